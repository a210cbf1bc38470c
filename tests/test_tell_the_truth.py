"""Issue #13, items 6 and 9: run.json and `zuav inspect` tell the truth over a run's
parts (a restart, a kill of everything, a resume), the segments of a killed supervisor
read with zuav.run.recording and with the plain `mcap` library, and `mesh.record_every`
records less. Real processes; each test kills only processes of the run it started."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
from pathlib import Path

import pytest
import zenoh
from click.testing import CliRunner
from mcap.reader import NonSeekingReader
from meshrun import SMALL, wait_for

from zuav.cli import cli
from zuav.mesh import identity, keys
from zuav.mesh.session import make_config
from zuav.nodes.procgroup import node_pids
from zuav.run.recording import read_messages

pytestmark = [pytest.mark.slow, pytest.mark.timeout(900)]


def meta_of(out: Path) -> dict:
    try:
        return json.loads((out / "run.json").read_text())
    except (OSError, ValueError):
        return {}


def ticks_of(path: Path) -> set[tuple[int, int]]:
    return {(d["episode"], d["tick"]) for _, _, d in read_messages(path, ["/world"])
            if d["tick"] > 0}


def test_restarts_resumes_and_replaced_ticks_are_reported_across_parts(
        tmp_path: Path, up_runs) -> None:
    # A long run (never let to end: each part is stopped by the test, so that no step
    # races the run's end): agent 1 killed and restarted, everything killed, --resume,
    # then Ctrl-C. run.json must still count the restart, name the checkpoints loaded,
    # and count the ticks over both segments, those recorded again as replaced.
    out = tmp_path / "up"
    args = [*SMALL, "--episodes", "500", "--steps", "30", "--set", "mesh.checkpoint_every=1"]
    run = up_runs(out, *args)
    ckpt = out / "checkpoints"
    wait_for(lambda: all((ckpt / f"uav-{j}" / "latest").exists() for j in range(4)), 300,
             "a checkpoint of every UAV")
    [victim] = node_pids(run.pgid, "agent", 1)
    os.kill(victim, signal.SIGKILL)
    # The restarted agent loaded a checkpoint: run.json says which (its own first
    # statistics, at the end of its first episode back).
    wait_for(lambda: any(r["uav"] == 1 for r in meta_of(out).get("restored") or []), 300,
             "the restarted agent to load its checkpoint")
    first = meta_of(out)
    assert first["restarts"] == {"1": 1}
    [loaded] = [r["episode"] for r in first["restored"] if r["uav"] == 1]
    assert 0 <= loaded <= int((ckpt / "uav-1" / "latest").read_text()[3:-3])
    os.killpg(run.pgid, signal.SIGKILL)  # everything, in the middle of an episode
    wait_for(lambda: run.members() == [] and run.proc.poll() is not None, 15,
             "the killed run to be gone")
    found = len((out / "episodes.jsonl").read_text().splitlines())

    second = up_runs(out, "--resume", str(out))
    wait_for(lambda: meta_of(out).get("resumes"), 300, "the resumed part to start")
    [resume] = meta_of(out)["resumes"]
    first_episode = resume["first_episode"]
    assert meta_of(out)["episodes_done"] == first_episode  # not the killed part's count
    # Past the episodes it found (a UAV behind in checkpoints makes it run some again):
    # a resume stopped short of them would put the directory back as it found it.
    wait_for(lambda: len((out / "episodes.jsonl").read_text().splitlines())
             > max(first_episode, found), 600, "the resumed part past the killed one")
    wait_for(lambda: len([r for r in meta_of(out)["restored"] if r["time"] >= resume["time"]])
             >= 4, 120, "the first statistics of every resumed agent")
    os.killpg(second.pgid, signal.SIGINT)  # Ctrl-C
    rc, _, err = second.wait(timeout=120)
    meta = meta_of(out)
    assert meta["status"] == "interrupted", (meta, err[-3000:])
    # The restart before the resume is still counted (the budget is the new part's).
    assert meta["restarts"] == {"1": 1} and meta["restarts_before_resume"] == {"1": 1}
    assert resume["segment"] == "recording-1.mcap" and first_episode >= 1
    # Every agent of the resumed part loaded the checkpoint of the episode before it.
    at_resume = {r["uav"]: r["episode"] for r in meta["restored"] if r["time"] >= resume["time"]}
    assert at_resume == dict.fromkeys(range(4), first_episode - 1)

    # ticks_recorded: the distinct ticks of both segments; ticks_replaced: those of the
    # killed segment that the resumed part recorded again.
    killed, resumed = ticks_of(out / "recording.mcap"), ticks_of(out / "recording-1.mcap")
    assert min(resumed) == (first_episode, 1)
    assert meta["ticks_recorded"] == len(killed | resumed)
    assert meta["ticks_replaced"] == len(killed & resumed)
    assert meta["segments"]["recording-1.mcap"]["closed"]
    # The killed segment read with the plain mcap library, as docs/reliability.md says:
    # from the start, up to the exception its torn end raises.
    plain = set()
    with open(out / "recording.mcap", "rb") as f:
        try:
            for _, _, m in NonSeekingReader(f, record_size_limit=1 << 30).iter_messages(
                    topics=["/world"], log_time_order=False):
                d = json.loads(m.data)
                if d["tick"] > 0:
                    plain.add((d["episode"], d["tick"]))
        except Exception:  # noqa: BLE001 - the torn end
            pass
    assert plain == killed

    r = CliRunner().invoke(cli, ["inspect", str(out)])
    assert r.exit_code == 0, r.output
    if meta["ticks_replaced"]:
        assert f"ticks replaced (recorded again by a later segment, the run resumed): " \
               f"{meta['ticks_replaced']} of recording.mcap (" in r.output, r.output
    assert "restarts: UAV 1 x1 over 2 parts (resumed 1x)" in r.output, r.output
    assert "checkpoints loaded (by restarted or resumed agents): " in r.output, r.output
    # Episodes counted from 1, as the progress lines count them.
    assert f"UAV 1: episodes {loaded + 1}, {first_episode}" in r.output, r.output


def test_record_every_records_every_nth_tick(tmp_path: Path, up_runs) -> None:
    out = tmp_path / "up"
    run = up_runs(out, *SMALL, "--greedy", "--set", "mesh.record_every=5")
    rc, _, err = run.wait(timeout=300)
    assert rc == 0, err[-3000:]
    world = [(d["episode"], d["tick"]) for _, _, d in
             read_messages(out / "recording.mcap", ["/world"])]
    assert world == [(e, t) for e in range(2) for t in range(0, 31, 5)]
    actions = {d["tick"] for _, _, d in read_messages(out / "recording.mcap", ["/action"])}
    assert actions and all(t % 5 == 0 for t in actions)
    assert meta_of(out)["ticks_recorded"] == 12
    r = CliRunner().invoke(cli, ["inspect", str(out)])
    assert "ticks recorded: 12 in 2 episodes, every 5th tick of each" in r.output, r.output
    assert "missing" not in r.output
    r = CliRunner().invoke(cli, ["config"])
    assert "record_every = 1" in r.output


def test_an_ask_for_a_checkpoint_is_not_a_restore(tmp_path: Path, up_runs) -> None:
    # Whoever holds UAV 1's key may ask for its checkpoint, and is answered; no agent
    # restored anything, so neither run.json nor `zuav inspect` may say one did. UAV 3's
    # agent is started by hand once the ask is answered: until it joins, the run waits.
    out = tmp_path / "up"
    run = up_runs(out, *SMALL, "--greedy", "--local-agents", "0-2")
    run_id = run.run_id()
    wait_for(lambda: (out / "keys" / "uav-3.key").exists(), 60, "the run's credentials")
    one = identity.load(out / "keys" / "uav-1.key", principal="uav/1")
    key = keys.checkpoint(run_id, 1)
    conf = make_config("peer", listen=["tcp/127.0.0.1:0"], connect=run.endpoints(),
                       scouting_delay_ms=0)
    with zenoh.open(conf) as session:
        def answered() -> bool:  # each ask fresh (a replayed one is refused)
            return any(r.ok is not None for r in
                       session.get(key, payload=one.seal_query(key), timeout=2.0))
        wait_for(answered, 240, "the supervisor to answer the checkpoint ask")
    hand = subprocess.Popen(
        [sys.executable, "-m", "zuav", "agent", "--run", run_id, "--uav", "3", "--no-torch",
         "--key", str(out / "keys" / "uav-3.key"), *run.connect_args()],
        stdin=subprocess.DEVNULL, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    try:
        rc, _, err = run.wait(timeout=300)
        assert hand.wait(timeout=60) == 0
    finally:
        if hand.poll() is None:
            hand.kill()
            hand.wait(timeout=10)
    assert rc == 0, err[-3000:]
    meta = meta_of(out)
    assert meta["status"] == "complete"
    assert "restored" not in meta, meta["restored"]
    assert meta["checkpoint_asks"]["1"] >= 1 and set(meta["checkpoint_asks"]) == {"1"}
    r = CliRunner().invoke(cli, ["inspect", str(out)])
    assert r.exit_code == 0 and "restarts: none" in r.output, r.output
    assert "checkpoints loaded" not in r.output, r.output
