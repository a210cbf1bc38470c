"""Kill the supervisor of a running `zuav up`: the launcher starts a new one that adopts
the run (its env and agents, its run directory, a new recording segment), and the run
goes on. Real processes; each test kills only processes of the run it started (by pid,
found in that run's process group)."""

from __future__ import annotations

import json
import os
import signal
import threading
from pathlib import Path

import pytest
import zenoh
from click.testing import CliRunner
from meshrun import SMALL, ZuavUp, episode_lines, records, sim, wait_for

from zuav.cli import cli
from zuav.mesh import codec, keys
from zuav.mesh.identity import unverified_body
from zuav.mesh.messages import Episode, WorldState
from zuav.mesh.session import make_config
from zuav.nodes.procgroup import in_group, node_pids
from zuav.run import checkpoint
from zuav.run.recording import read_messages

pytestmark = pytest.mark.slow

STEPS = 100
EPISODES = 5
# A checkpoint every other episode: episode 1's is the one a dead supervisor misses.
ARGS = [*SMALL, "--episodes", str(EPISODES), "--steps", str(STEPS),
        "--set", "mesh.checkpoint_every=2"]


class Watch:
    """The run's world states and episode lines, as a process of the mesh sees them."""

    def __init__(self, run: ZuavUp, run_id: str) -> None:
        conf = make_config("peer", connect=run.endpoints(), listen=["tcp/127.0.0.1:0"],
                           scouting_delay_ms=0)
        self.session = zenoh.open(conf)
        self.lock = threading.Lock()
        self.ticks: list[tuple[int, int]] = []
        self.lines: list[int] = []
        self.run_id = run_id

        def on_world(s: zenoh.Sample) -> None:
            w = codec.decode(unverified_body(s.payload.to_bytes()), WorldState)
            with self.lock:
                self.ticks.append((w.episode, w.tick))

        def on_episode(s: zenoh.Sample) -> None:
            e = codec.decode(unverified_body(s.payload.to_bytes()), Episode)
            with self.lock:
                self.lines.append(e.episode)

        self.subs = [self.session.declare_subscriber(keys.world(run_id), on_world),
                     self.session.declare_subscriber(keys.episode(run_id), on_episode)]

    def saw_tick(self, episode: int, tick: int) -> bool:
        with self.lock:
            return bool(self.ticks) and self.ticks[-1] >= (episode, tick)

    def saw_line(self, episode: int) -> bool:
        with self.lock:
            return episode in self.lines

    def close(self) -> None:
        for s in self.subs:
            s.undeclare()
        self.session.close()


def world_ticks(path: Path) -> list[tuple[int, int]]:
    return [(d["episode"], d["tick"]) for _, _, d in read_messages(path, ["/world"])]


def the_supervisor(run: ZuavUp, other_than: int | None = None) -> int:
    def one() -> int | None:
        pids = [p for p in node_pids(run.pgid, "supervisor") if p != other_than]
        return pids[0] if len(pids) == 1 else None
    return wait_for(one, 60, "the supervisor process")


def adoptions(out: Path) -> list[dict]:
    try:
        return json.loads((out / "run.json").read_text()).get("adoptions") or []
    except (OSError, ValueError):
        return []


def test_a_killed_supervisor_is_replaced_and_the_run_goes_on(tmp_path: Path, up_runs) -> None:
    out = tmp_path / "up"
    run = up_runs(out, *ARGS)
    watch = Watch(run, run.run_id())
    try:
        # Near the end of episode 1, freeze the supervisor, let the env publish the
        # episode's line (which the frozen supervisor never handles), then kill it: the
        # new supervisor must fetch that line from the env.
        wait_for(lambda: watch.saw_tick(1, STEPS - 10), 180, "episode 1's last ticks",
                 step=0.005)
        victim = the_supervisor(run)
        os.kill(victim, signal.SIGSTOP)
        wait_for(lambda: watch.saw_line(1), 60, "episode 1's line")
        os.kill(victim, signal.SIGKILL)
    finally:
        watch.close()
    rc, _, err = run.wait(timeout=300)
    assert rc == 0, err[-3000:]
    assert "the supervisor died (killed by SIGKILL); a new one adopts the run" in err
    wait_for(lambda: run.members() == [], 10, "every process of the run to end")

    # episodes.jsonl is that of a run never interrupted: no line lost, none repeated.
    sim(tmp_path / "sim", *ARGS)
    assert (out / "episodes.jsonl").read_bytes() == \
        (tmp_path / "sim" / "episodes.jsonl").read_bytes()
    meta = json.loads((out / "run.json").read_text())
    assert meta["status"] == "complete" and meta["supervisor_restarts"] == 1
    [adopted] = meta["adoptions"]
    assert adopted["episodes_written_before"] == 1  # episode 0's line, by the first one
    assert adopted["episodes_fetched"][:1] == [1]  # published while no supervisor ran
    assert adopted["agents_adopted"] == [0, 1, 2, 3] and adopted["agents_lost"] == []
    assert meta["restarts"] == {}

    # Two segments, each readable: the killed one from the start (up to its last whole
    # chunk), the new one from the tick it started at to the end, each tick once.
    every = [(e, t) for e in range(EPISODES) for t in range(STEPS + 1)]
    first = world_ticks(out / "recording.mcap")
    assert first and first == every[:len(first)]
    second = world_ticks(out / "recording-1.mcap")
    assert second[0] == tuple(adopted["first_tick"])
    assert second == every[every.index(second[0]):]
    missing = [x for x in every if x not in set(first) | set(second) and x[1] > 0]
    assert (1, STEPS) in missing  # at least the frozen window
    faults = records(out / "recording-1.mcap", "/fault")
    # Episode 1's snapshots, asked for by the new supervisor, may be overtaken by the next
    # collection; a snapshot of that episode or a later one does, so no checkpoint is
    # missed (issue #13: a fault only for a UAV left with nothing as new).
    assert [f["kind"] for f in faults] == ["supervisor_restarted"]

    # The new supervisor collected the checkpoints (episode 1's, missed by the dead one,
    # and the last), and wrote the policies.
    for j in range(4):
        latest = (out / "checkpoints" / f"uav-{j}" / "latest").read_text()
        assert latest == f"ep-{EPISODES - 1}.pt"
    assert json.loads((out / "policies" / "manifest.json").read_text())["uavs"] == 4

    r = CliRunner().invoke(cli, ["inspect", str(out)])
    assert r.exit_code == 0, r.output
    assert "recording: recording.mcap, recording-1.mcap" in r.output
    assert f"ticks missing from the recording: {len(missing)} (" in r.output
    assert "supervisor restarts: 1" in r.output and "faults: supervisor_restarted 1" in r.output


def test_a_supervisor_killed_while_writing_a_checkpoint_leaves_the_previous_one(
        tmp_path: Path, up_runs) -> None:
    # A checkpoint after every episode, of larger networks (about 1 MB: the write and
    # its fsync take some milliseconds); the supervisor is killed the moment a
    # checkpoint's temporary file appears, before it is renamed into place.
    out = tmp_path / "up"
    # Longer than the test: it is stopped (Ctrl-C) once the restarted agent is back, so
    # that however slow that restart is, the run is still going when it comes back.
    run = up_runs(out, *SMALL, "--episodes", "100000", "--steps", "40",
                  "--set", "mesh.checkpoint_every=1", "--set", "mesh.keep_checkpoints=10",
                  "--set", "agent.hidden=[256, 256]")
    folders = [out / "checkpoints" / f"uav-{j}" for j in range(4)]
    wait_for(lambda: all((f / "latest").exists() for f in folders), 180,
             "the checkpoints of episode 0")

    def temporary() -> Path | None:
        for f in folders:
            try:
                for entry in os.scandir(f):
                    if entry.name.startswith(".ep-") and entry.name.endswith(".pt.tmp"):
                        return Path(entry.path)
            except FileNotFoundError:
                pass
        return None

    caught = None
    victim = None
    for attempt in range(3):  # the write may be done before the signal lands: again
        victim = the_supervisor(run, other_than=victim)
        wait_for(lambda n=attempt: len(adoptions(out)) == n, 60, "the new supervisor")
        tmp = wait_for(temporary, 120, "a checkpoint being written", step=0.0005)
        os.kill(victim, signal.SIGKILL)
        wait_for(lambda v=victim: not in_group(v, run.pgid), 10, "the supervisor to die")
        if tmp.exists():  # killed before the rename: a torn or uncommitted write
            caught = tmp
            break
    assert caught is not None, "never caught a checkpoint write in 3 tries"
    uav = int(caught.parent.name.removeprefix("uav-"))
    episode = int(caught.name.removeprefix(".ep-").removesuffix(".pt.tmp"))
    # The previous checkpoint is still the latest, whole; the adopting supervisor takes it.
    previous = (caught.parent / "latest").read_text()
    before = int(previous.removeprefix("ep-").removesuffix(".pt"))
    assert 0 <= before < episode
    checkpoint.decode((caught.parent / previous).read_bytes(), source=previous, uav=uav)
    wait_for(lambda: len(adoptions(out)) == attempt + 1, 60, "the adopting supervisor")
    assert adoptions(out)[-1]["checkpoints"][str(uav)] == before
    # The torn write was cleared away, never loaded. (The file may be there again: the
    # adopting supervisor collects that episode's checkpoint, through the same name.)
    assert str(caught.relative_to(out)) in adoptions(out)[-1]["torn_writes_removed"]

    # The adopting supervisor restarts that UAV's agent (which an earlier supervisor
    # started) from a whole checkpoint: its weights are those of the file.
    [agent] = node_pids(run.pgid, "agent", uav)
    killed_in = len(episode_lines(out))  # the episode under way
    os.kill(agent, signal.SIGKILL)
    # It is back once an episode begun after the kill had no missed action at all; its
    # statistics of its first episode since the restart (with what it restored) went out
    # at that episode's end, two episode lines before the run is stopped.
    back = wait_for(lambda: next((e["episode"] for e in episode_lines(out)[killed_in + 1:]
                                  if e["missed_actions"] == 0), None),
                    300, "an episode with the restarted agent in every tick")
    wait_for(lambda: len(episode_lines(out)) > back + 2, 120, "two episodes more")
    os.kill(run.proc.pid, signal.SIGINT)
    rc, _, err = run.wait(timeout=60)
    assert rc == 130, err[-3000:]
    wait_for(lambda: run.members() == [], 10, "every process of the run to end")
    meta = json.loads((out / "run.json").read_text())
    assert meta["status"] == "interrupted" and meta["supervisor_restarts"] == attempt + 1
    assert meta["restarts"] == {str(uav): 1}
    segment = out / adoptions(out)[-1]["segment"]
    # (A snapshot the restarting agent could not give in time is recorded as missed too,
    # since #13: that is not part of the restart's story.)
    assert [(f["kind"], f["uav"]) for f in records(segment, "/fault")
            if f["kind"] != "checkpoint_missed"][-2:] == [("died", uav), ("restarted", uav)]
    [restored] = [s["stats"] for s in records(segment, "/stats")
                  if s["uav"] == uav and "restored_episode" in s["stats"]]
    assert restored["restored_episode"] >= before
    _, state = checkpoint.decode(
        (caught.parent / f"ep-{restored['restored_episode']}.pt").read_bytes(), source="file")
    assert restored["restored_digest"] == checkpoint.digest(state)
    # Every checkpoint file is whole.
    for f in folders:
        for ck in f.glob("ep-*.pt"):
            checkpoint.decode(ck.read_bytes(), source=str(ck), uav=int(f.name[4:]))
        assert not list(f.glob(".*.tmp"))
