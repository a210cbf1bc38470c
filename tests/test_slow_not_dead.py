"""Issue #13, item 8: a loaded machine is not a failed agent. A process whose token went
is dead only when it is gone or stopped (SIGSTOP); one that still runs was only slow and
is waited for. Real processes; every process a test starts is ended by it."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
from pathlib import Path
from types import SimpleNamespace

import pytest
from meshrun import SMALL, records, sim, wait_for

from zuav.config import Settings
from zuav.nodes import children as children_mod
from zuav.nodes.children import Children
from zuav.nodes.faults import FaultLog
from zuav.nodes.procgroup import state, stopped


def sleeper() -> subprocess.Popen[bytes]:
    return subprocess.Popen([sys.executable, "-c", "import time; time.sleep(300)"],
                            stdin=subprocess.DEVNULL)


def children_of(tmp_path: Path, recorded: list[dict]) -> tuple[Children, list]:
    rundir = SimpleNamespace(run_id="r1", settings=Settings(), meta={}, path=tmp_path,
                             update=lambda **kw: None)
    faults = FaultLog(lambda kind, msg: recorded.append(msg))
    ch = Children(rundir, faults, [0], "tcp/127.0.0.1:1", None, 1000,  # type: ignore[arg-type]
                  checkpoint_of=lambda j: 0, finished=lambda: False, stopping=lambda: False)
    started: list[tuple[int, bool]] = []

    def start_agent(j: int, restore: bool = False) -> None:  # no real agent: noted
        started.append((j, restore))
        ch.agents.pop(j, None)

    ch.start_agent = start_agent  # type: ignore[method-assign]
    return ch, started


def test_a_slow_agent_is_waited_for_and_a_stopped_or_hung_one_replaced(tmp_path: Path) -> None:
    recorded: list[dict] = []
    ch, started = children_of(tmp_path, recorded)
    p = sleeper()
    try:
        wait_for(lambda: state(p.pid) == "S", 10, "the child to sleep")
        ch.agents[0] = ch.procs["agent-0"] = p
        # Its token went (a lapsed lease), but the process runs: slow, not dead.
        ch.on_agent_down(0)
        assert p.poll() is None and not stopped(p.pid)
        assert started == [] and recorded == [] and 0 in ch.slow
        ch.check(alive={0})  # its token is back
        assert 0 not in ch.slow and p.poll() is None and started == []
        # Gone again, and now stopped (SIGSTOP): it cannot answer; ended and replaced.
        ch.on_agent_down(0)
        os.kill(p.pid, signal.SIGSTOP)
        wait_for(lambda: stopped(p.pid), 10, "the child to be stopped")
        ch.check(alive=set())
        assert p.wait(timeout=10) == -signal.SIGKILL
        assert started == [(0, True)]
        assert [f["kind"] for f in recorded] == ["died", "restarted"]
    finally:
        p.kill()
        p.wait()
    # One that runs but stays away past SLOW_GRACE_S is hung: ended and replaced.
    q = sleeper()
    try:
        ch.agents[0] = ch.procs["agent-0"] = q
        ch.on_agent_down(0)
        assert q.poll() is None and 0 in ch.slow
        ch.slow[0] = 0.0  # its grace is over
        ch.check(alive=set())
        assert q.wait(timeout=10) == -signal.SIGKILL and len(started) == 2
        assert "hung" in recorded[-2]["detail"] and recorded[-1]["kind"] == "restarted"
    finally:
        q.kill()
        q.wait()
    assert children_mod.SLOW_GRACE_S >= 30  # much longer than the 1 s lease


@pytest.mark.slow
@pytest.mark.timeout(600)
def test_a_fleet_on_a_loaded_machine_ends_as_zuav_sim_with_no_restart(
        tmp_path: Path, up_runs) -> None:
    # Three busy loops beside the run (on 2 cores, with whatever else runs here).
    burners = [subprocess.Popen([sys.executable, "-c", "while True: pass"],
                                stdin=subprocess.DEVNULL) for _ in range(3)]
    try:
        out = tmp_path / "up"
        run = up_runs(out, *SMALL)
        rc, _, err = run.wait(timeout=500)
    finally:
        for b in burners:
            b.kill()
            b.wait()
    assert rc == 0, err[-3000:]
    meta = json.loads((out / "run.json").read_text())
    assert meta["status"] == "complete" and meta.get("restarts", {}) == {}, meta
    kinds = [f["kind"] for f in records(out / "recording.mcap", "/fault")]
    assert "died" not in kinds and "restarted" not in kinds, kinds
    assert (out / "episodes.jsonl").read_bytes() == \
        (sim(tmp_path / "sim", *SMALL) and (tmp_path / "sim" / "episodes.jsonl").read_bytes())


def test_an_env_that_ended_is_judged_by_its_episode_lines_not_by_a_clock(
        tmp_path: Path) -> None:
    # The env an earlier supervisor started is not our child: when it is gone, whether it
    # ended the run or died is for its episode lines to say (the supervisor then waits
    # for them, boundedly), however long a loaded machine took to notice. Ours tells us
    # by its exit code: 0 ended the run, anything else fails it.
    from zuav.nodes.procgroup import Adopted

    recorded: list[dict] = []
    ch, _ = children_of(tmp_path, recorded)
    p = sleeper()  # in our process group, as an adopted env is
    try:
        ch.procs["env"] = Adopted(p.pid)
        assert ch.check(alive=set()) is None and ch.env_ended() is None
    finally:
        p.kill()
        p.wait()
    assert ch.env_ended() == "unknown" and ch.check(alive=set()) is None
    for code, ended, failed in ((0, "cleanly", None),
                                (3, None, "the env process exited with code 3")):
        own = subprocess.Popen([sys.executable, "-c", f"raise SystemExit({code})"],
                               stdin=subprocess.DEVNULL)
        own.wait(timeout=60)
        ch.procs["env"] = own
        assert ch.env_ended() == ended and ch.check(alive=set()) == failed
    assert recorded == []


# -- start-up: slow agents are waited for, stopped ones are not ----------------------

HERE = Path(__file__).parent
SLOW_START = ["--uavs", "2", "--episodes", "1", "--steps", "10", "--scenario", "clusters",
              "--set", "scenario.users=50", "--set", 'run.plugins=["zuav_toy_plugin"]',
              "--set", "run.approach=toy_slow_start",
              "--set", "world.takeoff=[[100.0, 500.0], [300.0, 900.0]]",
              "--set", "mesh.start_timeout_s=4"]
"""Agent 1 takes `ZUAV_TOY_SLOW_START` seconds of CPU to start; the env's start timeout
is 4 s, far less."""


@pytest.fixture
def busy_machine():
    """Two busy loops for the test's length: a machine made busy on purpose."""
    hogs = [subprocess.Popen([sys.executable, "-c", "while True: pass"],
                             stdin=subprocess.DEVNULL) for _ in range(2)]
    yield
    for h in hogs:
        h.kill()
        h.wait(timeout=10)


def _slow_env(monkeypatch: pytest.MonkeyPatch, seconds: float) -> None:
    monkeypatch.setenv("PYTHONPATH", os.pathsep.join(
        [str(HERE), *filter(None, [os.environ.get("PYTHONPATH")])]))
    monkeypatch.setenv("ZUAV_TOY_SLOW_START", f"1:{seconds:g}")


@pytest.mark.slow
def test_the_start_waits_for_an_agent_still_starting_on_a_busy_machine(
        tmp_path: Path, up_runs, busy_machine, monkeypatch: pytest.MonkeyPatch) -> None:
    _slow_env(monkeypatch, 20)  # 20 s of CPU: at least 20 s, five start timeouts
    run = up_runs(tmp_path / "up", *SLOW_START, quiet=False)
    rc, _, err = run.wait(timeout=600)
    assert rc == 0, err[-3000:]
    assert json.loads((tmp_path / "up" / "run.json").read_text())["status"] == "complete"
    said = [x for x in err.splitlines() if x.startswith("waiting for agents 1: still")]
    assert said and "still starting" in said[0], err[-3000:]
    assert len(said) <= 10, said  # every 15 s, not every look


@pytest.mark.slow
def test_the_start_fails_for_an_agent_stopped_before_it_joined(
        tmp_path: Path, up_runs, monkeypatch: pytest.MonkeyPatch) -> None:
    from zuav.nodes.procgroup import cpu_ticks, node_pids

    _slow_env(monkeypatch, 600)
    run = up_runs(tmp_path / "up", *SLOW_START)
    # Once agent 1 is busy starting (a second of CPU), stop it: it will never join.
    pid = wait_for(lambda: next((p for p in node_pids(run.pgid, "agent", 1)
                                 if (cpu_ticks(p) or 0) >= os.sysconf("SC_CLK_TCK")), None),
                   240, "agent 1 starting")
    os.kill(pid, signal.SIGSTOP)
    try:
        rc, _, err = run.wait(timeout=240)
    finally:
        if state(pid):
            os.kill(pid, signal.SIGCONT)
    assert rc == 1
    failed = [x for x in err.splitlines() if "never joined" in x]
    assert failed and "agents 1 " in failed[0] and "mesh.start_timeout_s" in failed[0], \
        err[-3000:]
