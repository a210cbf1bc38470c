"""The run's start, watched for agents that are slow, not dead (a part of the supervisor).

While the run waits for its agents, every `min(START_REPORT_S, start timeout / 4)` it
looks at the agents this supervisor started whose tokens were never seen: those whose
processes used CPU since its last look are still starting, and the env is told so
(`tell`, the `Starting` message: it then waits a start timeout more); from
`START_SAY_AFTER_S` on it says so (`say`), every `START_SAY_AFTER_S`. One that is
stopped, or used no CPU for the start timeout, will not join: `look` returns why the
run fails, one line naming the UAVs and the setting. A dead one is not judged here
(`Children.check` restarts it), nor one started by an earlier supervisor.
"""

from __future__ import annotations

import time
from collections.abc import Callable, Mapping

from zuav.nodes.procgroup import Adopted, Child, cpu_ticks, stopped

START_REPORT_S = 5.0
"""How often the watch looks (and tells the env which agents are still starting)."""
START_SAY_AFTER_S = 15.0
"""How often it says which agents it is still waiting for (from this long on)."""


class StartWatch:
    """`agents`: the supervisor's agent processes by UAV (`Children.agents`, read each
    look); `tell(uavs, waited_s)`: the env is told; `say(line)`: the user is told."""

    def __init__(self, agents: Mapping[int, Child], timeout_s: float,
                 tell: Callable[[list[int], float], None], say: Callable[[str], None],
                 clock: Callable[[], float] = time.monotonic) -> None:
        self.agents, self.timeout_s, self.tell, self.say, self.clock = (
            agents, timeout_s, tell, say, clock)
        self.began = self.said = clock()
        self.next = 0.0
        self.cpu: dict[int, tuple[int, float]] = {}  # CPU ticks, when they last moved
        self.joined: set[int] = set()  # agents whose tokens were seen at least once

    def look(self, alive: set[int]) -> str | None:
        """Look, if it is time (`alive`: the agents whose tokens are up); why the run
        fails, if an agent will not join."""
        now = self.clock()
        if now < self.next:
            return None
        self.next = now + min(START_REPORT_S, self.timeout_s / 4)  # before the env gives up
        going, stuck = self.starting(alive, now)
        if stuck:
            return (f"agents {', '.join(map(str, stuck))} never joined and made no "
                    f"progress for {self.timeout_s:.0f} s (their processes are stopped or "
                    "use no CPU); give them more time with --set "
                    "mesh.start_timeout_s=SECONDS")
        if going:
            waited = now - self.began
            self.tell(going, waited)
            if now - self.said >= START_SAY_AFTER_S:
                self.said = now
                self.say(f"waiting for agents {', '.join(map(str, going))}: still "
                         f"starting (their processes use CPU), {waited:.0f} s")
        return None

    def starting(self, alive: set[int], now: float) -> tuple[list[int], list[int]]:
        """The agents started here whose tokens were never seen: those whose processes
        used CPU since the last look, and those that used none for the start timeout or
        are stopped."""
        self.joined |= alive
        going: list[int] = []
        stuck: list[int] = []
        for j, p in sorted(self.agents.items()):
            if j in self.joined or isinstance(p, Adopted) or p.poll() is not None:
                continue  # joined, not ours to judge, or dead (`Children.check`)
            ticks = cpu_ticks(p.pid)
            if ticks is None:
                continue
            last = self.cpu.get(j)
            if stopped(p.pid):
                stuck.append(j)
            elif last is None or ticks != last[0]:
                self.cpu[j] = (ticks, now)
                going.append(j)
            elif now - last[1] >= self.timeout_s:
                stuck.append(j)
        return going, stuck
