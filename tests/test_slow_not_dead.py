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
