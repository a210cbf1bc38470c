"""Episode metrics from ticks: CDR, bits, energy and energy efficiency (MODEL.md).

An episode has two CDRs: ``cdr``, the mean over its steps of connected / users present
(steps with nobody present left out), and ``cdr_last``, the last step's (0 if nobody was
present then), which is what the authors' figures plot.

The same accumulator serves `zuav sim` and the mesh's environment process, so the two
write the same `episodes.jsonl` numbers.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from zuav.config import Settings
from zuav.model.world import Tick

COUNTERS = ("missed_actions", "late_actions", "deadline_ticks", "bad_messages",
            "agent_deaths", "agent_restarts")
"""Fault counters every episode line carries (0 in the in-process runner). The env
counts the first four (``deadline_ticks``: steps it closed at the deadline with a live
agent still silent, rather than when every live agent had answered); the supervisor
fills in deaths and restarts of agents."""


def fleet_hovered(line: dict[str, Any], s: Settings) -> bool:
    """Whether no action reached the env in this episode line's ticks: every UAV
    hovered throughout (the fleet lost the lockstep, or every agent was gone), so the
    episode measures nothing of the approach."""
    acted = int(line.get("steps", 0)) - (1 if s.world.pre_move else 0)  # ticks collected
    return acted > 0 and int(line.get("missed_actions", 0)) >= s.world.uavs * acted


class EpisodeMeter:
    """Sums one episode's steps (ticks 1..T; the reset tick is not a step)."""

    def __init__(self, episode: int) -> None:
        self.episode = episode
        self.steps = 0
        self.cdr_steps = 0
        self.cdr_sum = 0.0
        self.cdr_last = 0.0
        self.bits = 0.0
        self.energy = 0.0
        self.users_sum = 0
        self.connected_sum = 0
        self.distance = 0.0
        self.counters: dict[str, int] = dict.fromkeys(COUNTERS, 0)

    def add(self, tick: Tick) -> None:
        self.steps += 1
        n = tick.n_users
        c = tick.connected_total
        if n > 0:  # a step with nobody present has no CDR; it does not count as 0
            self.cdr_steps += 1
            self.cdr_sum += c / n
        self.cdr_last = c / n if n > 0 else 0.0
        self.users_sum += n
        self.connected_sum += c
        self.bits += float(np.sum(tick.bits))
        self.energy += float(np.sum(tick.energy))
        self.distance += float(np.sum(tick.distance))

    def count(self, name: str, n: int = 1) -> None:
        """Add to a named event counter (missed actions, drops...) shown in the line."""
        self.counters[name] = self.counters.get(name, 0) + n

    def result(self) -> dict[str, Any]:
        """The episodes.jsonl line of this episode."""
        steps = max(self.steps, 1)
        line: dict[str, Any] = {
            "episode": self.episode,
            "steps": self.steps,
            "cdr": self.cdr_sum / self.cdr_steps if self.cdr_steps else 0.0,
            "cdr_last": self.cdr_last,
            "bits": self.bits,
            "energy_j": self.energy,
            "ee_bits_per_joule": self.bits / self.energy if self.energy > 0 else 0.0,
            "users_mean": self.users_sum / steps,
            "connected_mean": self.connected_sum / steps,
            "distance_m": self.distance,
        }
        line.update(self.counters)
        return line
