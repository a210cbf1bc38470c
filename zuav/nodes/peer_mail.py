"""An agent's mail from its peers: their beacons and shares, filed by tick on Zenoh's
threads until the agent's own thread takes a tick's, and the episode's traffic counts.

Everything here is under one lock: Zenoh's threads file and count, the node's thread
says what it waits for (`expect`), learns what is still missing, and takes a tick's
messages (`take`), which forgets that tick and the older ones. The last awaited message
to come wakes the node's thread (`wake`). No Zenoh here: tests/test_peer_mail.py drives
it by hand.
"""

from __future__ import annotations

import threading
from collections.abc import Callable
from typing import Any

from zuav.mesh.codec import DropCounter
from zuav.mesh.messages import Beacon, Share

Tick = tuple[int, int]
"""(episode, tick)."""
STORES = ("beacons", "shares")
COUNTERS = ("bytes_sent", "bytes_received", "beacons_sent", "beacons_received",
            "beacons_fetched", "beacons_dropped", "beacon_timeouts", "shares_sent",
            "shares_received", "beacons_unaddressed")
"""The per-episode traffic counts (AgentStats)."""


class PeerMail:
    """UAV `uav`'s mail. `handled()`: the last tick its node answered (older messages are
    not filed); `episode()`: the episode it is in (a message more than one ahead is
    dropped as ``absurd_episode``); `lost(sender, episode, tick)`: a beacon the (chaos)
    link loses; `wake()`: the awaited messages are all in."""

    def __init__(self, uav: int, drops: DropCounter, wake: Callable[[], None],
                 handled: Callable[[], Tick], episode: Callable[[], int],
                 lost: Callable[[int, int, int], bool]) -> None:
        self.uav, self.drops, self.wake = uav, drops, wake
        self.handled, self.episode, self.lost = handled, episode, lost
        self.lock = threading.Lock()
        self.held: dict[str, dict[Tick, dict[int, Any]]] = {s: {} for s in STORES}
        self.dead: set[int] = set()
        self.waiting: tuple[str, Tick] | None = None
        self.missing: set[int] = set()
        self.traffic = dict.fromkeys(COUNTERS, 0)

    # -- Zenoh's threads -----------------------------------------------------------------
    def count(self, **n: int) -> None:
        with self.lock:
            for k, v in n.items():
                self.traffic[k] += v

    def keep_beacon(self, b: Beacon, **counts: int) -> None:
        """File a peer's beacon (and add `counts` to the traffic)."""
        with self.lock:
            for k, v in counts.items():
                self.traffic[k] += v
            if b.uav == self.uav:
                return
            if self.lost(b.uav, b.episode, b.tick):
                self.traffic["beacons_dropped"] += 1  # --chaos drop:beacon: the link lost it
                return
            self._file("beacons", b)

    def keep_share(self, sh: Share, **counts: int) -> None:
        """File a peer's share (and add `counts` to the traffic, unless it is our own)."""
        with self.lock:
            if sh.uav == self.uav:
                return
            for k, v in counts.items():
                self.traffic[k] += v
            self._file("shares", sh)

    def _file(self, store: str, msg: Beacon | Share) -> None:
        tick = (msg.episode, msg.tick)
        if tick <= self.handled():
            return  # a tick already handled
        episode = self.episode()
        if episode >= 0 and msg.episode > episode + 1:
            # More than an episode ahead of ours: dropped and counted, so that what is
            # held for later ticks stays bounded.
            self.drops.drop(msg.KIND, "absurd_episode")
            return
        self.held[store].setdefault(tick, {})[msg.uav] = msg
        if self.waiting == (store, tick) and msg.uav in self.missing:
            self.missing.discard(msg.uav)
            if not self.missing:
                self.wake()

    def peer(self, uav: int, alive: bool) -> None:
        """A peer's token came or went: a gone peer is no longer waited for."""
        with self.lock:
            if alive:
                self.dead.discard(uav)
            else:
                self.dead.add(uav)
                self.missing.discard(uav)

    # -- the node's thread ---------------------------------------------------------------
    def expect(self, store: str, tick: Tick, senders: set[int]) -> None:
        """Wait for `senders`' messages of `tick` (those of dead peers excepted)."""
        with self.lock:
            self.missing = senders - self.dead - self.held[store].get(tick, {}).keys()
            self.waiting = (store, tick)

    def still_missing(self) -> set[int]:
        with self.lock:
            return set(self.missing)

    def all_in(self) -> bool:
        return not self.missing

    def waits_for(self, tick: Tick) -> bool:
        """Whether the node is waiting for peers' messages of `tick`."""
        w = self.waiting
        return w is not None and w[1] == tick

    def take(self, store: str, tick: Tick) -> dict[int, Any]:
        """`tick`'s messages by sender; the wait ends, and that tick and the older ones
        are forgotten."""
        with self.lock:
            self.waiting, self.missing = None, set()
            held = self.held[store]
            got = held.get(tick, {})
            for old in [k for k in held if k <= tick]:
                del held[old]
            return got

    def take_traffic(self) -> dict[str, int]:
        """The episode's traffic counts; the next episode's start at 0 (its beacons may
        already be coming in)."""
        with self.lock:
            out, self.traffic = self.traffic, dict.fromkeys(COUNTERS, 0)
            return out
