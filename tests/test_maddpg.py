"""MADDPG (MODEL.md baselines): continuous moves, Liu et al.'s reward by hand, a critic
that sees every UAV's observation and action, learning, checkpoints, and the same run in
`zuav sim` and `zuav up`."""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pytest
import torch
from conftest import P_REF, make_settings
from meshrun import SMALL, records, sim

from zuav import sim as runner
from zuav.agents import make_agent
from zuav.agents.base import LocalObs, Shared
from zuav.agents.maddpg import ACT_DIM, HOVER, OBS_DIM, MaddpgAgent, to_move
from zuav.model.world import World
from zuav.scenarios import build_user_source

E_HOVER = P_REF[0]  # dt * P(0): the energy scale


def obs(tick: int = 1, x: float = 500.0, y: float = 500.0, covered: int = 100,
        users: int = 1000, energy: float = E_HOVER, fairness: float = 0.5,
        last: bool = False, terminal: bool = False, uav: int = 0) -> LocalObs:
    return LocalObs(episode=0, tick=tick, uav=uav, x=x, y=y, h=120.0, connected=7,
                    energy=energy, users=users, battery=1e5, last=last, terminal=terminal,
                    covered=covered, fairness=fairness)


def agent(uav: int = 0, **kw) -> MaddpgAgent:
    a = make_agent(make_settings(run__approach="maddpg", **kw), uav)
    assert isinstance(a, MaddpgAgent)
    a.begin_episode(0)
    return a


@pytest.mark.parametrize("action, move", [
    ((0.0, 1.0), (20.0, 0.0)),     # heading 0, full step: east
    ((0.5, 1.0), (0.0, 20.0)),     # heading pi/2: north
    ((1.0, 0.0), (-10.0, 0.0)),    # heading pi, half a step: west
    ((-0.5, 0.0), (0.0, -10.0)),   # heading -pi/2: south
    ((0.3, -1.0), (0.0, 0.0)),     # distance 0: hover, whatever the heading
])
def test_actions_are_heading_and_distance(action: tuple, move: tuple) -> None:
    got = to_move(np.array(action), 20.0)
    assert got == pytest.approx(move, abs=1e-9)
    assert np.hypot(*to_move(np.array([0.123, 1.0]), 20.0)) == pytest.approx(20.0)


@pytest.mark.parametrize("o, hit, expected", [
    (obs(), False, 0.5 * 0.1 / 1.0),                           # f x covered share / energy
    (obs(energy=2 * E_HOVER), False, 0.5 * 0.1 / 2.0),          # twice the energy, half
    (obs(fairness=1.0, covered=500), False, 0.5),
    (obs(covered=0), False, 0.0),
    (obs(), True, 0.05 - 10.0),                                 # the border penalty
    (obs(energy=0.0), False, 0.0),                              # an empty battery spends 0
])
def test_reward_by_hand(o: LocalObs, hit: bool, expected: float) -> None:
    assert agent().reward(o, hit) == pytest.approx(expected)


def test_observation_layout_and_scaling() -> None:
    a = agent(world__height=2000.0)
    o = a.observe(obs(x=250.0, y=500.0, covered=100, users=400, energy=E_HOVER / 2,
                      fairness=0.25))
    battery = 1e5 / a.battery_full
    assert o.tolist() == pytest.approx([0.25, 0.25, 0.25, 0.5, battery, 0.25])
    assert o.shape == (OBS_DIM,) and o.dtype == np.float32


def test_a_move_off_the_area_is_a_border_hit() -> None:
    a = agent()  # 1000 m x 1000 m
    assert a.leaves_area(obs(x=995.0), np.array([10.0, 0.0]))
    assert a.leaves_area(obs(y=5.0), np.array([0.0, -10.0]))
    assert not a.leaves_area(obs(x=990.0), np.array([10.0, 0.0]))


def lockstep(settings, ticks: int):
    """A few ticks of the runner's own tick loop; returns the agents and what each
    shared at every tick."""
    users = build_user_source(settings)
    world = World(settings, users)
    agents = [make_agent(settings, j) for j in range(world.n)]
    for a in agents:
        a.begin_episode(0)
    log: list[list[Shared]] = []
    tick = world.reset(0)
    for _ in range(ticks):
        obs_now = LocalObs.of_tick(tick, False)
        shared = [a.share(o) for a, o in zip(agents, obs_now, strict=True)]
        log.append(shared)
        for j, a in enumerate(agents):
            for k, sh in enumerate(shared):
                if k != j:
                    a.gather(sh)
        moves = [a.act(o) for a, o in zip(agents, obs_now, strict=True)]
        tick = world.step(np.array(moves))
    users.close()
    return agents, log


def test_the_critic_sees_every_uavs_observation_and_action() -> None:
    s = make_settings(run__approach="maddpg", world__uavs=3, agent__buffer_size=64)
    agents, log = lockstep(s, ticks=4)
    n = 3
    for a in agents:
        buf = a.buffer
        assert len(buf) == 3  # transitions of ticks 0, 1, 2 (tick 3's comes with tick 4)
        for t in range(3):
            for k in range(n):
                # Row t: every UAV's observation at t and the action it took at t,
                # which UAV k shared at t + 1; then the next observations and the
                # target actions of t + 1.
                assert buf.obs[t, k].tolist() == log[t][k].obs.tolist()
                assert buf.actions[t, k].tolist() == log[t + 1][k].action.tolist()
                assert buf.next_obs[t, k].tolist() == log[t + 1][k].obs.tolist()
                assert buf.next_target[t, k].tolist() == log[t + 1][k].target.tolist()
        # The UAVs saw different things: the rows are not copies of one UAV's.
        assert len({tuple(buf.obs[0, k].tolist()) for k in range(n)}) == n
        assert a.critic[0].in_features == n * (OBS_DIM + ACT_DIM)
    # The critic's value depends on another UAV's action, not only its own.
    a0 = agents[0]
    o = torch.from_numpy(a0.buffer.obs[:1])
    acts = torch.from_numpy(a0.buffer.actions[:1]).clone()
    with torch.no_grad():
        q1 = float(a0.critic(a0.critic_input(o, acts)))
        acts[0, 2] = -acts[0, 2] + 0.5
        assert float(a0.critic(a0.critic_input(o, acts))) != pytest.approx(q1)


def test_a_uav_that_shared_nothing_reads_as_zeros_and_hovering() -> None:
    a = agent(world__uavs=3)
    a.share(obs(tick=0))
    a.gather(Shared(2, 0, np.ones(OBS_DIM, np.float32), np.array([0.5, 0.5], np.float32),
                    np.array([0.1, 0.2], np.float32)))
    a.gather(Shared(1, 7, np.ones(OBS_DIM, np.float32), np.zeros(2, np.float32),
                    np.zeros(2, np.float32)))  # another tick's: ignored
    o, last, target = a.joint()
    assert o[1].tolist() == [0.0] * OBS_DIM and o[2].tolist() == [1.0] * OBS_DIM
    assert last[1].tolist() == HOVER.tolist() and last[2].tolist() == [0.5, 0.5]
    assert target[1].tolist() == HOVER.tolist()
    assert target[2].tolist() == pytest.approx([0.1, 0.2])


def test_moves_stay_within_a_step_and_greedy_has_no_noise() -> None:
    a = agent()
    for t in range(20):
        a.share(obs(tick=t))
        move = a.act(obs(tick=t))
        assert np.hypot(*move) <= 20.0 + 1e-9
    greedy = agent(run__learn=False)
    assert greedy.noise == 0.0
    greedy.share(obs(tick=0))
    move = greedy.act(obs(tick=0))
    with torch.no_grad():
        a_det = greedy.actor(torch.from_numpy(greedy.observe(obs(tick=0)))).numpy()
    assert move == pytest.approx(to_move(a_det, 20.0), abs=1e-6)
    assert a.noise == pytest.approx(0.5)  # noise_start at episode 0


def test_the_last_tick_stores_a_bootstrapped_transition_and_asks_no_move() -> None:
    a = agent()
    a.share(obs(tick=0))
    a.act(obs(tick=0))
    a.share(obs(tick=1, last=True))
    assert a.act(obs(tick=1, last=True)) is None
    assert len(a.buffer) == 1 and a.buffer.terminals[0] == 0.0
    b = agent()
    b.share(obs(tick=0))
    b.act(obs(tick=0))
    b.share(obs(tick=1, terminal=True))
    assert b.act(obs(tick=1, terminal=True)).tolist() == [0.0, 0.0]
    assert b.buffer.terminals[0] == 1.0


def test_learning_moves_actor_and_critic_and_checkpoints_continue_exactly() -> None:
    s = make_settings(run__approach="maddpg", world__uavs=2, agent__batch_size=4)
    agents, _ = lockstep(s, ticks=8)
    a = agents[0]
    before = [p.detach().clone() for p in (*a.actor.parameters(), *a.critic.parameters())]
    state = a.get_state()
    twin = make_agent(s, 0)
    twin.set_state(state)
    losses = [a.update() for _ in range(3)]
    assert all(math.isfinite(c) and math.isfinite(x) for c, x in losses)
    after = [p.detach() for p in (*a.actor.parameters(), *a.critic.parameters())]
    assert all(not torch.equal(x, y) for x, y in zip(before, after, strict=True))
    # The restored twin makes exactly the same updates (networks, optimisers, replay, rng).
    assert [twin.update() for _ in range(3)] == losses
    for x, y in zip(a.get_state()["actor"].values(), twin.get_state()["actor"].values(),
                    strict=True):
        assert torch.equal(x, y)


def test_maddpg_learns_through_the_runner() -> None:
    s = make_settings(run__approach="maddpg", run__steps=12, run__episodes=2,
                      agent__batch_size=4)
    agents = [make_agent(s, j) for j in range(s.world.uavs)]
    lines = runner.run(s, agents=agents)
    assert [x["episode"] for x in lines] == [0, 1]
    stats = [a.end_episode() for a in agents]
    assert all(st["updates"] > 0 for st in stats)
    assert all(a.updates == a.steps - 3 for a in agents)  # one update a transition from 4


# -- the mesh ----------------------------------------------------------------------------

@pytest.mark.slow
@pytest.mark.parametrize("approach", ["maddpg", "mad", "cmad"])
def test_up_equals_sim_for_every_baseline(approach: str, tmp_path: Path, up_runs) -> None:
    args = [*SMALL, "--approach", approach, "--episodes", "1"]
    run = up_runs(tmp_path / "up", *args)
    rc, _, err = run.wait(timeout=240)
    assert rc == 0, err[-3000:]
    assert run.members() == [], "processes left behind"
    sim(tmp_path / "sim", *args)
    assert (tmp_path / "up" / "episodes.jsonl").read_bytes() == \
        (tmp_path / "sim" / "episodes.jsonl").read_bytes()
    stats = [s["stats"] for s in records(tmp_path / "up" / "recording.mcap", "/stats")]
    assert len(stats) == 4 and all(st["updates"] > 0 for st in stats)
    if approach == "maddpg":  # every tick (31) from each of the 3 others; no beacons
        # A share the subscription missed (declared an instant after the sender's first
        # put) is fetched from its sender's `latest` (counted in beacons_fetched).
        assert all(st["shares_received"] <= 31 * 3 <= st["shares_received"]
                   + st["beacons_fetched"] and st["beacons_sent"] == 0 for st in stats)
        assert sum(st["shares_received"] for st in stats) >= 4 * 31 * 3 - 4
    elif approach == "mad":
        assert all(st["beacons_sent"] == st["beacons_received"] == 0 for st in stats)
    else:
        assert all(st["beacons_received"] > 0 and st["shares_sent"] == 0 for st in stats)
    assert json.loads((tmp_path / "up" / "run.json").read_text())["status"] == "complete"
