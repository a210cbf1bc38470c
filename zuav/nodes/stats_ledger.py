"""The supervisor's ledger of the agents' statistics: each agent's `AgentStats` of an
episode handed on, whether it came on its stream or had to be asked for.

An agent publishes its statistics once, after an episode's last tick. One lost on the
way (a link made again on a busy machine) left that UAV out of the episode's learning
record, and the run's end waited for it in vain. So each agent keeps its statistics of
its last episodes (its ``stats_sent`` queryable, `zuav.nodes.agent.STATS_KEPT`). Once an
episode's line is written, the ledger expects the statistics of every agent live in it
(`expect`); those still missing after `ASK_AFTER_S` are asked for, again every
`ASK_AGAIN_S`, and given up after `GIVE_UP_S` (the agent died or restarted since, and
what it kept went with it): the record is then written without them, and the run's end
does not wait for them. An agent whose statistics are still asked for does not leave
the run's end before it has answered: the supervisor's ``stored`` answer stays below the
episode (`first_awaited`). The learning record of an episode waits while the ledger still
asks for one of its UAVs (`waiting`), so the records stay whole and in order.
"""

from __future__ import annotations

import logging
import time
from collections import defaultdict
from collections.abc import Callable, Iterable

from zuav.mesh.messages import AgentStats
from zuav.nodes.routing import Events, Part

log = logging.getLogger("zuav.supervisor")

ASK_AFTER_S = 1.0
"""How long after an episode's line an agent's statistics of it may still come on their
own before they are asked for."""
ASK_AGAIN_S = 2.0
"""How often a missing one is asked for again."""
GIVE_UP_S = 10.0
"""How long after the episode's line the ledger asks before it gives up on one."""
FORGET_AFTER = 64
"""Episodes this far behind the latest line are forgotten (the agents keep 16)."""


class StatsLedger(Part):
    """The agents' statistics, in: on their stream and asked for; out: each once."""

    def __init__(self, ask: Callable[[int], None],
                 clock: Callable[[], float] = time.monotonic) -> None:
        self.ask, self.clock = ask, clock
        self.seen: defaultdict[int, set[int]] = defaultdict(set)
        """Per episode, the UAVs whose statistics were handed on."""
        self.fetched: set[tuple[int, int]] = set()
        """(episode, UAV) of those that came asked for: a late copy on the stream is
        not handed on again."""
        self.awaited: dict[tuple[int, int], tuple[float, float]] = {}
        """(episode, UAV) expected and missing: when to ask next, when to give up."""
        self.given_up: defaultdict[int, set[int]] = defaultdict(set)
        """Per episode, the UAVs whose statistics did not come in time (one that comes
        later still is handed on, but its learning record is written already)."""
        self.asked = 0
        """Queries sent."""

    def handles(self) -> dict[type, Callable[[AgentStats], Events]]:
        return {AgentStats: self.on_stats}

    def on_stats(self, st: AgentStats) -> Events:
        """On the stream: handed on, unless it came asked for already."""
        if (st.episode, st.uav) in self.fetched:
            return None
        return self._take(st)

    def on_fetched(self, st: AgentStats) -> Events:
        """Asked for: handed on if it is one still awaited (the others came already, or
        were not expected)."""
        if (st.episode, st.uav) not in self.awaited:
            return None
        self.fetched.add((st.episode, st.uav))
        return self._take(st)

    def _take(self, st: AgentStats) -> Events:
        self.seen[st.episode].add(st.uav)
        self.awaited.pop((st.episode, st.uav), None)
        return [st]

    def expect(self, episode: int, agents: Iterable[int]) -> None:
        """The episode's line is written: the statistics of `agents` (those live in it)
        are due."""
        now = self.clock()
        for j in set(agents) - self.seen[episode]:
            self.awaited.setdefault((episode, j), (now + ASK_AFTER_S, now + GIVE_UP_S))
        old = episode - FORGET_AFTER  # what no agent keeps any more: forgotten
        for e in [e for e in self.seen if e < old]:
            del self.seen[e]
        self.fetched = {(e, j) for e, j in self.fetched if e >= old}

    def first_awaited(self, uav: int) -> int | None:
        """The first episode whose statistics of `uav` are still asked for, or None: its
        agent, the run over, stays to answer (`CheckpointStore.on_stored_query`)."""
        return min((e for e, j in self.awaited if j == uav), default=None)

    def waiting(self, episode: int) -> bool:
        """Whether the statistics of a UAV of `episode` are still asked for."""
        return any(e == episode for e, _ in self.awaited)

    def report(self) -> dict[str, object]:
        """For run.json: the statistics that came asked for (``stats_fetched``) and
        those that never came (``stats_missing``, [episode, UAV] pairs), if any."""
        out: dict[str, object] = {}
        if self.fetched:
            out["stats_fetched"] = len(self.fetched)
        missing = sorted((e, j) for e, js in self.given_up.items() for j in js)
        if missing:
            out["stats_missing"] = [list(p) for p in missing]
        return out

    def due(self) -> Events:
        """Ask for what is missing (one query per agent, whatever episodes it lacks);
        give up on what is past its time."""
        now = self.clock()
        ask: set[int] = set()
        for (e, j), (at, give_up) in list(self.awaited.items()):
            if now >= give_up:
                del self.awaited[(e, j)]
                self.given_up[e].add(j)
                log.warning("the statistics of UAV %d for episode %d did not come (asked "
                            "for over %.0f s): its learning record is written without them",
                            j, e + 1, GIVE_UP_S)
            elif now >= at:
                self.awaited[(e, j)] = (now + ASK_AGAIN_S, give_up)
                ask.add(j)
        for j in sorted(ask):
            self.asked += 1
            self.ask(j)
        return None
