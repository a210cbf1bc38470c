"""Noticing that this process did not run for a while: a stall.

A process stopped by SIGSTOP (an operator, a debugger), a suspended VM or a machine so
busy that the process was not scheduled sees, once it runs again, a clock that jumped:
every timeout it was waiting on has passed, though it waited for nothing, and its peers
closed their links to it meanwhile if the stall was longer than its lease (they noticed
it silent). A node's `pump` counts only the time this process ran against its timeouts
(`StallWatch.stalled`). For a while after a stall its links are being made again
(`relink_s`): a peer's token lost then is a link, not a peer gone (`Relinks`), so the env
keeps waiting for that agent and asks again for what the reset links lost
(`zuav.nodes.env`), and an agent keeps waiting for that peer's beacon
(`zuav.nodes.agent`).

A thread looks at the clock every `LOOK_S`; a look that comes more than `STALL_S` late
means that the process did not run meanwhile. The main thread can tell a stall under
way that the watch has not seen yet (it woke first) from the watch's last look being
late (`under_way`), so a stall is never missed for the order in which threads wake.
"""

from __future__ import annotations

import threading
import time
from collections import deque
from collections.abc import Callable

LOOK_S = 0.1
"""How often the watch looks at the clock."""
STALL_S = 0.5
"""A look this much later than due is a stall (a machine under load delays a thread by
tens of milliseconds, not half a second)."""


class StallWatch:
    """Stalls of this process, from a daemon thread looking at the clock."""

    def __init__(self, look_s: float = LOOK_S, stall_s: float = STALL_S) -> None:
        self.look_s = look_s
        self.stall_s = stall_s
        self.looked = time.monotonic()
        self.stalled = 0.0
        """Seconds this process did not run, in all the stalls seen so far."""
        self.last_end: float | None = None
        """When the last stall seen ended (monotonic), None before the first."""
        self.seen: deque[tuple[float, float]] = deque(maxlen=16)
        """The last stalls seen: (when each ended, monotonic; how long it lasted, s)."""
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, name="zuav-stall-watch",
                                        daemon=True)
        self._thread.start()

    def _run(self) -> None:
        while not self._stop.wait(self.look_s):
            now = time.monotonic()
            late = now - self.looked - self.look_s
            if late > self.stall_s:
                self.stalled += late
                self.last_end = now
                self.seen.append((now, late))
            self.looked = now

    def under_way(self) -> bool:
        """The watch's last look is late: this process has just run again after a stall
        that the watch has not counted yet (or it is so busy that it will)."""
        return time.monotonic() - self.looked - self.look_s > self.stall_s

    def within(self, seconds: float) -> bool:
        """A stall is under way or ended less than `seconds` ago."""
        if self.under_way():
            return True
        end = self.last_end
        return end is not None and time.monotonic() - end < seconds

    def close(self) -> None:
        self._stop.set()


RELINK_MAX_S = 60.0
"""After a stall, how long a process waits at most for the links it lost meanwhile to be
made again: past `relink_s`, only while a token lost since is not back (a link made
again on a loaded machine: a peer's dial, Zenoh's handshake, the routes). Reached only
if a peer also died while this process was stopped and no one restarts it."""


def relink_s(lease_ms: float) -> float:
    """How long after a stall of its own a process's links may still be being made
    again: every peer closed its link a lease in, and dials again within a second or so
    (`zuav.mesh.session.RECONNECT_MAX_MS`), a client (an agent) within a few seconds, a
    loaded machine later. A token lost meanwhile is a link being made again, not a peer
    gone."""
    return 4 * lease_ms / 1000.0 + 4.0


class Relinks:
    """The peers' tokens a process lost while its links were being made again after a
    stall of its own (`relink_s`): links, not peers gone. The env keeps waiting for
    those agents' actions, an agent for those peers' beacons, until their tokens are
    back or `RELINK_MAX_S` has passed since the stall.

    `stalls`: the process's `StallWatch` (looked up at each call); `window_s`: its
    `relink_s`. Tokens come and go on Zenoh's threads, the waits look on the node's."""

    def __init__(self, stalls: Callable[[], StallWatch], window_s: Callable[[], float],
                 max_s: float = RELINK_MAX_S) -> None:
        self.stalls, self.window_s, self.max_s = stalls, window_s, max_s
        self.lost: set[int] = set()
        self.back: dict[int, float] = {}  # lost, then back: when (monotonic)
        self._lock = threading.Lock()

    def active(self) -> bool:
        """A stall of this process ended lately (`relink_s`), or a token lost since is
        not back yet (up to `max_s`): its links may be being made again."""
        stalls = self.stalls()
        if stalls.within(self.window_s()):
            return True
        with self._lock:
            return bool(self.lost) and stalls.within(self.max_s)

    def token(self, who: int, put: bool) -> bool:
        """Peer `who`'s token came (`put`) or went: True if it went while the links are
        being made again (kept in `lost`: a link, not a peer gone)."""
        if put:
            with self._lock:
                if who in self.lost:
                    self.lost.discard(who)
                    self.back[who] = time.monotonic()
            return False
        if not self.active():
            return False
        with self._lock:
            self.lost.add(who)
        return True

    def since(self, peers: set[int]) -> float | None:
        """For a wait on `peers`: None if none of them lost its token while the links
        were being made again; else when the last of them came back (monotonic), or
        +inf while one is not back yet."""
        with self._lock:
            if peers & self.lost:
                return float("inf")
            got = [self.back[p] for p in peers if p in self.back]
        return max(got) if got else None

    def settle(self) -> set[int]:
        """Once the links are no longer being made again (`active` is false): the peers
        whose tokens were lost and never came back (gone after all), forgotten here."""
        if self.active():
            return set()
        with self._lock:
            out, self.lost, self.back = self.lost, set(), {}
        return out
