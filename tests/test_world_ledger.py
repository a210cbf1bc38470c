"""The world ledger: the env's world states reach the supervisor's recording once each
and in order, also when the stream lost some (a link being made again, a new
supervisor's subscription not yet at the env): the env's history gives them back.

The env's side runs as in a run (`EnvNode.publish_world` over a real world,
`on_worlds_query`); only Zenoh is left out: its puts are kept in a list, its replies
handed to the ledger as the supervisor decodes them.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable
from types import SimpleNamespace

import numpy as np
import pytest
from conftest import make_world

from zuav.config import Settings
from zuav.mesh import keys
from zuav.mesh.codec import decode
from zuav.mesh.messages import WorldState
from zuav.nodes.env import EnvNode
from zuav.nodes.world_ledger import FETCH_EVERY_S, GAP_WAIT_S, WorldHistory, WorldLedger

Pos = tuple[int, int]


class Env:
    """An env that publishes the world states of `episodes` episodes of `steps` ticks
    (the last episode `short` steps shorter, as an episode a goal ends), all kept."""

    def __init__(self, episodes: int = 3, steps: int = 6, cap: int | None = None,
                 users_xy: list[list[float]] | None = None) -> None:
        s = Settings()
        self.node = EnvNode("r1", conf=None, settings=s)  # type: ignore[arg-type]
        self.node.n = s.world.uavs
        if cap is not None:
            self.node.worlds = WorldHistory(cap)
        self.put: list[bytes] = []
        self.node.world_pub = SimpleNamespace(put=self.put.append)  # type: ignore[assignment]
        world = make_world(s, users_xy or [[100.0, 100.0], [900.0, 400.0]])
        rng = np.random.default_rng(0)
        for e in range(episodes):
            self.node.publish_world(world.reset(e), [], users=True)
            for _ in range(steps - (e == 1)):  # episode 1 ends a tick early
                moves = rng.uniform(-20, 20, size=(s.world.uavs, 2))
                self.node.publish_world(world.step(moves), [], users=False, moves=moves)

    def states(self) -> list[WorldState]:
        return [decode(d, WorldState, run="r1") for d in self.put]

    def ask(self, episode: int) -> list[WorldState]:
        """The supervisor's `query_worlds`: the replies to a query on the episode's key."""
        replies: list[bytes] = []
        query = SimpleNamespace(key_expr=keys.worlds("r1", episode),
                                reply=lambda key, data: replies.append(data))
        self.node.on_worlds_query(query)
        self.asked.append(episode)
        return [decode(d, WorldState, run="r1") for d in replies]

    asked: list[int]


def pos(w: WorldState) -> Pos:
    return (w.episode, w.tick)


class Clock:
    def __init__(self) -> None:
        self.t = 100.0

    def __call__(self) -> float:
        return self.t


class Handed:
    """A ledger whose released states (what its methods return) are noted in `got`."""

    def __init__(self, ledger: WorldLedger, got: list[Pos]) -> None:
        self.ledger, self.got = ledger, got

    def _note(self, out: str | list[WorldState]) -> str | None:
        if isinstance(out, str):
            return out
        self.got.extend(pos(w) for w in out)
        return None

    def on_world(self, w: WorldState) -> str | None:
        return self._note(self.ledger.on_world(w))

    def due(self) -> None:
        self._note(self.ledger.due())

    def give_up(self) -> None:
        self._note(self.ledger.give_up())

    def __getattr__(self, name: str) -> object:
        return getattr(self.ledger, name)


def run(env: Env, lost: set[Pos], start: Pos | None = (0, -1),
        stream: list[WorldState] | None = None, clock: Clock | None = None,
        fetch: Callable[[int], list[WorldState]] | None = None,
        ) -> tuple[list[Pos], Handed]:
    """The positions the supervisor handles, in order, when the stream loses `lost`."""
    env.asked = []
    got: list[Pos] = []
    ledger = Handed(WorldLedger(fetch or env.ask, start, clock=clock or Clock()), got)
    for w in env.states() if stream is None else stream:
        if pos(w) not in lost:
            ledger.on_world(w)
    return got, ledger


def test_every_state_names_the_one_before_it() -> None:
    env = Env()
    states = env.states()
    assert states[0].previous == -1  # the env's first
    for a, b in zip(states, states[1:], strict=False):
        assert b.previous == a.tick  # across an episode's end too (episode 1 is short)
    assert [(w.episode, w.previous) for w in states if w.tick == 0] == [(0, -1), (1, 6), (2, 5)]


def test_a_stream_with_nothing_lost_is_handled_as_it_came_and_asks_nothing() -> None:
    env = Env()
    got, ledger = run(env, set())
    assert got == [pos(w) for w in env.states()]
    assert env.asked == [] and ledger.fetched == 0 and ledger.gaps == []


@pytest.mark.parametrize("lost", [
    {(0, 3)},                      # one tick
    {(0, 2), (0, 3), (0, 4)},      # a run of them
    {(0, 6), (1, 0), (1, 1)},      # across an episode's end
    {(1, 5), (2, 0)},              # after a short episode: its last tick and the next 0
    {(0, 0), (0, 1)},              # the run's first states (a subscription not yet there)
])
def test_lost_states_are_fetched_and_handled_in_order(lost: set[Pos]) -> None:
    env = Env()
    got, ledger = run(env, lost)
    assert got == [pos(w) for w in env.states()]
    assert ledger.fetched == len(lost) and ledger.gaps == []
    assert sorted(set(env.asked)) == sorted({e for e, _ in lost})


def test_copies_and_late_states_are_refused_and_counted_as_out_of_order() -> None:
    env = Env()
    states = env.states()
    got, ledger = run(env, {(0, 3)})
    # The env's last state put again, and the lost one coming late by another route
    # after the history gave it: neither is handled twice.
    assert ledger.on_world(states[-1]) == "out_of_order"
    assert ledger.on_world(states[3]) == "out_of_order"
    assert got == [pos(w) for w in states]


def test_what_the_history_no_longer_holds_is_held_then_given_up_as_a_gap() -> None:
    env = Env(cap=3 * len(Env(episodes=1, steps=0).put[0]))  # about the last 3 states
    states = env.states()
    lost = {(0, 2), (0, 3)}
    clock = Clock()
    got, ledger = run(env, lost, clock=clock)
    # Held behind the gap, the env asked again every FETCH_EVERY_S, for GAP_WAIT_S.
    assert got == [(0, 0), (0, 1)] and len(ledger.held) == len(states) - 4
    asked = len(env.asked)
    clock.t += FETCH_EVERY_S / 2
    ledger.due()
    assert len(env.asked) == asked  # not yet
    clock.t += GAP_WAIT_S
    ledger.due()
    assert len(env.asked) > asked
    assert got == [pos(w) for w in states if pos(w) not in lost] and not ledger.held
    assert ledger.gaps == [((0, 1), (0, 4))] and ledger.fetched == 0
    assert ledger.report() == {"world_states_fetched": 0, "world_gaps": [[0, 1, 0, 4]]}


def test_an_env_out_of_reach_when_asked_closes_the_gap_when_asked_again() -> None:
    # The env's link being made again: its queryable answers nothing at first.
    env = Env()
    states = env.states()
    reachable = [False]
    clock = Clock()

    def fetch(episode: int) -> list[WorldState]:
        return env.ask(episode) if reachable[0] else []

    got, ledger = run(env, {(0, 3), (0, 4)}, clock=clock, fetch=fetch)
    assert got == [(0, 0), (0, 1), (0, 2)] and ledger.held
    reachable[0] = True
    clock.t += FETCH_EVERY_S
    ledger.due()
    assert got == [pos(w) for w in states] and ledger.gaps == [] and ledger.fetched == 2


def test_the_run_s_end_gives_up_what_is_held() -> None:
    env = Env()
    states = env.states()
    got, ledger = run(env, {(2, 1)}, fetch=lambda e: [])
    ledger.give_up()
    assert got == [pos(w) for w in states if pos(w) != (2, 1)]
    assert ledger.gaps == [((2, 0), (2, 2))]


def test_a_supervisor_that_takes_over_starts_with_the_first_state_it_gets() -> None:
    env = Env()
    states = env.states()
    got, ledger = run(env, set(), start=None, stream=states[9:])
    assert got == [pos(w) for w in states[9:]] and env.asked == []


def test_an_env_restarted_within_the_episode_replays_it_and_is_handled_again() -> None:
    old, new = Env(episodes=2), Env(episodes=2)  # the same world, deterministic
    old_states = old.states()
    replay = new.states()[7:]  # episode 1 again, from its tick 0, by an env just started
    first = dataclasses.replace(replay[0], previous=-1)
    got, ledger = run(old, set(), stream=old_states[:10] + [first] + replay[1:])
    assert got == [pos(w) for w in old_states[:10]] + [pos(w) for w in replay]
    assert ledger.gaps == []


def test_the_history_keeps_its_last_state_within_its_cap() -> None:
    h = WorldHistory(cap=10)
    assert h.last is None and h.of(0) == []
    h.add(0, b"a" * 6)
    h.add(0, b"b" * 6)  # over the cap: the oldest goes
    assert h.of(0) == [b"b" * 6] and h.size == 6
    h.add(1, b"c" * 40)  # larger than the cap alone: still kept, as the last
    assert h.last == b"c" * 40 and h.of(0) == [] and h.of(1) == [b"c" * 40]


def test_a_world_state_names_who_serves_whom_and_the_scene_draws_it(tmp_path) -> None:
    # The env's association travels in the world state: the supervisor's scene draws
    # it as it comes, computing no radio of its own.
    from zuav.nodes.scene_feed import SceneFeed

    grid = np.linspace(50.0, 1950.0, 12)
    env = Env(episodes=1, steps=4, users_xy=[[x, y] for x in grid for y in grid])
    feed = SceneFeed(tmp_path, Settings())
    served_some = False
    for w in env.states():
        assert w.serving is not None and w.serving.dtype == np.int16
        assert len(w.serving) == w.users
        served = w.serving[w.serving >= 0].astype(np.int64)
        assert np.array_equal(np.bincount(served, minlength=len(w.connected)), w.connected)
        served_some |= served.size > 0
        feed.world(w)  # (the users come with the episode's first state)
        assert np.array_equal(feed.state(w).serving, w.serving)
    feed.close()
    assert served_some
    # A user's UAV beyond the fleet, or a list for other users, is refused.
    from zuav.mesh.codec import BadMessage, encode

    w = env.states()[1]
    bad = dataclasses.replace(w, serving=np.full(w.users, len(w.connected), dtype=np.int16))
    with pytest.raises(BadMessage):
        decode(encode(bad), WorldState, run="r1")
    short = dataclasses.replace(w, serving=w.serving[:-1])
    with pytest.raises(BadMessage):
        decode(encode(short), WorldState, run="r1")
