"""Zenoh session configuration, endpoint checks and a bounded close for zuav processes.

This is the only module that builds a `zenoh.Config` (`make_config`) and the place
where the hazards measured in ZENOH-NOTES are dealt with once:

* `close_session` closes a session in a daemon thread with a timeout: closing while a
  peer is frozen can hang for about 10 s.
* `check_endpoint` / `parse_endpoint` validate endpoints (those given to `make_config`
  and on the command line) before Zenoh sees them, with a readable error.
* Cut links: closing a link to a cut-off peer blocks one of Zenoh's receiving threads
  for up to 10 s (its SO_LINGER); `make_config` gives the process `RX_THREADS` of them
  (`runtime_env`), so that peers cut at once do not stall its other links.
* Lease: `make_config` announces a 1000 ms lease by default. A frozen or partitioned
  process is noticed after about 0.95 x the lease *it* announces, so every process of
  a run should use the short lease.

Processes use the zenoh API directly on the session (see `zuav.nodes.actor.Node`:
subscribers whose callbacks only queue samples, DROP publishers, queryables, liveliness
tokens).

Topology: a run has one router (any session opened with ``mode="router"`` is a full
router, no zenohd needed); the supervisor and the env are peers that ``connect`` to it
and learn each other's locators through gossip, then connect directly, and so do the
agents; with ``mesh.hub`` the env is a router too, and the agents `zuav up` starts are
its clients (one link each, `CLIENT_RX_THREADS`); agents started by hand are peers or
clients of their host's router
(docs/architecture.md, "Topology").
Peers must listen on an address the others can reach for that (``tcp/127.0.0.1:0`` on
one host; ``tcp/0.0.0.0:0`` or the host's address across hosts: `zuav up
--listen-host` gives it to every process it starts, see docs/architecture.md).
Multicast scouting is off unless asked for. A lost link is dialled again at least every
`RECONNECT_MAX_MS` (Zenoh's default backs off to 4 s), so that a host whose link was cut
rejoins soon after the link is back.
"""

from __future__ import annotations

import ipaddress
import json
import logging
import os
import re
import threading
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from typing import Any, Literal

import zenoh

__all__ = [
    "MODES",
    "Endpoint",
    "check_endpoint",
    "close_session",
    "local_endpoint",
    "make_config",
    "parse_endpoint",
]

log = logging.getLogger("zuav.mesh")

Mode = Literal["peer", "client", "router"]
MODES: tuple[str, ...] = ("peer", "client", "router")


# -- endpoints -------------------------------------------------------------------------

_IP_PROTOCOLS = ("tcp", "udp", "tls", "quic", "ws")
PROTOCOLS = (*_IP_PROTOCOLS, "unixsock-stream")
"""Endpoint protocols `parse_endpoint` accepts."""

_HOST_RE = re.compile(
    r"(?=.{1,253}$)[A-Za-z0-9](?:[A-Za-z0-9-]{0,61}[A-Za-z0-9])?"
    r"(?:\.[A-Za-z0-9](?:[A-Za-z0-9-]{0,61}[A-Za-z0-9])?)*")
_PORT_RE = re.compile(r"0|[1-9][0-9]{0,4}")


@dataclass(frozen=True)
class Endpoint:
    """A parsed Zenoh endpoint ``<proto>/<address>[?metadata][#config]``."""

    proto: str
    host: str
    """Host name, IPv4 address or IPv6 address (without brackets); the socket path
    for ``unixsock-stream``."""
    port: int | None
    """None for ``unixsock-stream``."""
    suffix: str = ""
    """``?metadata`` and/or ``#config`` part, verbatim."""

    def __str__(self) -> str:
        if self.port is None:
            return f"{self.proto}/{self.host}{self.suffix}"
        host = f"[{self.host}]" if ":" in self.host else self.host
        return f"{self.proto}/{host}:{self.port}{self.suffix}"


def parse_endpoint(text: str, *, listen: bool = False) -> Endpoint:
    """Parse and check an endpoint such as ``tcp/127.0.0.1:7447``; ValueError if bad.

    Port 0 (let the OS choose) is valid only for a `listen` endpoint.
    """
    def bad(why: str) -> ValueError:
        return ValueError(
            f"invalid endpoint {text!r}: {why} "
            f"(expected <proto>/<host>:<port>, e.g. tcp/127.0.0.1:7447)")

    if not isinstance(text, str):
        raise ValueError(f"invalid endpoint {text!r}: expected a string")
    if any(c.isspace() for c in text):
        raise bad("contains white space")
    proto, sep, rest = text.partition("/")
    if not sep:
        raise bad("no '/' after the protocol")
    if proto not in PROTOCOLS:
        raise bad(f"unknown protocol {proto!r} (one of {', '.join(PROTOCOLS)})")
    cut = min((i for i in (rest.find("?"), rest.find("#")) if i >= 0), default=len(rest))
    address, suffix = rest[:cut], rest[cut:]
    if suffix in ("?", "#"):
        raise bad("empty metadata or config part")
    if proto == "unixsock-stream":
        if not address:
            raise bad("empty socket path")
        return Endpoint(proto, address, None, suffix)
    host, sep, port_text = address.rpartition(":")
    if not sep:
        raise bad("no ':<port>'")
    if _PORT_RE.fullmatch(port_text) is None or int(port_text) > 65535:
        raise bad(f"port {port_text!r} is not a number in 0-65535")
    port = int(port_text)
    if port == 0 and not listen:
        raise bad("port 0 is only valid for listening")
    if host.startswith("[") and host.endswith("]"):
        try:
            host = str(ipaddress.IPv6Address(host[1:-1]))
        except ValueError:
            raise bad(f"bad IPv6 address {host!r}") from None
    elif ":" in host:
        raise bad("an IPv6 address must be in brackets, e.g. tcp/[::1]:7447")
    elif not host:
        raise bad("empty host")
    elif re.fullmatch(r"[0-9.]+", host):
        try:
            host = str(ipaddress.IPv4Address(host))
        except ValueError:
            raise bad(f"bad IPv4 address {host!r}") from None
    elif host.startswith("<") and host.endswith(">"):
        raise bad(f"{host} is a placeholder: put the address of the run's host there "
                  "(the host that ran `zuav up`)")
    elif _HOST_RE.fullmatch(host) is None:
        raise bad(f"bad host name {host!r}")
    return Endpoint(proto, host, port, suffix)


def check_endpoint(text: str, *, listen: bool = False) -> str:
    """The canonical string of a valid endpoint; ValueError if it is not one."""
    return str(parse_endpoint(text, listen=listen))


_WILDCARDS = {"0.0.0.0": "127.0.0.1", "::": "::1"}


def local_endpoint(text: str) -> str:
    """The endpoint a process on this host connects to for listen endpoint `text`: a
    wildcard address (``0.0.0.0``, ``[::]``) becomes loopback, anything else stays."""
    e = parse_endpoint(text, listen=True)
    host = _WILDCARDS.get(e.host, e.host)
    return str(Endpoint(e.proto, host, e.port, e.suffix))


# -- configuration ---------------------------------------------------------------------

_GOSSIP_TARGET = {"router": ["router", "peer"], "peer": ["router", "peer"]}
_GOSSIP_AUTOCONNECT = {"router": [], "peer": ["router", "peer"]}
_GOSSIP_STRATEGY = {"peer": {"to_router": "always", "to_peer": "greater-zid"}}
_GOSSIP_NO_DIAL = {"router": [], "peer": ["router"]}
"""A process everyone dials (`zuav up`'s env: every agent and the supervisor connect to
its own port) need dial no peer, and should not: Zenoh 1.10 redialling a peer whose host
was cut off held the dialling process's routing for about 10 s (issue #13), and the
env's routing carries every agent's tick (tests/test_two_hosts.py)."""
RECONNECT_MAX_MS = 1000
"""The longest pause between two attempts to dial a lost ``connect`` endpoint again."""
RX_THREADS = 32
"""Worker threads of Zenoh's receiving runtime in every zuav process. Zenoh 1.10 sets
SO_LINGER to 10 s on its TCP and TLS sockets, so closing a link whose peer is cut off
(its lease ran out) blocks the thread that closes it, one of these, until the peer
acknowledges or for 10 s. With Zenoh's default of 2, two peers cut at once (two agents
on a host that lost its link) stalled every link of the process, its local ones too:
host A's world stopped for the whole cut (tests/test_two_hosts.py). With 32, up to 30
peers of a process can be cut at once at no cost to the others; a fleet with more
processes on one host sets ``ZENOH_RUNTIME`` itself (see `runtime_env`)."""


CLIENT_OPEN_WAIT_MS = 120_000
"""How long a client's `zenoh.open` waits for its router (`connect/timeout_ms`): an agent
of `zuav up` may start before its env listens, one on another host before that host's
router (the run's own start timeout is 120 s by default)."""
CLIENT_RX_THREADS = 1
"""A client's receiving threads: one, not Zenoh's default of 2. A client has one link, to
its router; closing it when it is cut holds that thread (`RX_THREADS`) only while the
link is cut, when there is nothing else to receive, and the close ends once the link is
back. With two, both wake for every message (one works, the other looks for work):
one thread makes a 10-UAV greedy tick about 10 % cheaper and faster (docs/performance.md
section 7)."""
_OURS = {"client": f"(rx: (worker_threads: {CLIENT_RX_THREADS}))",
         "peer": f"(rx: (worker_threads: {RX_THREADS}))"}


def runtime_env(mode: str = "peer",
                environ: dict[str, str] | os._Environ[str] = os.environ) -> str:
    """Set ``ZENOH_RUNTIME`` in `environ` to this mode's receiving threads (`RX_THREADS`;
    a client, with one link, `CLIENT_RX_THREADS`) unless it holds a value of the user's
    (Zenoh's own variable, read once, when its first session opens: a process of ours
    calls this before it opens one; a value of ours inherited from the process that
    started this one is replaced); return the value in force."""
    ours = _OURS["client" if mode == "client" else "peer"]
    if environ.get("ZENOH_RUNTIME") in (None, *_OURS.values()):
        environ["ZENOH_RUNTIME"] = ours
    return environ["ZENOH_RUNTIME"]


def make_config(
    mode: Mode = "peer",
    *,
    listen: Sequence[str] | None = None,
    connect: Sequence[str] | None = None,
    multicast_scouting: bool = False,
    lease_ms: int = 1000,
    gossip: bool = True,
    dial_peers: bool = True,
    timeout_ms: int | None = None,
    scouting_delay_ms: int | None = None,
    extra: Mapping[str, Any] | None = None,
    base_file: str | None = None,
) -> zenoh.Config:
    """Build the `zenoh.Config` of a zuav process.

    mode:               ``peer`` (every zuav node), ``router`` (the run's router) or
                        ``client`` (talks only through a router).
    listen:             endpoints to listen on; None keeps Zenoh's default for the
                        mode (a peer on ``tcp/[::]:0``, a router on ``tcp/[::]:7447``),
                        ``[]`` listens nowhere. Port 0 lets the OS choose.
    connect:            endpoints to connect to (the router).
    multicast_scouting: UDP multicast discovery (off: runs and tests stay isolated).
    lease_ms:           the link lease this process announces, ms; peers notice it
                        frozen or cut off after about 0.95 x this.
    gossip:             gossip scouting, much as ros2/rmw_zenoh does: the router
                        gossips to everyone, and peers connect to every peer they
                        learn of (``greater-zid`` strategy: one link per pair), which
                        turns a star around the router into a full mesh. Unlike
                        rmw_zenoh, peers gossip to peers too, so that a process that
                        joins through any peer (zuav up's env) learns the whole mesh
                        when the router is gone.
    dial_peers:         with gossip, dial the peers gossip names (the pair's
                        greater id dials). False: this process takes the links others
                        open to it, and dials only its ``connect`` endpoints, so it
                        never waits on a peer that went away (the env: see
                        `_GOSSIP_NO_DIAL`).
    timeout_ms:         ``connect/timeout_ms``: how long `zenoh.open` keeps trying the
                        connect endpoints; -1 waits forever, None keeps Zenoh's default
                        (a client fails at once when its router is down, a peer returns
                        and retries in the background).
    scouting_delay_ms:  ``scouting/delay``: how long `zenoh.open` waits for scouting to
                        settle (Zenoh's default is 500 ms, and a router always waits
                        it); 0 makes `open` return at once.
    extra:              further ``{key: value}`` settings, each inserted with
                        ``insert_json5(key, json.dumps(value))`` last.
    base_file:          a Zenoh JSON5 config file to start from (TLS certificates,
                        access control...); the settings above are applied over it.

    It also gives this process's Zenoh runtime `RX_THREADS` receiving threads
    (`runtime_env`), which must happen before its first session opens.
    """
    runtime_env(mode)
    if mode not in MODES:
        raise ValueError(f"invalid mode {mode!r}: expected one of {', '.join(MODES)}")
    if type(lease_ms) is not int or lease_ms < 100:
        raise ValueError(f"lease_ms must be an int >= 100, got {lease_ms!r}")
    if timeout_ms is not None and (type(timeout_ms) is not int or timeout_ms < -1):
        raise ValueError(f"timeout_ms must be an int >= -1 or None, got {timeout_ms!r}")
    if scouting_delay_ms is not None and (
            type(scouting_delay_ms) is not int or scouting_delay_ms < 0):
        raise ValueError(f"scouting_delay_ms must be an int >= 0, got {scouting_delay_ms!r}")
    listen_eps = None if listen is None else [
        check_endpoint(e, listen=True) for e in _as_list(listen, "listen")]
    connect_eps = [] if connect is None else [
        check_endpoint(e) for e in _as_list(connect, "connect")]
    if mode == "client" and listen_eps:
        raise ValueError("a client does not listen: give listen only to peers and routers")
    if mode == "client" and not connect_eps and not multicast_scouting:
        raise ValueError("a client needs a router to connect to (connect=[...])")

    settings: list[tuple[str, Any]] = [
        ("mode", mode),
        ("connect/endpoints", connect_eps),
        ("scouting/multicast/enabled", bool(multicast_scouting)),
        ("transport/link/tx/lease", lease_ms),
        # What may block waits at most a lease for room on a stuck link, then the link
        # is closed (Zenoh waits 5 s): a peer that stopped reading that long is as good
        # as gone, and a send to it must not hold up the rest (issue #18).
        ("transport/link/tx/queue/congestion_control/block/wait_before_close",
         lease_ms * 1000),
        ("scouting/gossip/enabled", bool(gossip)),
        ("connect/retry", {"period_init_ms": min(500, RECONNECT_MAX_MS),
                           "period_max_ms": RECONNECT_MAX_MS, "period_increase_factor": 2}),
        # Zenoh's shared-memory transport only takes messages over 3 KiB; zuav's are a
        # few hundred bytes. Left on, every pair of local peers negotiates it and each
        # process runs its watchdog threads (about 0.1 ms of CPU per process per tick).
        ("transport/shared_memory/enabled", False),
    ]
    if listen_eps is not None:
        settings.append(("listen/endpoints", listen_eps))
    if gossip:
        settings += [
            ("scouting/gossip/multihop", False),
            ("scouting/gossip/target", _GOSSIP_TARGET),
            ("scouting/gossip/autoconnect",
             _GOSSIP_AUTOCONNECT if dial_peers else _GOSSIP_NO_DIAL),
            ("scouting/gossip/autoconnect_strategy", _GOSSIP_STRATEGY),
        ]
    if timeout_ms is not None:
        settings.append(("connect/timeout_ms", timeout_ms))
    if scouting_delay_ms is not None:
        settings.append(("scouting/delay", scouting_delay_ms))
    settings += list((extra or {}).items())

    if base_file is None:
        cfg = zenoh.Config()
    else:
        try:
            cfg = zenoh.Config.from_file(str(base_file))
        except Exception as e:  # zenoh's own error type: a missing or malformed file
            # One line: a parse error comes drawn over several (the line, a caret).
            raise ValueError(f"zenoh config file {base_file}: {' '.join(str(e).split())}"
                             ) from None
    for key, value in settings:
        try:
            cfg.insert_json5(key, json.dumps(value))
        except Exception as e:  # zenoh raises its own error type for a bad key/value
            raise ValueError(f"zenoh config {key} = {value!r} rejected: {e}") from None
    _check_tls(cfg, base_file)
    return cfg


_TLS = "transport/link/tls"


def _tls_endpoints(cfg: zenoh.Config, which: str) -> bool:
    """Whether the config's `which` (listen, connect) endpoints include a tls/ one."""
    try:
        value = json.loads(cfg.get_json(f"{which}/endpoints"))
    except Exception:  # not set
        return False
    found = value.values() if isinstance(value, dict) else [value]  # per mode, or a list
    return any(isinstance(e, str) and e.startswith("tls/")
               for v in found for e in (v if isinstance(v, list) else [v]))


def _check_tls(cfg: zenoh.Config, base_file: str | os.PathLike[str] | None) -> None:
    """tls/ endpoints need the host's certificates in the config (as files or inline,
    ``_base64``), and the files it names must be there: else Zenoh fails only when the
    router or a node listens or connects, in a child process, after the run has started.
    ValueError naming what is missing."""
    listening, connecting = _tls_endpoints(cfg, "listen"), _tls_endpoints(cfg, "connect")
    if not (listening or connecting):
        return
    fix = "(deploy/make-certs.sh writes one per host; deploy/README.md)"
    if base_file is None:
        raise ValueError(f"tls/ endpoints need the host's certificates: give --zenoh-config "
                         f"FILE {fix}")
    where = f"zenoh config file {base_file}"

    def field(name: str) -> Any:
        try:
            return json.loads(cfg.get_json(f"{_TLS}/{name}"))
        except Exception:
            return None

    mtls = bool(field("enable_mtls"))
    need = ["root_ca_certificate"] if connecting or mtls else []
    if listening:
        need += ["listen_certificate", "listen_private_key"]
    if connecting and mtls:
        need += ["connect_certificate", "connect_private_key"]
    for name in need:
        if field(f"{name}_base64"):
            continue
        path = field(name)
        if not path:
            raise ValueError(f"tls/ endpoints need the host's certificates, and {where} has "
                             f"no transport.link.tls.{name} (nor {name}_base64) {fix}")
        path = str(path)
        why = ("does not exist" if not os.path.exists(path) else "is a folder"
               if os.path.isdir(path) else None if os.access(path, os.R_OK) else "cannot be read")
        if why is not None:
            raise ValueError(f"{where}: transport.link.tls.{name} {path} {why} {fix}")


def _as_list(value: Sequence[str], name: str) -> list[str]:
    if isinstance(value, str):
        raise ValueError(f"{name} must be a list of endpoints, not one string {value!r}")
    return list(value)


# -- session lifetime ------------------------------------------------------------------

def close_session(session: zenoh.Session, timeout_s: float = 5.0) -> bool:
    """Close `session`, giving up after `timeout_s`; True if it closed cleanly.

    ``Session.close`` can block for about 10 s, or raise "close operation timed out",
    when a peer is frozen. It runs here in a daemon thread (it releases the GIL), so
    the caller goes on after `timeout_s` at the latest; the close then finishes in the
    background or dies with the process.
    """
    try:
        if session.is_closed():
            return True
    except Exception:  # noqa: BLE001 - a half-dead session: try to close anyway
        pass
    done = threading.Event()
    errors: list[BaseException] = []

    def run() -> None:
        try:
            session.close()
        except BaseException as e:  # noqa: BLE001 - reported below
            errors.append(e)
        finally:
            done.set()

    threading.Thread(target=run, name="zuav-zenoh-close", daemon=True).start()
    if not done.wait(timeout_s):
        log.warning("zenoh session did not close within %.1f s; leaving it to close in "
                    "the background", timeout_s)
        return False
    if errors:
        log.warning("zenoh session close failed: %s", errors[0])
        return False
    return True


def on_zenoh_thread(callback: Callable[[Any], None]) -> Any:
    """`callback` as a Zenoh handler that runs on the Zenoh thread that received the item.
    zenoh-python's default runs each handler in a Python thread of its own, fed through a
    channel: a thread per subscriber, queryable and query (an agent had some 20), and a
    hand-off between threads per message. Every callback of a node only queues the item,
    or files a beacon away, in microseconds (ZENOH-NOTES: never block one)."""
    return zenoh.handlers.Callback(callback, indirect=False)
