"""The supervisor's tape: each world state the world ledger hands over, written where it
goes.

The recording gets the state (``/world``) and, before it, one ``/action`` record per UAV
that acted in the step to it, every `mesh.record_every` ticks (0: none); the segment
counts the ticks it holds; the run directory's rows (``steps.csv.gz``,
``trajectory.csv.gz``) get every tick. The actions are read from the world state, so
no agent's action has to reach the supervisor too. Every other recorded kind (the
agents' statistics, the env's controls, a plugin's) is recorded as it comes (`handles`).
"""

from __future__ import annotations

import time
from typing import Any

from zuav.mesh.messages import Action, AgentStats, Episode, WorldState, recorded_kinds
from zuav.nodes.routing import Part
from zuav.nodes.segments import SegmentBook
from zuav.run.recording import Recorder
from zuav.run.runlog import RunDir

FLUSH_S = 1.0
"""The recording's chunk in progress is ended at least this often (and at every episode
line): a supervisor killed outright loses at most about this much of the recording."""


class Tape(Part):
    """World states in; the recording, the segment's ticks and the run's rows out."""

    def __init__(self, recorder: Recorder, segments: SegmentBook, rundir: RunDir,
                 every: int) -> None:
        self.recorder, self.segments, self.rundir, self.every = recorder, segments, rundir, every
        self.ticks = 0
        """Ticks recorded (the reset's state, tick 0, is not one)."""

    def handles(self) -> dict[type, Any]:
        """The recorded kinds that come in no order of the run's: written as they come
        (the world states come here in order, from the world ledger; the episode lines
        from the episode ledger; the agents' statistics from the stats ledger; the
        actions inside the world states)."""
        return {cls: self.recorder.write_message for cls in recorded_kinds()
                if cls not in (WorldState, Action, Episode, AgentStats)}

    def due(self) -> None:
        """The recording flushed if `FLUSH_S` has passed."""
        if time.monotonic() - self.recorder.flushed_at >= FLUSH_S:
            self.recorder.flush()

    def records(self, tick: int) -> bool:
        """Whether the recording holds this tick's world state and actions."""
        return self.every > 0 and tick % self.every == 0

    def on_state(self, w: WorldState) -> None:
        if w.tick > 0 and self.records(w.tick - 1):
            self.write_actions(w)  # the actions of the step, before the world after it
        if self.records(w.tick):
            self.recorder.write("world", w)
        self.rundir.write_tick(w)
        if w.tick > 0 and self.records(w.tick):
            self.ticks += 1
            self.segments.add(w.episode, w.tick)

    def write_actions(self, w: WorldState) -> None:
        """The actions the env applied in the step to `w` (of tick ``w.tick - 1``), one
        `Action` record per UAV that acted."""
        if w.moves is None or w.actions is None:
            return
        missed, goals = set(w.missed), set(w.goals)
        for j in range(w.moves.shape[0]):
            if j not in missed:
                self.recorder.write("action", Action(
                    run=w.run, episode=w.episode, tick=w.tick - 1, uav=j, dx=float(w.moves[j, 0]),
                    dy=float(w.moves[j, 1]), action=int(w.actions[j]), goal=j in goals))
