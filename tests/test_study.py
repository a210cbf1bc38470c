"""zuav.study: a study of tiny runs in the local pool and on a local Ray cluster of 2 CPUs
(started by these tests in a session of its own, and ended by them, every process of that
session by id); the same episodes.jsonl either way, a killed Ray worker's run retried, a
killed driver's finished runs kept."""

from __future__ import annotations

import gzip
import json
import os
import re
import secrets
import shutil
import signal
import socket
import subprocess
import sys
import tempfile
import time
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import Any

import psutil
import pytest

from zuav import study

pytest.importorskip("ray")
pytestmark = [pytest.mark.slow, pytest.mark.timeout(1200)]

DRIVER = Path(__file__).resolve().parent / "studyrun.py"
RAY = Path(sys.executable).with_name("ray")


def wait_for(cond: Callable[[], Any], timeout: float, what: str) -> Any:
    end = time.monotonic() + timeout
    while time.monotonic() < end:
        v = cond()
        if v:
            return v
        time.sleep(0.2)
    raise AssertionError(f"timed out after {timeout:.0f} s waiting for {what}")


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def session_members(sid: int) -> list[psutil.Process]:
    out = []
    for p in psutil.process_iter():
        try:
            if os.getsid(p.pid) == sid and p.pid != os.getpid():
                out.append(p)
        except (ProcessLookupError, PermissionError, psutil.Error):
            pass
    return out


def end_session(sid: int, grace: float = 15.0) -> None:
    """SIGTERM, then after `grace` seconds SIGKILL, every process of session `sid` (the
    ones we started)."""
    procs = session_members(sid)
    for p in procs:
        try:
            p.terminate()
        except psutil.Error:
            pass
    _, alive = psutil.wait_procs(procs, timeout=grace)
    for p in alive:
        try:
            p.kill()
        except psutil.Error:
            pass
    psutil.wait_procs(alive, timeout=10)


RAY_ENV: dict[str, str] = {}
"""What the test cluster's head and its drivers share: its authentication token's file."""


@pytest.fixture(scope="module")
def ray_cluster() -> Iterator[str]:
    """A Ray head of 2 CPUs, no dashboard, a small object store, and token authentication
    (Ray's default since 2.6x) with a token of its own; its address. (Ray binds the node's
    routable address whatever --node-ip-address says: 127.0.0.1 is replaced by it.)"""
    tmp = tempfile.mkdtemp(prefix="ray", dir="/tmp")  # short: Ray's socket paths
    token = Path(tmp) / "auth_token"
    token.write_text(secrets.token_hex(32))
    token.chmod(0o600)
    RAY_ENV.update(RAY_AUTH_MODE="token", RAY_AUTH_TOKEN_PATH=str(token))
    port = free_port()
    head = subprocess.Popen(
        [str(RAY), "start", "--head", "--num-cpus=2", "--num-gpus=0",
         "--memory=4000000000", "--object-store-memory=100000000",
         "--include-dashboard=false", "--disable-usage-stats", f"--port={port}",
         f"--dashboard-agent-listen-port={free_port()}", f"--temp-dir={tmp}"],
        stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True,
        start_new_session=True, env=dict(os.environ, RAY_USAGE_STATS_ENABLED="0", **RAY_ENV))
    try:
        out, _ = head.communicate(timeout=240)
        assert head.returncode == 0, out
        m = re.search(r"ray start --address='([^']+)'", out)
        assert m, out
        yield m.group(1)
    finally:
        if head.poll() is None:
            head.kill()
        # A throwaway cluster, its folder removed next: no grace (some of Ray's daemons
        # took the whole 15 s of one to leave on SIGTERM).
        end_session(head.pid, grace=1.0)
        assert not session_members(head.pid), "a Ray process outlived the test"
        RAY_ENV.clear()
        shutil.rmtree(tmp, ignore_errors=True)


def driver(out: Path, *args: str) -> subprocess.Popen[str]:
    return subprocess.Popen([sys.executable, str(DRIVER), "--out", str(out), *args],
                            stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True,
                            start_new_session=True, env=dict(os.environ, **RAY_ENV))


def finish(p: subprocess.Popen[str], timeout: float = 900) -> str:
    try:
        out, _ = p.communicate(timeout=timeout)
    finally:
        if p.poll() is None:
            os.killpg(p.pid, signal.SIGKILL)
            p.wait()
    return out


def sims_of(run: Path) -> list[psutil.Process]:
    """The `zuav sim` processes writing into `run`."""
    want = f"--out {run}"
    found = []
    for p in psutil.process_iter(["cmdline"]):
        cmd = " ".join(p.info["cmdline"] or [])
        if "zuav sim" in cmd and want in cmd:
            found.append(p)
    return found


def lines(path: Path) -> int:
    try:
        return len(path.read_text().splitlines())
    except OSError:
        return 0


def test_ray_study_gives_the_local_pool_s_runs(tmp_path: Path, ray_cluster: str) -> None:
    args = ("--runs", "2", "--episodes", "2", "--steps", "15", "--memory", "512")
    local, cluster = tmp_path / "local", tmp_path / "ray"
    out = finish(driver(local, "--jobs", "2", *args))
    assert json.loads((local / "study.json").read_text())["status"] == "complete", out
    # Collected: every run written on its worker, sent back as a tar archive.
    out = finish(driver(cluster, "--ray", ray_cluster, "--ray-collect", *args))
    doc = study.read_study(cluster)
    assert doc["status"] == "complete" and doc["executor"] == "ray", out
    assert doc["files"] == "collect" and doc["counts"]["done"] == 2
    assert "on Ray cluster" in out and "ETA" in out
    for i in range(2):
        a, b = local / "runs" / f"run{i}", cluster / "runs" / f"run{i}"
        assert study.complete(b)
        assert (a / "episodes.jsonl").read_bytes() == (b / "episodes.jsonl").read_bytes()
        assert lines(b / "episodes.jsonl") == 2  # episodes
        with gzip.open(a / "steps.csv.gz") as fa, gzip.open(b / "steps.csv.gz") as fb:
            assert fa.read() == fb.read()
        assert sorted(p.name for p in a.iterdir()) == sorted(p.name for p in b.iterdir())
        assert "$ zuav sim --out" in (cluster / "runs" / f"run{i}.log").read_text()
    # The seeds differ, so the runs do: the comparison above is not of four copies.
    assert ((local / "runs/run0/episodes.jsonl").read_bytes()
            != (local / "runs/run1/episodes.jsonl").read_bytes())
    # `zuav report` over either study's output: the same figures and report.md, byte for
    # byte (run directories named relative to the study, as report.md shows them).
    for root in (local, cluster):
        r = subprocess.run([sys.executable, "-m", "zuav", "report",
                            *(f"runs/run{i}" for i in range(2)), "--out", "report"],
                           cwd=root, capture_output=True, text=True, timeout=600)
        assert r.returncode == 0 and "for 2 run(s)" in r.stdout, r.stdout + r.stderr
    made = sorted(p.name for p in (local / "report").iterdir())
    assert "report.md" in made and "cdr_episodes.png" in made
    assert made == sorted(p.name for p in (cluster / "report").iterdir())
    for name in made:
        assert ((local / "report" / name).read_bytes()
                == (cluster / "report" / name).read_bytes()), name


def test_a_killed_ray_worker_s_run_is_retried(tmp_path: Path, ray_cluster: str) -> None:
    root = tmp_path / "study"
    p = driver(root, "--ray", ray_cluster, "--runs", "2", "--episodes", "4", "--steps", "40",
               "--memory", "512", "--retries", "2")
    try:
        run0 = root / "runs" / "run0"
        # Mid-run: its first episode written, the rest to come.
        wait_for(lambda: lines(run0 / "episodes.jsonl") >= 1 and sims_of(run0), 600,
                 "run0's first episode")
        sim = sims_of(run0)[0]
        worker = sim.parent()
        assert worker is not None and "ray::" in " ".join(worker.cmdline()), worker.cmdline()
        worker.kill()  # the Ray worker executing run0's task
        psutil.wait_procs([worker], timeout=30)
        # The run's `zuav sim` dies with its worker (no writer left in the directory).
        wait_for(lambda: not sim.is_running() or sim.status() == psutil.STATUS_ZOMBIE, 30,
                 "the killed worker's zuav sim to end")
    finally:
        out = finish(p)
    assert p.returncode == 0, out
    doc = study.read_study(root)
    assert doc["status"] == "complete" and doc["counts"] == {
        "done": 2, "kept": 0, "running": 0, "pending": 0, "failed": 0}, doc
    r0 = doc["runs"]["run0"]
    assert r0["attempts"] == 2 and len(r0["errors"]) == 1, r0
    assert "retrying" in out and "run0" in out
    assert doc["runs"]["run1"]["attempts"] == 1
    assert lines(run0 / "episodes.jsonl") == 4 and study.complete(run0)
    log = (root / "runs" / "run0.log").read_text()
    assert "# attempt 1" in log and "# attempt 2" in log


@pytest.mark.parametrize("where", ["local", "ray"])
def test_a_killed_driver_s_finished_runs_are_kept(tmp_path: Path, where: str,
                                                  request: pytest.FixtureRequest) -> None:
    root = tmp_path / "study"
    how = (["--ray", request.getfixturevalue("ray_cluster")] if where == "ray" else [])
    args = (*how, "--jobs", "1", "--runs", "3", "--episodes", "3", "--steps", "40",
            "--memory", "512")
    p = driver(root, *args)
    try:
        wait_for(lambda: (root / "study.json").exists()
                 and study.read_study(root)["counts"]["done"] >= 1, 600, "a run done")
        p.kill()  # the driver only, SIGKILL: no chance to clean up
        p.wait(timeout=30)
    finally:
        finish(p)
    doc = study.read_study(root)
    finished = [n for n, r in doc["runs"].items() if r["status"] == "done"]
    assert finished and len(finished) < 3, doc
    stamps = {n: (root / "runs" / n / "episodes.jsonl").stat().st_mtime_ns for n in finished}
    # The killed driver's unfinished run stops writing (its zuav sim died with it).
    wait_for(lambda: not any(sims_of(root / "runs" / f"run{i}") for i in range(3)), 60,
             "the killed driver's runs to end")
    p = driver(root, *args)
    out = finish(p)
    assert p.returncode == 0, out
    doc = study.read_study(root)
    assert doc["status"] == "complete", doc
    for n in finished:
        assert doc["runs"][n]["status"] == "kept"
        assert (root / "runs" / n / "episodes.jsonl").stat().st_mtime_ns == stamps[n]
    for i in range(3):
        run = root / "runs" / f"run{i}"
        assert study.complete(run) and lines(run / "episodes.jsonl") == 3
    assert f"{len(finished)} done before, kept" in out


def test_bad_execution_options_are_refused_before_anything_is_written(tmp_path: Path) -> None:
    script = Path(__file__).resolve().parents[1] / "scripts" / "reproduce.py"
    for args, says in ((["--ray-collect"], "--ray-collect needs --ray"),
                       (["--retries", "-1"], "must be >= 0")):
        r = subprocess.run([sys.executable, str(script), "--out", str(tmp_path / "o"), *args],
                           capture_output=True, text=True, timeout=120)
        assert r.returncode == 2 and says in r.stderr, r.stderr
        assert "Traceback" not in r.stderr and not (tmp_path / "o").exists()


def test_a_kept_run_keeps_its_record_and_a_failing_run_fails_after_its_retries(
        tmp_path: Path) -> None:
    (tmp_path / "runs" / "a").mkdir(parents=True)
    (tmp_path / "runs" / "a" / "run.json").write_text('{"status": "complete"}')
    (tmp_path / "study.json").write_text(json.dumps({"runs": {"a": {
        "status": "done", "attempts": 2, "errors": [{"attempt": 1, "error": "x"}],
        "cpu_s": 36.0}}}))
    said: list[str] = []
    specs = [study.RunSpec("a", (("sim", "--no-such-option"),)),
             study.RunSpec("b", (("sim", "--no-such-option"),))]
    s = study.run_study(specs, tmp_path, study.Executor(jobs=1), retries=1, say=said.append)
    doc = study.read_study(tmp_path)
    assert doc["status"] == "failed" and s.counts()["failed"] == 1
    assert doc["runs"]["a"] == {"status": "kept", "attempts": 2, "cpu_s": 36.0,
                                "errors": [{"attempt": 1, "error": "x"}]}
    assert doc["core_hours"] == 0.01
    b = doc["runs"]["b"]
    assert b["status"] == "failed" and b["attempts"] == 2 and len(b["errors"]) == 2
    assert "exited with 2" in b["errors"][0]["error"]
    assert any("retrying" in m for m in said) and any("FAILED after 2" in m for m in said)


def test_a_run_killed_with_its_study_goes_on_where_it_stopped(tmp_path: Path) -> None:
    """The study's driver killed mid-run (its `zuav sim` dies with it): started again, it
    resumes that run (`zuav sim --resume`) instead of starting it over, and the run ends
    with the episode lines of a study never stopped."""
    root, ref = tmp_path / "study", tmp_path / "ref"
    args = ("--jobs", "1", "--runs", "1", "--episodes", "80", "--steps", "20")
    run0 = root / "runs" / "run0"
    p = driver(root, *args)
    try:
        wait_for(lambda: lines(run0 / "episodes.jsonl") >= 3, 600, "three episodes of run0")
        p.kill()  # the driver only: its zuav sim dies with it (PR_SET_PDEATHSIG)
        p.wait(timeout=30)
    finally:
        finish(p)
    wait_for(lambda: not sims_of(run0), 60, "the killed driver's zuav sim to end")
    kept = lines(run0 / "episodes.jsonl")
    assert 3 <= kept < 80
    p = driver(root, *args)
    out = finish(p)
    assert p.returncode == 0, out
    log = (root / "runs" / "run0.log").read_text()
    assert f"$ zuav sim --resume {run0} --quiet" in log, log[-2000:]
    assert study.complete(run0) and study.read_study(root)["status"] == "complete"
    p = driver(ref, *args)
    assert finish(p) and p.returncode == 0
    assert (run0 / "episodes.jsonl").read_bytes() == \
        (ref / "runs" / "run0" / "episodes.jsonl").read_bytes()
