"""`zuav sim` and `zuav config`: the run directory, reproducibility, and user errors."""

from __future__ import annotations

import csv
import gzip
import io
import json
import subprocess
import sys
import tomllib
from pathlib import Path

import pytest
from click.testing import CliRunner
from conftest import P_REF

from zuav.cli import cli
from zuav.config import Settings

UAVS, EPISODES, STEPS, USERS = 2, 2, 6, 30
SMALL = [
    "--uavs", str(UAVS), "--episodes", str(EPISODES), "--steps", str(STEPS), "--seed", "3",
    "--scenario", "clusters",
    "--quiet",
    "--set", f"scenario.users={USERS}",
    "--set", "world.width=800", "--set", "world.height=800",
    "--set", "agent.batch_size=4", "--set", "agent.buffer_size=50",
    "--set", "agent.hidden=[16]", "--set", "agent.target_update=5",
]
EPISODE_FIELDS = {"episode", "cdr", "bits", "energy_j", "ee_bits_per_joule", "users_mean"}


def invoke(*args: str):
    return CliRunner().invoke(cli, list(args))


def read_gz_csv(path: Path) -> list[dict[str, str]]:
    with gzip.open(path, "rt", encoding="utf-8", newline="") as f:
        return list(csv.DictReader(f))


@pytest.fixture(scope="module")
def run_dir(tmp_path_factory: pytest.TempPathFactory) -> Path:
    out = tmp_path_factory.mktemp("sim") / "run"
    r = invoke("sim", "--out", str(out), *SMALL)
    assert r.exit_code == 0, r.output
    assert str(out) in r.stdout
    return out


def test_run_directory_files(run_dir: Path) -> None:
    assert {p.name for p in run_dir.iterdir()} >= {
        "config.toml", "run.json", "episodes.jsonl", "steps.csv.gz", "trajectory.csv.gz"}
    meta = json.loads((run_dir / "run.json").read_text())
    assert meta["status"] == "complete"
    assert meta["episodes_done"] == EPISODES


def test_config_toml_is_the_resolved_settings(run_dir: Path) -> None:
    s = Settings.load(run_dir / "config.toml")
    s.validate()
    assert (s.world.uavs, s.run.episodes, s.run.steps, s.run.seed) == (UAVS, EPISODES, STEPS, 3)
    assert (s.scenario.users, s.world.width, s.agent.batch_size) == (USERS, 800.0, 4)
    assert s.agent.hidden == [16]
    assert len(s.world.takeoff) == UAVS  # take-off positions written out


def test_episodes_jsonl(run_dir: Path) -> None:
    lines = [json.loads(x) for x in (run_dir / "episodes.jsonl").read_text().splitlines()]
    assert [x["episode"] for x in lines] == list(range(EPISODES))
    for x in lines:
        assert EPISODE_FIELDS <= set(x)
        assert 0.0 <= x["cdr"] <= 1.0
        assert x["users_mean"] == USERS  # static users: all present at every step
        assert x["steps"] == STEPS
        assert x["energy_j"] > 0 and x["bits"] >= 0
        assert x["ee_bits_per_joule"] == pytest.approx(x["bits"] / x["energy_j"], rel=1e-12)
        # Every UAV spends between about P(10) = 125.78 W (the cheapest speed a step can fly)
        # and P(20) = 176.35 W in each 1 s step.
        assert 125.0 * UAVS * STEPS < x["energy_j"] <= (P_REF[20] + 0.01) * UAVS * STEPS


def test_steps_csv(run_dir: Path) -> None:
    rows = read_gz_csv(run_dir / "steps.csv.gz")
    assert list(rows[0]) == ["episode", "tick", "users", "connected", "cdr", "bits", "energy_j"]
    assert len(rows) == EPISODES * STEPS  # the reset tick is not a step
    lines = [json.loads(x) for x in (run_dir / "episodes.jsonl").read_text().splitlines()]
    for ep in range(EPISODES):
        mine = [r for r in rows if int(r["episode"]) == ep]
        assert [int(r["tick"]) for r in mine] == list(range(1, STEPS + 1))
        for r in mine:
            assert int(r["users"]) == USERS
            assert float(r["cdr"]) == pytest.approx(int(r["connected"]) / USERS)
        assert sum(float(r["bits"]) for r in mine) == pytest.approx(lines[ep]["bits"])
        assert sum(float(r["energy_j"]) for r in mine) == pytest.approx(lines[ep]["energy_j"])
        assert sum(float(r["cdr"]) for r in mine) / STEPS == pytest.approx(lines[ep]["cdr"])


def test_trajectory_csv(run_dir: Path) -> None:
    rows = read_gz_csv(run_dir / "trajectory.csv.gz")
    assert list(rows[0]) == ["episode", "tick", "uav", "x", "y", "connected", "energy_j",
                             "bits", "battery_j"]
    assert len(rows) == EPISODES * (STEPS + 1) * UAVS  # ticks 0..STEPS, every UAV
    steps = read_gz_csv(run_dir / "steps.csv.gz")
    takeoff = Settings.load(run_dir / "config.toml").world.takeoff
    for ep in range(EPISODES):
        for j in range(UAVS):
            mine = [r for r in rows if int(r["episode"]) == ep and int(r["uav"]) == j]
            assert [int(r["tick"]) for r in mine] == list(range(STEPS + 1))
            xy = [(float(r["x"]), float(r["y"])) for r in mine]
            assert xy[0] == pytest.approx(tuple(takeoff[j]))  # every episode starts there
            assert float(mine[0]["energy_j"]) == pytest.approx(P_REF[0], abs=0.01)
            for (x0, y0), (x1, y1) in zip(xy, xy[1:], strict=False):
                # one of the five actions: 20 m along one axis or nothing (clipped at 800)
                assert x0 == x1 or y0 == y1
                assert abs(x1 - x0) + abs(y1 - y0) <= 20.0 + 1e-9
                assert 0 <= x1 <= 800 and 0 <= y1 <= 800
        # The per-UAV rows add up to the step rows.
        for r in (r for r in steps if int(r["episode"]) == ep):
            t = int(r["tick"])
            tr = [x for x in rows if int(x["episode"]) == ep and int(x["tick"]) == t]
            assert sum(int(x["connected"]) for x in tr) == int(r["connected"])
            assert sum(float(x["energy_j"]) for x in tr) == pytest.approx(float(r["energy_j"]))


def test_same_seed_same_episodes(run_dir: Path, tmp_path: Path) -> None:
    r = invoke("sim", "--out", str(tmp_path / "again"), *SMALL)
    assert r.exit_code == 0, r.output
    assert (tmp_path / "again" / "episodes.jsonl").read_bytes() == \
        (run_dir / "episodes.jsonl").read_bytes()
    for name in ("steps.csv.gz", "trajectory.csv.gz"):
        with gzip.open(tmp_path / "again" / name) as a, gzip.open(run_dir / name) as b:
            assert a.read() == b.read()


def test_other_seed_other_episodes(run_dir: Path, tmp_path: Path) -> None:
    r = invoke("sim", "--out", str(tmp_path / "other"), *SMALL, "--seed", "4")
    assert r.exit_code == 0, r.output
    assert (tmp_path / "other" / "episodes.jsonl").read_bytes() != \
        (run_dir / "episodes.jsonl").read_bytes()


def test_rerun_from_config_toml(run_dir: Path, tmp_path: Path) -> None:
    r = invoke("sim", "--config", str(run_dir / "config.toml"), "--out",
               str(tmp_path / "rerun"), "--quiet")
    assert r.exit_code == 0, r.output
    assert (tmp_path / "rerun" / "episodes.jsonl").read_bytes() == \
        (run_dir / "episodes.jsonl").read_bytes()
    assert Settings.load(tmp_path / "rerun" / "config.toml") == \
        Settings.load(run_dir / "config.toml")


def test_empty_existing_out_is_used(tmp_path: Path) -> None:
    out = tmp_path / "empty"
    out.mkdir()
    r = invoke("sim", "--out", str(out), *SMALL, "--episodes", "1", "--steps", "2")
    assert r.exit_code == 0, r.output
    assert len((out / "episodes.jsonl").read_text().splitlines()) == 1


def test_hover_and_random_approaches_run(tmp_path: Path) -> None:
    for approach in ("hover", "random"):
        out = tmp_path / approach
        r = invoke("sim", "--out", str(out), *SMALL, "--approach", approach)
        assert r.exit_code == 0, r.output
        lines = [json.loads(x) for x in (out / "episodes.jsonl").read_text().splitlines()]
        if approach == "hover":
            # Hovering every step: P(0) = 168.48 J per UAV per step, nothing flown.
            for x in lines:
                assert x["energy_j"] == pytest.approx(P_REF[0] * UAVS * STEPS, abs=0.1)
                assert x["distance_m"] == 0.0


BAD_CASES = {
    "unknown scenario option": ["--scenario", "nope"],
    "unknown scenario setting": ["--set", "scenario.name=nope"],
    "unknown approach": ["--approach", "maddpg-x"],
    "negative count option": ["--uavs", "-1"],
    "zero episodes": ["--episodes", "0"],
    "negative count setting": ["--set", "world.uavs=-2"],
    "negative users": ["--set", "scenario.users=-5"],
    "negative seed": ["--seed", "-1"],
    "missing csv": ["--users", "{in}/missing.csv"],
    "malformed csv": ["--users", "{in}/bad.csv"],
    "csv out of area": ["--users", "{in}/outside.csv"],
    "empty csv": ["--users", "{in}/empty.csv"],
    "malformed toml": ["--config", "{in}/bad.toml"],
    "missing toml": ["--config", "{in}/missing.toml"],
    "unknown key": ["--config", "{in}/unknown.toml"],
    "unknown key set": ["--set", "world.uav=3"],
    "wrong type": ["--config", "{in}/wrongtype.toml"],
    "wrong type set": ["--set", "run.steps=abc"],
    "uav outside the area": ["--uavs", "1", "--set", "world.takeoff=[[5000, 10]]"],
    "bad set syntax": ["--set", "nodot=3"],
}


@pytest.fixture
def inputs(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> Path:
    d = tmp_path / "in"
    d.mkdir()
    (d / "bad.csv").write_text("x,y\n1,2\n3;4\n")
    (d / "outside.csv").write_text("1,2\n9000,4\n")
    (d / "empty.csv").write_text("")
    (d / "bad.toml").write_text("[run\nsteps = 3\n")
    (d / "unknown.toml").write_text("[run]\nstepz = 3\n")
    (d / "wrongtype.toml").write_text("[world]\nuavs = \"three\"\n")
    cwd = tmp_path / "cwd"
    cwd.mkdir()
    monkeypatch.chdir(cwd)  # a default run directory would appear here, under runs/
    return d


def assert_one_line_error(code: int, stderr: str) -> None:
    assert code == 2, stderr
    assert "Traceback" not in stderr
    lines = stderr.strip().splitlines()
    assert len(lines) == 1, stderr
    assert lines[0].startswith("zuav: error: ")


@pytest.mark.parametrize("case", sorted(BAD_CASES))
def test_bad_input(case: str, inputs: Path, tmp_path: Path) -> None:
    args = [a.replace("{in}", str(inputs)) for a in BAD_CASES[case]]
    out = tmp_path / "out"
    r = CliRunner().invoke(cli, ["sim", "--out", str(out), *SMALL, *args])
    assert r.exception is None or isinstance(r.exception, SystemExit), r.exception
    assert_one_line_error(r.exit_code, r.stderr)
    assert r.stdout == ""
    assert not out.exists()
    # Without --out, nothing appears in the working directory either.
    r = CliRunner().invoke(cli, ["sim", *SMALL, *args])
    assert_one_line_error(r.exit_code, r.stderr)
    assert list(Path.cwd().iterdir()) == []


def test_bad_input_messages_name_the_problem(inputs: Path, tmp_path: Path) -> None:
    def err(*args: str) -> str:
        r = CliRunner().invoke(cli, ["sim", "--out", str(tmp_path / "o"), *SMALL, *args])
        return r.stderr

    assert "line 3" in err("--users", str(inputs / "bad.csv"))
    assert "missing.csv" in err("--users", str(inputs / "missing.csv"))
    assert "run.stepz" in err("--config", str(inputs / "unknown.toml"))
    assert "world.uavs" in err("--config", str(inputs / "wrongtype.toml"))
    assert "bad.toml" in err("--config", str(inputs / "bad.toml"))
    assert "world.takeoff" in err("--uavs", "1", "--set", "world.takeoff=[[5000, 10]]")
    assert "--scenario" in err("--scenario", "nope")


def test_out_exists_and_is_not_empty(tmp_path: Path) -> None:
    out = tmp_path / "busy"
    out.mkdir()
    (out / "keep.txt").write_text("precious")
    r = invoke("sim", "--out", str(out), *SMALL)
    assert_one_line_error(r.exit_code, r.stderr)
    assert "busy" in r.stderr
    assert [p.name for p in out.iterdir()] == ["keep.txt"]
    assert (out / "keep.txt").read_text() == "precious"
    # An existing file as --out is refused too.
    f = tmp_path / "afile"
    f.write_text("x")
    r = invoke("sim", "--out", str(f), *SMALL)
    assert r.exit_code == 2
    assert f.read_text() == "x"


def test_two_runs_started_at_once_on_one_folder(monkeypatch, tmp_path: Path) -> None:
    # Both found the folder empty; before, both wrote config.toml and run.json into it
    # and ran, each over the other's files. The other run's claim is made here just
    # after this one's look, as it is when two start at once.
    from zuav.run import runlog

    out = tmp_path / "both"
    other = json.dumps({"run": "the-other-one", "status": "starting"}) + "\n"
    mkdir = Path.mkdir

    def mkdir_then_the_other_claims(self: Path, *a, **kw) -> None:
        mkdir(self, *a, **kw)
        if self == out:
            (out / "run.json").write_text(other)
    monkeypatch.setattr(Path, "mkdir", mkdir_then_the_other_claims)
    r = invoke("sim", "--out", str(out), *SMALL)
    assert_one_line_error(r.exit_code, r.stderr)
    assert r.stderr.strip() == (f"zuav: error: run directory {out} was taken by another run "
                                "as this one started")
    assert sorted(p.name for p in out.iterdir()) == ["run.json"]
    assert (out / "run.json").read_text() == other
    monkeypatch.undo()
    # Alone, the claim is the run's own run.json, whole, and no temporary file is left.
    p = runlog.prepare(tmp_path / "alone", Settings().resolved(), "r1")
    assert sorted(x.name for x in p.iterdir()) == ["config.toml", "run.json"]
    assert json.loads((p / "run.json").read_text())["run"] == "r1"


def test_a_new_file_never_replaces_one(tmp_path: Path) -> None:
    from zuav.run.files import write_new

    f = tmp_path / "x.json"
    write_new(f, "first")
    with pytest.raises(FileExistsError):
        write_new(f, "second")
    assert f.read_text() == "first"
    assert [p.name for p in tmp_path.iterdir()] == ["x.json"]


def test_config_command_prints_the_defaults() -> None:
    r = invoke("config")
    assert r.exit_code == 0, r.output
    data = tomllib.loads(r.stdout)
    assert Settings.from_dict(data) == Settings().resolved()
    assert data["radio"]["tx_power_dbm"] == 20.0
    assert data["world"]["uavs"] == 10 and len(data["world"]["takeoff"]) == 10
    assert data["agent"]["batch_size"] == 1024
    assert "#" in r.stdout
    plain = invoke("config", "--no-comments")
    assert plain.exit_code == 0
    assert not any(line.lstrip().startswith("#") for line in plain.stdout.splitlines())
    assert tomllib.loads(plain.stdout) == data


def test_config_command_resolves_options() -> None:
    r = invoke("config", "--uavs", "3", "--episodes", "4", "--set", "agent.lr=0.001",
               "--approach", "hover", "--greedy")
    assert r.exit_code == 0, r.output
    s = Settings.from_dict(tomllib.loads(r.stdout))
    assert (s.world.uavs, s.run.episodes, s.agent.lr) == (3, 4, 0.001)
    assert (s.run.approach, s.run.learn) == ("hover", False)
    assert len(s.world.takeoff) == 3
    bad = invoke("config", "--set", "agent.lr=-1")
    assert_one_line_error(bad.exit_code, bad.stderr)


def test_every_command_has_help() -> None:
    top = invoke("--help")
    assert top.exit_code == 0
    assert cli.commands, "no commands"
    for name, cmd in cli.commands.items():
        # A hidden command (the zygote, which only the supervisor starts) is not listed.
        assert (f"  {name} " in top.stdout) != cmd.hidden, name
        assert (cmd.help or "").strip(), f"{name} has no help text"
        r = invoke(name, "--help")
        assert r.exit_code == 0, (name, r.output)
        assert f"Usage: cli {name}" in r.stdout or f"Usage: zuav {name}" in r.stdout
        assert cmd.help.split()[0] in r.stdout
        assert "-h, --help" in r.stdout


# -- the real thing: a separate process ---------------------------------------------------
def zuav_command() -> list[str]:
    script = Path(sys.executable).parent / "zuav"
    return [str(script)] if script.exists() else [sys.executable, "-m", "zuav.cli"]


def test_subprocess_run_matches_in_process(run_dir: Path, tmp_path: Path) -> None:
    out = tmp_path / "proc"
    p = subprocess.run([*zuav_command(), "sim", "--out", str(out), *SMALL],
                       capture_output=True, text=True, timeout=120, check=False)
    assert p.returncode == 0, p.stderr
    assert "Traceback" not in p.stderr
    assert (out / "episodes.jsonl").read_bytes() == (run_dir / "episodes.jsonl").read_bytes()
    assert json.loads((out / "run.json").read_text())["status"] == "complete"


@pytest.mark.parametrize("args", [
    ["--scenario", "nope"],
    ["--config", "{tmp}/bad.toml"],
    ["--set", "world.uavs=-1"],
])
def test_subprocess_bad_input(args: list[str], tmp_path: Path) -> None:
    (tmp_path / "bad.toml").write_text("[world]\nuavs = = 3\n")
    out = tmp_path / "out"
    args = [a.replace("{tmp}", str(tmp_path)) for a in args]
    p = subprocess.run([sys.executable, "-m", "zuav.cli", "sim", "--out", str(out), *args],
                       capture_output=True, text=True, timeout=120, check=False,
                       cwd=tmp_path)
    assert_one_line_error(p.returncode, p.stderr)
    assert p.stdout == ""
    assert not out.exists() and not (tmp_path / "runs").exists()


def test_gzip_files_are_complete_streams(run_dir: Path) -> None:
    # Readable as a whole with the standard gzip reader (not only flushed members).
    for name in ("steps.csv.gz", "trajectory.csv.gz"):
        data = gzip.decompress((run_dir / name).read_bytes()).decode()
        assert list(csv.reader(io.StringIO(data)))[-1][0] == str(EPISODES - 1)


def test_a_run_whose_learning_can_never_start_says_so_with_the_setting(tmp_path: Path) -> None:
    args = ["sim", "--uavs", "2", "--episodes", "2", "--steps", "10", "--scenario", "clusters",
            "--set", "scenario.users=40"]
    r = CliRunner().invoke(cli, [*args, "--out", str(tmp_path / "a")])
    assert r.exit_code == 0, r.output
    said = [x for x in r.stderr.splitlines() if x.startswith("learning never starts")]
    assert len(said) == 1 and "at most 20 transitions" in said[0]
    assert "agent.batch_size = 1024" in said[0] and "--set agent.batch_size=10" in said[0]
    r = CliRunner().invoke(cli, [*args, "--set", "agent.batch_size=16",
                                 "--out", str(tmp_path / "b")])
    assert r.exit_code == 0 and "learning never starts" not in r.stderr
    r = CliRunner().invoke(cli, [*args, "--greedy", "--out", str(tmp_path / "c")])
    assert "learning never starts" not in r.stderr  # nothing to learn


def test_a_second_eval_goes_to_a_free_directory_and_leaves_the_first(tmp_path: Path) -> None:
    run = tmp_path / "run"
    r = CliRunner().invoke(cli, ["sim", "--uavs", "2", "--episodes", "1", "--steps", "5",
                                 "--scenario", "clusters", "--set", "scenario.users=40",
                                 "--quiet", "--out", str(run)])
    assert r.exit_code == 0, r.output
    r = CliRunner().invoke(cli, ["eval", str(run), "--episodes", "1", "--quiet"])
    assert r.exit_code == 0, r.output
    first = (run / "eval" / "episodes.jsonl").read_bytes()
    r = CliRunner().invoke(cli, ["eval", str(run), "--episodes", "2"])
    assert r.exit_code == 0, r.output
    assert f"writing {run / 'eval-2'}" in r.stderr and "--out DIR" in r.stderr
    assert (run / "eval" / "episodes.jsonl").read_bytes() == first  # untouched
    assert len((run / "eval-2" / "episodes.jsonl").read_text().splitlines()) == 2


def _endless_sim(out: Path, err: Path):
    """A greedy `zuav sim` that only a signal ends, its stderr in `err`."""
    from meshrun import start_logged

    return start_logged([sys.executable, "-m", "zuav", "sim", "--uavs", "2", "--episodes",
                         "100000", "--steps", "5", "--scenario", "clusters", "--set",
                         "scenario.users=40", "--greedy", "--out", str(out)], err)


def _episodes_done(out: Path) -> int:
    """run.json's count, written after each episode line (0 before it is readable)."""
    try:
        return int(json.loads((out / "run.json").read_text()).get("episodes_done", 0))
    except (OSError, ValueError):
        return 0


def test_sigterm_stops_zuav_sim_as_ctrl_c_does(tmp_path: Path) -> None:
    """A timeout, a job scheduler or `docker stop` sends SIGTERM: run.json says
    interrupted (not running), the finished episodes stay, the last line says so."""
    import signal

    from meshrun import end_group, wait_for

    out, err = tmp_path / "run", tmp_path / "err"
    proc = _endless_sim(out, err)
    try:
        wait_for(lambda: proc.poll() is not None or _episodes_done(out) >= 1, 120,
                 "the first episode in run.json")
        proc.send_signal(signal.SIGTERM)
        rc = proc.wait(timeout=60)
    finally:
        end_group(proc)
    said = err.read_text()
    assert rc == 130, said[-2000:]
    meta = json.loads((out / "run.json").read_text())
    assert meta["status"] == "interrupted" and meta["episodes_done"] >= 1
    assert "interrupted after" in said and "Traceback" not in said


def test_inspect_prints_a_failed_runs_error(tmp_path: Path) -> None:
    from zuav.run.runlog import set_status

    run = tmp_path / "run"
    r = CliRunner().invoke(cli, ["sim", "--uavs", "2", "--episodes", "1", "--steps", "3",
                                 "--scenario", "clusters", "--set", "scenario.users=40",
                                 "--quiet", "--out", str(run)])
    assert r.exit_code == 0, r.output
    r = CliRunner().invoke(cli, ["inspect", str(run)])
    assert r.exit_code == 0 and "error:" not in r.output
    # One process: no restarts, agent deaths or messages to tell of.
    assert r.output.splitlines()[0].endswith(", 2 UAVs, in one process"), r.output
    for mesh_only in ("restarts:", "agent deaths:", "bad messages"):
        assert mesh_only not in r.output, r.output
    set_status(run, "failed", "the env stopped the run: agents missing")
    r = CliRunner().invoke(cli, ["inspect", str(run)])
    assert r.exit_code == 0, r.output
    lines = r.output.splitlines()
    assert lines[0].startswith("run ") and ": failed" in lines[0]
    assert lines[1] == "error: the env stopped the run: agents missing"


def test_sigusr1_prints_where_every_thread_is_and_the_run_goes_on(tmp_path: Path) -> None:
    """`kill -USR1` on a zuav process that seems stuck: every thread's stack on its
    stderr, and the run goes on (here: to its end on SIGTERM, interrupted)."""
    import signal

    from meshrun import end_group, wait_for

    out, err = tmp_path / "run", tmp_path / "err"
    proc = _endless_sim(out, err)
    try:
        wait_for(lambda: proc.poll() is not None or _episodes_done(out) >= 1, 120,
                 "the first episode in run.json")
        proc.send_signal(signal.SIGUSR1)
        wait_for(lambda: "most recent call first" in err.read_text(), 60, "the stacks")
        done = _episodes_done(out)
        wait_for(lambda: proc.poll() is not None or _episodes_done(out) > done, 120,
                 "an episode after the dump")
        assert proc.poll() is None
        proc.send_signal(signal.SIGTERM)
        rc = proc.wait(timeout=60)
    finally:
        end_group(proc)
    said = err.read_text()
    assert rc == 130 and 'File "' in said and "zuav" in said, said[-2000:]


def test_a_ctrl_c_lost_in_a_library_still_stops_the_run_at_the_next_tick() -> None:
    """A KeyboardInterrupt raised inside a library's callback into Python can be
    swallowed there; the request is kept (`zuav.interrupt`), and the run stops at the
    next tick instead of going on."""
    import os
    import signal

    from zuav import interrupt, sim
    from zuav.cli import resolve_settings

    settings = resolve_settings(episodes=3, steps=20, uavs=2, scenario="clusters",
                                greedy=True, overrides=("scenario.users=20",))
    ticks: list[int] = []

    def watch(tick, world) -> None:
        ticks.append(tick.tick)
        if len(ticks) == 5:
            try:  # as a C extension that calls back into Python may do
                os.kill(os.getpid(), signal.SIGINT)
                for _ in range(1000):  # the handler runs between these bytecodes
                    pass
            except KeyboardInterrupt:
                pass

    with interrupt.kept(), pytest.raises(KeyboardInterrupt):
        sim.run(settings, watch=watch)
    assert len(ticks) == 5  # not one tick more
    assert not interrupt.requested()  # (kept only while inside)


def test_a_runs_files_are_found_from_any_folder(tmp_path: Path,
                                                monkeypatch: pytest.MonkeyPatch) -> None:
    # `--users u.csv` was recorded as given, relative: `zuav eval` (or --resume) from any
    # other folder then said "users file u.csv does not exist". And a config file's
    # relative users_file was read from the working folder, not from beside the file.
    here, elsewhere, exp = tmp_path / "here", tmp_path / "elsewhere", tmp_path / "exp"
    for d in (here, elsewhere, exp):
        d.mkdir()
    (here / "u.csv").write_text("x,y\n100,200\n500,600\n")
    (exp / "users.csv").write_text("x,y\n300,300\n")
    (exp / "exp.toml").write_text('[scenario]\nname = "file"\nusers_file = "users.csv"\n')
    small = [a for a in SMALL if a != "clusters" and a != "--scenario"]
    monkeypatch.chdir(here)
    r = invoke("sim", "--out", str(tmp_path / "a"), "--users", "u.csv", *small)
    assert r.exit_code == 0, r.output
    monkeypatch.chdir(elsewhere)
    s = Settings.load(tmp_path / "a" / "config.toml")
    assert s.scenario.users_file == str(here / "u.csv")
    r = invoke("eval", str(tmp_path / "a"), "--episodes", "1")
    assert r.exit_code == 0, r.output
    r = invoke("sim", "--out", str(tmp_path / "b"), "--config", str(exp / "exp.toml"), *small)
    assert r.exit_code == 0, r.output
    s = Settings.load(tmp_path / "b" / "config.toml")
    assert (s.scenario.name, s.scenario.users_file) == ("file", str(exp / "users.csv"))
    assert json.loads((tmp_path / "b" / "episodes.jsonl").read_text().splitlines()[0])[
        "users_mean"] == 1.0


def test_a_stopped_sim_resumes_as_if_never_stopped(tmp_path: Path) -> None:
    """A learning `zuav sim` stopped mid-run (SIGTERM: a scheduler, a timeout) goes on
    with `zuav sim --resume`: its agents restored from their checkpoints, it ends with
    the episode lines, learning records and CSV rows of a run never stopped; a second
    --resume, of the complete run, and one of a `zuav up` run are refused in one line."""
    import signal

    from meshrun import end_group, start_logged, wait_for

    run = ["--uavs", "2", "--episodes", "150", "--steps", "8", "--seed", "5",
           "--scenario", "clusters", "--set", "scenario.users=30", "--set",
           "agent.batch_size=4", "--set", "agent.hidden=[16]", "--quiet"]
    ref, out, err = tmp_path / "ref", tmp_path / "run", tmp_path / "err"
    proc = start_logged([sys.executable, "-m", "zuav", "sim", *run, "--out", str(out)], err)
    try:
        wait_for(lambda: proc.poll() is not None or _episodes_done(out) >= 3, 120,
                 "three episodes in run.json")
        proc.send_signal(signal.SIGTERM)
        assert proc.wait(timeout=60) == 130, err.read_text()[-2000:]
    finally:
        end_group(proc)
    stopped = _episodes_done(out)
    assert 3 <= stopped < 150
    said = subprocess.run([sys.executable, "-m", "zuav", "inspect", str(out)],
                          capture_output=True, text=True, timeout=120).stdout
    assert f"to continue it: zuav sim --resume {out}" in said, said
    r = subprocess.run([sys.executable, "-m", "zuav", "sim", "--resume", str(out)],
                       capture_output=True, text=True, timeout=600)
    assert r.returncode == 0, r.stderr[-2000:]
    assert f"resuming at episode {stopped + 1} (counted from 1)" in r.stderr
    assert subprocess.run([sys.executable, "-m", "zuav", "sim", *run, "--out", str(ref)],
                          capture_output=True, timeout=600).returncode == 0
    for name in ("episodes.jsonl", "learning.jsonl"):
        assert (out / name).read_bytes() == (ref / name).read_bytes(), name
    for name in ("steps.csv.gz", "trajectory.csv.gz"):
        assert gzip.decompress((out / name).read_bytes()) == \
            gzip.decompress((ref / name).read_bytes()), name
    meta = json.loads((out / "run.json").read_text())
    assert meta["status"] == "complete" and meta["resumes"][0]["first_episode"] == stopped
    assert (out / "scene.mcap").is_file() and (out / "scene-1.mcap").is_file()
    assert (out / "policies").is_dir() and not (out / "checkpoints").exists()

    again = invoke("sim", "--resume", str(out))
    assert again.exit_code == 2 and "the run is complete" in again.output
    (ref / "keys").mkdir()  # what makes a run directory zuav up's
    meta = json.loads((ref / "run.json").read_text())
    (ref / "run.json").write_text(json.dumps({**meta, "status": "interrupted"}))
    other = invoke("sim", "--resume", str(ref))
    assert other.exit_code == 2 and f"zuav up --resume {ref}" in other.output
    assert invoke("sim", "--resume", str(out), "--uavs", "3").exit_code == 2


def test_a_stopped_evaluation_is_made_again_not_resumed(run_dir: Path, tmp_path: Path) -> None:
    """An evaluation killed mid-way is no training run to go on with: `--resume` of it
    (either runner) is refused in one line naming `zuav eval`, and `zuav inspect` says
    to evaluate again (before, `zuav sim --resume` went on with untrained agents)."""
    import signal

    from meshrun import end_group, start_logged, wait_for

    ev, err = tmp_path / "ev", tmp_path / "err"
    proc = start_logged([sys.executable, "-m", "zuav", "eval", str(run_dir), "--episodes",
                         "2000", "--out", str(ev), "--quiet"], err)
    try:
        wait_for(lambda: proc.poll() is not None or _episodes_done(ev) >= 1, 120,
                 "an evaluation episode")
        proc.send_signal(signal.SIGKILL)
        proc.wait(timeout=30)
    finally:
        end_group(proc)
    for runner in ("sim", "up"):
        r = invoke(runner, "--resume", str(ev))
        assert r.exit_code == 2, r.output
        assert "is an evaluation of run" in r.output and f"zuav eval {run_dir}" in r.output
    said = invoke("inspect", str(ev)).output
    assert f"to evaluate again: zuav eval {run_dir}" in said, said
