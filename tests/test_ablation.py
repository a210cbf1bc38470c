"""scripts/ablation.py: the plan of variants, every variant's settings valid, a smoke run
end to end (train, report, summary) and one in the city (traces recorded by the study and
replayed, resumed), and a recorded trace (`zuav trace record`, `scenario.trace`) giving
the live run's episodes bit for bit."""

from __future__ import annotations

import dataclasses
import gzip
import importlib.util
import json
import subprocess
import sys
from pathlib import Path

import pytest

from zuav.cli import resolve_settings

SCRIPT = Path(__file__).resolve().parents[1] / "scripts" / "ablation.py"


def load_script():
    spec = importlib.util.spec_from_file_location("ablation", SCRIPT)
    mod = importlib.util.module_from_spec(spec)
    sys.modules["ablation"] = mod
    spec.loader.exec_module(mod)
    return mod


def test_plan_has_both_presets_and_one_mechanism_on_and_off_each() -> None:
    ab = load_script()
    mechs = list(ab.MECHANISMS)
    jobs = ab.plan(["clusters"], list(ab.APPROACHES), mechs, range(3))
    names = {j.variant for j in jobs}
    assert names == {"paper", "authors", *(f"paper+{m}" for m in mechs),
                     *(f"authors-{m}" for m in mechs)}
    assert {j.seed for j in jobs} == {0, 1, 2}
    # MADDPG under the presets only; an approach a mechanism does not touch is the
    # preset's run again, not a new one.
    assert {j.variant for j in jobs if j.approach == "maddpg"} == {"paper", "authors"}
    goal_mad = next(j for j in jobs if j.variant == "paper+goal" and j.approach == "mad")
    assert goal_mad.alias == "paper" and goal_mad.run_name() == "clusters-paper-mad-s0"
    goal_dac = next(j for j in jobs if j.variant == "authors-goal" and j.approach == "dacemad")
    assert goal_dac.alias is None and goal_dac.sets == {"goal.enabled": "false"}


def test_plan_of_one_side_and_preset_trains_only_what_differs() -> None:
    ab = load_script()
    jobs = ab.plan(["clusters"], list(ab.APPROACHES), ["lock", "pre_move"], range(1),
                   sides="off", variant_approaches=("dacemad", "cmad"), presets=("authors",))
    assert {j.variant for j in jobs} == {"authors", "authors-lock", "authors-pre_move"}
    by = {(j.variant, j.approach): j for j in jobs}
    # the lock is DACEMAD's and DAMAD's: CMAD-DDQN's run under it is the preset's
    assert by[("authors-lock", "cmad")].alias == "authors"
    assert by[("authors-lock", "dacemad")].alias is None
    # the pre-move changes every approach's world: CMAD-DDQN trains again, DAMAD-DDQN
    # (not a variant approach here) is not run; the lock changes DAMAD-DDQN too
    assert by[("authors-pre_move", "cmad")].alias is None
    assert ("authors-pre_move", "damad") not in by and ("authors-lock", "damad") not in by
    assert by[("authors-lock", "mad")].alias == "authors"
    # the before-learning scale: the authors' cap, epsilon of a 250-episode run, no update
    before = ab.SCALES["before"]
    assert (before.episodes, before.steps, before.window) == (10, 2101, (1, 10))
    assert "agent.eps_episodes=250" in before.sets()


@pytest.mark.parametrize("scenario", ["clusters", "city"])
def test_every_variant_is_valid_settings(scenario: str) -> None:
    ab = load_script()
    scale = ab.SCALES["ablation"]
    for j in ab.plan([scenario], list(ab.APPROACHES), list(ab.MECHANISMS), range(1)):
        sets = [*scale.sets(), *(f"{k}={v}" for k, v in j.sets.items())]
        s = resolve_settings(preset=j.preset, approach=j.approach, scenario=scenario,
                             episodes=scale.episodes, steps=scale.steps, overrides=tuple(sets))
        assert s.run.preset == j.preset
        for key, value in j.sets.items():
            sec, name = key.split(".")
            got = getattr(getattr(s, sec), name)
            if not (scenario == "city" and sec == "world" and name in ("width", "height")):
                assert repr(got).replace("'", '"').lower() == value.lower() or \
                    float(got) == float(value)
    # The scale decays epsilon over at least 100 episodes.
    assert scale.episodes >= 100


@pytest.mark.slow
def test_ablation_smoke_trains_reports_and_summarises(tmp_path: Path) -> None:
    out = tmp_path / "abl"
    r = subprocess.run(
        [sys.executable, str(SCRIPT), "--scale", "smoke", "--out", str(out), "--scenarios",
         "clusters", "--approaches", "dacemad,mad", "--mechanisms", "goal",
         "--jobs", "2"], capture_output=True, text=True, timeout=900)
    assert r.returncode == 0, r.stdout + r.stderr
    runs = sorted(p.name for p in (out / "runs").iterdir() if p.is_dir())
    # paper, authors, and the mechanism on and off for DACEMAD-DDQN; MAD-DDQN only under
    # the presets (the goal does not change it).
    assert runs == sorted([f"clusters-{v}-dacemad-s0" for v in (
        "paper", "authors", "paper+goal", "authors-goal")]
        + ["clusters-paper-mad-s0", "clusters-authors-mad-s0"])
    md = (out / "ablation.md").read_text()
    assert "| paper+goal | MAD-DDQN |" in md and "= paper |" in md
    assert "| authors-goal | DACEMAD-DDQN |" in md
    assert "DACEMAD-DDQN lead" in md
    assert (out / "report" / "clusters" / "authors" / "report.md").is_file()
    assert json.loads((out / "scale.json").read_text())["trained"] == 6
    # The goal ended the authors' episodes early; switched off, they run every step.
    goal_on = (out / "runs" / "clusters-authors-dacemad-s0" / "episodes.jsonl")
    goal_off = (out / "runs" / "clusters-authors-goal-dacemad-s0" / "episodes.jsonl")
    steps_on = [json.loads(x)["steps"] for x in goal_on.read_text().splitlines()]
    steps_off = [json.loads(x)["steps"] for x in goal_off.read_text().splitlines()]
    assert steps_off == [8, 8] and steps_on[0] < 8


@pytest.mark.slow
def test_ablation_city_smoke_records_traces_replays_them_and_resumes(tmp_path: Path) -> None:
    out = tmp_path / "abl"
    args = [sys.executable, str(SCRIPT), "--scale", "smoke", "--out", str(out), "--scenarios",
            "city", "--approaches", "dacemad", "--mechanisms", "", "--jobs", "2"]
    r = subprocess.run(args, capture_output=True, text=True, timeout=900)
    assert r.returncode == 0, r.stdout + r.stderr
    # One trace per preset (the authors' city is replayed and scaled), recorded by the
    # study (traces.json), and each run replays its own.
    traces = json.loads((out / "traces.json").read_text())
    assert traces["status"] == "complete" and traces["counts"]["done"] == 2, traces
    runs = json.loads((out / "study.json").read_text())
    assert runs["status"] == "complete" and set(runs["runs"]) == {
        "city-paper-dacemad-s0", "city-authors-dacemad-s0"}, runs
    used = set()
    for name in runs["runs"]:
        config = (out / "runs" / name / "config.toml").read_text()
        trace = next(x for x in config.splitlines() if x.startswith("trace = "))
        used.add(Path(json.loads(trace.split("= ", 1)[1])).name)
        assert len((out / "runs" / name / "episodes.jsonl").read_text().splitlines()) == 2
    assert used == set(traces["runs"]) and len(used) == 2
    assert "| authors | DACEMAD-DDQN |" in (out / "ablation.md").read_text()
    # Again: every trace and run kept, nothing recorded or trained twice.
    stamp = (out / "runs" / "city-paper-dacemad-s0" / "episodes.jsonl").stat().st_mtime_ns
    r = subprocess.run(args, capture_output=True, text=True, timeout=900)
    assert r.returncode == 0, r.stdout + r.stderr
    assert "2 runs (2 done before, kept), 0 to run" in r.stdout, r.stdout
    assert json.loads((out / "traces.json").read_text())["counts"]["kept"] == 2
    assert (out / "runs" / "city-paper-dacemad-s0" / "episodes.jsonl").stat().st_mtime_ns \
        == stamp


def zuav(*args: str) -> subprocess.CompletedProcess[str]:
    return subprocess.run([sys.executable, "-m", "zuav", *args], capture_output=True,
                          text=True, timeout=600)


@pytest.mark.slow
@pytest.mark.parametrize("preset", ["paper", "authors"])
def test_a_recorded_city_trace_gives_the_same_run_as_live_sumo(tmp_path: Path,
                                                               preset: str) -> None:
    from zuav import study

    ab = load_script()
    scale = ab.SCALES["smoke"]
    job = ab.Job("city", preset, "dacemad", 0, preset)
    trace = tmp_path / "trace"
    # Recorded as the ablation records it (`zuav trace record`, the run's sim options).
    study.execute(ab.trace_spec(job, scale, True, trace), trace, tmp_path / "t.log")
    assert sorted(p.name for p in trace.iterdir()) == ["0.npz", "1.npz", "trace.json"]
    study.execute(ab.run_spec(job, scale, True), tmp_path / "live", tmp_path / "l.log")
    study.execute(ab.run_spec(job, scale, True, trace), tmp_path / "replay",
                  tmp_path / "r.log")
    for name in ("episodes.jsonl", "trajectory.csv.gz", "steps.csv.gz"):
        live, replay = ((tmp_path / d / name).read_bytes() for d in ("live", "replay"))
        if name.endswith(".gz"):  # the gzip header holds a time stamp
            live, replay = gzip.decompress(live), gzip.decompress(replay)
        assert live and live == replay, name
    if preset == "authors":
        return
    # A trace is refused, in one line and before any run directory exists, for a run
    # whose traffic would differ (another seed here) or that is longer.
    other = ab.zuav_args(ab.Job("city", preset, "dacemad", 1, preset), scale,
                         tmp_path / "other", True)
    r = zuav(*other, "--set", f"scenario.trace={trace}")
    assert r.returncode == 2 and "Traceback" not in r.stderr, r.stderr
    assert r.stderr.strip().splitlines()[-1] == (
        f"zuav: error: scenario.trace {trace} was made for other scenario settings: "
        "run.seed 0 there, 1 in this run")
    assert not (tmp_path / "other").exists()
    longer = ab.zuav_args(job, dataclasses.replace(scale, episodes=3),
                          tmp_path / "longer", True)
    r = zuav(*longer, "--set", f"scenario.trace={trace}")
    assert r.returncode == 2 and "holds 2 episodes, the run has 3" in r.stderr, r.stderr
    # A trace of the script before `zuav trace record` (key.txt, no trace.json) is
    # adopted: it serves the run it was made for, and no other.
    from zuav.errors import InputError
    from zuav.scenarios import trace as tr

    old = tmp_path / "old"
    old.mkdir()
    for ep in (0, 1):
        (old / f"{ep}.npz").write_bytes((trace / f"{ep}.npz").read_bytes())
    (old / "key.txt").write_text(json.loads((trace / "trace.json").read_text())["key"] + "\n")
    with pytest.raises(InputError, match="not a recorded trace"):
        tr.check(old, ab.settings_of(ab.zuav_args(job, scale, tmp_path / "x", True)[1:]))
    assert ab.adopt_old_trace(old, job, scale, True)
    assert not ab.adopt_old_trace(old, job, scale, True)  # once
    tr.check(old, ab.settings_of(ab.zuav_args(job, scale, tmp_path / "x", True)[1:]))
    with pytest.raises(InputError, match="run.seed 0 there, 1 in this run"):
        tr.check(old, ab.settings_of(other[1:]))
    (old / "trace.json").unlink()
    (old / "1.npz").unlink()  # cut short: recorded again, not adopted
    assert not ab.adopt_old_trace(old, job, scale, True)


def test_trace_folders_are_one_per_seed_and_traffic() -> None:
    ab = load_script()
    scale = ab.SCALES["smoke"]
    jobs = ab.plan(["city"], ["dacemad", "mad"], ["goal", "coop_zero"], range(2))
    dirs = ab.trace_dirs(jobs, scale, Path("/nonexistent"), True)
    assert set(dirs) == {j.name for j in jobs if not j.alias}
    # Neither variant changes the traffic, but the presets do (the authors' city is
    # replayed and scaled into 1 km): one trace per seed and preset.
    by_preset = {(j.seed, j.preset): dirs[j.name] for j in jobs if j.name in dirs}
    assert len(set(dirs.values())) == len(set(by_preset.values())) == 4
    for j in jobs:
        if j.name in dirs:
            assert dirs[j.name] == by_preset[(j.seed, j.preset)]
