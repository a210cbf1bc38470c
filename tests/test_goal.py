"""DACEMAD-DDQN's dense goal (`[goal]`): hits, reward, terminal, hover lock, early end."""

from __future__ import annotations

import pytest
from conftest import make_settings

from zuav import sim
from zuav.agents import make_agent
from zuav.agents.base import LocalObs
from zuav.model.episode import EpisodeEnd
from zuav.model.world import HOVER


def obs(tick: int, x: float, y: float, connected: int = 10, battery: float = 1e5,
        last: bool = False) -> LocalObs:
    return LocalObs(episode=0, tick=tick, uav=0, x=x, y=y, h=120.0, connected=connected,
                    energy=168.48, users=100, battery=battery, last=last)


def goal_agent(**kw):
    s = make_settings(world__uavs=1, world__takeoff=[[500.0, 500.0]], goal__enabled=True,
                      **kw)
    a = make_agent(s, 0)
    a.begin_episode(0)
    return a


def step(a, o: LocalObs):
    a.beacon(o)
    return a.act(o)


def test_a_step_into_the_goal_square_earns_the_goal_reward_as_a_terminal() -> None:
    a = goal_agent(goal__reward=150.0)
    step(a, obs(0, 500.0, 500.0, connected=10))  # tick 0: no transition, no hit
    assert not a.goal_hit
    # (x*, y*) = take-off (500, 500); 39 m away on each axis is inside the square.
    step(a, obs(1, 539.0, 461.0, connected=5))
    assert a.goal_hit
    buf = a.learner.buffer
    assert buf.rewards[0] == 150.0 and buf.terminals[0] == 1.0
    step(a, obs(2, 541.0, 500.0, connected=5))  # 41 m on x: outside
    assert not a.goal_hit
    assert buf.rewards[1] != 150.0 and buf.terminals[1] == 0.0
    # An empty battery never reaches a goal.
    b = goal_agent()
    step(b, obs(0, 500.0, 500.0))
    step(b, obs(1, 500.0, 500.0, battery=0.0))
    assert not b.goal_hit


def test_goal_terminal_off_stores_a_bootstrapping_transition() -> None:
    a = goal_agent(goal__terminal=False)
    step(a, obs(0, 500.0, 500.0))
    step(a, obs(1, 500.0, 500.0))
    assert a.goal_hit and a.learner.buffer.terminals[0] == 0.0


def test_after_hover_after_hits_the_uav_only_hovers() -> None:
    a = goal_agent(goal__hover_after=2)
    a.eps = 1.0  # exploring: without the lock it would move
    moves = [step(a, obs(t, 500.0, 500.0)) for t in range(12)]
    assert a.goal.hits == 11
    assert all(a2 is not None for a2 in moves)
    assert all((m == a.moves[HOVER]).all() for m in moves[2:])
    assert a.end_episode()["goal_hits"] == 11


def test_only_dacemad_has_a_goal() -> None:
    for approach in ("cmad", "mad"):
        s = make_settings(run__approach=approach, world__uavs=1,
                          world__takeoff=[[500.0, 500.0]], goal__enabled=True)
        a = make_agent(s, 0)
        a.begin_episode(0)
        step(a, obs(0, 500.0, 500.0))
        step(a, obs(1, 500.0, 500.0))
        assert not a.goal_hit
        assert not EpisodeEnd(s).active


def test_the_episode_ends_once_every_uav_reached_its_goal_in_sim() -> None:
    s = make_settings(world__uavs=3, run__steps=40, run__episodes=2, goal__enabled=True,
                      reward__bests="before")
    lines = sim.run(s)
    # Episode 0: every UAV is within 20 m of its take-off, which is (x*, y*), after one
    # step, so all hit at tick 1 and tick 2 is the last: two steps.
    assert lines[0]["steps"] == 2
    assert all(x["steps"] < 40 for x in lines)
    s.goal.end_episode = False
    assert [x["steps"] for x in sim.run(s)] == [40, 40]
    s.goal.end_episode, s.goal.enabled = True, False
    assert [x["steps"] for x in sim.run(s)] == [40, 40]


@pytest.mark.parametrize("end_at", ["next", "hit"])
def test_the_episode_end_needs_every_uav(end_at: str) -> None:
    g = EpisodeEnd(make_settings(world__uavs=3, run__steps=50, goal__enabled=True,
                                 goal__end_at=end_at))
    assert not g.after_actions([0, 1]) and not g.after_actions([1]) and not g.done
    assert not g.is_last(3)
    assert g.after_actions([2]) == (end_at == "hit")
    assert g.done
    assert g.is_last(4) == (end_at == "next")  # "next": the tick after is the last
    assert g.is_last(50)  # the cap
    g.reset()
    assert not g.done and not g.is_last(5)


@pytest.mark.parametrize("bests", ["after", "before"])
def test_bests_and_goal_leave_ratios_defined_over_a_run(bests: str) -> None:
    s = make_settings(world__uavs=3, run__steps=20, run__episodes=3, goal__enabled=True,
                      goal__end_episode=False, reward__bests=bests)
    agents = [make_agent(s, j) for j in range(3)]
    sim.run(s, agents=agents)
    for a in agents:
        st = a.learner.buffer
        assert st.size > 0
        if bests == "before":  # ratios <= 1, so every non-goal reward is bounded
            r = st.rewards[:st.size]
            assert ((r == 150.0) | (abs(r) <= 3.0)).all()


def test_inspect_counts_an_episode_the_goal_ended_as_whole(tmp_path) -> None:
    from click.testing import CliRunner

    from zuav.cli import cli
    from zuav.inspect import format_summary, summarize

    out = tmp_path / "run"
    r = CliRunner().invoke(cli, ["sim", "--preset", "authors", "--scenario", "clusters",
                                 "--uavs", "3", "--episodes", "2", "--steps", "20", "--quiet",
                                 "--set", "scenario.users=60", "--out", str(out)])
    assert r.exit_code == 0, r.output
    s = summarize(out)
    assert s["steps_of"][0] == 2  # ended by the goal
    assert s["ticks_missing"] == {}
    assert "short or over" not in format_summary(s)


def test_a_new_approach_has_the_goal_by_its_registry_entry_alone() -> None:
    from zuav import registry
    from zuav.agents.cmad import CmadAgent

    registry.register_approach("cmad_goal", "CMAD with a goal", CmadAgent, goal=True)
    try:
        s = make_settings(run__approach="cmad_goal", world__uavs=1,
                          world__takeoff=[[500.0, 500.0]], goal__enabled=True)
        a = make_agent(s, 0)
        assert a.goal is not None and EpisodeEnd(s).active
    finally:
        del registry.APPROACHES["cmad_goal"]


@pytest.mark.parametrize("end_at", ["next", "hit"])
def test_an_episode_run_meters_its_steps_and_ends_where_its_end_says(end_at: str) -> None:
    # The one episode driver of every runner: the start (reset, pre-move) metered as
    # steps, `last` before the agents act, `ended_by` after, a move per step between.
    import numpy as np
    from conftest import make_world

    from zuav.model.episode import EpisodeRun

    s = make_settings(world__uavs=2, run__steps=10, goal__enabled=True, goal__end_at=end_at,
                      world__pre_move=True)
    world = make_world(s, [[100.0, 100.0], [900.0, 900.0]])
    ep = EpisodeRun(world, EpisodeEnd(s), 0, pre_move=True)
    assert [st.moves is None for st in ep.starts] == [True, False] and ep.tick.tick == 1
    hits = {3: [0], 5: [1]}  # UAV 0 reaches its goal at tick 3, UAV 1 at tick 5
    while not ep.last:
        if ep.ended_by(hits.get(ep.tick.tick, [])):
            break
        ep.move(np.zeros((2, 2)))
    line = ep.line()
    # "hit": the episode ends at tick 5, its moves unmade; "next": tick 6 is the last.
    assert ep.tick.tick == (5 if end_at == "hit" else 6)
    assert line["steps"] == ep.tick.tick  # the pre-move's step counted, the reset's not
