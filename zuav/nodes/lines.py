"""An episode line, once the ledger hands it over in order, written where it goes: the
recording, episodes.jsonl (with the episode's agent deaths and restarts, and the
segments as they stand), the fault log's next episode, and `RunEnd`. What follows from
it for the node comes back as a `Written`."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

from zuav.config import Settings
from zuav.mesh.messages import Episode
from zuav.nodes.faults import FaultLog
from zuav.nodes.run_end import RunEnd
from zuav.nodes.segments import SegmentBook
from zuav.run.recording import Recorder
from zuav.run.runlog import RunDir


@dataclass(frozen=True)
class Written:
    """An episode line written."""

    episode: int
    metrics: dict[str, Any]
    """The env's figures of the episode (the progress bar shows them)."""
    checkpoint: bool
    """A checkpoint episode: the agents' snapshots of it are to be collected."""


class LineWriter:
    def __init__(self, settings: Settings, rundir: RunDir, recorder: Recorder,
                 segments: SegmentBook, faults: FaultLog, end: RunEnd) -> None:
        self.settings, self.rundir, self.recorder = settings, rundir, recorder
        self.segments, self.faults, self.end = segments, faults, end

    def write(self, e: Episode) -> Written:
        self.recorder.write("episode", e)
        line = dict(e.metrics)
        faults = self.faults.take_counts(e.episode)
        line["agent_deaths"] = faults["died"]
        line["agent_restarts"] = faults["restarted"]
        self.rundir.note(segments=self.segments.now())  # written with the line
        self.rundir.write_episode(line)
        self.recorder.flush()
        self.faults.at_episode(e.episode + 1)
        self.end.on_line(e.episode, line)
        return Written(e.episode, dict(e.metrics),
                       self.settings.is_checkpoint_episode(e.episode))
