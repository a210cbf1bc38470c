"""The presets (`--preset paper|authors`): shipped TOML files, their layer in the settings
order, and the same episodes.jsonl from `zuav up` and `zuav sim` under each."""

from __future__ import annotations

import json
import tomllib
from pathlib import Path

import pytest
from click.testing import CliRunner
from meshrun import sim

from zuav.cli import cli, resolve_settings
from zuav.config import PRESETS, Settings
from zuav.presets import load_preset, preset_text


def test_paper_is_the_defaults_written_out() -> None:
    paper = load_preset("paper")
    assert paper.to_dict() == Settings().to_dict()


def test_authors_switches_on_the_authors_mechanisms() -> None:
    a = load_preset("authors")
    assert a.run.preset == "authors"
    w = a.world
    assert (w.width, w.height, w.takeoff_layout) == (1000.0, 1000.0, "authors")
    assert (w.box, w.border, w.pre_move) == ([0.1, 0.1, 0.99, 0.9], "reflect", True)
    assert a.uav_box() == (100.0, 100.0, 990.0, 900.0)
    assert a.run.steps == 2101
    assert (a.energy.move_j, a.energy.hover_j) == (2603.948, 1.75)
    assert (a.reward.energy_term, a.reward.start_c) == ("running", 50)
    assert (a.goal.strict, a.goal.end_at) == (True, "hit")
    assert (a.radio.coverage, a.radio.coverage_radius) == ("disc", 180.0)
    assert a.energy.induced_sign == "plus"
    assert (a.agent.rmsprop_eps, a.agent.greedy_net) == (0.01, "target")
    r = a.reward
    assert (r.coop_unchanged, r.own_term, r.bests, r.neighbourhood) == \
        ("zero", "sign", "before", "nearest")
    g = a.goal
    assert (g.enabled, g.radius, g.reward, g.terminal, g.hover_after, g.end_episode) == \
        (True, 40.0, 150.0, True, 7, True)
    a.scenario.name = "clusters"
    a.validate()


def test_every_preset_is_valid_toml_of_known_keys() -> None:
    for name in PRESETS:
        data = tomllib.loads(preset_text(name))
        Settings.from_dict(data)  # unknown keys would raise


def test_order_defaults_preset_config_options_set(tmp_path: Path) -> None:
    cfg = tmp_path / "c.toml"
    cfg.write_text('[goal]\nradius = 25.0\n[world]\nuavs = 5\n[reward]\nown_term = "ratio"\n')
    s = resolve_settings(preset="authors", config_file=str(cfg), uavs=4,
                         scenario="clusters", overrides=("goal.reward=99",))
    assert s.goal.enabled and s.reward.bests == "before"  # from the preset
    assert s.goal.radius == 25.0 and s.reward.own_term == "ratio"  # the config over it
    assert s.world.uavs == 4  # the option over the config
    assert s.goal.reward == 99.0  # --set last
    assert s.run.preset == "authors"


def test_config_preset_prints_and_a_run_records_it(tmp_path: Path) -> None:
    r = CliRunner().invoke(cli, ["config", "--preset", "authors", "--scenario", "clusters"])
    assert r.exit_code == 0, r.output
    data = tomllib.loads(r.output)
    assert data["run"]["preset"] == "authors" and data["goal"]["enabled"] is True
    out = tmp_path / "run"
    sim(out, "--preset", "authors", "--scenario", "clusters", "--uavs", "2", "--episodes",
        "1", "--steps", "5", "--set", "scenario.users=50")
    recorded = tomllib.loads((out / "config.toml").read_text())
    assert recorded["run"]["preset"] == "authors"
    assert recorded["reward"]["neighbourhood"] == "nearest"


def test_unknown_preset_is_a_one_line_error(tmp_path: Path) -> None:
    r = CliRunner().invoke(cli, ["sim", "--preset", "nope", "--out", str(tmp_path / "x")])
    assert r.exit_code == 2
    assert not (tmp_path / "x").exists()


# -- up == sim under both presets ---------------------------------------------------------
# meshrun.SMALL without its area: each preset brings its own (authors: 1 km).
TINY = ["--uavs", "4", "--steps", "30", "--scenario", "clusters",
        "--set", "scenario.users=300", "--set", "agent.batch_size=16",
        "--set", "agent.target_update=20", "--set", "agent.hidden=[32, 16]"]


@pytest.mark.slow
@pytest.mark.parametrize("preset,approach", [("authors", "dacemad"), ("authors", "damad"),
                                             ("authors", "maddpg")])
# paper (the defaults): test_up.py's first test (dacemad) and test_maddpg.py's
# test_up_equals_sim_for_every_baseline (the three others). Under authors, dacemad goes
# over the mesh as cmad and mad do (beacons; mad none), with the goal besides, and
# maddpg shares: the two cover what crosses the mesh; cmad's and mad's authors rewards
# are the same functions in both runners (tests/test_readings.py).
def test_up_writes_the_same_episodes_as_sim_under_each_preset(
        tmp_path: Path, up_runs, preset: str, approach: str) -> None:
    args = ["--preset", preset, "--approach", approach, *TINY, "--episodes", "3"]
    run = up_runs(tmp_path / "up", *args)
    rc, _, err = run.wait(timeout=240)
    assert rc == 0, err[-3000:]
    assert run.members() == [], "processes left behind"
    expected = sim(tmp_path / "sim", *args)
    assert (tmp_path / "up" / "episodes.jsonl").read_bytes() == \
        (tmp_path / "sim" / "episodes.jsonl").read_bytes()
    got = [json.loads(x) for x in (tmp_path / "up" / "episodes.jsonl").read_text().splitlines()]
    assert got == expected and all("cdr_last" in x for x in got)
    if approach in ("dacemad", "damad"):
        # The goal ended episode 0 early, in both runners alike.
        assert expected[0]["steps"] < 30
