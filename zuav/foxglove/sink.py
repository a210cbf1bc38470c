"""Where the Foxglove scene goes: an MCAP file, a live WebSocket server, or both.

One `FoxgloveSink` owns a foxglove-sdk `Context` with a channel per topic of
`zuav.foxglove.scene` and the sinks attached to it: ``open_mcap`` (the SDK's MCAP writer;
the file stays readable by the plain `mcap` reader) and ``start_server`` (the Foxglove
WebSocket protocol, which the Foxglove app opens as "Foxglove WebSocket"). `publish`
builds the messages of a tick only when some sink takes them: a live server nobody
watches costs one check per tick (`docs/performance.md`).

While a client watches, a tick is sent at most `max_hz` times a second (the rest are
skipped): a viewer never slows a run to its own pace. A file takes every tick.

The SDK's server speaks the protocol under the subprotocol names ``foxglove.sdk.v1`` and
``foxglove.sdk.v1.1`` only; the Foxglove app before the SDK, Lichtblick, and the clients
of ``@foxglove/ws-protocol`` and ``foxglove-websocket`` offer the same protocol as
``foxglove.websocket.v1``. So the address the user gives is held by `_Front`: it reads
each client's HTTP upgrade request, offers a ``foxglove.websocket.v1``-only client to the
SDK's server (on a loopback port) as ``foxglove.sdk.v1``, names the answer back, and
then relays the bytes unchanged. A client offering none of `SUBPROTOCOLS` gets a 400 that
names them, and the first refusal is one line on stderr (`zuav.progress.note`, away from
the progress bar), the SDK's own "handshake failed" included; later ones are not shown.

The SDK's `Channel.log` keeps the GIL while it hands a message to the sinks, and what
the SDK calls back into Python runs under it: on its own threads, or on the logging
thread itself, where an exception raised in Python (a Ctrl-C's KeyboardInterrupt) may be
lost in the SDK. So the sink gives the SDK no Python callback: who watches is `_Front`'s
count of the clients it relays (not a ServerListener, which the SDK calls as a client
subscribes or leaves), and only the SDK's warnings and errors reach Python logging
(`_route_sdk_log`). (On CI a `zuav sim --live` whose watcher had just left ran on after
its Ctrl-C; `zuav.interrupt` is what makes any lost Ctrl-C stop a run.)
"""

from __future__ import annotations

import logging
import os
import socket
import threading
import time
from collections.abc import Callable
from pathlib import Path

import foxglove
from foxglove.channels import FrameTransformsChannel, PointCloudChannel, SceneUpdateChannel

from zuav.errors import InputError
from zuav.foxglove.scene import (
    FLEET_SCHEMA,
    UAVS_SCHEMA,
    SceneState,
    fleet_metrics,
    scene_update,
    transforms,
    uav_metrics,
    users_cloud,
)

DEFAULT_PORT = 8765
"""The Foxglove app's default connection (ws://localhost:8765)."""
SDK_SUBPROTOCOLS = ("foxglove.sdk.v1.1", "foxglove.sdk.v1")
"""The WebSocket subprotocols the SDK's server accepts."""
LEGACY_SUBPROTOCOL = "foxglove.websocket.v1"
"""The same protocol under its name before the SDK (offered to the SDK as foxglove.sdk.v1)."""
SUBPROTOCOLS = (*SDK_SUBPROTOCOLS, LEGACY_SUBPROTOCOL)
"""What `--live` serves."""
HEAD_MAX = 16384
"""The longest HTTP upgrade request (or answer) `_Front` reads."""
HANDSHAKE_S = 10.0
"""How long a client (and the SDK's server) may take over the HTTP upgrade."""
ACCEPT_POLL_S = 0.25
"""How often the front's accept loop looks whether it is closed."""


def parse_address(text: str) -> tuple[str, int]:
    """``[HOST:]PORT`` -> (host, port); the host defaults to 127.0.0.1 (this machine
    only). InputError for anything else."""
    host, _, port = text.strip().rpartition(":")
    host = host.strip("[]") or "127.0.0.1"
    try:
        p = int(port)
    except ValueError:
        p = -1
    if not 0 <= p <= 65535:
        raise InputError(f"--live {text!r}: expected [HOST:]PORT with a port 0-65535")
    return host, p


def live_line(host: str, port: int | None) -> str:
    """The line `zuav sim` and `zuav up` say where a client connects with."""
    where = f"[{host}]" if ":" in host else host
    return (f"live: Foxglove WebSocket on ws://{where}:{port} (in Foxglove: Open "
            f"connection; subprotocols {', '.join(SUBPROTOCOLS)})")


def listen_socket(host: str, port: int) -> socket.socket:
    """A listening socket on host:port (port 0: a free one), for `FoxgloveSink`'s
    `live_socket`; InputError (one line) if it cannot listen there, a taken port
    included. `zuav sim` and `zuav up` both open it before anything else starts."""
    family = socket.AF_INET6 if ":" in host else socket.AF_INET
    try:
        return socket.create_server((host, port), family=family)
    except OSError as e:
        why = os.strerror(e.errno) if e.errno else str(e)  # not create_server's wording
        raise InputError(f"--live {host}:{port}: cannot listen there ({why})") from None


class _Refusals:
    """The first refused handshake as one line (`zuav.progress.note`), later ones not."""

    def __init__(self) -> None:
        self.count = 0
        self._lock = threading.Lock()

    def __call__(self, why: str) -> None:
        with self._lock:
            self.count += 1
            if self.count > 1:
                return
        from zuav.progress import note

        note(f"live: a client's WebSocket handshake was refused ({why}); --live serves "
             f"the subprotocols {', '.join(SUBPROTOCOLS)} (docs/foxglove.md); further "
             "refusals are not shown")


REFUSALS = _Refusals()
"""This process's refused handshakes (the SDK logs its own on the ``foxglove`` logger)."""


class _SdkLog(logging.Handler):
    """The SDK's log records (its Rust side logs through `logging`): a failed handshake
    to `REFUSALS`, anything else one line away from the bar."""

    def emit(self, record: logging.LogRecord) -> None:
        msg = record.getMessage()
        if "handshake" in msg:  # "Dropping client 127.0.0.1:N: ...": N is the front's
            REFUSALS(f"by the SDK's server: {msg.rpartition(': ')[2]}")
        else:
            from zuav.progress import note

            note(f"live: {msg}")


def _route_sdk_log() -> None:
    # Only the SDK's warnings and errors reach Python: each record that does takes the
    # GIL on the SDK's own thread (see the module's docstring).
    foxglove.set_log_level("WARNING")
    sdk = logging.getLogger("foxglove")
    if not any(isinstance(h, _SdkLog) for h in sdk.handlers):
        sdk.addHandler(_SdkLog(logging.WARNING))
        sdk.propagate = False


def _read_head(sock: socket.socket, data: bytes = b"") -> tuple[bytes, bytes] | None:
    """An HTTP head from `sock` (up to its blank line, included) and the bytes after it;
    None if the peer closed, took too long or sent more than HEAD_MAX without one."""
    while b"\r\n\r\n" not in data:
        if len(data) > HEAD_MAX:
            return None
        try:
            chunk = sock.recv(4096)
        except OSError:
            return None
        if not chunk:
            return None
        data += chunk
    head, _, rest = data.partition(b"\r\n\r\n")
    return head + b"\r\n\r\n", rest


def _is_protocol_header(line: bytes) -> bool:
    return line.partition(b":")[0].strip().lower() == b"sec-websocket-protocol"


def _offered(head: bytes) -> list[str]:
    """The subprotocols an upgrade request offers (or its answer names), in order."""
    out = []
    for line in head.split(b"\r\n")[1:]:
        if _is_protocol_header(line):
            value = line.partition(b":")[2].decode("latin-1")
            out += [t.strip() for t in value.split(",") if t.strip()]
    return out


def _rename(head: bytes, new: str) -> bytes:
    """`head` with its Sec-WebSocket-Protocol header(s) replaced by one naming `new`."""
    lines = [x for x in head.split(b"\r\n") if not _is_protocol_header(x)]
    lines.insert(lines.index(b""), b"Sec-WebSocket-Protocol: " + new.encode("latin-1"))
    return b"\r\n".join(lines)


def _refuse(conn: socket.socket, offered: list[str]) -> None:
    body = (f"zuav --live serves the WebSocket subprotocols {', '.join(SUBPROTOCOLS)}; "
            f"this request offered {', '.join(offered) or 'none'}\n").encode()
    try:
        conn.sendall(b"HTTP/1.1 400 Bad Request\r\nContent-Type: text/plain\r\n"
                     b"Connection: close\r\nContent-Length: " + str(len(body)).encode()
                     + b"\r\n\r\n" + body)
    except OSError:
        pass


def _pipe(src: socket.socket, dst: socket.socket) -> None:
    """Copy src to dst until src ends; then end dst's sending side."""
    try:
        while data := src.recv(65536):
            dst.sendall(data)
    except OSError:
        pass
    try:
        dst.shutdown(socket.SHUT_WR)
    except OSError:
        pass


class _Front:
    """The user's `--live` address: each client's upgrade checked and, for a
    ``foxglove.websocket.v1`` client, renamed; then relayed to the SDK's server on
    127.0.0.1:`inner_port` (see the module's docstring)."""

    def __init__(self, sock: socket.socket, inner_port: int,
                 refused: Callable[[str], None] = REFUSALS) -> None:
        self.sock = sock
        self.port = int(sock.getsockname()[1])
        self.inner = ("127.0.0.1", inner_port)
        self.refused = refused
        self.closed = threading.Event()
        self._conns: set[socket.socket] = set()
        self._lock = threading.Lock()
        self.watching = 0
        """Clients upgraded and relayed now (whoever may want a tick)."""
        sock.settimeout(ACCEPT_POLL_S)
        self.thread = threading.Thread(target=self._accept, name="live-front", daemon=True)
        self.thread.start()

    def _accept(self) -> None:
        while not self.closed.is_set():
            try:
                conn, _ = self.sock.accept()
            except TimeoutError:
                continue
            except OSError:
                return  # closed
            threading.Thread(target=self._serve, args=(conn,), name="live-client",
                             daemon=True).start()

    def _track(self, x: socket.socket, add: bool = True) -> None:
        with self._lock:
            (self._conns.add if add else self._conns.discard)(x)

    def _serve(self, conn: socket.socket) -> None:
        up = None
        relayed = False
        self._track(conn)
        try:
            conn.settimeout(HANDSHAKE_S)
            got = _read_head(conn)
            if got is None:
                return
            head, rest = got
            offered = _offered(head)
            if not any(p in SUBPROTOCOLS for p in offered):
                self.refused("it offered " + (", ".join(offered) or "no subprotocol"))
                _refuse(conn, offered)
                return
            legacy = not any(p in SDK_SUBPROTOCOLS for p in offered)
            if legacy:
                head = _rename(head, "foxglove.sdk.v1")
            up = socket.create_connection(self.inner, timeout=HANDSHAKE_S)
            self._track(up)
            up.sendall(head + rest)
            answer = _read_head(up)
            if answer is None:
                return
            head, rest = answer
            if legacy and _offered(head) == ["foxglove.sdk.v1"]:
                head = _rename(head, LEGACY_SUBPROTOCOL)
            conn.sendall(head + rest)
            conn.settimeout(None)
            up.settimeout(None)
            with self._lock:
                self.watching += 1
                relayed = True
            back = threading.Thread(target=_pipe, args=(up, conn), name="live-relay",
                                    daemon=True)
            back.start()
            _pipe(conn, up)
            back.join()
        except OSError:
            pass
        finally:
            if relayed:
                with self._lock:
                    self.watching -= 1
            for x in (conn, up):
                if x is not None:
                    self._track(x, add=False)
                    x.close()

    def close(self) -> None:
        """Stop accepting, and end every connection relayed."""
        self.closed.set()
        self.thread.join(timeout=2 * ACCEPT_POLL_S + 1.0)
        self.sock.close()
        with self._lock:
            conns = list(self._conns)
        for x in conns:
            try:
                x.shutdown(socket.SHUT_RDWR)
            except OSError:
                pass


class FoxgloveSink:
    """The scene's channels and their sinks; `close` ends both."""

    def __init__(self, mcap: Path | None = None, live: tuple[str, int] | None = None,
                 max_hz: float = 30.0, live_socket: socket.socket | None = None) -> None:
        """`live`: listen on (host, port) (InputError if it cannot); or `live_socket`, a
        listening socket opened already (`listen_socket`; a `zuav up` supervisor's,
        passed on by its launcher), which the sink then owns."""
        self.context = foxglove.Context()
        ctx = self.context
        self._scene = SceneUpdateChannel("/scene", context=ctx)
        self._users = PointCloudChannel("/users", context=ctx)
        self._tf = FrameTransformsChannel("/tf", context=ctx)
        self._fleet = foxglove.Channel("/fleet", schema=FLEET_SCHEMA, context=ctx)
        self._uavs = foxglove.Channel("/uavs", schema=UAVS_SCHEMA, context=ctx)
        self._channels = (self._scene, self._users, self._tf, self._fleet, self._uavs)
        self.writer = foxglove.open_mcap(mcap, context=ctx) if mcap else None
        self.server = None
        self.front: _Front | None = None
        self.published = 0
        self._min_gap_ns = int(1e9 / max_hz) if max_hz > 0 else 0
        self._last_live = 0
        if live is not None and live_socket is None:
            live_socket = listen_socket(*live)
        if live_socket is not None:
            _route_sdk_log()
            try:  # the SDK's own server, on a loopback port only the front connects to
                self.server = foxglove.start_server(
                    name="zuav", host="127.0.0.1", port=0, context=ctx)
            except Exception as e:  # noqa: BLE001 - the SDK's error, whatever it is
                live_socket.close()
                self.close()
                raise InputError(f"--live: the Foxglove server cannot start ({e})") from None
            self.front = _Front(live_socket, self.server.port)

    @property
    def port(self) -> int | None:
        """The live address's port (the one chosen when asked for port 0)."""
        return self.front.port if self.front is not None else None

    def wanted(self) -> bool:
        """Whether a tick published now would go anywhere (a file, or a watching client
        whose rate allows it)."""
        if self.writer is not None:
            return True
        if self.front is None or not self.front.watching:
            return False
        return time.monotonic_ns() - self._last_live >= self._min_gap_ns

    def publish(self, state: SceneState, time_ns: int | None = None) -> bool:
        """Send one tick to every sink that takes it; False if none did."""
        if not self.wanted():
            return False
        t = time_ns or time.time_ns()
        self._last_live = time.monotonic_ns()
        self._scene.log(scene_update(state, t), log_time=t)
        self._users.log(users_cloud(state, t), log_time=t)
        self._tf.log(transforms(state, t), log_time=t)
        self._fleet.log(fleet_metrics(state), log_time=t)
        self._uavs.log(uav_metrics(state), log_time=t)
        self.published += 1
        return True

    def close(self) -> None:
        if self.front is not None:
            self.front.close()
            self.front = None
        if self.server is not None:
            self.server.stop()
            self.server = None
        if self.writer is not None:
            self.writer.close()
            self.writer = None
