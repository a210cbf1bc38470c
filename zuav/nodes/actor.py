"""The shape every zuav process shares: one Zenoh session, one inbox, one loop.

A `Node` opens its session, calls `on_start`, runs `main` (which pulls messages from the
inbox with `pump`), and always calls `on_stop`, on every exit path, signals included;
`on_failure` sees an exception from `main` first. Zenoh callbacks do nothing but append
to the inbox (ZENOH-NOTES: a slow callback stalls the whole session), and run on the
Zenoh thread that received the item (`on_zenoh_thread`), so every message is handled on
the node's own thread, in arrival order; the one exception is
`subscribe_direct`, for streams the node only files away (an agent's peers' beacons).
An inbox item is the pair (handler, what it handles): the handler is named where the
subscription is declared, so a misspelt one fails there, never as an unhandled item.

Every subscriber, queryable, liveliness token and the session itself are released in
`close`, with a bounded wait: a session whose peer is frozen can take ~10 s to close.

Trust: a node holds its credentials (`identity`, `zuav.mesh.identity`) and seals every
payload it sends for its receivers: its publishers, its queries, its query replies (for
the asker alone) and its liveliness token key are wrapped here, so a node's own code
puts plain payloads. What it receives is checked (`zuav.nodes.intake.Intake`): on
Zenoh's thread, before the payload is queued, its size (`max_message`) and the cheap
checks (tokens' proofs there too); then, on the node's thread, its signature, the
message and whether it fits the run. The inbox is bounded (`zuav.nodes.inbox.Inbox`):
when it is full the oldest item goes, and is counted.
"""

from __future__ import annotations

import logging
import queue
import signal
import struct
import threading
import time
from collections.abc import Callable
from typing import Any

import zenoh

from zuav.errors import ZuavError
from zuav.interrupt import on_stop_signals
from zuav.mesh import codec, keys
from zuav.mesh.handles import CLOCK_REPLY, QUERY_WINDOW_S, Stale
from zuav.mesh.identity import (
    DUPLICATE,
    NOT_ADDRESSED,
    Identity,
    QueryCheck,
    Refused,
    SignedPublisher,
    SignedQuery,
)
from zuav.mesh.session import close_session, on_zenoh_thread  # noqa: F401 - re-exported
from zuav.nodes import sole
from zuav.nodes.inbox import Inbox, payload_size
from zuav.nodes.intake import MAX_MESSAGE, MAX_REPLY, Intake, kind_of
from zuav.nodes.stall import StallWatch
from zuav.nodes.supervisor_asks import (  # noqa: F401 - the settings' waits, re-exported
    SETTINGS_GET_S,
    SETTINGS_SUPERVISED_S,
    SETTINGS_WAIT_S,
    SupervisorAsks,
    by_hand,
)
from zuav.progress import say

log = logging.getLogger("zuav.node")

CLOCK_REPLY_EVERY_S = 5.0
"""How often at most a queryable tells one asker that its clock is off."""


CLOSE_S = 3.0
"""The longest a node waits for its session to close (a frozen peer can hold it ~10 s)."""

Handler = Callable[[Any], None]
"""What handles one inbox item (a sample, a query, a reply) on the node's thread."""


def STOP(reason: Any) -> None:  # noqa: N802 - a sentinel, named as one
    """The inbox's stop request (a signal, or `request_stop`): `pump` returns on it,
    never calls it."""


def query_kind(key: str) -> str:
    """The kind of a queryable's key (``config``, ``latest``...), ``?`` for a key that
    is not zuav's."""
    try:
        return keys.parse_key(key).kind
    except ValueError:
        return "?"


class Node(Intake, SupervisorAsks):
    """A mesh process. Subclasses implement `on_start`, `main`, and the handlers."""

    role = "node"
    closed_cleanly = True
    """False once `close` gave up waiting for the Zenoh session (it closes on Zenoh's
    threads): `zuav.cli.served` then leaves with ``os._exit``."""
    needs_identity = True
    """False only for the router, which runs no zuav logic and signs nothing."""
    max_message = MAX_MESSAGE
    """The largest publication this node takes, bytes."""

    def __init__(self, run: str, conf: zenoh.Config) -> None:
        self.run = run
        self.conf = conf
        self.session: zenoh.Session | None = None
        self.identity: Identity | None = None
        self.query_check: QueryCheck | None = None  # made with the first queryable
        """This node's credentials; `zuav.cli` sets them before `serve`."""
        self.drops = codec.DropCounter()
        self.inbox = Inbox(on_drop=self._inbox_dropped)
        self.stop_requested = threading.Event()
        self._other_versions: set[str] = set()
        self._told_the_time: dict[int, float] = {}  # asker: when it was last told
        self.clock_off: float | None = None
        """How far (s) this host's clock was found ahead of a queryable's (`reply_body`)."""
        self.stalls = StallWatch()
        self._handles: list[Any] = []
        self.sole_due = False
        """A node started by hand whose identity check is not done: looked again at its
        first declaration (`declaring`), that time for the last time."""
        self.sole_looked = False

    @property
    def principal(self) -> str:
        """Whose credentials this node must hold (``env``, ``supervisor``, ``uav/<j>``)."""
        uav = getattr(self, "uav", None)
        return self.role if uav is None else f"uav/{uav}"

    def _inbox_dropped(self, item: Any) -> None:
        self.drops.drop("inbox", "overflow")

    def _check_identity(self) -> None:
        ident = self.identity
        if ident is None:
            raise ZuavError(f"the {self.role} has no credentials: give --key FILE (the "
                            "run directory's keys/, or `zuav keys`)")
        if ident.run != self.run or ident.principal != self.principal:
            raise ZuavError(f"the credentials given are {ident.principal}'s of run "
                            f"{ident.run!r}, not {self.principal}'s of run {self.run!r}")

    # -- lifecycle ---------------------------------------------------------------------
    def serve(self) -> int:
        """Run the node to completion; returns the process exit code."""
        if self.needs_identity:
            self._check_identity()
        previous = on_stop_signals(self._on_signal)
        try:
            try:
                self.session = zenoh.open(self.conf)
            except zenoh.ZError as e:  # a client whose router never came: one line
                raise ZuavError(f"the {self.role} cannot reach the run: "
                                f"{' '.join(str(e).split(' at ')[0].split())}") from None
            alone = by_hand()  # started by hand: it says what it does (`zuav up` does)
            if alone:
                say(f"zuav {self.speaker()}: joining run {self.run} through "
                    f"{self.endpoints() or 'the endpoints its Zenoh config names'}")
            if self.needs_identity and self.role in keys.ROLES and alone:
                self.sole_due = True  # started by hand: no other may hold its identity
                self.check_sole()
            try:
                self.on_start()
                if alone:
                    say(f"zuav {self.speaker()}: in run {self.run}; it leaves when the run "
                        "ends")
                return self.main()
            except BaseException as e:
                self.on_failure(e)
                raise
            finally:
                self.on_stop()
        finally:
            self.close()
            for s, h in previous.items():
                signal.signal(s, h)

    def on_start(self) -> None:
        """Declare publishers, subscribers and tokens."""

    def main(self) -> int:
        raise NotImplementedError

    def on_stop(self) -> None:
        """Flush what the node owns (files, statistics); called on every exit path."""

    def on_failure(self, exc: BaseException) -> None:
        # A ZuavError is a user's one line, which the command prints (`user_errors`).
        if not isinstance(exc, KeyboardInterrupt | SystemExit | ZuavError):
            log.exception("%s failed: %s", self.role, exc)

    def request_stop(self, reason: str = "") -> None:
        self.stop_requested.set()
        self.inbox.put((STOP, reason))

    def _on_signal(self, signum: int, frame: Any) -> None:
        self.request_stop(signal.Signals(signum).name)

    def close(self) -> None:
        self.stalls.close()
        for h in reversed(self._handles):
            try:
                h.undeclare()
            except Exception:  # noqa: BLE001 - closing anyway; the session goes next
                pass
        self._handles.clear()
        if self.session is not None:
            self.closed_cleanly = close_session(self.session, timeout_s=CLOSE_S)
            self.session = None

    # -- declarations ------------------------------------------------------------------
    def _keep(self, handle: Any) -> Any:
        self._handles.append(handle)
        return handle

    def later(self, handler: Handler, limit: int = MAX_REPLY) -> Handler:
        """A callback for Zenoh's thread that only queues its argument for `handler`,
        which `pump` then calls on the node's thread (a `get`'s replies, for instance).
        A sample or reply over `limit` bytes, or one the cheap checks refuse
        (`Identity.admit`: not sealed for us, a copy, a signer over its budget), is
        refused there, never queued: a flood without credentials costs a MAC each."""
        put, drop, admit = self.inbox.put, self.drops.drop, self.identity_admit

        def queue_it(item: Any) -> None:
            size = payload_size(item)
            if isinstance(item, zenoh.Sample):
                key, payload = str(item.key_expr), item.payload
            elif isinstance(item, zenoh.Reply) and item.ok is not None:
                key, payload = str(item.ok.key_expr), item.ok.payload
            else:  # an error reply, or what a node hands itself
                put((handler, item), size)
                return
            if size > limit:
                drop(kind_of(key), "too_large", key)
                return
            if not admit(key, payload.to_bytes(), size):
                return
            put((handler, item), size)
        return queue_it

    def subscribe(self, key: str, handler: Handler) -> Any:
        """Samples on `key` go to the inbox and are handled by `handler`."""
        return self._keep(self.declaring().declare_subscriber(
            key, on_zenoh_thread(self.later(handler, self.max_message))))

    def subscribe_direct(self, key: str, callback: Callable[[Any], None]) -> Any:
        """Samples on `key` go straight to `callback`, on Zenoh's thread, not through the
        inbox: for a stream of small messages the node only files away (a peer's beacon)
        and need not wake for one by one. The callback must be quick, never block, never
        call Zenoh, and guard what it shares with the node's thread by a lock."""
        return self._keep(self.declaring().declare_subscriber(key, on_zenoh_thread(callback)))

    def get(self, key: str, handler: Handler | None = None, *, timeout: float,
            **options: Any) -> Any:
        """``session.get`` on one concrete key, every reply kept (no consolidation: a
        refused reply must not hide a good one); with `handler`, the replies go through
        the inbox. `options` go to ``session.get`` (congestion_control, say). The
        query is signed (`Identity.seal_query`): a queryable answers no one else."""
        assert self.session is not None and self.identity is not None
        cons = zenoh.ConsolidationMode.NONE
        payload = self.identity.seal_query(key)
        if handler is None:
            return self.session.get(key, timeout=timeout, consolidation=cons, payload=payload,
                                    **options)
        return self.session.get(key, on_zenoh_thread(self.later(handler)), timeout=timeout,
                                consolidation=cons, payload=payload, **options)

    def fetch(self, key: str, expect: type, *, timeout: float) -> list[Any]:
        """Every reply to a query on `key`, as `reply_message` takes it (the bad ones
        left out). Replies are not consolidated: one key can give many."""
        got = (self.reply_message(r, key, expect) for r in self.get(key, timeout=timeout))
        return [m for m in got if m is not None]

    def undeclare(self, handle: Any) -> None:
        """Undeclare a subscriber or publisher this node declared, before it closes."""
        self._handles.remove(handle)
        handle.undeclare()

    def watch_liveliness(self, key: str, handler: Handler) -> Any:
        """Liveliness PUT/DELETE samples on `key` (with history) go to `handler`, those
        of tokens whose proof is their node's only (checked on Zenoh's thread: tokens
        are few); the others are dropped and counted."""
        assert self.session is not None and self.identity is not None
        check, put, drop = self.identity.check_token, self.inbox.put, self.drops.drop

        def on_token(sample: Any) -> None:
            k = str(sample.key_expr)
            try:
                check(k)
            except Refused as e:
                drop("alive", e.reason, k, sender=e.signer)
                return
            put((handler, sample))
        return self._keep(self.declaring().liveliness().declare_subscriber(
            key, on_zenoh_thread(on_token), history=True))

    def queryable(self, key: str, handler: Handler) -> Any:
        """Queries on `key` that pass the cheap checks (`Identity.admit_query`, on
        Zenoh's thread) go to the inbox; those signed by one who may ask, fresh and not
        seen before (`QueryCheck`) reach `handler`, which replies on our thread (each
        reply sealed for its asker alone); the others are dropped, unanswered, and
        counted as ``<kind>_query``."""
        assert self.session is not None and self.identity is not None
        ident = self.identity
        if self.query_check is None:
            self.query_check = QueryCheck(ident)
        put, check, drop = self.inbox.put, self.query_check, self.drops.drop

        def checked(q: Any) -> None:
            k = str(q.key_expr)
            try:
                asker = check(k, None if q.payload is None else q.payload.to_bytes())
            except Refused as e:
                if e.reason != DUPLICATE:  # (two copies admitted at once: one answered)
                    drop(f"{query_kind(k)}_query", e.reason, k, sender=e.signer)
                if isinstance(e, Stale):
                    self._tell_the_time(q, k, e)
                return
            handler(SignedQuery(q, lambda rk, body: ident.seal_reply(rk, body, asker),
                                asker))

        def arrived(q: Any) -> None:  # Zenoh's thread: the cheap checks, then queue it
            k = str(q.key_expr)
            try:
                ident.admit_query(k, None if q.payload is None else q.payload.to_bytes())
            except Refused as e:
                # A copy of a query taken is ignored, as a copy of a payload is (a query
                # comes twice whenever two routes lead here, a router's and a direct
                # link): it is not answered again.
                if e.reason not in (DUPLICATE, NOT_ADDRESSED):
                    drop(f"{query_kind(k)}_query", e.reason, k, sender=e.signer)
                return
            put((checked, q))
        return self._keep(self.declaring().declare_queryable(key, on_zenoh_thread(arrived)))

    def _tell_the_time(self, q: Any, key: str, e: Stale) -> None:
        """Answer a query refused as stale with an error reply that holds our time,
        sealed for its asker (who passed the signature check): an asker whose clock is
        off then learns it, instead of waiting for an answer that never comes. At most
        one per asker every `CLOCK_REPLY_EVERY_S` (a replay of old queries costs that)."""
        now = time.monotonic()
        if now - self._told_the_time.get(e.asker, -CLOCK_REPLY_EVERY_S) < CLOCK_REPLY_EVERY_S:
            return
        self._told_the_time[e.asker] = now
        assert self.identity is not None
        log.warning("%s: a query on %s from %s is %+.0f s off this host's clock (more than "
                    "%.0f s): refused; the hosts' clocks must agree (NTP)", self.role, key,
                    e.signer, e.skew_ns / 1e9, QUERY_WINDOW_S)
        try:
            q.reply_err(self.identity.seal_reply(
                key, CLOCK_REPLY + struct.pack(">Q", time.time_ns()), e.asker))
        except (Refused, zenoh.ZError):
            pass  # no pair key with it, or the query timed out meanwhile

    def alive_key(self) -> str:
        """This node's liveliness token key (without its proof chunk)."""
        return keys.alive(self.run, self.role, getattr(self, "uav", None))  # type: ignore[arg-type]

    def check_sole(self) -> None:
        """Refuse to start (`ZuavError`) while another process of the run holds this
        node's identity: its liveliness token is up (`zuav.nodes.sole`). Not known yet
        (no link, or no token of the run seen yet), it stays due (`sole_due`) and is
        looked for a last time at the node's first declaration."""
        assert self.session is not None and self.identity is not None
        self.sole_due = not sole.check(
            self.session, self.conf, self.identity.token_key(self.alive_key()),
            keys.alive_all(self.run), self.stop_requested,
            sole.refusal(self.run, self.role, getattr(self, "uav", None)),
            last=self.sole_due and self.sole_looked,
            whole_with=None if self.role == "supervisor"
            else keys.alive(self.run, "supervisor") + "/")
        self.sole_looked = True

    def declaring(self) -> zenoh.Session:
        """The session, to declare on: first the identity check, while it is due (a node
        started by hand before it had a link), so that nothing is declared unchecked."""
        assert self.session is not None
        if self.sole_due:
            self.check_sole()
        return self.session

    def token(self, key: str) -> Any:
        """Declare this node's liveliness token: `key` with its proof chunk."""
        assert self.session is not None and self.identity is not None
        return self._keep(self.declaring().liveliness().declare_token(
            self.identity.token_key(key)))

    def publisher(self, key: str, remote_only: bool = False) -> Any:
        """A DROP publisher on `key` whose payloads are sealed (signed, or for a link
        kind a MAC: `Identity.sealer`); with `remote_only`, never delivered to this
        node's own subscriptions (an agent's beacon, in its own cell)."""
        assert self.session is not None
        ident = self.identity
        assert ident is not None
        where = zenoh.Locality.REMOTE if remote_only else zenoh.Locality.ANY
        return self._keep(SignedPublisher(self.declaring().declare_publisher(
            key, congestion_control=zenoh.CongestionControl.DROP, allowed_destination=where),
            ident.sealer(key), lambda body, to: ident.seal_to(key, body, to)))

    # -- the loop ----------------------------------------------------------------------
    def pump(self, until: Callable[[], bool] | None = None, timeout: float | None = None) -> bool:
        """Handle inbox messages until `until()` holds (True), the timeout passes or a
        stop is requested (False). With no `until`, handle until the timeout.

        The timeout counts only time this process ran: a stall (`zuav.nodes.stall`)
        does not use it up, as nothing was waited for meanwhile."""
        end = None if timeout is None else time.monotonic() + timeout
        stalled = self.stalls.stalled
        while True:
            if until is not None and until():
                return True
            if self.stop_requested.is_set():
                return False
            wait = None if end is None else end - time.monotonic()
            if wait is not None and wait <= 0:
                if self.stalls.under_way():  # not counted yet: look again once it is
                    wait = self.stalls.look_s
                elif self.stalls.stalled > stalled:
                    assert end is not None
                    end += self.stalls.stalled - stalled
                    stalled = self.stalls.stalled
                    continue
                else:
                    return False
            try:
                handler, item = self.inbox.get(timeout=wait)
            except queue.Empty:
                continue  # (the time is looked at again, and `until`)
            if handler is STOP:
                return False
            handler(item)
