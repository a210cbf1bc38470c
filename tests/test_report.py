"""`zuav eval` (the saved policies, flown greedily) and `zuav report` (figures, report.md)
on small real runs."""

from __future__ import annotations

import json
import math
import struct
from pathlib import Path

import numpy as np
import pytest
import torch
from click.testing import CliRunner
from conftest import make_settings

from zuav import report, sim
from zuav.agents import make_agent
from zuav.cli import cli
from zuav.config import Settings
from zuav.errors import InputError
from zuav.evaluate import eval_settings, evaluate
from zuav.run import statefile
from zuav.run.policies import load_policies, save_policies
from zuav.run.runlog import RunDir, read_episodes

EPISODES, STEPS = 12, 6
SMALL = [
    "--uavs", "3", "--episodes", str(EPISODES), "--steps", str(STEPS),
    "--scenario", "clusters", "--quiet", "--set", "scenario.users=40",
    "--set", "world.width=1000", "--set", "world.height=1000", "--set", "agent.batch_size=4",
    "--set", "agent.buffer_size=50", "--set", "agent.hidden=[16]",
]
RUNS = {"dacemad-s0": ("dacemad", 0), "dacemad-s1": ("dacemad", 1), "mad-s0": ("mad", 0),
        "hover-s0": ("hover", 0)}
EVAL_EPISODES = 3


def invoke(*args: str):
    return CliRunner().invoke(cli, list(args))


def assert_one_line_error(r) -> None:
    assert r.exit_code == 2, r.output
    lines = r.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("zuav: error: "), r.stderr
    assert "Traceback" not in r.output


def png_size(path: Path) -> tuple[int, int]:
    data = path.read_bytes()
    assert data[:8] == b"\x89PNG\r\n\x1a\n", f"{path.name} is not a PNG"
    assert data[12:16] == b"IHDR"
    return struct.unpack(">II", data[16:24])


def pixels(size: tuple[float, float]) -> tuple[int, int]:
    return (round(size[0] * report.DPI), round(size[1] * report.DPI))


@pytest.fixture(scope="module")
def runs(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Path]:
    root = tmp_path_factory.mktemp("runs")
    out = {}
    for name, (approach, seed) in RUNS.items():
        p = root / name
        r = invoke("sim", "--out", str(p), *SMALL, "--approach", approach, "--seed", str(seed))
        assert r.exit_code == 0, r.output
        out[name] = p
    r = invoke("eval", str(out["mad-s0"]), "--episodes", str(EVAL_EPISODES), "--quiet")
    assert r.exit_code == 0, r.output
    return out


@pytest.fixture(scope="module")
def made(runs: dict[str, Path], tmp_path_factory: pytest.TempPathFactory) -> Path:
    out = tmp_path_factory.mktemp("report")
    r = invoke("report", *(str(p) for p in runs.values()), "--out", str(out))
    assert r.exit_code == 0, r.output
    return out


# -- eval ------------------------------------------------------------------------------
def test_sim_saves_the_policies(runs: dict[str, Path]) -> None:
    p = runs["dacemad-s0"] / "policies"
    manifest = json.loads((p / "manifest.json").read_text())
    meta = json.loads((runs["dacemad-s0"] / "run.json").read_text())
    assert manifest == {"schema": 2, "run": meta["run"], "approach": "dacemad", "uavs": 3,
                        "files": ["uav-0.state", "uav-1.state", "uav-2.state"]}
    header, state = statefile.unpack((p / "uav-1.state").read_bytes(), "f", "policy")
    assert header == {"schema": 2, "run": meta["run"], "uav": 1, "approach": "dacemad"}
    assert set(state) == {"learner", "bests"}
    assert isinstance(state["learner"]["online"]["0.weight"], np.ndarray)  # no torch needed


def test_eval_writes_a_greedy_run_directory(runs: dict[str, Path]) -> None:
    ev = runs["mad-s0"] / "eval"
    s = Settings.load(ev / "config.toml")
    assert (s.run.learn, s.run.episodes, s.run.approach) == (False, EVAL_EPISODES, "mad")
    meta = json.loads((ev / "run.json").read_text())
    assert meta["status"] == "complete"
    assert meta["evaluates"] == json.loads((runs["mad-s0"] / "run.json").read_text())["run"]
    lines = read_episodes(ev)
    assert [x["episode"] for x in lines] == list(range(EVAL_EPISODES))  # numbered from 0
    assert {"steps.csv.gz", "trajectory.csv.gz"} <= {q.name for q in ev.iterdir()}
    # The policies it flies do not explore.
    for a in load_policies(runs["mad-s0"], s):
        a.begin_episode(0)
        assert a.eps == 0.0 and not a.learning


def test_eval_is_deterministic(runs: dict[str, Path], tmp_path: Path) -> None:
    run = runs["dacemad-s1"]
    before = {q.name: q.read_bytes() for q in (run / "policies").iterdir()}
    for name in ("a", "b"):
        r = invoke("eval", str(run), "--episodes", "2", "--out", str(tmp_path / name),
                   "--quiet")
        assert r.exit_code == 0, r.output
    assert (tmp_path / "a" / "episodes.jsonl").read_bytes() == \
        (tmp_path / "b" / "episodes.jsonl").read_bytes()
    # Evaluating leaves the saved policies as they were.
    assert {q.name: q.read_bytes() for q in (run / "policies").iterdir()} == before


def test_loaded_policies_equal_the_saved_ones(tmp_path: Path) -> None:
    s = make_settings(run__episodes=3, run__steps=8)
    agents = [make_agent(s, j) for j in range(s.world.uavs)]
    sim.run(s, agents=agents)
    assert all(a.learner.updates > 0 for a in agents)
    run = RunDir.create(tmp_path / "run", s, "test-run")
    run.close("complete")
    save_policies(tmp_path / "run", agents)
    loaded = load_policies(tmp_path / "run", eval_settings(s, 2))
    states = np.random.default_rng(5).uniform(0, 1, size=(200, 27)).astype(np.float32)
    for a, b in zip(agents, loaded, strict=True):
        assert (a.bests.connected, a.bests.x, a.bests.y, a.bests.neighbourhood) == \
            (b.bests.connected, b.bests.x, b.bests.y, b.bests.neighbourhood)
        # Learning off: the numpy network, with the trained weights to the bit.
        for (w, bias), m in zip(b.learner.online, a.learner.online[0::2], strict=True):
            assert np.array_equal(w, m.weight.detach().numpy())
            assert np.array_equal(bias, m.bias.detach().numpy())
        assert [a.learner.greedy(x) for x in states] == [b.learner.greedy(x) for x in states]
        # The learner's replay travels with it (a greedy state saved again loses nothing).
        assert len(b.learner.get_state()["buffer"]["obs"]) == len(a.learner.buffer)
        # A copy: training the original further does not move the loaded one.
        w = b.learner.online[0][0].copy()
        with torch.no_grad():
            a.learner.online[0].weight.add_(1.0)
        assert np.array_equal(b.learner.online[0][0], w)


def test_plain_round_trip() -> None:
    state = {"a": np.arange(4, dtype=np.int64), "b": [np.float32(1.5), (2, "x")],
             "t": torch.ones(2), "big": 2**100}
    _, back = statefile.unpack(statefile.pack({}, state), "f", "policy")
    assert isinstance(back["a"], np.ndarray) and back["a"].tolist() == [0, 1, 2, 3]
    assert back["b"] == [1.5, (2, "x")] and back["big"] == 2**100
    assert back["t"].tolist() == [1.0, 1.0]  # a tensor comes back as its array


class Evil:
    def __reduce__(self):
        return (print, ("this must never run",))


def test_unsafe_or_broken_policy_files_are_refused(runs: dict[str, Path], tmp_path: Path,
                                                   capsys: pytest.CaptureFixture) -> None:
    import shutil

    run = tmp_path / "copy"
    shutil.copytree(runs["mad-s0"], run, ignore=shutil.ignore_patterns("eval"))
    torch.save({"learner": Evil()}, run / "policies" / "uav-0.state")
    with pytest.raises(InputError, match="not a zuav policy file"):
        evaluate(run, 1)
    assert "never run" not in capsys.readouterr().out
    (run / "policies" / "uav-0.state").write_bytes(b"garbage")
    with pytest.raises(InputError, match="not a zuav policy file"):
        evaluate(run, 1)
    (run / "policies" / "manifest.json").unlink()
    r = invoke("eval", str(run), "--episodes", "1", "--quiet")
    assert_one_line_error(r)
    assert "no trained policies" in r.stderr
    assert not (run / "eval").exists()


def test_eval_of_a_run_stopped_early_says_how_to_finish_it(runs: dict[str, Path],
                                                          tmp_path: Path) -> None:
    # Ctrl-C after 4 episodes: no policies yet (they are saved at a run's end).
    import shutil

    run = tmp_path / "stopped"
    shutil.copytree(runs["mad-s0"], run, ignore=shutil.ignore_patterns("eval", "policies"))
    meta = json.loads((run / "run.json").read_text())
    (run / "run.json").write_text(json.dumps({**meta, "status": "interrupted",
                                              "episodes_done": 4}))
    r = invoke("eval", str(run), "--episodes", "1", "--quiet")
    assert_one_line_error(r)
    assert r.stderr.strip().endswith(f"run: it is interrupted after 4 episodes, and `zuav up "
                                     f"--resume {run}` finishes it")


def test_eval_bad_input(tmp_path: Path, runs: dict[str, Path]) -> None:
    assert_one_line_error(invoke("eval", str(tmp_path), "--episodes", "1"))
    # --out naming a finished evaluation: refused, nothing written over (without --out a
    # second evaluation goes to eval-2: test_sim_cli)
    taken = runs["mad-s0"] / "eval"
    before = (taken / "episodes.jsonl").read_bytes()
    r = invoke("eval", str(runs["mad-s0"]), "--episodes", "1", "--quiet", "--out", str(taken))
    assert_one_line_error(r)
    assert "already exists" in r.stderr
    assert (taken / "episodes.jsonl").read_bytes() == before


# -- report ----------------------------------------------------------------------------
def test_report_writes_every_figure(made: Path) -> None:
    names = {p.name for p in made.iterdir()}
    traj = [f"trajectories-{i:02d}-{a}-clusters-s{s}.png"
            for i, (a, s) in enumerate(RUNS.values())]
    assert names == {"report.md", "cdr_episodes.png", "ee_episodes.png",
                     "energy_episodes.png", "after_training.png", *traj}
    for name in ("cdr_episodes.png", "ee_episodes.png", "energy_episodes.png"):
        assert png_size(made / name) == pixels(report.CURVE_SIZE) == (900, 500)
    assert png_size(made / "after_training.png") == pixels(report.AFTER_SIZE) == (2000, 500)
    for name in traj:  # two episodes shown (the first and the last): two rows
        assert png_size(made / name) == pixels(report.trajectory_size(2)) == (1400, 1200)


def table(md: str, first: str) -> list[dict[str, str]]:
    """The markdown tables whose header starts with `first`, as dicts: row k of each
    merged (report.md splits the after-training figures over three tables)."""
    lines = md.splitlines()
    merged: list[dict[str, str]] = []
    for start in (i for i, x in enumerate(lines) if x.startswith(f"| {first} |")):
        head = [c.strip() for c in lines[start].strip("|").split("|")]
        assert len(head) <= 9, head  # a table that fits a page
        rows = []
        for x in lines[start + 2:]:
            if not x.startswith("|"):
                break
            rows.append(dict(zip(head, (c.strip() for c in x.strip("|").split("|")),
                                 strict=True)))
        merged = rows if not merged else [{**a, **b} for a, b in zip(merged, rows, strict=True)]
    return merged


def pm(cell: str) -> tuple[float, float]:
    mean, std = cell.split("±")
    return float(mean), float(std)


def after(run: Path) -> list[dict]:
    ev = run / "eval" / "episodes.jsonl"
    if ev.exists():
        return read_episodes(run / "eval")
    lines = read_episodes(run)
    return lines[-math.ceil(0.1 * len(lines)):]


def test_report_md_matches_the_episodes(made: Path, runs: dict[str, Path]) -> None:
    md = (made / "report.md").read_text()
    value = {name: {m: float(np.mean([x[m] for x in after(p)]))
                    for m in ("cdr", "ee_bits_per_joule", "energy_j")}
             for name, p in runs.items()}
    groups = {"DACEMAD-DDQN": ["dacemad-s0", "dacemad-s1"], "MAD-DDQN": ["mad-s0"],
              "hover": ["hover-s0"]}
    rows = {r["approach"]: r for r in table(md, "approach")}
    assert list(rows) == list(groups)  # DACEMAD-DDQN first
    ref = {m: np.mean([value[n][m] for n in groups["DACEMAD-DDQN"]]) for m in value["mad-s0"]}
    for approach, names in groups.items():
        row = rows[approach]
        assert row["scenario"] == "clusters" and row["runs"] == str(len(names))
        for col, metric, scale in (("CDR", "cdr", 1), ("EE (bits/J)", "ee_bits_per_joule", 1),
                                   ("energy (kJ)", "energy_j", 1e-3)):
            v = np.array([value[n][metric] for n in names])
            mean, std = pm(row[col])
            assert mean == pytest.approx(v.mean() * scale, rel=1e-3, abs=1e-4)
            assert std == pytest.approx(v.std(ddof=1) * scale if len(v) > 1 else 0.0,
                                        rel=1e-3, abs=1e-4)
        if approach == "DACEMAD-DDQN":
            assert row["CDR vs DACEMAD-DDQN"] == "-"
            assert pm(row["EE / DACEMAD-DDQN mean"])[0] == 1.0
            continue
        for col, metric in (("CDR vs DACEMAD-DDQN", "cdr"),
                            ("EE vs DACEMAD-DDQN", "ee_bits_per_joule"),
                            ("energy vs DACEMAD-DDQN", "energy_j")):
            pct = float(row[col].rstrip("%").strip())
            assert pct == pytest.approx((value[names[0]][metric] - ref[metric])
                                        / ref[metric] * 100, abs=0.06)
        ee_norm = pm(row["EE / DACEMAD-DDQN mean"])[0]
        assert ee_norm == pytest.approx(value[names[0]]["ee_bits_per_joule"]
                                        / ref["ee_bits_per_joule"], abs=6e-4)
    # The paper's claims sit next to the approach they are about.
    assert rows["MAD-DDQN"]["CDR paper"] == "-33.0 %"
    assert rows["MAD-DDQN"]["EE paper"] == "-80.0 %"
    assert rows["hover"]["CDR paper"] == "-"
    assert "greedy evaluation (eval/), 3 episodes" in rows["MAD-DDQN"]["after training"]
    assert "last 10 % of training, 2 episodes" in rows["hover"]["after training"]
    # Both CDRs, relative and absolute: the last step's, and differences in points.
    v = {n: float(np.mean([x["cdr_last"] for x in after(p)])) for n, p in runs.items()}
    ref_last = np.mean([v[n] for n in groups["DACEMAD-DDQN"]])
    assert pm(rows["MAD-DDQN"]["CDR last step"])[0] == pytest.approx(v["mad-s0"], abs=1e-4)
    assert float(rows["MAD-DDQN"]["CDR last diff (points)"]) == pytest.approx(
        (v["mad-s0"] - ref_last) * 100, abs=0.06)
    assert float(rows["MAD-DDQN"]["CDR diff (points)"]) == pytest.approx(
        (value["mad-s0"]["cdr"] - ref["cdr"]) * 100, abs=0.06)
    assert rows["DACEMAD-DDQN"]["CDR diff (points)"] == "-"
    per_run = table(md, "run")
    assert [r["run"] for r in per_run] == [str(p) for p in runs.values()]
    for r, name in zip(per_run, runs, strict=True):
        assert float(r["CDR"]) == pytest.approx(value[name]["cdr"], abs=1e-4)
        assert r["episodes"] == str(EPISODES)


def test_a_sound_set_of_runs_has_no_caveats(made: Path) -> None:
    # RUNS: one world, one run per approach and seed.
    assert "Caveats" not in (made / "report.md").read_text()


def test_runs_of_other_worlds_or_a_seed_twice_are_said(runs: dict[str, Path],
                                                       tmp_path: Path) -> None:
    # A 2-UAV run beside the 3-UAV ones, and a copy of a run (its seed twice): the report
    # is still made, and says both, on stderr and at the top of report.md.
    import shutil

    other = tmp_path / "two"
    r = invoke("sim", "--out", str(other), *SMALL, "--uavs", "2", "--seed", "5")
    assert r.exit_code == 0, r.output
    copy = tmp_path / "copy"
    shutil.copytree(runs["mad-s0"], copy)
    shutil.rmtree(copy / "eval")
    r = invoke("report", *(str(p) for p in runs.values()), str(other), str(copy),
               "--out", str(tmp_path / "rep"))
    assert r.exit_code == 0, r.output
    notes = [x for x in r.stderr.splitlines() if x.startswith("note: ")]
    assert len(notes) == 2, r.stderr
    assert notes[0].startswith("note: clusters: the runs differ in world.uavs (")
    assert notes[0].endswith("their numbers are not of one world")
    assert notes[1].startswith("note: MAD-DDQN / clusters: seed 0 run more than once"), notes
    md = (tmp_path / "rep" / "report.md").read_text()
    assert all(f"- {n[len('note: '):]}" in md for n in notes)


def test_a_learning_run_cut_short_is_said(runs: dict[str, Path], tmp_path: Path) -> None:
    # A run stopped after 4 of its episodes (Ctrl-C, a failure, or still going): its
    # "after training" is then the last of those 4, which the table does not show.
    import shutil

    cut = tmp_path / "cut"
    shutil.copytree(runs["mad-s0"], cut)
    shutil.rmtree(cut / "eval")
    lines = (cut / "episodes.jsonl").read_text().splitlines(keepends=True)
    (cut / "episodes.jsonl").write_text("".join(lines[:4]))
    meta = json.loads((cut / "run.json").read_text())
    (cut / "run.json").write_text(json.dumps({**meta, "status": "interrupted"}))
    r = invoke("report", str(runs["dacemad-s0"]), str(cut), "--out", str(tmp_path / "rep"))
    assert r.exit_code == 0, r.output
    notes = [x for x in r.stderr.splitlines() if x.startswith("note: ")]
    assert notes == [f"note: MAD-DDQN / clusters / seed 0 (interrupted): 4 of its {len(lines)} "
                     "episodes finished: its after-training numbers are of episode 4, not of "
                     "the end of its training"], r.stderr
    assert f"- {notes[0][len('note: '):]}" in (tmp_path / "rep" / "report.md").read_text()


def test_a_folder_of_runs_is_reported_as_its_runs(runs: dict[str, Path],
                                                  tmp_path: Path) -> None:
    # `zuav report runs/` or a study's directory: every run directory below it (a
    # study's are two levels down, ROOT/runs/<name>), not an eval/ inside one; one with
    # no finished episode yet (a study under way) is left out, and said.
    import shutil

    study = tmp_path / "study"
    for name, p in runs.items():
        shutil.copytree(p, study / "runs" / name)
    RunDir.create(study / "runs" / "zz-started", make_settings(), "started").close("running")
    (study / "runs" / "zz-started.log").write_text("")
    named = sorted(str(study / "runs" / n) for n in runs)
    a = invoke("report", *named, "--out", str(tmp_path / "named"))
    b = invoke("report", str(study), "--out", str(tmp_path / "folder"))
    assert a.exit_code == 0 and b.exit_code == 0, (a.output, b.output)
    assert b.stdout.split(": ", 1)[1] == a.stdout.split(": ", 1)[1]
    assert f"report.md for {len(runs)} run(s) in " in b.stdout, b.stdout
    said = f"{study}: 1 of its {len(runs) + 1} runs has no finished episode yet and is left " \
           "out (zz-started)"
    assert f"note: {said}" in b.stderr.splitlines(), b.stderr
    folder = (tmp_path / "folder" / "report.md").read_text()
    assert f"**Caveats.**\n\n- {said}\n\n" in folder
    assert folder.replace(f"**Caveats.**\n\n- {said}\n\n", "") == \
        (tmp_path / "named" / "report.md").read_text().replace("named", "folder")
    # Any other command says which run directories a folder holds.
    r = invoke("inspect", str(study / "runs"))
    assert_one_line_error(r)
    assert f"it holds {len(runs) + 1} run directories ({study / 'runs' / sorted(runs)[0]}, " \
        in r.stderr and r.stderr.rstrip().endswith(", ...): name one of them"), r.stderr


def test_a_report_made_again_in_its_folder_leaves_no_figure_of_the_old(
        runs: dict[str, Path], tmp_path: Path) -> None:
    # The report of four runs, then of one, into the same folder: before, the other
    # three runs' trajectory figures stayed beside the new report.md.
    out = tmp_path / "rep"
    out.mkdir()
    (out / "notes.txt").write_text("mine")
    r = invoke("report", *(str(p) for p in runs.values()), "--out", str(out))
    assert r.exit_code == 0, r.output
    assert len(list(out.glob("trajectories-*.png"))) == len(runs)
    r = invoke("report", str(runs["mad-s0"]), "--out", str(out))
    assert r.exit_code == 0, r.output
    assert sorted(p.name for p in out.glob("trajectories-*.png")) == [
        "trajectories-00-mad-clusters-s0.png"]
    assert (out / "notes.txt").read_text() == "mine"  # not the report's: left


def test_report_episodes_shown(runs: dict[str, Path], tmp_path: Path) -> None:
    out = tmp_path / "rep"
    r = invoke("report", str(runs["mad-s0"]), "--out", str(out), "--episodes-shown", "1,5,12")
    assert r.exit_code == 0, r.output
    assert png_size(out / "trajectories-00-mad-clusters-s0.png") == \
        pixels(report.trajectory_size(3))
    md = (out / "report.md").read_text()
    assert "EE / DACEMAD-DDQN mean" in md and "| n/a |" in md  # nothing to normalise to


def test_report_after_a_range_of_training_episodes(runs: dict[str, Path],
                                                   tmp_path: Path) -> None:
    out = tmp_path / "rep"
    r = invoke("report", str(runs["mad-s0"]), str(runs["dacemad-s0"]), "--out", str(out),
               "--after", "5-8")
    assert r.exit_code == 0, r.output
    md = (out / "report.md").read_text()
    rows = {x["approach"]: x for x in table(md, "approach")}
    # The training episodes 5-8, not eval/ (which mad-s0 has).
    assert rows["MAD-DDQN"]["after training"] == "training episodes 5-8, 4 episodes"
    lines = read_episodes(runs["mad-s0"])[4:8]
    assert pm(rows["MAD-DDQN"]["CDR"])[0] == pytest.approx(
        np.mean([x["cdr"] for x in lines]), abs=1e-4)
    assert report.parse_after("eval") == "eval" and report.parse_after("201-250") == (201, 250)


@pytest.mark.parametrize("args, message", [
    (["{none}"], "is not a run directory"),
    (["{tmp}"], "holds 1 run directory, none with a finished episode yet"),
    (["{run}", "--after", "eval"], "has no eval/ run"),
    (["{run}", "--after", "20-30"], "no episodes in that range"),
    (["{run}", "--after", "8-2"], "expected auto, eval or episodes A-B"),
    (["{run}", "--episodes-shown", "13"], "has 12 episodes"),
    (["{run}", "--episodes-shown", "0"], "counted from 1"),
    (["{run}", "--episodes-shown", "a,b"], "expected episode numbers"),
    (["{empty}"], "no finished episodes"),
])
def test_report_bad_input(args: list[str], message: str, runs: dict[str, Path],
                          tmp_path: Path) -> None:
    empty, none = tmp_path / "empty", tmp_path / "o" / "none"
    RunDir.create(empty, make_settings(), "empty-run").close("complete")
    none.mkdir(parents=True)
    args = [a.format(tmp=tmp_path, run=runs["hover-s0"], empty=empty, none=none) for a in args]
    r = invoke("report", *args, "--out", str(tmp_path / "out"))
    assert_one_line_error(r)
    assert message in r.stderr


def test_users_from_a_recording(tmp_path: Path) -> None:
    from zuav.mesh.messages import Episode, WorldState
    from zuav.run.recording import Recorder

    rec = Recorder(tmp_path / "recording.mcap", "r", "", [WorldState, Episode])
    t = 1_000_000_000_000
    for ep in range(3):
        for tick in range(5):
            t += 10_000_000
            xy = np.array([[ep * 100.0 + tick, 7.0]])
            rec.write("world", WorldState(
                run="r", episode=ep, tick=tick, uav_xy=np.zeros((1, 2)),
                connected=np.zeros(1, dtype=np.int64), energy=np.zeros(1),
                bits=np.zeros(1), battery=np.ones(1), users=1, connected_total=0,
                user_ids=np.array([0]), user_xy=xy), log_time_ns=t)
        t += 10_000_000
        rec.write("episode", Episode(run="r", episode=ep, metrics={"cdr": 0.0}), log_time_ns=t)
    rec.close()
    xy = report.users_from_recording(tmp_path, 1, steps=4, snapshots=3)  # ticks 0, 2, 4
    assert xy.tolist() == [[100.0, 7.0], [102.0, 7.0], [104.0, 7.0]]
    assert report.users_from_recording(tmp_path, 2, steps=4, snapshots=1).tolist() == \
        [[200.0, 7.0]]
    assert report.users_from_recording(tmp_path / "nowhere", 1, steps=4) is None


def test_figure_titles_say_what_is_drawn() -> None:
    # A short run has no moving average ("over 1" said nothing); dots and error bars are
    # there only when some approach has more than one run.
    assert report.curve_title("CDR", 3) == "CDR against the episode (each episode)"
    assert "moving average over 3 episodes" in report.curve_title("CDR", 12)

    class G:
        def __init__(self, n: int) -> None:
            self.runs = [None] * n

    assert "(one run each)" in report.after_title([G(1), G(1)], ["x"])
    assert "dots: runs" in report.after_title([G(2), G(1)], ["x"])
