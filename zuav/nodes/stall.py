"""Noticing that this process did not run for a while: a stall.

A process stopped by SIGSTOP (an operator, a debugger), a suspended VM or a machine so
busy that the process was not scheduled sees, once it runs again, a clock that jumped:
every timeout it was waiting on has passed, though it waited for nothing, and its peers
closed their links to it meanwhile if the stall was longer than its lease (they noticed
it silent). A node's `pump` counts only the time this process ran against its timeouts
(`StallWatch.stalled`), and the env asks again for what the reset links lost
(`zuav.nodes.env`).

A thread looks at the clock every `LOOK_S`; a look that comes more than `STALL_S` late
means that the process did not run meanwhile. The main thread can tell a stall under
way that the watch has not seen yet (it woke first) from the watch's last look being
late (`under_way`), so a stall is never missed for the order in which threads wake.
"""

from __future__ import annotations

import threading
import time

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
