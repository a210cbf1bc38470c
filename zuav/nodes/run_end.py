"""How the supervisor ends a run: when it is over, what it then is, and the env told.

A run is over once the env said `done` (or ended without it) and then, boundedly,
every episode line, the last episode's statistics of the agents live at `done` and the
checkpoints being collected are in (`complete`). What it is then (`verdict`):
- lines missing: *failed* if the env may have died, *interrupted* if it ended the run
  (the lines of the gap are lost); either way `zuav up --resume` continues it;
- every line in, but no policies (an agent left before its last checkpoint reached a
  supervisor) or an episode in which no action reached the env: *interrupted*;
- else *complete*.
The env stays after the run until it is told every episode line is written (its
`written` query): the supervisor stays to tell it (`Verdict.tell_env`).
"""

from __future__ import annotations

import logging
from collections import defaultdict
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from zuav.config import Settings
from zuav.mesh import keys
from zuav.mesh.messages import AgentStats, Control, Episode
from zuav.model.metrics import fleet_hovered
from zuav.nodes.checkpoint_store import CheckpointStore
from zuav.nodes.ledger import EpisodeLedger
from zuav.nodes.routing import Part

log = logging.getLogger("zuav.supervisor")

END_WAIT_S = 30.0
"""After `done`: how long to wait for the last episode line, statistics, checkpoints."""
TELL_ENV_S = 10.0
"""Then how long to stay for the env's `written` query (it asks within a second or so)."""


@dataclass(frozen=True)
class Verdict:
    """What a run that is over is: the supervisor's exit code, and why it failed."""

    code: int
    failed: str | None = None
    """Why the run failed (run.json ``failed``); None if it did not."""
    tell_env: bool = False
    """Every line is written: stay until the env has been told so."""


class RunEnd(Part):
    """The end of a run: its episode lines, the last statistics, the env's word."""

    def __init__(self, settings: Settings, run_dir: Path, ledger: EpisodeLedger,
                 store: CheckpointStore) -> None:
        self.settings, self.run_dir, self.ledger, self.store = settings, run_dir, ledger, store
        self.stats_seen: defaultdict[int, set[int]] = defaultdict(set)
        """Per episode, the UAVs whose statistics came."""
        self.hovered: list[int] = []
        """Episodes in which no action reached the env."""
        self.env_ended: str | None = None
        """How the env ended if its `done` never came (`Children.env_ended`)."""
        self.told_env = False
        """The env was told that every episode line is written (it leaves on that)."""
        self.env_waiting = False
        """The env asked `written` with lines missing here: it ended the run meanwhile."""
        self.unsaved: str | None = None
        """Why the run, every episode line written, is not `complete`."""
        self.finished = False
        """The run is over: the env said `done`, or ended without it, or (adopting) the
        supervisor before us saw it through."""
        self.stopped: str | None = None
        """Why the env stopped the run (its `stop`): the run failed."""

    def handles(self) -> dict[type, Any]:
        return {Control: self.on_control}  # its AgentStats from the stats ledger

    def answers(self, run: str) -> dict[str, Any]:
        """The queryables it answers: ``written``."""
        return {keys.written(run): self.on_written_query}

    def over(self) -> bool:
        """The run is finished, or every episode line is in, or the env stopped it: an
        agent that leaves now has finished (it may have waited for its last snapshot to
        be taken, even before `done` is heard; after a `stop` it leaves saying why), so
        it is neither restarted nor ended before it leaves on its own."""
        return self.finished or self.lines_in or self.stopped is not None

    @property
    def lines_in(self) -> bool:
        return self.ledger.done >= self.settings.run.episodes

    def on_line(self, episode: int, line: dict[str, Any]) -> None:
        if fleet_hovered(line, self.settings):
            self.hovered.append(episode)

    def on_stats(self, st: AgentStats) -> None:
        self.stats_seen[st.episode].add(st.uav)

    def on_control(self, c: Control) -> None:
        if c.command == "done":
            self.finished = True
        elif c.command == "stop":
            self.stopped = f"the env stopped the run: {c.reason}"

    def due(self) -> list[Episode]:
        """Lines we lack, and the env waits with them (it ended the run) or the run is
        finished: ask the env for them (at most every `FETCH_EVERY_S`); the lines that
        releases."""
        if (self.env_waiting or self.finished) and not self.lines_in:
            return self.ledger.fetch()
        return []

    def seen_through(self) -> None:
        """Adopting a run whose every line is in and whose env has left: the dead
        supervisor saw it through (the last statistics are not waited for)."""
        self.finished = True
        self.ledger.fetched.append(self.settings.run.episodes - 1)

    def on_written_query(self, query: Any) -> None:
        """How many episode lines are in episodes.jsonl (those of earlier parts too), in
        decimal: the env leaves a run it ended once that is all of them."""
        query.reply(query.key_expr, str(self.ledger.done).encode())
        if self.lines_in:
            self.told_env = True
        else:  # it has ended the run and has the lines we lack: the main loop fetches them
            self.env_waiting = True

    def env_gone(self, ended: str, wait_s: float) -> None:
        """The env process ended and its `done` never came (frozen or busy here, or it
        died): the run is finished as after `done`, the lines say which it was."""
        self.env_ended = ended
        self.finished = True
        log.warning("the env process has ended (%s) but its `done` never came: "
                    "waiting up to %.0f s for the run's last episode lines",
                    "exit code 0" if ended == "cleanly" else
                    "started by an earlier supervisor, exit code unknown", wait_s)

    def complete(self, agents: set[int]) -> bool:
        """Every line, no checkpoint being collected, and the last episode's statistics
        of `agents` (those live at `done`; none are waited for if that episode's line
        came from the env: they were sent while no supervisor ran)."""
        last = self.settings.run.episodes - 1
        return (self.lines_in and not self.store.collecting
                and (last in self.ledger.fetched or agents <= self.stats_seen[last]))

    def verdict(self) -> Verdict:
        """What the run is, once over (the policies are saved here)."""
        s = self.settings
        if not self.lines_in:
            why = (f"{self.ledger.done} of {s.run.episodes} episode lines came before the "
                   f"env ended; `zuav up --resume {self.run_dir}` continues the run")
            if self.env_ended == "unknown":  # it may have died: the run failed
                failed = f"the env process is gone: {why}"
                log.error("run failed: %s", failed)
                return Verdict(1, failed)
            log.error("run interrupted: %s", why)  # it ended the run: the gap is lost
            return Verdict(1)
        lacking = self.store.save_policies()
        if lacking:
            # Their agents left first (a supervisor frozen over the run's end, and then
            # killed or woken too late): the run has no policies, so it is not complete.
            self.unsaved = (f"the last episode's checkpoints of UAVs {lacking} never "
                            "reached a supervisor (their agents left first): no policies "
                            f"were saved; `zuav up --resume {self.run_dir}` runs the "
                            "episodes after the last checkpoint every UAV has again")
            log.error("run interrupted: %s", self.unsaved)
        if self.hovered:
            why = (f"no action reached the env in episode(s) "
                   f"{', '.join(str(e + 1) for e in self.hovered)} (counted from 1): every "
                   "UAV hovered throughout, so they do not measure the approach")
            self.unsaved = f"{self.unsaved}; {why}" if self.unsaved else why
            log.error("run interrupted: %s", why)
        return Verdict(1 if self.unsaved else 0, tell_env=True)

    def status(self, failed: str | None) -> str:
        """run.json's ``status``."""
        if failed:
            return "failed"
        return "complete" if self.finished and self.lines_in and not self.unsaved else "interrupted"
