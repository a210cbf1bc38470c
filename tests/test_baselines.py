"""CMAD-DDQN and MAD-DDQN (MODEL.md baselines): state layouts, rewards, no beacons for
MAD-DDQN, and every approach through the runner (train, then evaluate)."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
from click.testing import CliRunner
from conftest import P_REF, make_settings

from zuav import sim
from zuav.agents import REGISTRY, make_agent
from zuav.agents.base import LocalObs
from zuav.agents.cmad import CmadAgent, cmad_reward
from zuav.agents.dqn_agent import Bests, Measures
from zuav.agents.mad import MadAgent, mad_reward
from zuav.cli import cli
from zuav.config import APPROACHES
from zuav.model.neighbours import Beacon

HOVER = P_REF[0]  # the energy scale: one step of hovering, dt * P(0) = 168.48 J


def obs(tick: int = 0, x: float = 250.0, y: float = 500.0, connected: int = 30,
        energy: float = 84.24, users: int = 200, episode: int = 0,
        last: bool = False) -> LocalObs:
    return LocalObs(episode=episode, tick=tick, uav=0, x=x, y=y, h=120.0, connected=connected,
                    energy=energy, users=users, battery=1e5, last=last)


def area_settings(approach: str):
    # A 1000 x 2000 m area so that x and y scale differently; comm range 500 m.
    return make_settings(run__approach=approach, world__uavs=6, world__height=2000.0,
                         neighbours__comm_range=500.0)


SHARE = 200 / 6  # scores are scaled per UAV: users present / UAVs (6 in area_settings)

NEIGHBOURS = (  # uav, x, y, C_z, e_z around (250, 500): UAV 3 at 100 m, 1 at 300 m,
    (1, 250.0, 800.0, 20, 84.24),  # 2 at 400 m; UAV 4 at 600 m is out of range
    (2, 650.0, 500.0, 50, 168.48),
    (3, 250.0, 400.0, 10, 42.12),
    (4, 250.0, 1100.0, 99, 1.0),
)


def hear_all(agent) -> None:
    for uav, x, y, c, e in NEIGHBOURS:
        agent.hear(Beacon(uav=uav, tick=0, x=x, y=y, connected=c, energy=e))


def test_both_are_registered_approaches() -> None:
    assert {"cmad", "mad"} <= set(APPROACHES)
    assert REGISTRY["cmad"] is CmadAgent and REGISTRY["mad"] is MadAgent


# -- CMAD-DDQN -------------------------------------------------------------------------
def test_cmad_state_layout_and_scaling() -> None:
    agent = make_agent(area_settings("cmad"), 0)
    assert isinstance(agent, CmadAgent) and agent.communicates
    agent.begin_episode(0)
    o = obs()
    assert agent.beacon(o) is not None
    hear_all(agent)
    # The bests exist (the shared tick loop keeps them) but are not in the state.
    agent.bests = Bests(connected=40, x=100.0, y=300.0, neighbourhood=220)
    m = agent.measure(o)
    assert m == Measures(connected=30, neighbourhood=30 + 10 + 20 + 50, energy=84.24)
    s = agent.state(o, m)
    assert s.shape == (23,) and s.dtype == np.float32
    expected = [
        250 / 1000, 500 / 2000, 120 / 2000,        # 0-2: x / width, y / height, h / max(w, h)
        30 / SHARE,                                # 3: C_j / (users / UAVs)
        84.24 / HOVER,                             # 4: e_j / (dt P(0)) = 0.5
        100 / 500, 300 / 500, 400 / 500, 1, 1, 1,  # 5-10: N_d / range, padded with 1
        10 / SHARE, 20 / SHARE, 50 / SHARE, 0, 0, 0,  # 11-16: C_z / share, padded with 0
        42.12 / HOVER, 84.24 / HOVER, 168.48 / HOVER, 0, 0, 0,  # 17-22: e_z / (dt P(0))
    ]
    assert s.tolist() == pytest.approx(expected, abs=1e-6)
    assert agent.learner.online[0].in_features == 23


def test_cmad_state_size_follows_k() -> None:
    s = make_settings(run__approach="cmad", neighbours__k=2)
    agent = make_agent(s, 0)
    agent.begin_episode(0)
    o = obs()
    agent.beacon(o)
    assert agent.state(o, agent.measure(o)).shape == (5 + 3 * 2,)
    assert agent.learner.online[0].in_features == 11


def test_cmad_state_shares_dacemads_scaling() -> None:
    cmad, dacemad = make_agent(area_settings("cmad"), 0), make_agent(area_settings("dacemad"), 0)
    for a in (cmad, dacemad):
        a.begin_episode(0)
        a.beacon(obs())
        hear_all(a)
    sc = cmad.state(obs(), cmad.measure(obs()))
    sd = dacemad.state(obs(), dacemad.measure(obs()))
    k = 6
    assert sc[0:5].tolist() == sd[0:5].tolist()                    # own x, y, h, C_j, e_j
    assert sc[5:5 + k].tolist() == sd[8:8 + k].tolist()            # N_d
    assert sc[5 + k:5 + 2 * k].tolist() == sd[8 + k:8 + 2 * k].tolist()  # C_z
    assert sc[5 + 2 * k:].tolist() == sd[9 + 2 * k:].tolist()      # e_z


@pytest.mark.parametrize("prev, now, expected", [
    # C_j up (+1), C_o up (+1), omega = (100 - 60) / 160 = 0.25.
    (Measures(10, 50, 100.0), Measures(20, 60, 60.0), 1 + 1 + 0.25),
    # C_j held (0), C_o held: the neighbour factor is -1 ("else"), omega 0.
    (Measures(20, 60, 100.0), Measures(20, 60, 100.0), 0 - 1 + 0.0),
    # C_j held, C_o up, omega = (100 - 300) / 400 = -0.5.
    (Measures(20, 60, 100.0), Measures(20, 90, 300.0), 0 + 1 - 0.5),
    # C_j down (-1), C_o down (-1), omega = (50 - 150) / 200 = -0.5.
    (Measures(20, 60, 50.0), Measures(10, 40, 150.0), -1 - 1 - 0.5),
    # C_j up, C_o down (a neighbour lost more than this UAV gained), omega 0.
    (Measures(10, 50, 80.0), Measures(15, 30, 80.0), 1 - 1 + 0.0),
    # C_j down, C_o up, omega = (168.48 - 84.24) / 252.72 = 1/3.
    (Measures(10, 50, 168.48), Measures(5, 70, 84.24), -1 + 1 + 1 / 3),
    # Both energies 0 (an empty battery): omega 0, no division by zero.
    (Measures(2, 2, 0.0), Measures(1, 2, 0.0), -1 - 1 + 0.0),
])
def test_cmad_reward(prev: Measures, now: Measures, expected: float) -> None:
    assert cmad_reward(prev, now) == pytest.approx(expected)


def test_cmad_reward_is_magnitude_free() -> None:
    # Only the signs of the changes count, not their size (nor any best).
    a = cmad_reward(Measures(10, 50, 100.0), Measures(11, 51, 100.0))
    b = cmad_reward(Measures(10, 50, 100.0), Measures(500, 900, 100.0))
    assert a == b == 2.0


# -- MAD-DDQN --------------------------------------------------------------------------
def test_mad_state_layout_and_scaling() -> None:
    agent = make_agent(area_settings("mad"), 0)
    assert isinstance(agent, MadAgent)
    agent.begin_episode(0)
    o = obs()
    agent.beacon(o)
    s = agent.state(o, agent.measure(o))
    assert s.shape == (5,) and s.dtype == np.float32
    assert s.tolist() == pytest.approx(
        [250 / 1000, 500 / 2000, 120 / 2000, 30 / SHARE, 84.24 / HOVER], abs=1e-6)
    assert agent.learner.online[0].in_features == 5
    o0 = obs(x=0.0, y=2000.0, connected=0, energy=0.0, users=0)
    assert agent.state(o0, agent.measure(o0)).tolist() == pytest.approx(
        [0.0, 1.0, 0.06, 0.0, 0.0])  # no users: C_j scaled by max(users, 1)


@pytest.mark.parametrize("prev, now, expected", [
    (Measures(10, 10, 100.0), Measures(20, 20, 60.0), 1 + 0.25),   # C_j up
    (Measures(20, 20, 100.0), Measures(20, 20, 100.0), 0.0),       # held, same energy
    (Measures(20, 20, 100.0), Measures(20, 20, 300.0), -0.5),      # held, more energy
    (Measures(20, 20, 50.0), Measures(10, 10, 150.0), -1 - 0.5),   # C_j down
    (Measures(3, 3, 0.0), Measures(3, 3, 0.0), 0.0),               # both energies 0
])
def test_mad_reward(prev: Measures, now: Measures, expected: float) -> None:
    assert mad_reward(prev, now) == pytest.approx(expected)


def test_mad_sends_and_reads_no_beacons() -> None:
    agent = make_agent(area_settings("mad"), 0)
    assert agent.communicates is False
    agent.begin_episode(0)
    o = obs()
    assert agent.beacon(o) is None
    hear_all(agent)
    assert len(agent.neighbours) == 0 and agent.neighbours.heard == 0
    m = agent.measure(o)
    assert m.neighbourhood == m.connected  # C_o is its own C_j


@pytest.mark.parametrize("approach, hears", [("mad", False), ("damad", False),
                                             ("cmad", True)])
def test_mad_neighbour_tables_stay_empty_in_a_run(approach: str, hears: bool) -> None:
    # Close UAVs in a big range, so a communicating approach would hear everyone.
    s = make_settings(run__approach=approach, run__steps=6, world__uavs=3,
                      world__takeoff=[[400.0, 400.0], [450.0, 400.0], [400.0, 450.0]])
    agents = [make_agent(s, j) for j in range(3)]
    sizes: list[int] = []
    beacons: list[object] = []
    for a in agents:
        act, beacon = a.act, a.beacon

        def spy_act(o, a=a, act=act):
            sizes.append(len(a.neighbours))
            return act(o)

        def spy_beacon(o, beacon=beacon):
            b = beacon(o)
            beacons.append(b)
            return b

        a.act, a.beacon = spy_act, spy_beacon
    lines = sim.run(s, agents=agents)
    assert len(lines) == 2
    assert len(sizes) == 2 * 7 * 3  # every agent's act of ticks 0..6 of both episodes
    if hears:
        assert all(b is not None for b in beacons)
        assert max(sizes) == 2 and all(a.neighbours.heard > 0 for a in agents)
    else:
        assert beacons and all(b is None for b in beacons)
        assert max(sizes) == 0 and all(a.neighbours.heard == 0 for a in agents)


def test_damad_is_dacemads_goal_and_bests_without_communication() -> None:
    s = make_settings(run__approach="damad", world__uavs=1, world__takeoff=[[500.0, 500.0]],
                      goal__enabled=True, reward__own_term="sign")
    a = make_agent(s, 0)
    assert not a.communicates and a.goal is not None and a.obs_dim == 8
    a.begin_episode(0)
    a.act(LocalObs(0, 0, 0, 500.0, 500.0, 120.0, 10, 100.0, 100, 1e5))
    o = LocalObs(0, 1, 0, 600.0, 500.0, 120.0, 8, 300.0, 100, 1e5)  # worse, 100 m away
    a.act(o)
    assert not a.goal_hit
    # the own sign (-1) and omega, no cooperative factor: -1 + (100 - 300) / 400
    assert a.learner.buffer.rewards[0] == pytest.approx(-1.5)
    # C/C*, x*, y* (the best at the take-off: 10 users at (500, 500) of the 1 km area)
    assert a.state(o, a.measure(o))[5:8].tolist() == pytest.approx([0.8, 0.5, 0.5])


def test_cmad_stores_its_reward_through_the_tick_loop() -> None:
    agent = make_agent(area_settings("cmad"), 0)
    buf = agent.learner.buffer
    agent.begin_episode(0)

    def tick(o: LocalObs, neighbour_c: int) -> None:
        agent.beacon(o)
        agent.hear(Beacon(uav=3, tick=o.tick, x=o.x, y=o.y + 100.0, connected=neighbour_c,
                          energy=100.0))
        agent.act(o)

    tick(obs(0, connected=10, energy=100.0), neighbour_c=5)    # C_o = 15
    tick(obs(1, connected=12, energy=300.0), neighbour_c=1)    # C_o = 13: fell
    tick(obs(2, connected=12, energy=300.0), neighbour_c=9)    # C_o = 21: grew
    tick(obs(3, connected=4, energy=100.0, last=True), neighbour_c=9)  # C_o = 13: fell
    assert len(buf) == 3
    # +1 (C_j up) - 1 (C_o fell) + (100 - 300) / 400; 0 + 1 + 0; -1 - 1 + (300 - 100) / 400.
    assert buf.rewards[:3].tolist() == pytest.approx([-0.5, 1.0, -1.5])
    assert buf.terminals[2] == 0.0  # the last tick is a time limit


# -- every approach through the runner ---------------------------------------------------
SMALL = [
    "--uavs", "3", "--episodes", "3", "--steps", "8", "--seed", "1", "--scenario", "clusters",
    "--quiet", "--set", "scenario.users=40", "--set", "world.width=1000",
    "--set", "world.height=1000", "--set", "agent.batch_size=4",
    "--set", "agent.buffer_size=50", "--set", "agent.hidden=[16]",
]


@pytest.mark.parametrize("approach", APPROACHES)
def test_every_approach_trains_and_evaluates(approach: str, tmp_path: Path) -> None:
    runner = CliRunner()
    run = tmp_path / "run"
    r = runner.invoke(cli, ["sim", "--out", str(run), "--approach", approach, *SMALL])
    assert r.exit_code == 0, r.output
    train = [json.loads(x) for x in (run / "episodes.jsonl").read_text().splitlines()]
    assert [x["episode"] for x in train] == [0, 1, 2]
    manifest = json.loads((run / "policies" / "manifest.json").read_text())
    assert (manifest["approach"], manifest["uavs"]) == (approach, 3)
    r = runner.invoke(cli, ["eval", str(run), "--episodes", "2", "--quiet"])
    assert r.exit_code == 0, r.output
    ev = [json.loads(x) for x in (run / "eval" / "episodes.jsonl").read_text().splitlines()]
    assert [x["episode"] for x in ev] == [0, 1]
    assert all(0.0 <= x["cdr"] <= 1.0 and x["energy_j"] > 0 for x in ev)
    if approach == "hover":  # nothing trained, nothing random: the same as training
        assert ev == train[:2]
