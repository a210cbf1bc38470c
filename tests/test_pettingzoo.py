"""zuav.pettingzoo: PettingZoo's own API and seed tests, static users and SUMO, and the
env flown by zuav's own agents reproduces `zuav sim`'s episodes line for line."""

from __future__ import annotations

import json

import numpy as np
import pytest
from pettingzoo.test import parallel_api_test, parallel_seed_test

from zuav import sim
from zuav.agents import LocalObs, make_agent
from zuav.errors import ConfigError
from zuav.pettingzoo import PALETTE, parallel_env
from zuav.resolve import resolve_settings

SMALL = dict(uavs=3, steps=12, scenario="clusters", seed=3, overrides=[
    "scenario.users=60", "world.width=800", "world.height=800", "agent.batch_size=4",
    "agent.buffer_size=50", "agent.hidden=[16]", "agent.target_update=5"])
CITY = dict(uavs=2, steps=4, scenario="city", seed=1, overrides=["scenario.sumo_warmup=20"])


@pytest.mark.parametrize("approach", ["dacemad", "damad", "cmad", "mad", "maddpg"])
def test_api_static_users(approach):
    env = parallel_env(approach=approach, **SMALL)
    parallel_api_test(env, num_cycles=20)
    obs, infos = env.reset(seed=0)
    assert env.agents == ["uav_0", "uav_1", "uav_2"]
    space = env.observation_space("uav_0")
    assert space.shape == {"dacemad": (27,), "damad": (8,), "cmad": (23,), "mad": (5,),
                           "maddpg": (6,)}[approach]
    assert all(space.contains(o) for o in obs.values())
    assert set(infos["uav_0"]) >= {"connected", "energy_j", "bits", "cdr", "ee_bits_per_joule"}
    env.close()


def test_seed_static_users():
    parallel_seed_test(lambda: parallel_env(**SMALL), num_cycles=20)


def test_seed_changes_the_world():
    env = parallel_env(**SMALL)
    a, _ = env.reset(seed=1)
    b, _ = env.reset(seed=2)
    assert not all(np.array_equal(a[k], b[k]) for k in a)
    c, _ = env.reset(seed=1)
    assert all(np.array_equal(a[k], c[k]) for k in a)


def test_api_and_seed_sumo_city():
    env = parallel_env(**CITY)
    parallel_api_test(env, num_cycles=6)
    _, infos = env.reset(seed=1)
    assert infos["uav_0"]["users"] > 0  # vehicles after the warm-up
    env.close()
    parallel_seed_test(lambda: parallel_env(**CITY), num_cycles=6)  # two envs take turns


def test_truncation_at_the_episode_end_and_episode_line():
    env = parallel_env(**SMALL)
    env.reset(seed=0)
    steps = 0
    while env.agents:
        _, rewards, term, trunc, infos = env.step({a: 4 for a in env.agents})  # hover
        steps += 1
        assert not any(term.values())
    assert steps == 12 and all(trunc.values())
    assert infos["uav_0"]["episode"]["steps"] == 12


def test_empty_battery_terminates():
    env = parallel_env(**{**SMALL, "overrides": [*SMALL["overrides"],
                                                 "energy.battery_mah=2"]})
    env.reset(seed=0)
    ended = {}
    while env.agents:
        _, _, term, trunc, _ = env.step({a: 0 for a in env.agents})
        ended.update({a: t for a, t in term.items() if t or trunc[a]})
    assert set(ended) == set(env.possible_agents) and all(ended.values())


def test_render_top_view():
    env = parallel_env(render_mode="rgb_array", **SMALL)
    env.reset(seed=0)
    img = env.render()
    assert img.shape == (480, 480, 3) and img.dtype == np.uint8
    colours = {tuple(c) for c in img.reshape(-1, 3)}
    assert tuple(PALETTE[0]) in colours and (0, 0, 0) in colours
    # Users are drawn in their serving UAV's colour (the tick's association): with no
    # one served, the served users' dots turn grey and nothing else changes.
    import dataclasses

    from zuav.foxglove.scene import GREY
    from zuav.pettingzoo import top_view

    t = env.tick
    assert (t.serving >= 0).any()
    unserved = top_view(dataclasses.replace(t, serving=np.full_like(t.serving, -1)), env.world)
    changed = (img != unserved).any(axis=2)
    assert changed.any() and (unserved[changed] == GREY).all()


def test_an_approach_without_state_is_refused():
    with pytest.raises(ConfigError, match="run.approach"):
        parallel_env(approach="hover", **SMALL)


GOAL = dict(preset="authors", steps=20, overrides=[*SMALL["overrides"], "goal.radius=10"])
"""The dense goal on (the authors' preset), with a goal small enough that the episodes
end early in some episodes and not in others (the test asserts both)."""


def test_api_with_the_goal_on():
    env = parallel_env(**{**SMALL, **GOAL})
    parallel_api_test(env, num_cycles=25)
    env.reset(seed=3)
    steps, goals = 0, set()
    while env.agents:
        _, _, term, trunc, infos = env.step({a: 4 for a in env.agents})  # hover
        steps += 1
        goals |= {a for a in infos if infos[a]["goal"]}
    assert goals == set(env.possible_agents)  # every UAV reached its goal...
    assert steps < 20 and all(term.values()) and not any(trunc.values())  # ...so it ended
    env.close()


@pytest.mark.parametrize("approach,extra", [("dacemad", {}), ("cmad", {}),
                                            ("dacemad", GOAL)], ids=["dacemad", "cmad",
                                                                     "dacemad-goal"])
def test_zuav_agents_through_the_env_reproduce_zuav_sim(approach, extra):
    """With the same seed and the actions zuav's own (learning) agents choose, the env
    flies `zuav sim`'s episodes; its observations, rewards and terminal flags are the
    agents' own; with the goal on, its episodes end early where sim's do."""
    options = {**SMALL, **extra}
    episodes = 3 if extra else 2
    settings = resolve_settings(episodes=episodes, approach=approach, **{
        **options, "overrides": tuple(options["overrides"])})
    expected = [json.dumps(x) for x in sim.run(settings)]
    if extra:  # the goal ends one episode early and not another: both paths are tried
        steps = [json.loads(x)["steps"] for x in expected]
        assert min(steps) < settings.run.steps == max(steps), steps

    env = parallel_env(settings)
    agents = [make_agent(settings, j) for j in range(settings.world.uavs)]
    seen: list[list[tuple[str, np.ndarray]]] = [[] for _ in agents]
    for j, a in enumerate(agents):  # record what each agent builds, then carry on
        act, remember = a.learner.act, a.learner.remember

        def rec_act(s, eps, j=j, act=act):
            seen[j].append(("s", s.copy()))
            return act(s, eps)

        def rec_remember(s0, a0, r, s, terminal=False, j=j, remember=remember):
            seen[j].append(("r", r))
            seen[j].append(("t", terminal))
            seen[j].append(("s", s.copy()))
            return remember(s0, a0, r, s, terminal=terminal)

        a.learner.act, a.learner.remember = rec_act, rec_remember
    lines = []
    hits = terminals = 0
    for episode in range(settings.run.episodes):
        obs, _ = env.reset(seed=settings.run.seed) if episode == 0 else env.reset()
        for a in agents:
            a.begin_episode(episode)
        rewards, infos = None, {}
        while True:
            for log in seen:
                log.clear()
            last = not env.agents
            # An episode the last first goal hit ended (goal.end_at = "hit") ends after
            # that tick's acts, as in sim: the agents act on it, their moves unmade.
            hit_end = last and settings.goal.end_at == "hit" and \
                env.tick.tick < settings.run.steps
            sim.lockstep_tick(agents, env.tick, last=last and not hit_end)
            for j, name in enumerate(env.possible_agents):
                got = dict((k, v) for k, v in seen[j][::-1])  # the first of each kind
                assert np.array_equal(got["s"], obs[name])
                if rewards is not None:
                    assert got["r"] == rewards[name]
                    assert got["t"] == infos[name]["terminal"]
                    assert agents[j].goal_hit == infos[name]["goal"]
                    hits += agents[j].goal_hit
                    terminals += got["t"]
            for a in agents:
                a.learn()
            if last:
                break
            obs, rewards, term, trunc, infos = env.step(
                {n: agents[j].last_action for j, n in enumerate(env.possible_agents)})
        for a in agents:
            a.end_episode()
        line = infos["uav_0"]["episode"]
        early = line["steps"] < settings.run.steps
        assert all(term.values()) == early and all(trunc.values()) == (not early)
        lines.append(json.dumps(line))
    assert lines == expected
    if extra:  # goal hits that were terminal transitions, the agents flying on
        assert hits > 0 and terminals >= hits


def test_reset_with_a_seed_starts_over():
    """reset(seed=S) after episodes gives what a fresh env gives (the bests start over)."""
    env = parallel_env(**SMALL)
    env.reset(seed=0)
    while env.agents:
        env.step({a: 0 for a in env.agents})
    again, _ = env.reset(seed=0)
    fresh, _ = parallel_env(**SMALL).reset(seed=0)
    assert all(np.array_equal(again[k], fresh[k]) for k in fresh)


def test_train_pettingzoo_example_runs(tmp_path):
    """scripts/train_pettingzoo.py, with a tiny budget: it trains and reports episodes."""
    import subprocess
    import sys
    from pathlib import Path

    script = Path(__file__).resolve().parents[1] / "scripts" / "train_pettingzoo.py"
    out = tmp_path / "lines.jsonl"
    r = subprocess.run(
        [sys.executable, str(script), "--uavs", "2", "--episodes", "2", "--steps", "40",
         "--learning-starts", "20", "--batch", "16", "--set", "scenario.users=60",
         "--out", str(out)], capture_output=True, text=True, timeout=300)
    assert r.returncode == 0, r.stderr
    lines = [json.loads(x) for x in out.read_text().splitlines()]
    assert [x["episode"] for x in lines] == [0, 1]
    assert all(0.0 <= x["cdr"] <= 1.0 and x["ee_bits_per_joule"] > 0 for x in lines)
    assert lines[1]["epsilon"] < lines[0]["epsilon"]


def test_maddpg_agents_through_the_env_reproduce_zuav_sim():
    """MADDPG's continuous actions: the env flies the actions zuav's MADDPG agents take
    (shares gathered, critics learning) and writes `zuav sim`'s episodes."""
    settings = resolve_settings(episodes=2, approach="maddpg", **{
        **SMALL, "overrides": tuple(SMALL["overrides"])})
    expected = [json.dumps(x) for x in sim.run(settings)]
    env = parallel_env(settings)
    agents = [make_agent(settings, j) for j in range(settings.world.uavs)]
    lines = []
    for episode in range(settings.run.episodes):
        obs, _ = env.reset(seed=settings.run.seed) if episode == 0 else env.reset()
        for a in agents:
            a.begin_episode(episode)
        while True:
            last = not env.agents
            shared = [a.observe(o) for a, o in zip(agents, LocalObs.of_tick(env.tick, last),
                                                   strict=True)]
            assert all(np.array_equal(shared[j], obs[n])
                       for j, n in enumerate(env.possible_agents))
            sim.lockstep_tick(agents, env.tick, last=last)
            for a in agents:
                a.learn()
            if last:
                break
            # the action each agent took, in [-1, 1]^2 (what it shares at the next tick)
            obs, _, _, _, infos = env.step(
                {n: agents[j]._last_a for j, n in enumerate(env.possible_agents)})
        for a in agents:
            a.end_episode()
        lines.append(json.dumps(infos["uav_0"]["episode"]))
    assert lines == expected



def test_bad_options_raise_config_error_and_print_nothing(capsys) -> None:
    # The library's resolution: no click error, no echo (the command line adds those).
    with pytest.raises(ConfigError, match="needs a network"):
        parallel_env(uavs=2, sumo_routes="r.rou.xml")
    with pytest.raises(ConfigError, match="world.width"):
        parallel_env(uavs=2, scenario="city", overrides=["world.width=100.0"])
    assert capsys.readouterr() == ("", "")
