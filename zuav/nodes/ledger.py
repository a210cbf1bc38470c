"""The supervisor's episode ledger: every episode line written once, in episode order.

The env publishes an ``Episode`` message at each episode's end; one can overtake an
earlier one, or be lost while no supervisor ran. The ledger holds a line that comes
before an earlier one until that one is in, asks the env for every line it published
when there is a gap (``episodes`` queryable, at most every `FETCH_EVERY_S`), and drops
repeats. Its methods return the lines released, in order: writing them is the
supervisor's.
"""

from __future__ import annotations

import time
from collections.abc import Callable, Iterable
from typing import Any

from zuav.mesh.messages import Episode
from zuav.nodes.routing import Part

FETCH_EVERY_S = 0.5
"""How often the ledger asks the env for its lines, at most, while a line is missing."""


class EpisodeLedger(Part):
    """Episode lines in; each released once and in order, as what its methods return."""

    def __init__(self, first_episode: int, fetch: Callable[[], Iterable[Episode]]) -> None:
        self.done = first_episode
        """Episodes released (a resumed or adopted run has those before it already)."""
        self._fetch = fetch
        self.held: dict[int, Episode] = {}
        """Lines that came before an earlier one (written once that one is in)."""
        self.fetched: list[int] = []
        """The episodes whose lines came from the env's store, not from the stream."""
        self._next_fetch = 0.0

    def handles(self) -> dict[type, Any]:
        return {Episode: self.on_episode}

    def on_episode(self, e: Episode) -> list[Episode]:
        """An episode line: the lines it releases (itself, if it is the next one, with
        those it freed); held if an earlier one is missing (and the env is asked),
        dropped if a repeat."""
        self._take(e, fetched=False)
        return self._released()

    def fetch(self, force: bool = False) -> list[Episode]:
        """Ask the env for every line it published (at most every FETCH_EVERY_S): the
        lines that releases."""
        self._ask(force)
        return self._released()

    def _take(self, e: Episode, fetched: bool) -> None:
        if e.episode < self.done or e.episode in self.held:
            return
        self.held[e.episode] = e
        if fetched:
            self.fetched.append(e.episode)
        while self.done in self.held:
            self._emit(self.held.pop(self.done))
            self.done += 1
        if self.held:
            self._ask(False)

    def _ask(self, force: bool) -> None:
        now = time.monotonic()
        if not force and now < self._next_fetch:
            return
        self._next_fetch = now + FETCH_EVERY_S
        for e in sorted(self._fetch(), key=lambda e: e.episode):
            self._take(e, fetched=True)
