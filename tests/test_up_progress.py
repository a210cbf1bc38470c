"""What `zuav up` says on stderr (not a terminal: plain lines), the learning record it
writes (the same as `zuav sim`'s), and the way out after repeated Ctrl-C."""

from __future__ import annotations

import io
import json
import os
import signal
import sys
from pathlib import Path

import pytest
from meshrun import SMALL, sim, wait_for

pytestmark = pytest.mark.slow


def test_up_says_its_phases_and_writes_the_same_learning_record_as_sim(
        tmp_path: Path, up_runs) -> None:
    run = up_runs(tmp_path / "up", *SMALL, quiet=False)
    rc, out, err = run.wait(timeout=240)
    assert rc == 0, err[-3000:]
    assert run.members() == [], "processes left behind"
    for phase in ("4 UAVs, dacemad, clusters, 2 episodes x 30 steps, training",
                  "Ctrl-C stops it, `zuav up --resume", "starting the router",
                  "starting the supervisor, the env and the agents (each loads torch)",
                  "the env joined", "agents joined: 4/4"):
        assert phase in err, (phase, err[-3000:])
    sim(tmp_path / "sim", *SMALL)
    up_learning = (tmp_path / "up" / "learning.jsonl").read_bytes()
    assert up_learning == (tmp_path / "sim" / "learning.jsonl").read_bytes()
    episodes = [json.loads(x) for x in (tmp_path / "up" / "episodes.jsonl").read_text()
                .splitlines()]
    learning = [json.loads(x) for x in up_learning.decode().splitlines()]
    plain = [x for x in err.splitlines() if x.startswith("episode ")]
    assert len(plain) == 2, err[-3000:]
    for k, (line, learn) in enumerate(zip(episodes, learning, strict=True)):
        assert plain[k].startswith(f"episode {k + 1}/2: CDR {line['cdr']:.3f}")
        assert f"epsilon {learn['fleet']['epsilon']:.4g}" in plain[k]
    assert f"2 episodes, last CDR {episodes[-1]['cdr']:.3f}" in out


def test_repeated_ctrl_c_ends_with_130(tmp_path: Path, up_runs) -> None:
    # Greedy (agents without torch start sooner), and longer than the test waits.
    run = up_runs(tmp_path / "up", *SMALL, "--episodes", "100000", "--greedy", quiet=False)
    wait_for(lambda: (tmp_path / "up" / "episodes.jsonl").exists()
             and (tmp_path / "up" / "episodes.jsonl").stat().st_size > 0, 180,
             "the first episode")
    before = len(run.members())
    # Ctrl-C in a terminal: SIGINT to the whole process group, three times, each once
    # the previous one has ended something.
    os.killpg(run.pgid, signal.SIGINT)
    for _ in range(2):
        n = len(run.members())
        wait_for(lambda n=n: len(run.members()) < n or run.proc.poll() is not None, 30,
                 "a process to end")
        if run.proc.poll() is None:
            os.killpg(run.pgid, signal.SIGINT)
    rc, _, err = run.wait(timeout=60)
    assert rc == 130, err[-3000:]
    # A greedy DQN fleet's agents load no torch, and start-up does not say they do.
    assert "starting the supervisor, the env and the agents\n" in err, err[-3000:]
    assert before >= 7
    assert err.count("stopping: ") == 1, err[-3000:]  # once, not per process ended
    assert "Traceback" not in err
    wait_for(lambda: run.members() == [], 10, "every process of the run to end")
    assert run.run_json()["status"] == "interrupted"


def test_stopping_is_said_once(capsys) -> None:
    from zuav.progress import Stopping

    left = iter([12, 11, 7, 3, 0])
    stopping = Stopping(lambda: next(left))
    for _ in range(5):
        stopping()
    assert capsys.readouterr().err == "stopping: 12 processes left\n"


def test_counts_read_as_english() -> None:
    from zuav.progress import ordinal, plural

    assert [ordinal(n) for n in (1, 2, 3, 4, 5, 11, 12, 13, 21, 22, 23, 101, 111, 112)] == [
        "1st", "2nd", "3rd", "4th", "5th", "11th", "12th", "13th", "21st", "22nd", "23rd",
        "101st", "111th", "112th"]
    assert (plural(1, "agent"), plural(2, "agent")) == ("1 agent", "2 agents")
    from conftest import make_settings

    from zuav.progress import what_runs

    one = what_runs(make_settings(world__uavs=1, run__episodes=1, run__steps=1))
    assert one.startswith("1 UAV, ") and "1 episode x 1 step, " in one, one


def test_the_estimate_waits_for_learning_only_of_an_approach_that_learns() -> None:
    # Whether an approach learns is asked of its registry entry, not of a name list.
    from conftest import make_settings

    from zuav import registry
    from zuav.agents.hover import HoverAgent
    from zuav.progress import Bar

    s = make_settings(run__approach="dacemad")
    assert Bar(s, quiet=True).learn_from == s.agent.batch_size
    registry.register_approach("still", "Still", HoverAgent, torch="never", learns=False)
    try:
        assert Bar(make_settings(run__approach="still"), quiet=True).learn_from == 0
        assert Bar(make_settings(run__approach="hover"), quiet=True).learn_from == 0
    finally:
        del registry.APPROACHES["still"]


class _Writes(io.RawIOBase):
    """A raw stream that keeps each write: what a pipe's reader gets, write by write."""

    def __init__(self) -> None:
        self.writes: list[bytes] = []

    def writable(self) -> bool:
        return True

    def write(self, b) -> int:  # type: ignore[override]
        if len(b):  # (an empty write reaches no reader)
            self.writes.append(bytes(b))
        return len(b)


def test_a_line_said_is_one_write_on_a_shared_stderr(monkeypatch) -> None:
    # A process's stderr on a pipe (the launcher's, shared by every process of the run)
    # is unbuffered and writes through: print's text and newline are two writes, which
    # another process's line can come between.
    from zuav.progress import say

    raw = _Writes()
    monkeypatch.setattr(sys, "stderr", io.TextIOWrapper(raw, write_through=True))
    line = "zuav agent 1: the env stopped the run (agents missing); leaving"
    print(line, file=sys.stderr, flush=True)
    assert raw.writes == [line.encode(), b"\n"]  # what say is there for
    raw.writes.clear()
    say(line)
    assert raw.writes == [line.encode() + b"\n"]
