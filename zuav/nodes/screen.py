"""What the supervisor shows its user on stderr: the processes joining, then the bar
(every `PROGRESS_EVERY` ticks and at each episode line, with the learning figures), and
a stall of its own.
Quiet without `--progress`; an adopting supervisor does not tell the start-up again."""

from __future__ import annotations

from typing import Any

from zuav.config import Settings
from zuav.mesh.messages import WorldState
from zuav.nodes.stall import StallWatch
from zuav.progress import Bar, Joining, Progress, phase

PROGRESS_EVERY = 50
"""The progress bar moves every this many ticks (and at each episode line)."""
STALL_TOLD_S = 2.0
"""A stall of the supervisor this long is said (shorter ones pass without a word)."""


class Screen:
    def __init__(self, settings: Settings, show: bool, first_episode: int,
                 adopt: bool) -> None:
        self.settings, self.show, self.first_episode = settings, show, first_episode
        self.joining = Joining(settings, quiet=not show or adopt)
        self.bar: Bar | None = None
        self.last_line: dict[str, Any] | None = None
        """The latest episode's figures (the bar shows them)."""
        self.stall_told = 0.0
        """When the last stall looked at by `stalls` ended (monotonic)."""

    def __enter__(self) -> Screen:
        self.bar = Bar(self.settings, quiet=not self.show,
                       first_episode=self.first_episode).__enter__()
        return self

    def __exit__(self, *exc: Any) -> None:
        if self.bar is not None:
            self.bar.__exit__(*exc)

    def say(self, line: str) -> None:
        """A start-up phase's line."""
        phase(line, not self.show)

    def stalls(self, watch: StallWatch) -> None:
        """Say once each stall of the supervisor's of `STALL_TOLD_S` or more (Ctrl-Z and
        `fg`, a suspended machine: the whole run stopped, most likely): its links, and
        the agents' tokens, are then being made again, which is not a fault."""
        for end, seconds in list(watch.seen):
            if end > self.stall_told:
                self.stall_told = end
                if seconds >= STALL_TOLD_S:
                    self.say(f"the supervisor did not run for {seconds:.0f} s (stopped, or "
                             "its machine suspended): the run's links are being made again")

    def joined(self, role: str, members: Any) -> None:
        self.joining(role, members)

    def on_tick(self, w: WorldState, ticks: int) -> None:
        """World state `w`, the `ticks`-th recorded."""
        if self.bar and w.tick > 0 and ticks % PROGRESS_EVERY == 0:
            self.bar(Progress(w.episode, w.tick, ticks, self.last_line))

    def on_line(self, episode: int, metrics: dict[str, Any], ticks: int) -> None:
        self.last_line = metrics
        if self.bar:
            self.bar(Progress(episode, self.settings.run.steps, ticks, metrics))

    def on_learning(self, line: dict[str, Any]) -> None:
        if self.bar:
            self.bar.learning(line)

    def finish(self) -> None:
        if self.bar:
            self.bar.finish()
