"""The learning record of an episode: what the agents report, per UAV and for the fleet.

Both runners build the same record from the same figures: `zuav sim` from each agent's
`end_episode()`, `zuav up` from the agents' /stats messages (which carry those figures
and the mesh's traffic counters besides). Only the learner's own, deterministic figures
go in, so that the two runners write the same ``learning.jsonl`` for the same seed:

    {"episode": 3, "fleet": {"reward_sum": ..., "epsilon": ..., ...},
     "uavs": [{"uav": 0, "reward_sum": ..., "loss_mean": ..., ...}, ...]}

"fleet" holds the mean over the UAVs of each figure (over those that have it).
"""

from __future__ import annotations

from collections.abc import Callable, Mapping
from typing import Any

LEARNING_KEYS = (
    "reward_sum",        # the agent's rewards of the episode, summed
    "loss_mean",         # Double DQN: mean TD loss of the episode's updates
    "critic_loss_mean",  # MADDPG: mean critic loss
    "actor_loss_mean",   # MADDPG: mean actor loss
    "epsilon",           # DQN exploration at the episode's end
    "noise",             # MADDPG exploration noise std
    "updates",           # training updates made in the episode
    "transitions",       # transitions stored in the episode
    "q_mean",            # mean Q of the chosen actions, where an approach reports it
    "best_connected",    # DACEMAD/CMAD: the best C_j seen so far
    "best_neighbourhood",
    "border_hits",
)
"""The figures of an agent's episode statistics that make the learning record, in order."""

SHORT = (("reward_sum", "reward"), ("loss_mean", "loss"), ("critic_loss_mean", "critic loss"),
         ("epsilon", "epsilon"), ("noise", "noise"), ("q_mean", "mean Q"))
"""The fleet figures a one-line summary shows, and their names there."""


def learning_figures(stats: Mapping[str, Any]) -> dict[str, Any]:
    """The learner's figures of one agent's episode statistics (see `LEARNING_KEYS`)."""
    return {k: stats[k] for k in LEARNING_KEYS if k in stats}


def learning_line(episode: int, stats: Mapping[int, Mapping[str, Any]]) -> dict[str, Any]:
    """The learning record of `episode` from each UAV's episode statistics."""
    uavs = [{"uav": int(j), **learning_figures(stats[j])} for j in sorted(stats)]
    fleet: dict[str, float] = {}
    for k in LEARNING_KEYS:
        values = [u[k] for u in uavs if k in u]
        if values:
            fleet[k] = sum(float(v) for v in values) / len(values)
    return {"episode": int(episode), "fleet": fleet, "uavs": uavs}


def summary(line: Mapping[str, Any] | None) -> str:
    """The fleet's figures in a few words, e.g. ``reward 12.3  loss 0.0412  epsilon 0.96``."""
    if not line:
        return ""
    fleet = line.get("fleet", {})
    return "  ".join(f"{name} {fleet[k]:.4g}" for k, name in SHORT if k in fleet)


class Collector:
    """Learning records from statistics that come one UAV at a time (`zuav up`).

    The record of an episode is written once every expected UAV's statistics are in;
    records are written in episode order, each once, and one still short of a UAV (an
    agent that died, or gave up) is written as it is when a later episode's is complete
    and the missing statistics are no longer asked for (`waiting`, the supervisor's
    `StatsLedger`), or at `flush` (the run's end).
    """

    def __init__(self, uavs: int, write: Any, first_episode: int = 0,
                 waiting: Callable[[int], bool] = lambda episode: False) -> None:
        self.uavs = uavs
        self.write = write
        self.next = first_episode
        self.waiting = waiting
        self.pending: dict[int, dict[int, Mapping[str, Any]]] = {}
        self.absent: set[int] = set()
        """UAVs not expected any more (given up)."""

    def add(self, episode: int, uav: int, stats: Mapping[str, Any]) -> None:
        if episode < self.next:
            return  # written already (or before a resume point)
        self.pending.setdefault(episode, {})[uav] = stats
        self.write_ready()

    def write_ready(self) -> None:
        """Write the records up to the last complete one, in order, but none past an
        incomplete one whose missing statistics are still asked for."""
        expected = set(range(self.uavs)) - self.absent
        complete = {e for e, got in self.pending.items() if expected <= set(got)}
        if complete:
            self._write_up_to(max(complete), complete)

    def flush(self) -> None:
        if self.pending:
            self._write_up_to(max(self.pending))

    def _write_up_to(self, last: int, complete: set[int] | None = None) -> None:
        for e in sorted(e for e in self.pending if e <= last):
            if complete is not None and e not in complete and self.waiting(e):
                return
            self.write(learning_line(e, self.pending.pop(e)))
            self.next = e + 1
        self.next = last + 1
