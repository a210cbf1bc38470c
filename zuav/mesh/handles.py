"""A node's sealed handles: a publisher that seals what it puts, a query whose replies
are sealed for the asker, and the queryable's check of a query's time and nonce."""

from __future__ import annotations

import time
from collections import OrderedDict
from collections.abc import Callable, Iterable
from typing import TYPE_CHECKING, Any

from zuav.mesh.credentials import principal_name
from zuav.mesh.envelope import Refused

if TYPE_CHECKING:
    from zuav.mesh.identity import Identity

__all__ = ["CLOCK_REPLY", "QUERY_WINDOW_S", "QueryCheck", "SignedPublisher", "SignedQuery",
           "Stale"]

QUERY_WINDOW_S = 300.0
"""How far a query's time may be from the queryable's clock, either way: the hosts'
clocks must agree to within this (NTP does far better); a replay is refused by its
nonce within it, and by its time after it."""


CLOCK_REPLY = b"zuav clock\0"
"""The body of an error reply to a query refused as stale, before the queryable's time
(ns, 8 bytes big-endian): sealed for the asker, so that it learns its clock is off."""


class Stale(Refused):
    """A query whose time is outside the window: `skew_ns` is the asker's time less
    ours (a replay, or an asker whose clock is off)."""

    def __init__(self, asker: int, skew_ns: int) -> None:
        super().__init__("stale", principal_name(asker))
        self.asker, self.skew_ns = asker, skew_ns


class QueryCheck:
    """A queryable node's check of the queries it receives: signed by one who may ask
    (`Identity.open_query`), timed within `window_s` of our clock, and not seen before
    (the nonces of the window are kept, at most `cap`: past it the oldest go, and so
    does the window's start, so nothing older than what is kept is taken). One per node,
    used from the node's own thread."""

    def __init__(self, identity: Identity, window_s: float = QUERY_WINDOW_S,
                 cap: int = 1 << 16, clock: Callable[[], int] = time.time_ns) -> None:
        self.identity, self.cap, self.clock = identity, cap, clock
        self.window = int(window_s * 1e9)
        self.seen: OrderedDict[bytes, int] = OrderedDict()  # nonce: time, in arrival order
        self.floor = 0  # queries older than this are refused (past the evicted ones)

    def __call__(self, key: str, payload: bytes | None) -> int:
        """The asker's code if the query may be answered; `Refused` otherwise."""
        if payload is None:
            raise Refused("unsigned")
        asker, t, nonce = self.identity.open_query(key, payload)  # (a copy: `duplicate`)
        now = self.clock()
        floor = max(self.floor, now - self.window)
        if t < floor or t > now + self.window:
            raise Stale(asker, t - now)
        if nonce in self.seen:
            raise Refused("replayed", principal_name(asker))
        while self.seen:  # forget what the window has left behind, and past the cap
            old, ot = next(iter(self.seen.items()))
            if len(self.seen) >= self.cap:
                self.floor = max(self.floor, ot + 1)  # its replay would now be stale
            elif ot >= now - self.window:
                break
            del self.seen[old]
        self.seen[nonce] = t
        return asker


# -- senders' handles: what a node puts is sealed on the way out -------------------

class SignedPublisher:
    """A Zenoh publisher whose `put` seals the payload for its key (`seal`: one of
    `Identity.sealer`'s)."""

    __slots__ = ("_pub", "_seal", "_seal_to")

    def __init__(self, pub: Any, seal: Callable[[bytes], bytes],
                 seal_to: Callable[[bytes, Iterable[int]], bytes] | None = None) -> None:
        self._pub, self._seal, self._seal_to = pub, seal, seal_to

    def put(self, payload: bytes, **kw: Any) -> None:
        self._pub.put(self._seal(payload), **kw)

    def put_sealed(self, payload: bytes, **kw: Any) -> None:
        """Put a payload sealed already (one of `Identity.seal_batch`'s)."""
        self._pub.put(payload, **kw)

    def put_to(self, payload: bytes, receivers: Iterable[int], **kw: Any) -> None:
        """Put `payload` with a tag for each of `receivers` (`Identity.seal_to`)."""
        assert self._seal_to is not None
        self._pub.put(self._seal_to(payload, receivers), **kw)

    def undeclare(self) -> None:
        self._pub.undeclare()

    def __getattr__(self, name: str) -> Any:  # matching_status, key_expr...
        return getattr(self._pub, name)


class SignedQuery:
    """A Zenoh query whose `reply` seals the payload for the reply's key and the asker
    (`Identity.seal_reply`)."""

    __slots__ = ("_q", "_seal", "asker")

    def __init__(self, q: Any, seal: Callable[[str, bytes], bytes], asker: int = -1) -> None:
        self._q, self._seal, self.asker = q, seal, asker

    def reply(self, key_expr: Any, payload: bytes, **kw: Any) -> None:
        self._q.reply(key_expr, self._seal(str(key_expr), payload), **kw)

    def __getattr__(self, name: str) -> Any:  # key_expr, selector, parameters...
        return getattr(self._q, name)
