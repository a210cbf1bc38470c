"""One episode of the world, as every runner drives it: `EpisodeRun`.

`zuav sim`, the env process and the PettingZoo env differ only in how a tick's moves
are found (agents in process, agents over the mesh, the caller's actions); the episode
itself (its start, its steps, which tick is its last, its metered line) is one
`EpisodeRun`, driven by each:

    ep = EpisodeRun(world, end, episode, pre_move)   # the start ticks: ep.starts
    while True:
        last = ep.last                  # the agents observe ep.tick, so marked
        moves, hits = ...               # their moves, and whose reached its goal
        if last or ep.ended_by(hits):   # an end after the actions makes no move
            break
        tick = ep.move(moves)           # the next tick, metered
    line = ep.line()

When an episode starts and which of its ticks is the last is decided here, once:

- `start(world, episode)`: the world's reset and, with ``world.pre_move``, one random
  move of every UAV that no agent chooses or stores (the authors' code starts every
  episode so). A runner records every `Start` it returns, meters those after a step,
  and its agents first observe the last one (so the first transition they store, and the
  first goal check, come after the second move).
- `EpisodeEnd`: whether a tick is the episode's last before the agents act (`is_last`:
  the step cap ``run.steps``, or an end the goals decided at the previous tick), and
  whether it is the last after they acted (`after_actions`: the tick's goal hits). With
  ``goal.end_episode`` the episode ends once every UAV has reached its goal at least
  once: with ``goal.end_at = "hit"`` at that very tick (its moves are not made; the env
  tells the agents with an `Obs` of that tick marked last, docs/protocol.md), with
  ``"next"`` the world makes one more step with that tick's moves and the tick after it
  is the last (agents store its transition, move no more).

Both runners feed the hits in the same order (`zuav sim` from each agent's ``goal_hit``,
the env from each `Action`'s ``goal``), so they end the same episodes at the same ticks
and write the same episodes.jsonl.
"""

from __future__ import annotations

from collections.abc import Iterable
from dataclasses import dataclass

import numpy as np

from zuav.config import Settings
from zuav.model.metrics import EpisodeMeter
from zuav.model.world import Tick, World
from zuav.registry import APPROACHES


@dataclass(frozen=True)
class Start:
    """One tick of an episode's start: the reset's (``moves`` None), then the pre-move's."""

    tick: Tick
    moves: np.ndarray | None = None
    """(uavs, 2) the displacements of the step to this tick."""
    actions: np.ndarray | None = None
    """(uavs,) int64: their action indices."""


def start(world: World, episode: int, pre_move: bool) -> list[Start]:
    """Reset the world for `episode` and, with `pre_move`, make its random first move."""
    out = [Start(world.reset(episode))]
    if pre_move:
        actions = world.pre_move_actions()
        moves = world.action_moves(actions)
        out.append(Start(world.step(moves), moves, actions))
    return out


class EpisodeEnd:
    """Which tick of the current episode is its last."""

    def __init__(self, settings: Settings) -> None:
        g = settings.goal
        self.steps = settings.run.steps
        self.active = g.enabled and g.end_episode and APPROACHES[settings.run.approach].goal
        self.at_hit = g.end_at == "hit"
        self.n = settings.world.uavs
        self.reached: set[int] = set()
        self.pending = False
        """Every UAV reached its goal at the last tick, and the end is the next tick."""

    def reset(self) -> None:
        self.reached.clear()
        self.pending = False

    def is_last(self, tick: int) -> bool:
        """Whether the agents observe tick `tick` as the episode's last (they store its
        transition and move no more)."""
        return tick >= self.steps or self.pending

    def after_actions(self, hits: Iterable[int]) -> bool:
        """The UAVs whose action at this tick reached their goal; True if the episode ends
        at this tick, with its moves unmade (``end_at = "hit"``)."""
        self.reached.update(hits)
        done = self.active and len(self.reached) >= self.n
        if done and self.at_hit:
            return True
        self.pending = done
        return False

    @property
    def done(self) -> bool:
        """Every UAV has reached its goal (and the setting ends the episode on it)."""
        return self.active and len(self.reached) >= self.n


class EpisodeRun:
    """One episode of `world`: its start (`starts`, the reset's tick and, with
    `pre_move`, the pre-move's, metered), then one `move` per tick until its end, which
    `end` decides (`last` before the agents act, `ended_by` after). `line()` is the
    episode's line (`EpisodeMeter`); `meter.count` adds a runner's own counters."""

    def __init__(self, world: World, end: EpisodeEnd, episode: int, pre_move: bool) -> None:
        self.world, self.end = world, end
        self.meter = EpisodeMeter(episode)
        end.reset()
        self.starts = start(world, episode, pre_move)
        for st in self.starts:
            if st.moves is not None:  # the pre-move is a step of the episode
                self.meter.add(st.tick)
        self.tick = self.starts[-1].tick
        """The tick the agents observe now."""

    @property
    def last(self) -> bool:
        """Whether the agents observe `tick` as the episode's last (the step cap, or every
        goal reached at the previous tick with ``goal.end_at = "next"``)."""
        return self.end.is_last(self.tick.tick)

    def ended_by(self, hits: Iterable[int]) -> bool:
        """The UAVs whose action at `tick` reached their goal: True if the episode ends
        at this tick, its moves unmade (``goal.end_at = "hit"``)."""
        return self.end.after_actions(hits)

    def move(self, moves: np.ndarray) -> Tick:
        """Make the tick's moves ((uavs, 2) displacements): the next tick, metered."""
        self.tick = self.world.step(moves)
        self.meter.add(self.tick)
        return self.tick

    def line(self) -> dict:
        """The episode's line (episodes.jsonl)."""
        return self.meter.result()
