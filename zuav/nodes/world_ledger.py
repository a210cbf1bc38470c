"""The supervisor's world ledger: the env's world states handled once each, in its order.

The env publishes a `WorldState` per tick on one key, and the supervisor records it,
shows it and counts it. A state can be lost where the stream cannot help it: while a
link is being made again, or before a new supervisor's subscription has reached the
env (its first states go to nobody). Each state names the tick of the one the env
published before it (`WorldState.previous`), so a gap shows at the next state that
comes. The ledger then asks the env for the states of the episodes in the gap (its
``worlds`` queryable, a bounded history), hands over in order those that close it, and
hands over the state that showed it; what the env no longer holds is lost, counted and
logged. A state from before the last one handed over (a copy, or one that came late
by another route) is dropped; a new env's first state (``previous`` -1) is taken as it
comes: a run's start, or an env restarted within the run, which replays its episode.
"""

from __future__ import annotations

import logging
from collections import deque
from collections.abc import Callable, Iterable

from zuav.mesh.messages import WorldState

log = logging.getLogger("zuav.supervisor")

Pos = tuple[int, int]
"""(episode, tick) of a world state."""

HISTORY_BYTES = 64 * 1024 * 1024
"""The encoded world states an env keeps for its ``worlds`` queryable, at most (the
oldest go first, the last always stays): episodes of a small world, ticks of a huge one."""


def before(w: WorldState) -> Pos | None:
    """The position of the state the env published before `w` (None: `w` was its
    first)."""
    if w.previous < 0:
        return None
    return (w.episode - 1 if w.tick == 0 else w.episode, w.previous)


class WorldLedger:
    """World states in, each handed to `on_state` once and in the env's order."""

    def __init__(self, on_state: Callable[[WorldState], None],
                 fetch: Callable[[int], Iterable[WorldState]], last: Pos | None) -> None:
        self.on_state = on_state
        self._fetch = fetch
        """The states of an episode the env still holds (the ``worlds`` queryable)."""
        self.last = last
        """The last state handed over: ``(first_episode, -1)`` before a run's start (its
        first states are owed), None if unknown (a supervisor that takes over a run
        starts with the first state it gets)."""
        self.fetched = 0
        """States that came from the env's history, not from the stream."""
        self.gaps: list[tuple[Pos, Pos]] = []
        """The gaps the env's history could not close: (last handed over, next)."""

    def on_world(self, w: WorldState) -> str | None:
        """A state from the stream: handed over (after those the env still holds of a
        gap before it), or refused: the reason to count it by."""
        pos, prev = (w.episode, w.tick), before(w)
        if self.last is not None and prev is not None and prev != self.last:
            if pos <= self.last or prev < self.last:
                return "out_of_order"  # a copy, or late: a state after it is handed over
            self._fill(prev)
            if self.last != prev:
                self.gaps.append((self.last, pos))
                log.warning("world states lost between episode %d tick %d and episode %d "
                            "tick %d: the env no longer holds them (the recording lacks "
                            "them)", *self.last, *pos)
        elif pos == self.last:
            return "out_of_order"  # the env's state again (it puts its last once more)
        self._hand(w)
        return None

    def report(self) -> dict[str, object]:
        """run.json's account: ``world_states_fetched``, and ``world_gaps`` as
        ``[episode, tick, next episode, next tick]`` rows (states lost between)."""
        return {"world_states_fetched": self.fetched,
                "world_gaps": [[*a, *b] for a, b in self.gaps]}

    def _fill(self, upto: Pos) -> None:
        """Hand over the states the env holds from after `last` up to `upto`, while
        each follows the one before."""
        assert self.last is not None
        for episode in range(self.last[0], upto[0] + 1):
            for w in sorted(self._fetch(episode), key=lambda w: w.tick):
                pos = (w.episode, w.tick)
                if self.last < pos <= upto and w.episode == episode and (
                        before(w) in (self.last, None)):
                    self.fetched += 1
                    self._hand(w)

    def _hand(self, w: WorldState) -> None:
        self.last = (w.episode, w.tick)
        self.on_state(w)


class WorldHistory:
    """The env's side: the world states it published (encoded), oldest first, within
    `cap` bytes."""

    def __init__(self, cap: int = HISTORY_BYTES) -> None:
        self.cap = cap
        self.size = 0
        self._states: deque[tuple[int, bytes]] = deque()

    def add(self, episode: int, data: bytes) -> None:
        self._states.append((episode, data))
        self.size += len(data)
        while self.size > self.cap and len(self._states) > 1:
            self.size -= len(self._states.popleft()[1])

    @property
    def last(self) -> bytes | None:
        """The last state published (None before the first)."""
        return self._states[-1][1] if self._states else None

    def of(self, episode: int) -> list[bytes]:
        """The states of `episode` still held, in the order published."""
        return [d for e, d in self._states if e == episode]
