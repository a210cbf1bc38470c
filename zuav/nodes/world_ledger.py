"""The supervisor's world ledger: the env's world states handled once each, in its order.

The env publishes a `WorldState` per tick on one key, and the supervisor records it,
shows it and counts it. A state can be lost where the stream cannot help it: while a
link is being made again, or before a new supervisor's subscription has reached the
env (its first states go to nobody). Each state names the tick of the one the env
published before it (`WorldState.previous`), so a gap shows at the next state that
comes. The ledger then holds the states after the gap and asks the env for the states
of the episodes in it (its ``worlds`` queryable, a bounded history): at once, and again
every `FETCH_EVERY_S` (its queryable may be out of reach while its links are made
again); it hands over in order what closes the gap. A gap still open after `GAP_WAIT_S`
(or at the run's end, `give_up`) is lost: counted and logged, and what is held handed
over. A state from before the last one handed over (a copy, or one that came late by
another route) is dropped; a new env's first state (``previous`` -1) is taken as it
comes: a run's start, or an env restarted within the run, which replays its episode.
"""

from __future__ import annotations

import logging
import time
from collections import deque
from collections.abc import Callable, Iterable
from typing import Any

from zuav.mesh.messages import WorldState
from zuav.nodes.routing import Part

log = logging.getLogger("zuav.supervisor")

Pos = tuple[int, int]
"""(episode, tick) of a world state."""

GAP_WAIT_S = 10.0
"""How long a gap may stay open, its env asked every `FETCH_EVERY_S`, before the states
held behind it are handed over and the gap recorded as lost."""
FETCH_EVERY_S = 0.5
"""How often the env is asked for a gap's states, at most."""
HISTORY_BYTES = 64 * 1024 * 1024
"""The encoded world states an env keeps for its ``worlds`` queryable, at most (the
oldest go first, the last always stays): episodes of a small world, ticks of a huge one."""


def before(w: WorldState) -> Pos | None:
    """The position of the state the env published before `w` (None: `w` was its
    first)."""
    if w.previous < 0:
        return None
    return (w.episode - 1 if w.tick == 0 else w.episode, w.previous)


class WorldLedger(Part):
    """World states in; each handed over once and in the env's order, as the events
    its methods return (the states released, in order)."""

    def __init__(self, fetch: Callable[[int], Iterable[WorldState]], last: Pos | None,
                 clock: Callable[[], float] = time.monotonic) -> None:
        self._fetch = fetch
        """The states of an episode the env still holds (the ``worlds`` queryable; the
        supervisor drops, and counts, a reply of another episode)."""
        self._clock = clock
        self.last = last
        """The last state handed over: ``(first_episode, -1)`` before a run's start (its
        first states are owed), None if unknown (a supervisor that takes over a run
        starts with the first state it gets)."""
        self.held: dict[Pos, WorldState] = {}
        """States after an open gap, handed over once it closes or is given up."""
        self._gap_since = 0.0
        self._next_fetch = 0.0
        self.fetched = 0
        """States that came from the env's history, not from the stream."""
        self.gaps: list[tuple[Pos, Pos]] = []
        """The gaps the env's history did not close: (last handed over, next)."""

    def handles(self) -> dict[type, Any]:
        return {WorldState: self.on_world}

    def on_world(self, w: WorldState) -> str | list[WorldState]:
        """A state from the stream: the states it releases (itself first, unless it is
        held behind a gap: the env is asked at once, and again by `due`), or refused:
        the reason to count it by."""
        pos, prev = (w.episode, w.tick), before(w)
        if prev is None and self.last is not None and pos != self.last:
            self._give_up()  # a new env's first: what is held came from the one before it
            self._hand(w)
            return self._released()
        if self.last is not None and (pos <= self.last or pos in self.held):
            return "out_of_order"  # a copy (the env puts its last once more), or late
        if self.last is None or prev == self.last:
            self._hand(w)
            self._release()  # (it may close a gap: those held after it follow)
            return self._released()
        opened = not self.held
        if opened:
            self._gap_since = self._clock()
        self.held[pos] = w
        self._due(force=opened)
        return self._released()

    def due(self, force: bool = False) -> list[WorldState]:
        """While a gap is open: ask the env for its states (at most every
        `FETCH_EVERY_S`), hand over what closes it, and give it up after `GAP_WAIT_S`
        (the env's queryable may be out of reach while its links are made again)."""
        self._due(force)
        return self._released()

    def give_up(self) -> list[WorldState]:
        """Hand over every state held, in order, each gap before one recorded as lost."""
        self._give_up()
        return self._released()

    def _due(self, force: bool) -> None:
        now = self._clock()
        if not self.held or (not force and now < self._next_fetch):
            return
        self._next_fetch = now + FETCH_EVERY_S
        assert self.last is not None
        upto = max(self.held)  # (the states after it come on the stream)
        for episode in range(self.last[0], upto[0] + 1):
            for w in self._fetch(episode):
                pos = (w.episode, w.tick)
                if self.last < pos < upto and pos not in self.held:
                    self.fetched += 1
                    self.held[pos] = w
        self._release()
        if self.held and now - self._gap_since >= GAP_WAIT_S:
            self._give_up()

    def _give_up(self) -> None:
        for pos in sorted(self.held):
            w = self.held.pop(pos)
            if before(w) not in (self.last, None):
                assert self.last is not None
                self.gaps.append((self.last, pos))
                log.warning("world states lost between episode %d tick %d and episode %d "
                            "tick %d: the env no longer holds them (the recording lacks "
                            "them)", *self.last, *pos)
            self._hand(w)

    def _release(self) -> None:
        """Hand over the held states that follow the last one handed over."""
        for pos in sorted(self.held):
            if before(self.held[pos]) not in (self.last, None):
                return
            self._hand(self.held.pop(pos))

    def report(self) -> dict[str, object]:
        """run.json's account: ``world_states_fetched``, and ``world_gaps`` as
        ``[episode, tick, next episode, next tick]`` rows (states lost between)."""
        return {"world_states_fetched": self.fetched,
                "world_gaps": [[*a, *b] for a, b in self.gaps]}

    def _hand(self, w: WorldState) -> None:
        self.last = (w.episode, w.tick)
        self._emit(w)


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
