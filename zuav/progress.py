"""What a run tells its user on stderr, shared by `zuav sim` and `zuav up`'s processes:
what will run, the start-up phases, a progress bar (a terminal) or one plain line per
episode (a log), a first estimate of the run's duration, and the way out."""

from __future__ import annotations

import sys
import time
from dataclasses import dataclass
from typing import Any, TextIO

import click

from zuav import registry
from zuav.config import Settings
from zuav.run.learning import summary


@dataclass
class Progress:
    """What a progress display is told, every few ticks and at each episode's end."""

    episode: int
    tick: int
    ticks_done: int
    last: dict[str, Any] | None
    """The latest finished episode's line."""
    learning: dict[str, Any] | None = None
    """That episode's learning record, if it is known already."""


def plural(n: int, word: str, many: str | None = None) -> str:
    """'1 episode', '2 episodes'; `many` for a word that is not made plural with an s."""
    return f"{n} {word if n == 1 else many or word + 's'}"


def ordinal(n: int) -> str:
    """'2nd', '3rd', '11th', '21st'."""
    last = "th" if 10 <= n % 100 <= 20 else {1: "st", 2: "nd", 3: "rd"}.get(n % 10, "th")
    return f"{n}{last}"


class Stopping:
    """Says "stopping: k processes left" the first time it is called (the way out of
    `zuav up`, after Ctrl-C), once: the run's last line says how it ended."""

    def __init__(self, left: Any, quiet: bool = False) -> None:
        self.left = left
        self.quiet = quiet
        self.shown: int | None = None

    def __call__(self) -> None:
        if self.shown is None:
            self.shown = n = self.left()
            phase(f"stopping: {plural(n, 'process', 'processes')} left", self.quiet)

    def wait(self, proc: Any, timeout: float) -> None:
        """Wait for `proc` (a Popen) to end, telling the count meanwhile;
        subprocess.TimeoutExpired after `timeout` seconds."""
        import subprocess

        end = time.monotonic() + timeout
        while True:
            self()
            try:
                proc.wait(timeout=min(0.5, max(end - time.monotonic(), 0.0)))
                return
            except subprocess.TimeoutExpired:
                if time.monotonic() >= end:
                    raise

def duration(seconds: float) -> str:
    """'45 s', '12 min', '6 h 40 min', '2 d 3 h'."""
    s = int(round(max(seconds, 0.0)))
    if s < 60:
        return f"{s} s"
    m = s // 60
    if m < 60:
        return f"{m} min"
    h, m = divmod(m, 60)
    if h < 48:
        return f"{h} h {m} min" if m else f"{h} h"
    d, h = divmod(h, 24)
    return f"{d} d {h} h"


def say(message: str) -> None:
    """One line on stderr, in one write. The processes of a run share their launcher's
    stderr, which writes through: `print`'s text and its newline are two writes there,
    and another process's line can come between them."""
    click.echo(message, err=True)


def phase(message: str, quiet: bool = False) -> None:
    """One line of what is going on (start-up, shutdown), unless quiet."""
    if not quiet:
        say(message)


def note(message: str) -> None:
    """One line on stderr from anywhere (another thread too), away from a progress bar
    being drawn there: on a line of its own, the bar drawn again below it."""
    bar = Bar.active
    if bar is not None and bar.drawing():
        click.echo("\r\x1b[2K" + message, file=bar.file)
        assert bar._bar is not None
        bar._bar._last_line = None  # drawn again at its next update
    else:
        click.echo(message, err=True)


def what_runs(settings: Settings, first_episode: int = 0) -> str:
    """'10 UAVs, dacemad, city, 250 episodes x 1500 steps': what a run will do."""
    s = settings
    eps = s.run.episodes - first_episode
    what = "training" if s.run.learn else "greedy (no learning)"
    rest = f" (episodes {first_episode + 1}-{s.run.episodes})" if first_episode else ""
    return (f"{plural(s.world.uavs, 'UAV')}, {s.run.approach}, {s.scenario.name}, "
            f"{plural(eps, 'episode')} x {plural(s.run.steps, 'step')}{rest}, {what}")


def learning_note(settings: Settings) -> str | None:
    """A run whose learning can never start, said with the setting to change: each UAV
    stores at most a transition a step, and learns once it holds agent.batch_size."""
    from zuav.registry import APPROACHES

    s = settings
    entry = APPROACHES.get(s.run.approach)
    if not s.run.learn or entry is None or entry.torch == "never":
        return None  # greedy, or an approach that has no learner
    most = s.run.episodes * s.run.steps
    if most >= s.agent.batch_size:
        return None
    return (f"learning never starts: each UAV stores at most {most} transitions "
            f"({plural(s.run.episodes, 'episode')} x {plural(s.run.steps, 'step')}) and learns "
            f"once it holds agent.batch_size = {s.agent.batch_size}; give --set agent.batch_size="
            f"{max(most // 2, 1)} or more episodes or steps")


def warmup_note(settings: Settings) -> str | None:
    """What the first tick of each episode waits for (the scenario's own word, asked of
    the registry: a SUMO scenario's warm-up), or None."""
    from zuav.registry import first_tick_note

    return first_tick_note(settings)


class Joining:
    """The start-up of `zuav up` as its processes join: "agents joined: k/N" (each count
    once), and the env, with what its first tick waits for."""

    def __init__(self, settings: Settings, quiet: bool = False) -> None:
        self.settings = settings
        self.quiet = quiet
        self.agents = 0
        self.env = False

    def __call__(self, role: str, members: Any) -> None:
        if role == "agent":
            n = sum(1 for r, _ in members if r == "agent")
            phase(f"agents joined: {n}/{self.settings.world.uavs}",
                  self.quiet or n <= self.agents)
            self.agents = max(self.agents, n)
        elif role == "env":  # once: its token comes again after a link is made again
            phase("the env joined; " + (warmup_note(self.settings) or "it builds the world"),
                  self.quiet or self.env)
            self.env = True


def episode_text(line: dict[str, Any], learning: dict[str, Any] | None) -> str:
    """An episode's figures: 'CDR 0.345  EE 1.23e+04 b/J  reward 12.3  loss 0.04 ...'."""
    text = f"CDR {line['cdr']:.3f}  EE {line['ee_bits_per_joule']:.4g} b/J"
    more = summary(learning)
    return f"{text}  {more}" if more else text


class Bar:
    """The progress of a run over all its ticks.

    On a terminal: a click progress bar, its ETA counted from the first tick (not from
    the start-up), showing the latest finished episode's figures, named by its number.
    Otherwise (a log file, a pipe): one plain line per episode, with its learning
    figures. Either way, once the first episode is done, a line estimating how long the
    whole run takes.
    """

    active: Bar | None = None
    """The bar of this process's run, while it runs (`note` prints away from it)."""

    def __init__(self, settings: Settings, quiet: bool = False, first_episode: int = 0,
                 file: TextIO | None = None) -> None:
        self.file = file or sys.stderr
        self.steps = settings.run.steps
        self.episodes = settings.run.episodes
        self.first_episode = first_episode
        self.total = (settings.run.episodes - first_episode) * settings.run.steps
        self.quiet = quiet
        self.tty = not quiet and self.file.isatty()
        self.shown = 0
        self.text = ""
        self.started: float | None = None  # the first report of ticks done
        # Learning starts once the replay buffers hold a batch (a transition a tick), and
        # a tick then takes many times longer: the estimate is made from ticks after it.
        learns = settings.run.learn and registry.learns(settings.run.approach)
        self.learn_from = settings.agent.batch_size if learns and not first_episode else 0
        self.mark: tuple[float, int, int] | None = None
        """(time, ticks, episode) where learning began: the estimate is measured from there."""
        self.estimated = False
        self.lines: dict[int, dict[str, Any]] = {}  # episode lines waiting for learning
        self.learnt: dict[int, dict[str, Any]] = {}
        self.printed = first_episode - 1  # the last episode a plain line was printed for
        self.closed = False
        self._bar = None if not self.tty else click.progressbar(
            length=self.total, label="training" if settings.run.learn else "evaluating",
            file=self.file, show_eta=False, item_show_func=lambda _: self.text)

    def __enter__(self) -> Bar:
        Bar.active = self
        return self  # the bar is drawn from the first tick on, not before (see __call__)

    def __exit__(self, *exc: Any) -> None:
        # The last episode's learning figures may be on their way still (zuav up): its
        # line waits for them, or for `finish`.
        last = max([*self.lines, self.printed])
        self._print_plain(upto=last - 1)
        self._print_plain(upto=last, only_complete=True)
        if self._bar and self._bar.entered:
            self._bar.__exit__(*exc)
        self.closed = True
        if Bar.active is self:
            Bar.active = None

    def drawing(self) -> bool:
        """Whether the bar is on the terminal's last line now."""
        return self._bar is not None and self._bar.entered and not self.closed

    def finish(self) -> None:
        """Print what is left to print (the run is over)."""
        self._print_plain(upto=max([*self.lines, self.printed]))

    def __call__(self, p: Progress) -> None:
        if self.quiet:
            return
        if self.started is None:
            self.started = time.monotonic()
            if self._bar:
                self._bar.__enter__()
        if self.mark is None and p.ticks_done >= self.learn_from:
            self.mark = (time.monotonic(), p.ticks_done, p.episode)
        ended = p.last is not None and p.last.get("episode") == p.episode
        if ended:
            assert p.last is not None
            self.lines[p.episode] = p.last
            if p.learning is not None:
                self.learnt[p.episode] = p.learning
            self._estimate(p)
        if self._bar:
            self._draw(p, ended)
        else:
            self.shown = max(self.shown, p.ticks_done)
            self._print_plain(upto=p.episode - 1)
            self._print_plain(upto=p.episode, only_complete=True)

    def learning(self, line: dict[str, Any]) -> None:
        """An episode's learning record, when it comes after its episode line (zuav up)."""
        if self.quiet:
            return
        e = int(line["episode"])
        self.learnt[e] = line
        if self._bar:
            if not (self._bar.entered and e in self.lines and e == max(self.lines)):
                return
            if not self.closed:
                self.text = self._text(e, e)
                self._bar.render_progress()
            elif e + 1 == self.episodes:  # the bar is done: its last figures below it
                click.echo(f"ep {e + 1}/{self.episodes}: {summary(line)}", file=self.file)
        else:
            self._print_plain(upto=e, only_complete=True)

    # -- a terminal ------------------------------------------------------------------
    def _text(self, current: int, done: int | None) -> str:
        text = f"ep {current + 1}/{self.episodes}"
        eta = self.eta(self.shown)
        text += f" {eta}" if eta else ""
        if done is not None and done in self.lines:
            text += f" | ep {done + 1}: {episode_text(self.lines[done], self.learnt.get(done))}"
        return text

    def _draw(self, p: Progress, ended: bool) -> None:
        assert self._bar is not None
        done = max(self.lines) if self.lines else None
        self.shown = max(self.shown, p.ticks_done)
        self.text = self._text(p.episode, done) if not ended else (
            f"ep {p.episode + 1}/{self.episodes} done: "
            f"{episode_text(self.lines[p.episode], self.learnt.get(p.episode))}")
        ticks = p.ticks_done - self._bar.pos
        self._bar.update(max(ticks, 0), current_item=self.text)
        if ticks <= 0:
            self._bar.render_progress()  # click draws only a step forward

    # -- a log -----------------------------------------------------------------------
    def _print_plain(self, upto: int, only_complete: bool = False) -> None:
        if self.tty or self.quiet:
            return
        while self.printed < upto and self.printed + 1 in self.lines:
            e = self.printed + 1
            if only_complete and e not in self.learnt:
                return
            line = self.lines.pop(e)
            eta = self.eta(self.shown) if e + 1 < self.episodes else ""
            click.echo(f"episode {e + 1}/{self.episodes}: "
                       f"{episode_text(line, self.learnt.pop(e, None))}"
                       f"{'  ' + eta if eta else ''}", file=self.file)
            self.printed = e

    # -- the first estimate ----------------------------------------------------------
    def rate(self, ticks_done: int) -> float | None:
        """Seconds per tick, measured from where learning began, once it can be."""
        if self.mark is None or ticks_done - self.mark[1] < min(100, self.steps):
            return None
        return (time.monotonic() - self.mark[0]) / (ticks_done - self.mark[1])

    def eta(self, ticks_done: int) -> str:
        rate = self.rate(ticks_done)
        return "" if rate is None else f"ETA {duration(rate * (self.total - ticks_done))}"

    def _estimate(self, p: Progress) -> None:
        rate = self.rate(p.ticks_done)
        if self.estimated or rate is None:
            return
        self.estimated = True
        left = self.episodes - p.episode - 1
        if left <= 0:
            return
        n = self.episodes - self.first_episode
        assert self.mark is not None
        since = self.mark[2]
        measured = (f"episode {p.episode + 1}" if since == p.episode
                    else f"episodes {since + 1}-{p.episode + 1}")
        msg = (f"about {duration(rate * self.steps)} per episode: {plural(n, 'episode')} take "
               f"about {duration(rate * self.total)}, {duration(rate * left * self.steps)} "
               f"more from now (measured on this machine, as loaded as it is now, over "
               f"{measured}" + (", from where learning began" if self.learn_from else "")
               + ")")
        if self.drawing():
            click.echo("\r\x1b[2K" + msg, file=self.file)
            assert self._bar is not None
            self._bar._last_line = None  # draw the bar again below the message
        else:
            click.echo(msg, file=self.file)
