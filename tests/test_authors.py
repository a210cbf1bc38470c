"""The `authors` preset behaves as the authors' result files show (AUTHORS-CODE.md,
"Corrections and additions"): the strict goal square, the unstored pre-move, the end at
the step of the last first hit, the hover lock, their take-off, border and energy."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from click.testing import CliRunner
from conftest import make_settings

from zuav import sim
from zuav.agents import make_agent
from zuav.agents.base import LocalObs
from zuav.cli import cli
from zuav.config import AUTHORS_TAKEOFF
from zuav.model.world import ACTIONS, World
from zuav.presets import load_preset


def authors(**set_: object):
    s = load_preset("authors")
    s.scenario.name = "clusters"
    s.scenario.users = 400
    for key, value in set_.items():
        sec, name = key.split("__")
        setattr(getattr(s, sec), name, value)
    return s.validate()


@pytest.fixture(scope="module")
def seeded_run():
    """Six episodes of 400 steps, every tick's positions and goal hits, as they happen:
    before learning, as the authors' first episodes (epsilon of a 250-episode run, a
    batch no buffer of these episodes fills, so no update)."""
    s = authors(run__episodes=6, run__steps=400, run__seed=3, agent__eps_episodes=250,
                agent__buffer_size=3000, agent__batch_size=3000)
    agents = [make_agent(s, j) for j in range(s.world.uavs)]
    seen: list[tuple[int, int, np.ndarray, list[int]]] = []

    def watch(tick, world) -> None:
        seen.append((tick.episode, tick.tick, tick.uav_xy.copy(),
                     [a.goal.hits for a in agents]))

    lines = sim.run(s, agents=agents, watch=watch)
    return s, lines, seen


def test_episode_0_ends_within_3_steps_and_early_episodes_run_long(seeded_run) -> None:
    s, lines, _ = seeded_run
    steps = [x["steps"] for x in lines]
    assert steps[0] <= 3  # every best is new or equal in episode 0: all hit at once
    assert max(steps[1:]) > 100  # epsilon about 1: long, exploring episodes


def test_the_hover_lock_parks_a_uav_for_the_rest_of_its_episode(seeded_run) -> None:
    s, lines, seen = seeded_run
    by_episode: dict[int, list[tuple[int, np.ndarray, list[int]]]] = {}
    for e, t, xy, hits in seen:
        by_episode.setdefault(e, []).append((t, xy, hits))
    locked = 0
    for ticks in by_episode.values():
        for j in range(s.world.uavs):
            # `hits` at tick u counts the hits of the agents' acts up to tick u - 1.
            at = next((i for i, (_, _, h) in enumerate(ticks) if h[j] >= 7), None)
            if at is None:
                continue
            locked += 1
            parked = ticks[at - 1][1][j]
            assert all((xy[j] == parked).all() for _, xy, _ in ticks[at:])
    assert locked > 0  # the lock engaged somewhere in the run


def test_the_episode_ends_at_the_last_first_hit_and_reads_its_cdr_there() -> None:
    got = {}
    for end_at in ("hit", "next"):
        s = authors(run__episodes=1, run__steps=50, goal__end_at=end_at)
        cdr: dict[int, float] = {}
        lines = sim.run(s, watch=lambda t, w, cdr=cdr: cdr.__setitem__(
            t.tick, t.connected_total / t.n_users))
        got[end_at] = lines[0]["steps"]
        assert lines[0]["cdr_last"] == cdr[lines[0]["steps"]]  # the last step's own CDR
    assert got["hit"] == 2 and got["next"] == 3  # "next" makes one more step


def test_the_pre_move_is_random_seeded_and_never_stored() -> None:
    s = authors(run__episodes=1, run__steps=4, goal__enabled=False)
    agents = [make_agent(s, j) for j in range(s.world.uavs)]
    first: list[np.ndarray] = []
    sim.run(s, agents=agents, watch=lambda t, w: first.append(t.uav_xy.copy()))
    moved = first[1] - first[0]
    assert {tuple(m) for m in moved} <= {tuple(a) for a in ACTIONS * s.world.step_size}
    assert len({tuple(m) for m in moved}) > 1  # random, not one action for all
    # Ticks 1-4 observed, transitions stored at 2, 3 and 4: the pre-move is none of them.
    assert all(a.learner.buffer.size == 3 for a in agents)
    s.world.pre_move = False
    agents = [make_agent(s, j) for j in range(s.world.uavs)]
    sim.run(s, agents=agents)
    assert all(a.learner.buffer.size == 4 for a in agents)


def goal_agent(strict: bool):
    s = make_settings(world__uavs=1, world__takeoff=[[500.0, 500.0]], goal__enabled=True,
                      goal__strict=strict)
    a = make_agent(s, 0)
    a.begin_episode(0)
    return a


def at(tick: int, x: float, y: float) -> LocalObs:
    return LocalObs(episode=0, tick=tick, uav=0, x=x, y=y, h=120.0, connected=10,
                    energy=1.75, users=100, battery=1e5)


@pytest.mark.parametrize("strict", [False, True])
def test_the_strict_square_is_open_at_its_radius(strict: bool) -> None:
    a = goal_agent(strict)
    a.act(at(0, 500.0, 500.0))
    a.act(at(1, 540.0, 500.0))  # exactly 40 m on x from (x*, y*) = the take-off
    assert a.goal_hit == (not strict)
    b = goal_agent(strict)
    b.act(at(0, 500.0, 500.0))
    b.act(at(1, 539.9, 460.1))
    assert b.goal_hit


def test_the_border_reflects_off_the_authors_box() -> None:
    s = authors(world__uavs=2, world__takeoff=[[985.0, 500.0], [120.0, 890.0]],
                world__pre_move=False)
    w = World(s, _Nobody())
    w.reset(0)
    t = w.step(np.array([[20.0, 0.0], [0.0, 20.0]]))
    assert t.uav_xy.tolist() == [[975.0, 500.0], [120.0, 890.0]]  # 1005 -> 975; 910 -> 890
    # each a move, priced as one: the authors' constant
    assert t.energy.tolist() == [2603.948, 2603.948]
    assert w.step(np.zeros((2, 2))).energy.tolist() == [1.75, 1.75]
    s.world.border = "clip"
    w = World(s, _Nobody())
    w.reset(0)
    assert w.step(np.array([[20.0, 0.0], [0.0, 20.0]])).uav_xy.tolist() == \
        [[990.0, 500.0], [120.0, 900.0]]


def test_the_running_energy_term_and_the_old_c_of_50() -> None:
    s = make_settings(world__uavs=1, world__takeoff=[[500.0, 500.0]], run__approach="mad",
                      reward__energy_term="running", reward__start_c=50)
    a = make_agent(s, 0)
    a.begin_episode(0)
    a.act(LocalObs(0, 1, 0, 500.0, 500.0, 120.0, 60, 100.0, 100, 1e5))
    a.act(LocalObs(0, 2, 0, 520.0, 500.0, 120.0, 60, 300.0, 100, 1e5))
    # first reward: sign(60 - 50) = +1; omega from 100 / (2 - 1) against (100 + 300) / 2
    r = a.learner.buffer.rewards[0]
    assert r == pytest.approx(1.0 + (100.0 - 200.0) / (100.0 + 200.0))
    a.act(LocalObs(0, 3, 0, 520.0, 500.0, 120.0, 60, 300.0, 100, 1e5))
    # then the measured C: unchanged, 0; omega 100 / 2 against 700 / 3
    assert a.learner.buffer.rewards[1] == pytest.approx((50.0 - 700 / 3) / (50.0 + 700 / 3))


def test_the_authors_take_off_is_theirs_scaled_and_extended() -> None:
    s = authors()
    assert s.takeoff_positions().tolist() == [list(map(float, p)) for p in AUTHORS_TAKEOFF]
    big = make_settings(world__takeoff_layout="authors", world__uavs=12, world__width=3000.0,
                        world__height=3000.0)
    pos = big.takeoff_positions()
    assert pos[:10].tolist() == (np.asarray(AUTHORS_TAKEOFF, float) * 3.0).tolist()
    lo, hi = pos[:10].min(axis=0), pos[:10].max(axis=0)
    assert ((pos[10:] >= lo) & (pos[10:] <= hi)).all()


@pytest.mark.parametrize("args,says", [
    (["--set", "world.takeoff_layout=ring"], "world.takeoff_layout must be one of"),
    (["--set", "world.takeoff=[[100.0, 100.0]]"], "world.takeoff has 1 positions for 3"),
    (["--set", "world.takeoff=[[100.0, 100.0], [200.0, 200.0], [5000.0, 5.0]]"],
     "outside the 3000 x 3000 m area"),
    (["--set", "world.box=[0.0, 0.0, 1.5, 0.9]"], "is not within the area"),
    (["--set", "world.box=[0.5, 0.0, 0.4, 0.9]"], "x0 < x1"),
    (["--preset", "authors", "--uavs", "10", "--set", "world.box=[0.1, 0.1, 0.3, 0.3]"],
     "outside world.box"),
    (["--set", "world.takeoff=[[100.0, 100.0], [200.0, 200.0], [300.0, 300.0]]", "--set",
      "world.box=[0.5, 0.5, 0.9, 0.9]"], "outside world.box"),
    (["--set", "energy.move_j=2603.948"], "set together"),
    (["--set", "goal.end_at=later"], "goal.end_at must be one of"),
])
def test_bad_take_off_box_and_energy_are_one_line_and_exit_2(tmp_path: Path, args: list[str],
                                                              says: str) -> None:
    out = tmp_path / "run"
    r = CliRunner().invoke(cli, ["sim", "--uavs", "3", "--episodes", "1", "--steps", "2",
                                 "--scenario", "clusters", "--out", str(out), *args])
    assert r.exit_code == 2, r.output
    assert says in r.output and len(r.output.strip().splitlines()) == 1, r.output
    assert not out.exists()


class _Nobody:
    """A user source with no users (the border and energy need none)."""

    dynamic = False

    def reset(self, episode: int):
        from zuav.model.users import Users
        return Users(np.zeros(0, np.int64), np.zeros((0, 2)))

    def step(self):
        return self.reset(0)

    def close(self) -> None:
        pass
