"""DACEMAD-DDQN's dense goal (`[goal]`): Algorithm 1's "while goal not reached".

The paper never defines the goal; the authors' code does (AUTHORS-CODE.md), and so does
this module, as a setting that is off in the `paper` preset:

- a UAV reaches its goal at a tick (after a step, so tick >= 1) when it is within
  ``goal.radius`` of (x*, y*) on each axis (a square, not a disc; with ``goal.strict``
  an open one, ``< radius``) and its battery is not empty; (x*, y*) are the bests as
  they stand after the tick's update, so with ``reward.bests = "before"`` every new or
  equal best is a hit;
- that step's reward is ``goal.reward`` and, with ``goal.terminal``, its transition is
  stored as terminal;
- after ``goal.hover_after`` hits in one episode the UAV hovers for the rest of it;
- with ``goal.end_episode`` the episode ends once every UAV has hit its goal at least
  once (`zuav.model.episode.EpisodeEnd`, shared by `zuav sim`, the env process and the
  PettingZoo env; an agent tells the env with the `Action`'s ``goal`` field).
"""

from __future__ import annotations

from zuav.config import GoalSettings


class Goal:
    """One UAV's goal hits within the current episode."""

    def __init__(self, settings: GoalSettings) -> None:
        self.settings = settings
        self.hits = 0

    def begin_episode(self) -> None:
        self.hits = 0

    def reached(self, x: float, y: float, best_x: float, best_y: float,
                battery: float) -> bool:
        """Whether (x, y) is within the goal square around (best_x, best_y), with energy
        left; counts the hit."""
        r = self.settings.radius
        if self.settings.strict:  # the open square: 3 x 3 cells of the 20 m lattice at 40 m
            hit = battery > 0.0 and abs(x - best_x) < r and abs(y - best_y) < r
        else:
            hit = battery > 0.0 and abs(x - best_x) <= r and abs(y - best_y) <= r
        self.hits += hit
        return hit

    @property
    def hover_locked(self) -> bool:
        """After hover_after hits (0: never) the UAV only hovers for the episode's rest."""
        n = self.settings.hover_after
        return n > 0 and self.hits >= n
