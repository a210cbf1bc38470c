"""Issue #13: compound faults and operator habits must not lose finished work, hang, or
leave a wrong status. Real processes; each test kills only processes of the run it
started (by pid, found in that run's process group)."""

from __future__ import annotations

import json
import os
import re
import signal
import subprocess
import sys
import time
from collections.abc import Callable
from pathlib import Path

import pytest
from click.testing import CliRunner
from meshrun import SMALL, sim, wait_for

from zuav.cli import cli
from zuav.nodes.procgroup import node_pids
from zuav.run.recording import read_messages

# Each test runs zuav up twice (fault, then --resume) and zuav sim once: on a loaded
# 2-core machine that can take longer than the suite's default timeout.
pytestmark = [pytest.mark.slow, pytest.mark.timeout(900)]


def lines_of(out: Path) -> list[dict]:
    f = out / "episodes.jsonl"
    return [json.loads(x) for x in f.read_text().splitlines()] if f.exists() else []


def kill_all(run) -> None:
    os.killpg(run.pgid, signal.SIGKILL)
    wait_for(lambda: run.members() == [] and run.proc.poll() is not None, 15,
             "the killed run to be gone")


def resume_cli(out: Path) -> subprocess.CompletedProcess[str]:
    return subprocess.run([sys.executable, "-m", "zuav", "up", "--resume", str(out), "--quiet"],
                          stdin=subprocess.DEVNULL, capture_output=True, text=True, timeout=120)


def test_a_run_killed_after_its_first_episode_resumes_losing_no_episode(
        tmp_path: Path, up_runs) -> None:
    # Killed after its first episode, with checkpoints only every 10 episodes: there is
    # a checkpoint of the first (before, there was none, and --resume refused, "no
    # episode has a checkpoint of every UAV"). --resume keeps it and ends as `zuav sim`.
    out = tmp_path / "up"
    args = [*SMALL, "--episodes", "3", "--steps", "150", "--set", "mesh.checkpoint_every=10"]
    run = up_runs(out, *args)
    ckpt = out / "checkpoints"
    wait_for(lambda: all((ckpt / f"uav-{j}" / "ep-0.pt").exists() for j in range(4)), 240,
             "the checkpoints of the first episode")
    kill_all(run)
    kept = lines_of(out)[:1]
    # run.json still says `running` (nothing could write otherwise); inspect tells.
    r = CliRunner().invoke(cli, ["inspect", str(out)])
    assert r.exit_code == 0 and "running (but no process of it is left" in r.output, r.output
    assert f"to continue it: zuav up --resume {out} (keeps episode" in r.output, r.output
    second = up_runs(out, "--resume", str(out))
    rc, _, err = second.wait(timeout=300)
    assert rc == 0, err[-3000:]
    assert lines_of(out)[:1] == kept
    assert (out / "episodes.jsonl").read_bytes() == \
        (sim(tmp_path / "sim", *args) and (tmp_path / "sim" / "episodes.jsonl").read_bytes())
    assert not (out / ".resume-backup").exists()


def test_resume_of_a_live_run_is_refused_and_touches_nothing(tmp_path: Path, up_runs) -> None:
    # A second launcher resuming a run that still goes: refused in one line, exit code
    # 2, before anything is written (before, it cut the run's files and the original
    # ended `complete` with 2 of its 6 episodes). The live run ends as `zuav sim`.
    out = tmp_path / "up"
    args = [*SMALL, "--episodes", "4", "--steps", "100"]
    run = up_runs(out, *args)
    wait_for(lambda: len(lines_of(out)) >= 1, 240, "a finished episode")
    r = resume_cli(out)
    assert r.returncode == 2, r.stderr
    err = r.stderr.strip().splitlines()
    assert len(err) == 1 and "the run is still going" in err[0], r.stderr
    assert "nothing was touched" in err[0] and "Traceback" not in r.stderr
    rc, _, err = run.wait(timeout=300)
    assert rc == 0, err[-3000:]
    assert (out / "episodes.jsonl").read_bytes() == \
        (sim(tmp_path / "sim", *args) and (tmp_path / "sim" / "episodes.jsonl").read_bytes())
    assert not (out / ".resume-backup").exists()
    assert not list(out.glob("recording-*.mcap"))  # no second part was started


def test_checkpoints_back_to_the_last_common_episode_are_kept_for_resume(
        tmp_path: Path, up_runs) -> None:
    # Agent 1 is given up on (no restarts allowed) after episode 0's checkpoint; the
    # others checkpoint episodes 1 and 2 with keep_checkpoints=1. Everything is killed.
    # Their episode-0 checkpoints must survive, and --resume must continue from there
    # (episode 1), ending byte for byte like `zuav sim`.
    out = tmp_path / "up"
    args = [*SMALL, "--episodes", "4", "--steps", "100", "--set", "mesh.checkpoint_every=1"]
    run = up_runs(out, *args, "--set", "mesh.keep_checkpoints=1",
                  "--set", "mesh.max_restarts=0")
    ckpt = out / "checkpoints"
    wait_for(lambda: all((ckpt / f"uav-{j}" / "ep-0.pt").exists() for j in range(4)), 180,
             "the checkpoints of episode 0")
    [victim] = node_pids(run.pgid, "agent", 1)
    os.kill(victim, signal.SIGKILL)
    wait_for(lambda: all((ckpt / f"uav-{j}" / "ep-2.pt").exists() for j in (0, 2, 3)), 240,
             "the others' checkpoints of episode 2")
    kill_all(run)
    for j in (0, 2, 3):
        assert (ckpt / f"uav-{j}" / "ep-0.pt").exists(), f"UAV {j}'s common checkpoint pruned"
    second = up_runs(out, "--resume", str(out))
    rc, _, err = second.wait(timeout=300)
    assert rc == 0, err[-3000:]
    assert "resuming at episode 2 (counted from 1)" in err
    assert (out / "episodes.jsonl").read_bytes() == \
        (sim(tmp_path / "sim", *args) and (tmp_path / "sim" / "episodes.jsonl").read_bytes())
    resumed = {d["episode"] for _, _, d in read_messages(out / "recording-1.mcap", ["/world"])}
    assert resumed == {1, 2, 3}


def freeze_at(run, ticks_at: list[int], seconds: list[float],
              stop: Callable[[int], None], go: Callable[[int], None]) -> None:
    """Once the run has published `ticks_at[k]` world states, `stop` the processes (by
    signal), wait `seconds[k]`, and let them `go`, for each k."""
    import zenoh

    from zuav.mesh import keys
    from zuav.mesh.session import make_config

    run_id = run.run_id()
    conf = make_config("peer", connect=run.endpoints(), listen=["tcp/127.0.0.1:0"],
                       scouting_delay_ms=0)
    ticks: list[int] = []  # world states seen (sealed: only their arrival)
    with zenoh.open(conf) as session:
        sub = session.declare_subscriber(keys.world(run_id), lambda _: ticks.append(1))
        try:
            for at, pause in zip(ticks_at, seconds, strict=True):
                wait_for(lambda at=at: len(ticks) >= at, 240, f"tick {at}")
                stop(signal.SIGSTOP)
                try:
                    time.sleep(pause)
                finally:
                    go(signal.SIGCONT)
        finally:
            sub.undeclare()


def test_an_env_frozen_for_1_to_4_s_costs_time_and_no_tick(tmp_path: Path, up_runs) -> None:
    # SIGSTOP the env for 1, 2, 3 and 4 s, 40 ticks apart: past the lease its agents and
    # supervisor close their links to it, and what was in flight is lost. Woken, it must
    # not count the freeze against the deadline, must wait for the links to be made
    # again, ask its agents again for the tick's actions and publish its last world
    # state again: no UAV hovers for it, every tick is recorded, and the run ends byte
    # for byte as `zuav sim` (before: every UAV hovered to the run's end).
    out = tmp_path / "up"
    args = [*SMALL, "--episodes", "2", "--steps", "150"]
    run = up_runs(out, *args)
    env: list[int] = []

    def stop(sig: int) -> None:
        [pid] = node_pids(run.pgid, "env")
        env[:] = [pid]
        os.kill(pid, sig)
    freeze_at(run, [20, 60, 100, 140], [1.0, 2.0, 3.0, 4.0], stop,
              lambda sig: os.kill(env[0], sig))
    rc, _, err = run.wait(timeout=300)
    assert rc == 0, err[-3000:]
    assert "missed the deadline" not in err
    meta = json.loads((out / "run.json").read_text())
    assert meta["status"] == "complete" and meta["ticks_recorded"] == 2 * 150, meta
    assert (out / "episodes.jsonl").read_bytes() == \
        (sim(tmp_path / "sim", *args) and (tmp_path / "sim" / "episodes.jsonl").read_bytes())


def test_the_whole_run_frozen_past_its_lease_costs_time_and_no_beacon(
        tmp_path: Path, up_runs) -> None:
    # Every process of the run stopped at once, past the lease, twice: Ctrl-Z and `fg`
    # a while later, a laptop's suspend, a batch scheduler suspending the job (SIGSTOP
    # to its processes). Woken, every process finds its links closed (its peers seemed
    # silent) and their tokens gone. An agent must take a peer's token lost so for a
    # link being made again, not a peer gone, and still wait for its beacon: the run
    # ends as `zuav sim`, what the agents learnt included (before: agents acted
    # without the beacons of the tick, counted nowhere, and learnt from that).
    out = tmp_path / "up"
    args = [*SMALL, "--episodes", "2", "--steps", "150"]
    run = up_runs(out, *args, quiet=False)
    freeze_at(run, [20, 80], [3.0, 3.0], lambda sig: os.killpg(run.pgid, sig),
              lambda sig: os.killpg(run.pgid, sig))
    rc, _, err = run.wait(timeout=300)
    assert rc == 0, err[-3000:]
    meta = json.loads((out / "run.json").read_text())
    assert meta["status"] == "complete" and meta["ticks_recorded"] == 2 * 150, meta
    # Said once per freeze, as what it is; the agents' tokens that went and came back
    # with the links are no fault to warn of.
    said = re.findall(r"the supervisor did not run for (\d+) s \(stopped, or its machine "
                      r"suspended\): the run's links are being made again", err)
    assert len(said) == 2 and all(3 <= int(s) <= 6 for s in said), err[-3000:]
    assert "WARNING" not in err and err.count("the env joined") == 1, err[-3000:]
    sim(tmp_path / "sim", *args)
    for name in ("episodes.jsonl", "learning.jsonl"):
        assert (out / name).read_bytes() == (tmp_path / "sim" / name).read_bytes(), name


def test_a_run_in_which_no_action_reached_the_env_is_not_complete(
        tmp_path: Path, up_runs, monkeypatch: pytest.MonkeyPatch) -> None:
    # A fleet that never acts (a toy approach): every UAV hovers throughout, from the
    # env's side the lockstep was lost. The run must say so, not end `complete`.
    monkeypatch.setenv("PYTHONPATH", os.pathsep.join(
        [str(Path(__file__).parent), *filter(None, [os.environ.get("PYTHONPATH")])]))
    out = tmp_path / "up"
    run = up_runs(out, "--uavs", "2", "--episodes", "1", "--steps", "4", "--scenario",
                  "clusters", "--set", "scenario.users=50", "--set", "mesh.deadline_ms=300",
                  "--set", "mesh.beacon_wait_ms=100",
                  "--set", 'run.plugins=["zuav_toy_plugin"]', "--set", "run.approach=toy_mute")
    rc, _, err = run.wait(timeout=300)
    meta = json.loads((out / "run.json").read_text())
    assert rc == 1 and meta["status"] == "interrupted", (meta, err[-3000:])
    assert "no action reached the env in episode(s) 1 (counted from 1)" in meta["error"]
    [line] = lines_of(out)
    assert line["missed_actions"] == 2 * 4
    r = subprocess.run([sys.executable, "-m", "zuav", "inspect", str(out)],
                       capture_output=True, text=True, timeout=120)
    assert f"to run it again: zuav up --config {out}/config.toml" in r.stdout, r.stdout


def test_a_frozen_env_fails_the_run_clearly_and_resume_continues_it(
        tmp_path: Path, up_runs) -> None:
    # SIGSTOP the env for good: the supervisor must notice its token is gone and its
    # process stopped for `children.ENV_TOKEN_GONE_S`, end it, and fail the run; `zuav up
    # --resume` then finishes it as `zuav sim`.
    out = tmp_path / "up"
    args = [*SMALL, "--episodes", "3", "--steps", "150", "--set", "mesh.checkpoint_every=1"]
    run = up_runs(out, *args)
    ckpt = out / "checkpoints"
    wait_for(lambda: all((ckpt / f"uav-{j}" / "ep-0.pt").exists() for j in range(4)), 180,
             "the checkpoints of episode 0")
    [env] = node_pids(run.pgid, "env")
    os.kill(env, signal.SIGSTOP)
    try:
        rc, _, err = run.wait(timeout=90)
    finally:
        try:
            os.kill(env, signal.SIGCONT)
        except ProcessLookupError:
            pass
    assert rc == 1, err[-3000:]
    meta = json.loads((out / "run.json").read_text())
    assert meta["status"] == "failed" and "env was unreachable" in meta["error"], meta
    wait_for(lambda: run.members() == [], 15, "every process of the run to end")
    second = up_runs(out, "--resume", str(out))
    rc, _, err = second.wait(timeout=300)
    assert rc == 0, err[-3000:]
    assert (out / "episodes.jsonl").read_bytes() == \
        (sim(tmp_path / "sim", *args) and (tmp_path / "sim" / "episodes.jsonl").read_bytes())
    meta = json.loads((out / "run.json").read_text())
    assert meta["status"] == "complete" and "error" not in meta, meta  # no stale error


@pytest.mark.parametrize("then", ["woken", "killed"])
def test_a_supervisor_frozen_over_the_runs_end_loses_no_episode_line(
        tmp_path: Path, up_runs, then: str) -> None:
    # Freeze the supervisor in the last episode; the env finishes and says `done`
    # (unheard). The env stays, serving its episode lines, until a supervisor says it has
    # written them all (`written`); the agents stay, past their old 15 s, until a
    # supervisor has taken their last snapshot. Woken, the supervisor fetches the lines
    # and snapshots it missed; killed, the one that adopts the run does. Either way the
    # run is complete, with its policies, and equal to `zuav sim`'s, with no resume.
    import zenoh

    from zuav.mesh import keys
    from zuav.mesh.session import make_config
    from zuav.nodes.agent_end import DONE_GRACE_S

    out = tmp_path / "up"
    args = [*SMALL, "--episodes", "2", "--steps", "150", "--set", "mesh.checkpoint_every=1"]
    run = up_runs(out, *args)
    run_id = run.run_id()
    conf = make_config("peer", connect=run.endpoints(), listen=["tcp/127.0.0.1:0"],
                       scouting_delay_ms=0)
    done: list[float] = []  # when the env's `done` (sealed: only its arrival) came
    with zenoh.open(conf) as session:
        sub = session.declare_subscriber(keys.control(run_id),
                                         lambda _: done or done.append(time.monotonic()))
        ckpt = out / "checkpoints"
        wait_for(lambda: all((ckpt / f"uav-{j}" / "ep-0.pt").exists() for j in range(4)),
                 180, "the checkpoints of episode 0")
        [sup] = node_pids(run.pgid, "supervisor")
        os.kill(sup, signal.SIGSTOP)
        try:
            wait_for(lambda: done, 120, "the env to end the run (`done`)")
            # Past the agents' old grace after `done`: they used to leave with their last
            # snapshots untaken, and the run then ended `complete` without policies. (The
            # supervisor killed, its successor's adoption is the point: no need to wait.)
            if then == "woken":
                time.sleep(max(0.0, done[0] + DONE_GRACE_S + 5 - time.monotonic()))
            tokens = {keys.parse_alive(str(r.ok.key_expr)) for r in
                      session.liveliness().get(keys.alive_all(run_id), timeout=10) if r.ok}
            assert {("agent", j) for j in range(4)} <= tokens, f"an agent left: {tokens}"
            assert node_pids(run.pgid, "env"), "the env left before its lines were written"
        finally:
            os.kill(sup, signal.SIGKILL if then == "killed" else signal.SIGCONT)
            sub.undeclare()
    rc, _, err = run.wait(timeout=180)
    meta = json.loads((out / "run.json").read_text())
    assert rc == 0 and meta["status"] == "complete", (meta, err[-3000:])
    assert meta.get("supervisor_restarts", 0) == (1 if then == "killed" else 0)
    assert "resumes" not in meta or not meta["resumes"]
    assert (out / "policies" / "manifest.json").is_file()
    assert all((ckpt / f"uav-{j}" / "ep-1.pt").exists() for j in range(4))
    faults = [f for seg in sorted(out.glob("recording*.mcap"))
              for _, _, f in read_messages(seg, ["/fault"])]
    assert not [f for f in faults if f["kind"] == "checkpoint_missed"], faults
    wait_for(lambda: run.members() == [], 15, "every process of the run to end")
    assert (out / "episodes.jsonl").read_bytes() == \
        (sim(tmp_path / "sim", *args) and (tmp_path / "sim" / "episodes.jsonl").read_bytes())
    r = CliRunner().invoke(cli, ["eval", str(out), "--episodes", "1", "--quiet"])
    assert r.exit_code == 0, r.output


def test_after_the_router_died_no_checkpoint_is_lost_silently(tmp_path: Path, up_runs) -> None:
    # Short episodes, a checkpoint after each, the router killed: a query opened before
    # the kill may answer only at its timeout, after the next episode's collection
    # began. Every checkpoint episode must end up on disk, superseded by a later one
    # (the overtaking collection got it: nothing is lost, as pruning would drop it), or
    # as a recorded fault; and every UAV has the last episode's.
    out = tmp_path / "up"
    episodes = 6
    run = up_runs(out, *SMALL, "--episodes", str(episodes), "--steps", "30",
                  "--set", "mesh.checkpoint_every=1", "--set", f"mesh.keep_checkpoints={episodes}")
    ckpt = out / "checkpoints"
    wait_for(lambda: all((ckpt / f"uav-{j}" / "ep-0.pt").exists() for j in range(4)), 180,
             "the checkpoints of episode 0")
    [router] = node_pids(run.pgid, "router")
    os.kill(router, signal.SIGKILL)
    rc, _, err = run.wait(timeout=300)
    assert rc == 0, err[-3000:]
    faults = [f for _, _, f in read_messages(out / "recording.mcap", ["/fault"])]
    missed = {(f["uav"], int(f["detail"].split("episode ")[1].split()[0]))
              for f in faults if f["kind"] == "checkpoint_missed"}
    for j in range(4):
        assert (ckpt / f"uav-{j}" / f"ep-{episodes - 1}.pt").exists()
        for e in range(episodes):
            superseded = (ckpt / f"uav-{j}" / f"ep-{e + 1}.pt").exists()
            assert (ckpt / f"uav-{j}" / f"ep-{e}.pt").exists() or superseded \
                or (j, e) in missed, (j, e, sorted(missed))


def fill(disk: Path, leave: int = 0) -> Path:
    """Fill `disk` up to its last `leave` bytes; returns the filler file."""
    filler = disk / "filler"
    fd = os.open(filler, os.O_WRONLY | os.O_CREAT)
    try:
        while os.write(fd, b"\0" * 65536) > 0:
            pass
    except OSError:
        pass
    finally:
        os.close(fd)
    if leave:
        os.truncate(filler, max(0, filler.stat().st_size - leave))
    return filler


@pytest.fixture
def tiny_disk(tmp_path: Path):
    """A 16 MiB tmpfs (root only: skipped elsewhere), unmounted at the end."""
    where = tmp_path / "disk"
    where.mkdir()
    r = subprocess.run(["mount", "-t", "tmpfs", "-o", "size=16m", "tmpfs", str(where)],
                       capture_output=True, text=True)
    if r.returncode != 0:
        pytest.skip(f"cannot mount a tmpfs here: {r.stderr.strip()}")
    yield where
    subprocess.run(["umount", "-l", str(where)], capture_output=True)


def test_a_full_disk_fails_the_run_in_one_line_and_resume_works_with_space(
        tmp_path: Path, up_runs, tiny_disk: Path) -> None:
    out = tiny_disk / "up"
    args = [*SMALL, "--episodes", "4", "--steps", "100", "--set", "mesh.checkpoint_every=1"]
    run = up_runs(out, *args)
    ckpt = out / "checkpoints"
    wait_for(lambda: all((ckpt / f"uav-{j}" / "ep-0.pt").exists() for j in range(4)), 180,
             "the checkpoints of episode 0")
    filler = fill(tiny_disk)  # the disk fills up
    rc, _, err = run.wait(timeout=300)
    assert rc == 1, err[-3000:]
    assert "No space left on device (ENOSPC)" in err, err[-3000:]
    assert "Traceback" not in err and "adopts the run" not in err, err[-3000:]
    wait_for(lambda: run.members() == [], 15, "every process of the run to end")
    meta = json.loads((out / "run.json").read_text())  # whole: failed, or as it was
    assert meta["status"] in ("failed", "running"), meta
    if meta["status"] == "failed":
        assert "ENOSPC" in meta["error"], meta
    assert not list(out.rglob(".*.tmp")), "a temporary file was left behind"
    # With space again, --resume finishes the run as `zuav sim` does.
    filler.unlink()
    second = up_runs(out, "--resume", str(out))
    rc, _, err = second.wait(timeout=300)
    assert rc == 0, err[-3000:]
    assert (out / "episodes.jsonl").read_bytes() == \
        (sim(tmp_path / "sim", *args) and (tmp_path / "sim" / "episodes.jsonl").read_bytes())


@pytest.mark.parametrize("leave", [0, 640 * 1024], ids=["full", "fills-during-the-run"])
def test_zuav_sim_on_a_full_disk_says_so_in_one_line(tiny_disk: Path, leave: int) -> None:
    # A disk full before the run (its first file) or during it (an episode's checkpoints,
    # about 100 KB per UAV, and the per-step files):
    # one line naming the run directory or the file and ENOSPC, exit code 1, no
    # traceback; the episodes written before it stay.
    fill(tiny_disk, leave)
    out = tiny_disk / "sim"
    r = subprocess.run([sys.executable, "-m", "zuav", "sim", "--uavs", "3", "--episodes",
                        "30", "--steps", "300", "--scenario", "clusters", "--greedy",
                        "--quiet", "--out", str(out)],
                       stdin=subprocess.DEVNULL, capture_output=True, text=True, timeout=300)
    assert r.returncode == 1, r.stderr[-3000:]
    assert "Traceback" not in r.stderr, r.stderr[-3000:]
    [line] = [x for x in r.stderr.splitlines() if "ENOSPC" in x]
    assert line.startswith(f"zuav sim: {out}") and line.endswith(
        "No space left on device (ENOSPC)"), line
    if leave:
        assert lines_of(out), "no episode finished before the disk filled up"
    if out.exists():
        assert not list(out.rglob(".*.tmp")), "a temporary file was left behind"


@pytest.mark.parametrize("command", ["up", "sim"])
def test_a_run_directory_removed_while_it_runs_stops_the_run_in_one_line(
        tmp_path: Path, command: str) -> None:
    # Before, the run went on to its end writing into the removed files, recreated a
    # run.json at the path, and `zuav up` ended on "is not a run directory", exit code 2.
    import shutil

    out = tmp_path / command
    argv = [sys.executable, "-m", "zuav", command, "--out", str(out), "--uavs", "2",
            "--episodes", "100000", "--steps", "50", "--greedy", "--scenario", "clusters",
            "--quiet"]
    if command == "up":
        from zuav.nodes.launcher import free_port

        argv += ["--port", str(free_port())]
    proc = subprocess.Popen(argv, stdin=subprocess.DEVNULL, stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True, start_new_session=True)
    try:
        wait_for(lambda: lines_of(out) or proc.poll() is not None, 300, "an episode done")
        for _ in range(5):  # `rm -rf` again if a file came in while it ran (ENOTEMPTY)
            shutil.rmtree(out, ignore_errors=True)
            if not out.exists():
                break
        _, err = proc.communicate(timeout=120)
    finally:
        if proc.poll() is None:
            os.killpg(proc.pid, signal.SIGKILL)
            proc.wait()
    assert proc.returncode == 1, err[-3000:]
    assert "Traceback" not in err, err[-3000:]
    assert f"{out}: the run directory was removed or replaced while the run was going" \
        in err, err[-3000:]
    assert not out.exists(), sorted(out.rglob("*"))


def test_resume_never_starts_past_the_last_episode_line(tmp_path: Path) -> None:
    # Checkpoints of episodes 0 and 1, but only episode 0's line (its supervisor was
    # frozen when episode 1's came): the run goes on at episode 1, not 2.
    from conftest import make_settings

    from zuav.run.files import write_atomic
    from zuav.run.resume import Resume
    from zuav.run.runlog import RunDir, checkpoint_file

    path = tmp_path / "run"
    run = RunDir.create(path, make_settings(world__uavs=2), "r1")
    run.write_episode({"episode": 0, "cdr": 1.0})
    run.close("interrupted")
    for j in (0, 1):
        for e in (0, 1):
            write_atomic(checkpoint_file(path, j, e), b"")
    assert Resume.plan(path).first_episode == 1


def test_an_episode_line_torn_by_a_crash_is_left_out_everywhere(tmp_path: Path) -> None:
    # Power lost (or the process killed, the disk full) while episode 2's line was being
    # written: episodes.jsonl ends in half a line. Before, `zuav inspect` and `zuav up
    # --resume` failed with a traceback and `zuav report` refused the run.
    from conftest import make_settings

    from zuav.errors import InputError
    from zuav.run.files import write_atomic
    from zuav.run.resume import Resume
    from zuav.run.runlog import RunDir, checkpoint_file, read_jsonl

    path = tmp_path / "run"
    run = RunDir.create(path, make_settings(world__uavs=2, run__episodes=5), "r1")
    metrics = {"cdr": 0.5, "cdr_last": 0.5, "ee_bits_per_joule": 1e5, "energy_j": 1e3}
    for e in (0, 1):
        run.write_episode({"episode": e, **metrics})
    run.close("running")
    for j in (0, 1):
        for e in (0, 1):
            write_atomic(checkpoint_file(path, j, e), b"")
    episodes = path / "episodes.jsonl"
    whole = episodes.read_text()
    with open(episodes, "a") as f:
        f.write(json.dumps({"episode": 2, **metrics})[:25])
    records, torn = read_jsonl(episodes)
    assert torn and [x["episode"] for x in records] == [0, 1]
    r = CliRunner().invoke(cli, ["inspect", str(path)])
    assert r.exit_code == 0, r.output
    assert ("episodes: 2 of 5 done; episodes.jsonl ends in a torn line (a write cut short: "
            "the process killed, power lost, the disk full), left out") in r.output
    r = CliRunner().invoke(cli, ["report", str(path), "--out", str(tmp_path / "rep")])
    assert r.exit_code == 0, r.output
    plan = Resume.plan(path)
    assert plan.first_episode == 2
    plan.apply()
    assert episodes.read_text() == whole  # the torn line cut off: the run appends after it
    # A line that is not JSON before the last is damage, not a crash: said, not skipped.
    episodes.write_text('{"episode": 0}\n{"epis\n{"episode": 1}\n')
    with pytest.raises(InputError, match=r"episodes.jsonl line 2 is not JSON \(.*\): the "
                       "file is damaged"):
        read_jsonl(episodes)
