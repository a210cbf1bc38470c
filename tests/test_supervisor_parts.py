"""The supervisor's parts and the run-directory helpers they use, each on its own: the
episode ledger, the fault log, the atomic writer's temporary files, RunDir as a context
manager, and the recording's segments (also of a killed writer)."""

from __future__ import annotations

import json
import subprocess
import sys
from contextlib import nullcontext
from pathlib import Path
from types import SimpleNamespace

import pytest
from click.testing import CliRunner

from zuav.cli import cli
from zuav.config import Settings
from zuav.errors import InputError
from zuav.inspect import format_summary, summarize
from zuav.mesh.messages import Episode
from zuav.nodes.faults import FaultLog
from zuav.nodes.ledger import EpisodeLedger
from zuav.run.files import remove_torn_temps, temp_name, write_atomic
from zuav.run.recording import Recorder, read_messages, segment_path, segments
from zuav.run.resume import Resume
from zuav.run.runlog import RunDir, checkpoint_file, read_episodes


def episode(e: int) -> Episode:
    return Episode(run="r1", episode=e, metrics={"episode": e, "cdr": 0.5})


def test_the_ledger_writes_each_line_once_and_in_order() -> None:
    written: list[int] = []
    store = [episode(1)]  # what the env answers when asked
    fetches: list[int] = []

    def fetch() -> list[Episode]:
        fetches.append(len(written))
        return list(store)

    ledger = EpisodeLedger(0, fetch)

    def take(e: int) -> None:
        written.extend(x.episode for x in ledger.on_episode(episode(e)))  # what it released

    take(0)
    assert written == [0] and fetches == []
    take(2)  # overtook episode 1: held, and the env is asked
    assert written == [0, 1, 2] and fetches == [1] and ledger.fetched == [1]
    for e in (0, 1, 2):
        take(e)  # repeats change nothing
    assert written == [0, 1, 2] and ledger.done == 3 and not ledger.held


def test_a_resumed_ledger_starts_at_its_first_episode() -> None:
    written: list[int] = []
    ledger = EpisodeLedger(5, list)
    for e in (4, 5):
        written.extend(x.episode for x in ledger.on_episode(episode(e)))
    assert written == [5]


def test_faults_count_in_the_episode_going_on() -> None:
    recorded: list[tuple[str, dict]] = []
    faults = FaultLog(lambda kind, msg: recorded.append((kind, msg)), episode=2)
    faults.on_fault("died", 1, "exit code -9")
    faults.at_episode(1)  # an older world state moves nothing
    faults.on_fault("restarted", 1)
    faults.at_episode(3)
    faults.on_fault("died", 0)
    assert faults.take_counts(2) == {"died": 1, "restarted": 1}
    assert faults.take_counts(2) == {}  # taken once
    assert faults.take_counts(3) == {"died": 1}
    assert [(k, m["kind"], m["uav"], m["episode"]) for k, m in recorded] == [
        ("fault", "died", 1, 2), ("fault", "restarted", 1, 2), ("fault", "died", 0, 3)]


def test_torn_temporary_files_are_the_writers_own(tmp_path: Path) -> None:
    target = tmp_path / "uav-0" / "ep-3.pt"
    write_atomic(target, b"whole")
    temp_name(target).write_bytes(b"torn")  # a crash between write and rename
    (tmp_path / "uav-0" / "latest").write_text("ep-3.pt")
    assert remove_torn_temps(tmp_path / "uav-0") == [temp_name(target)]
    assert sorted(p.name for p in (tmp_path / "uav-0").iterdir()) == ["ep-3.pt", "latest"]
    assert target.read_bytes() == b"whole"
    write_atomic(tmp_path / "run.json", "text\n")
    assert (tmp_path / "run.json").read_text() == "text\n"


def small_settings() -> Settings:
    s = Settings()
    s.world.uavs, s.run.episodes, s.run.steps, s.scenario.name = 2, 1, 2, "clusters"
    return s.validate()


@pytest.mark.parametrize("raised, status, error", [
    (None, "complete", None),
    (KeyboardInterrupt(), "interrupted", None),
    (SystemExit(130), "interrupted", None),
    (RuntimeError("disk full"), "failed", "RuntimeError: disk full"),
])
def test_the_run_directory_status_is_how_its_block_ended(
        tmp_path: Path, raised: BaseException | None, status: str, error: str | None) -> None:
    path = tmp_path / "run"
    with pytest.raises(type(raised)) if raised else nullcontext():
        with RunDir.create(path, small_settings(), "r1") as run:
            run.write_episode({"episode": 0, "cdr": 1.0})
            if raised:
                raise raised
    meta = json.loads((path / "run.json").read_text())
    assert meta["status"] == status and meta.get("error") == error
    assert meta["episodes_done"] == 1


def test_a_run_directory_closed_in_its_block_keeps_that_status(tmp_path: Path) -> None:
    with RunDir.create(tmp_path / "run", small_settings(), "r1") as run:
        run.close("failed", "the env stopped the run")
    meta = json.loads((tmp_path / "run" / "run.json").read_text())
    assert meta["status"] == "failed" and meta["error"] == "the env stopped the run"


@pytest.mark.parametrize("how", ["removed", "replaced"])
def test_a_run_directory_removed_under_its_writer_stops_it_and_is_not_made_again(
        tmp_path: Path, how: str) -> None:
    # `rm -rf RUN_DIR` (or a new directory put in its place) while the run goes: the
    # next episode's end raises RunDirGone, a storage error (one line, no restart), and
    # closing writes no run.json: nothing is made again at the path, nor written into
    # the directory that took its place.
    import shutil

    from zuav.run.files import RunDirGone, describe_os_error, is_storage_error

    path = tmp_path / "run"
    with pytest.raises(RunDirGone) as e:
        with RunDir.create(path, small_settings(), "r1") as run:
            run.write_episode({"episode": 0, "cdr": 1.0})
            assert not run.gone()
            if how == "removed":
                shutil.rmtree(path)
            else:
                path.rename(tmp_path / "moved")
                path.mkdir()
            assert run.gone()
            run.write_episode({"episode": 1, "cdr": 1.0})
    assert is_storage_error(e.value)
    assert describe_os_error(e.value) == (f"{path}: the run directory was removed or replaced "
                                          "while the run was going; the run stops (ENOENT)")
    assert not path.exists() if how == "removed" else list(path.iterdir()) == []
    if how == "replaced":  # the moved directory kept what was written before
        assert read_episodes(tmp_path / "moved") == [{"episode": 0, "cdr": 1.0}]


def test_segments_are_listed_in_the_order_they_were_written(tmp_path: Path) -> None:
    for n in (0, 1, 2, 10):
        (tmp_path / ("recording.mcap" if n == 0 else f"recording-{n}.mcap")).write_bytes(b"")
    (tmp_path / "recording-x.mcap").write_bytes(b"")  # not a segment's name
    assert [p.name for p in segments(tmp_path)] == [
        "recording.mcap", "recording-1.mcap", "recording-2.mcap", "recording-10.mcap"]
    assert segment_path(tmp_path).name == "recording-3.mcap"
    assert segments(tmp_path / "nowhere") == []


def test_a_killed_writers_segment_reads_up_to_its_last_flush(tmp_path: Path) -> None:
    rec = Recorder.for_run(tmp_path, "r1", "[run]\n")
    assert rec.path.name == "recording.mcap"
    for e in range(3):
        rec.write("episode", episode(e), log_time_ns=1000 + e)
    rec.flush()
    rec.write("episode", episode(3), log_time_ns=2000)  # not flushed: lost with the writer
    copy = tmp_path / "recording-1.mcap"  # as a killed writer leaves it: no summary, and
    copy.write_bytes(rec.path.read_bytes() + b"\x06\x40\x00")  # a torn record at the end
    rec.close()
    got = [m["episode"] for _, _, m in read_messages(copy, ["/episode"])]
    assert got == [0, 1, 2]
    whole = [m["episode"] for _, _, m in read_messages(rec.path, ["/episode"])]
    assert whole == [0, 1, 2, 3]
    window = [m["episode"] for _, _, m in read_messages(rec.path, ["/episode"], 1001, 2000)]
    assert window == [1, 2]
    assert [m["episode"] for _, _, m in read_messages(copy, ["/episode"], 1001, 1002)] == [1]


def killed_run(tmp_path: Path) -> Path:
    """A run directory of 2 UAVs and 3 episodes killed after episode 1 (0-based), with
    checkpoints of episode 0."""
    path = tmp_path / "run"
    s = small_settings()
    s.run.episodes = 3
    run = RunDir.create(path, s, "r1")
    for e in (0, 1):
        run.write_episode({"episode": e, "cdr": 1.0, "ee_bits_per_joule": 2.0,
                           "energy_j": 3.0})
    run.close("interrupted")
    for j in (0, 1):
        write_atomic(checkpoint_file(path, j, 0), b"")
    return path


def test_resume_plans_from_the_last_common_checkpoint_and_writes_only_on_apply(
        tmp_path: Path) -> None:
    path = killed_run(tmp_path)
    before = (path / "episodes.jsonl").read_bytes()
    plan = Resume.plan(path)
    assert (plan.run_id, plan.first_episode) == ("r1", 1)
    assert (path / "episodes.jsonl").read_bytes() == before
    plan.apply()
    assert [x["episode"] for x in read_episodes(path)] == [0]


def snapshot(path: Path) -> dict[str, bytes]:
    return {str(f.relative_to(path)): f.read_bytes() for f in sorted(path.rglob("*"))
            if f.is_file()}


def test_a_checkpoint_follows_the_first_episode_and_by_default_every_one() -> None:
    # A run stopped after any finished episode has a checkpoint of it to go on from.
    s = Settings()
    assert all(s.is_checkpoint_episode(e) for e in range(s.run.episodes))
    s.mesh.checkpoint_every = 10
    assert [e for e in range(25) if s.is_checkpoint_episode(e)] == [0, 9, 19]
    assert s.is_checkpoint_episode(s.run.episodes - 1)


def test_resume_without_a_common_checkpoint_reruns_and_a_failed_one_is_undone(
        tmp_path: Path) -> None:
    # Finished episodes but no checkpoint of every UAV: the resumed run starts again
    # from episode 1 (the same episodes, as an uninterrupted run runs them), and if it
    # ends with fewer finished episodes than it found, the directory is put back.
    path = killed_run(tmp_path)
    for f in (path / "checkpoints").rglob("ep-0.pt"):
        f.unlink()
    write_atomic(checkpoint_file(path, 0, 1), b"1")  # UAV 1 has none
    before = snapshot(path)
    plan = Resume.plan(path)
    assert (plan.first_episode, plan.found, plan.rerun) == (0, 2, 2)
    plan.apply()
    assert read_episodes(path) == []
    # The resumed run writes a segment and a checkpoint, then fails.
    (path / "recording-1.mcap").write_bytes(b"segment")
    write_atomic(checkpoint_file(path, 1, 0), b"new")
    (path / "checkpoints" / "uav-0" / "ep-1.pt").unlink()  # pruned
    with RunDir.open(path) as run:
        run.write_episode({"episode": 0, "cdr": 1.0})
        run.close("failed", "the env process is gone")
    assert plan.finish() is True
    assert snapshot(path) == before


def test_a_failed_resume_leaves_the_run_directory_as_it_found_it(
        tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    # `zuav up --resume` whose run fails having finished none of its own (before, the
    # episodes it had cut were gone): every file back, the new ones (credentials, a
    # recording segment) removed; one line says so; the run's exit code.
    path = killed_run(tmp_path)
    before = snapshot(path)

    def failing_up(run_dir: Path, **kw: object) -> int:
        with RunDir.open(run_dir) as run:
            run.close("failed", "the env process is gone")
        (Path(run_dir) / "recording-1.mcap").write_bytes(b"part")
        return 1

    monkeypatch.setattr("zuav.nodes.launcher.up", failing_up)
    r = CliRunner().invoke(cli, ["up", "--resume", str(path), "--quiet"])
    assert r.exit_code == 1, r.output
    assert "the resume ended with fewer finished episodes than the 2 it found, or none " \
           "of its own: the run directory is back as it found it" in r.output, r.output
    assert snapshot(path) == before


def test_a_resume_stopped_having_run_again_what_it_cut_keeps_its_part(
        tmp_path: Path) -> None:
    # Cut back to episode 1 of 2, it ran episode 2 again (as an uninterrupted run runs
    # it) and was stopped: nothing found is missing, and its part's records stay.
    path = killed_run(tmp_path)
    plan = Resume.plan(path)
    plan.apply()
    with RunDir.open(path) as run:
        run.write_episode({"episode": 1, "cdr": 1.0})
        run.close("interrupted")
    (path / "recording-1.mcap").write_bytes(b"part")
    assert plan.finish() is False and not (path / ".resume-backup").exists()
    assert [x["episode"] for x in read_episodes(path)] == [0, 1]
    assert (path / "recording-1.mcap").exists()


def test_a_resume_killed_with_its_launcher_is_undone_by_the_next_one(tmp_path: Path) -> None:
    path = killed_run(tmp_path)
    before = snapshot(path)
    first = Resume.plan(path)
    first.apply()  # and its launcher is killed: no finish
    assert [x["episode"] for x in read_episodes(path)] == [0]
    second = Resume.plan(path)
    assert (second.found, second.first_episode, second.restore_first) == (2, 1, True)
    assert snapshot(path) != before
    second.apply()
    assert [x["episode"] for x in read_episodes(path)] == [0]
    with RunDir.open(path) as run:  # this one finishes more than it found
        for e in (1, 2):
            run.write_episode({"episode": e, "cdr": 1.0})
    assert second.finish() is False and not (path / ".resume-backup").exists()
    assert [x["episode"] for x in read_episodes(path)] == [0, 1, 2]


def fake_zuav(tmp_path: Path, *args: str, cwd: Path) -> subprocess.Popen:
    """A process that looks like a zuav node in /proc (`.../zuav ARGS`) and sleeps."""
    exe = tmp_path / "bin" / "zuav"
    exe.parent.mkdir(exist_ok=True)
    if not exe.exists():
        exe.symlink_to(sys.executable)
    return subprocess.Popen([str(exe), "-c", "import time; time.sleep(120)", *args],
                            cwd=cwd, stdin=subprocess.DEVNULL)


@pytest.mark.parametrize("node", ["supervisor", "agent"])
def test_resume_of_a_run_with_a_live_process_is_refused_and_inspect_tells(
        tmp_path: Path, node: str) -> None:
    path = killed_run(tmp_path)
    (path / "keys").mkdir()
    meta = json.loads((path / "run.json").read_text())
    meta["status"] = "running"
    write_atomic(path / "run.json", json.dumps(meta))
    before = snapshot(path)
    # The supervisor names the directory relative to its own working directory; an
    # agent names the run id.
    args = ["supervisor", "--run-dir", "run"] if node == "supervisor" else \
        ["agent", "--run", "r1", "--uav", "0"]
    proc = fake_zuav(tmp_path, *args, cwd=tmp_path)
    try:
        wait_until_cmdline(proc.pid)
        with pytest.raises(InputError, match=f"still going .*pids {proc.pid}"):
            Resume.plan(path)
        assert snapshot(path) == before
        text = format_summary(summarize(path))
        assert f"run r1: running (1 process of it running on this machine: pids {proc.pid})" \
            in text, text
        assert "to continue it" not in text
    finally:
        proc.kill()
        proc.wait(timeout=10)
    text = format_summary(summarize(path))
    assert "running (but no process of it is left on this machine: it died)" in text
    assert f"to continue it: zuav up --resume {path} (keeps episode 1, runs 1 finished " \
           "episode again, then episode 3)" in text, text


def wait_until_cmdline(pid: int) -> None:
    """Until the process's /proc cmdline is its own (after exec), boundedly."""
    import time

    end = time.monotonic() + 30
    while time.monotonic() < end:
        try:
            if b"sleep(120)" in Path(f"/proc/{pid}/cmdline").read_bytes():
                return
        except OSError:
            pass
        time.sleep(0.02)
    raise AssertionError("the fake node never started")


def test_inspect_counts_episodes_from_1_everywhere(tmp_path: Path) -> None:
    # The progress lines say "episode 1/N" for the first: so does inspect, for the
    # checkpoints, the checkpoints loaded and the last episode.
    path = killed_run(tmp_path)
    meta = json.loads((path / "run.json").read_text())
    meta["restored"] = [{"uav": 1, "episode": 0, "time": 1.0},
                        {"uav": 1, "episode": -1, "time": 2.0}]
    write_atomic(path / "run.json", json.dumps(meta))
    for j in (0, 1):
        write_atomic(checkpoint_file(path, j, 0).with_name("latest"), b"ep-0.pt")
    text = format_summary(summarize(path))
    assert "episodes: 2 of 3 done" in text
    assert "checkpoints: 2 UAVs, latest after episode 1\n" in text, text
    assert "UAV 1: episodes 1, none (afresh)" in text, text
    assert "last episode (2): CDR 1.000" in text, text


def test_inspect_says_what_zenoh_delivered_under_another_key(tmp_path: Path) -> None:
    path = killed_run(tmp_path)
    (path / "keys").mkdir()  # a `zuav up` run's: its nodes' credentials
    assert "under another key" not in format_summary(summarize(path))  # none: not said
    meta = json.loads((path / "run.json").read_text())
    meta["misrouted"] = {"world": 2, "episode": 1}  # the supervisor's, as it notes them
    write_atomic(path / "run.json", json.dumps(meta))
    text = format_summary(summarize(path))
    assert "messages Zenoh delivered to the supervisor under another key than their own " \
        "(while links were made again): 3, dropped as lost" in text, text
    assert "bad messages dropped: 0 by the env, 0 by the supervisor" in text, text


def test_resume_with_bad_input_writes_nothing(tmp_path: Path) -> None:
    path = killed_run(tmp_path)
    before = (path / "episodes.jsonl").read_bytes()
    r = CliRunner().invoke(cli, ["up", "--resume", str(path), "--local-agents", "5"])
    assert r.exit_code == 2 and "--local-agents" in r.output
    assert (path / "episodes.jsonl").read_bytes() == before
    with RunDir.open(path):
        pass  # ran through: complete
    r = CliRunner().invoke(cli, ["up", "--resume", str(path)])
    assert r.exit_code == 2 and "the run is complete" in r.output


def test_a_checkpoint_is_missed_only_when_nothing_as_new_comes_in_time(tmp_path: Path) -> None:
    # Issue #13: a collection overtaken by the next one is no fault (a snapshot of that
    # episode or a later one will do, as keep_checkpoints would prune it anyway); a UAV
    # left COLLECT_GIVE_UP_S with nothing as new is one, however many collections came.
    from zuav.mesh.codec import DropCounter
    from zuav.nodes.checkpoint_store import CheckpointStore

    s = Settings()
    s.world.uavs = 2
    rundir = RunDir.create(tmp_path / "run", s.validate(), "r1")
    recorded: list[dict] = []
    asked: list[int] = []
    store = CheckpointStore(rundir, FaultLog(lambda kind, msg: recorded.append(msg)),
                            DropCounter(), asked.append)
    store.collect(1, {0, 1})
    store.collect(3, {0, 1})  # episode 1's snapshots are still not in
    assert recorded == [] and {j: c[0] for j, c in store.collecting.items()} == {0: 3, 1: 3}
    assert sorted(asked) == [0, 0, 1, 1]
    store.collecting[0] = (3, 0.0, 0.0, 1)  # UAV 0's time is up (since episode 1's ask)
    store.due()
    assert [(f["kind"], f["uav"]) for f in recorded] == [("checkpoint_missed", 0)]
    assert "episode 3 or later" in recorded[0]["detail"]
    assert "since episode 1" in recorded[0]["detail"]
    store.give_up_all("before the run ended")  # the run ends with UAV 1's still owed
    assert [(f["kind"], f["uav"]) for f in recorded][1:] == [("checkpoint_missed", 1)]
    assert not store.collecting
    rundir.close("complete")


def test_no_policies_without_every_uavs_last_checkpoint_is_a_fault_per_uav(
        tmp_path: Path) -> None:
    # A supervisor frozen over the run's end and then killed: its successor found UAV 1's
    # agent gone with its last snapshot. No policies, and a `checkpoint_missed` for UAV 1
    # (the run is then not `complete`: the supervisor says so).
    from zuav.mesh.codec import DropCounter
    from zuav.nodes.checkpoint_store import CheckpointStore
    from zuav.run import checkpoint

    s = Settings()
    s.world.uavs, s.run.episodes, s.mesh.checkpoint_every = 2, 2, 1
    rundir = RunDir.create(tmp_path / "run", s.validate(), "r1")
    for j, e in ((0, 1), (1, 0)):
        write_atomic(checkpoint_file(rundir.path, j, e), checkpoint.encode(
            {}, run="r1", uav=j, episode=e, approach=s.run.approach))
    recorded: list[dict] = []
    store = CheckpointStore(rundir, FaultLog(lambda kind, msg: recorded.append(msg)),
                            DropCounter(), lambda j: None, from_disk=True)
    assert store.save_policies() == [1]
    assert [(f["kind"], f["uav"]) for f in recorded] == [("checkpoint_missed", 1)]
    assert "last episode (1)" in recorded[0]["detail"]
    assert not (rundir.path / "policies").exists()
    write_atomic(checkpoint_file(rundir.path, 1, 1), checkpoint.encode(
        {}, run="r1", uav=1, episode=1, approach=s.run.approach))
    store.latest[1] = 1
    assert store.save_policies() == []
    assert (rundir.path / "policies" / "manifest.json").is_file()
    rundir.close("complete")


def test_inspect_counts_distinct_ticks_and_names_those_a_resume_replaced(
        tmp_path: Path) -> None:
    # Segment 0 (its writer killed) holds episode 0 and ticks 1-2 of episode 1; the
    # resumed part's segment 1 holds all of episode 1: those two ticks were replaced.
    from zuav.inspect import format_summary, summarize
    from zuav.run.recording import TickSpans, tick_report, world_ticks

    path = tmp_path / "run"
    settings = small_settings()
    settings.run.steps, settings.run.episodes = 3, 2
    run = RunDir.create(path, settings, "r1")
    for e in (0, 1):
        run.write_episode({"episode": e, "steps": 3, "cdr": 1.0, "ee_bits_per_joule": 1.0,
                           "energy_j": 1.0})
    run.close("complete")
    killed = Recorder.for_run(path, "r1", "[run]\n")
    for e, t in [(0, 0), (0, 1), (0, 2), (0, 3), (1, 0), (1, 1), (1, 2)]:
        killed.write("world", {"run": "r1", "episode": e, "tick": t})
    killed.flush()  # and never closed: killed
    resumed = Recorder(segment_path(path), "r1", "[run]\n", [], {"world": {
        "title": "W", "type": "object", "properties": {}}})
    for t in range(4):
        resumed.write("world", {"run": "r1", "episode": 1, "tick": t})
    resumed.close()
    assert world_ticks(path / "recording.mcap") == {(0, 1), (0, 2), (0, 3), (1, 1), (1, 2)}
    report = tick_report(segments(path))
    assert len(report["ticks"]) == 6 and report["replaced"] == {
        "recording.mcap": {(1, 1), (1, 2)}}
    s = summarize(path)
    assert s["ticks_replaced"] == {"recording.mcap": {1: [1, 2]}} and not s["ticks_missing"]
    out = format_summary(s)
    assert "ticks recorded: 6 in 2 episodes, every episode all 3" in out
    # Counted from 1, as the progress lines count episodes: episode 1 is the second.
    assert ("ticks replaced (recorded again by a later segment, the run resumed): 2 of "
            "recording.mcap (episode 2: 1-2)") in out
    spans = TickSpans.of(report["ticks"])
    assert spans.spans == [[0, 1, 3], [1, 1, 3]] and spans.ticks() == report["ticks"]
    killed.close()


def test_the_supervisor_s_zenoh_config_reaches_every_process_it_starts(tmp_path: Path) -> None:
    # An access-control list binds only the process that holds it: the env and every
    # agent the supervisor starts, restarted ones too, get its --zenoh-config.
    from types import SimpleNamespace

    from zuav.nodes.children import Children

    rundir = SimpleNamespace(run_id="r1", settings=Settings(), meta={}, path=tmp_path,
                             update=lambda **kw: None)
    ch = Children(rundir, FaultLog(lambda kind, msg: None), [0, 1],  # type: ignore[arg-type]
                  "tcp/127.0.0.1:1", None, 1000, checkpoint_of=lambda j: -1,
                  finished=lambda: False, stopping=lambda: False,
                  zenoh_config="/etc/zuav/acl.json5")
    started: list[tuple[str, list[str]]] = []
    ch._popen = lambda name, cmd: started.append((name, cmd))  # type: ignore[method-assign]
    ch._spawn_agent = ch._popen  # type: ignore[method-assign]  # (forked or not: the same argv)
    ch.start(0)
    ch.replace_agent(1, "killed")  # a restart
    assert [name for name, _ in started] == ["env", "agent-0", "agent-1", "agent-1"]
    for _, cmd in started:
        assert cmd[cmd.index("--zenoh-config") + 1] == "/etc/zuav/acl.json5"
    assert "--restore" in started[-1][1]


def test_the_segment_book_counts_a_killed_writers_segment_and_what_ours_replaced(
        tmp_path: Path) -> None:
    # A killed supervisor's segment (not in run.json) is counted from its file; ours
    # records episode 1 again: 2 of its ticks are replaced, 6 distinct in all.
    import time

    from zuav.nodes.segments import SegmentBook

    killed = Recorder.for_run(tmp_path, "r1", "[run]\n")
    for e, t in [(0, 0), (0, 1), (0, 2), (0, 3), (1, 0), (1, 1), (1, 2)]:
        killed.write("world", {"run": "r1", "episode": e, "tick": t})
    killed.flush()  # and never closed
    ours = segment_path(tmp_path)
    book = SegmentBook(tmp_path, {}, 1, ours)
    Recorder(ours, "r1", "[run]\n", [], {"world": {"title": "W", "type": "object",
                                                   "properties": {}}}).close()
    book.count_earlier()
    end = time.monotonic() + 30
    while "recording.mcap" not in book.earlier and time.monotonic() < end:
        time.sleep(0.01)
    for t in (1, 2, 3):
        book.add(1, t)
    got = book.report(closed=True)
    assert got["ticks_recorded"] == 6 and got["ticks_replaced"] == 2
    assert got["segments"][ours.name] == {"every": 1, "spans": [[1, 1, 3]], "closed": True}
    assert "segments_uncounted" not in got
    killed.close()


def test_members_follow_the_tokens_and_report_each_change_once() -> None:
    from zuav.mesh import identity, keys
    from zuav.nodes.members import Members

    m = Members()
    creds = identity.generate("r1", 4)  # the keys as tokens carry them: with their proof
    env = creds["env"].token_key(keys.alive("r1", "env"))
    three = creds["uav/3"].token_key(keys.alive("r1", "agent", 3))
    c = m.on_token(env, True)
    assert c is not None and c.new and (c.role, c.uav) == ("env", None)
    assert ("env", None) in m
    c = m.on_token(three, True)
    assert c is not None and c.new and c.uav == 3 and m.agents() == {3}
    again = m.on_token(three, True)
    assert again is not None and not again.new  # a repeated PUT is no news
    gone = m.on_token(three, False)
    assert gone is not None and gone.gone and m.agents() == set()
    twice = m.on_token(three, False)
    assert twice is not None and not twice.gone  # nor is a repeated DELETE
    assert m.on_token("zuav/r1/not/a/token", True) is None and m.now == {("env", None)}


def test_members_count_an_agent_that_acted_in_the_episode_s_last_step_as_live() -> None:
    from zuav.nodes.members import Members

    m = Members()
    m.on_step(2, {0, 1})  # their actions reached the env before their tokens reached us
    assert m.live(2) == {0, 1} and m.live(3) == set()  # only in that episode


class _Sample:
    def __init__(self, key: str, payload: object) -> None:
        self.key_expr, self.payload = key, payload


class _Node:
    """What `subscribe_routes` asks of a node: its run, subscribe, decode, drops."""

    def __init__(self) -> None:
        from zuav.mesh.codec import DropCounter

        self.run, self.subs, self.drops = "r1", {}, DropCounter()

    def subscribe(self, key: str, handler: object) -> None:
        self.subs[key] = handler

    def decode(self, sample: _Sample, cls: type) -> object | None:
        return sample.payload if isinstance(sample.payload, cls) else None


def test_each_kind_is_decoded_once_and_handed_to_its_parts_in_their_order() -> None:
    from zuav.mesh.messages import AgentStats, Control
    from zuav.nodes.routing import route, subscribe_routes

    seen: list[tuple[str, object]] = []
    delivered: list[object] = []
    node = _Node()
    subscribe_routes(node, route([
        {AgentStats: lambda m: seen.append(("a", m))},
        {AgentStats: lambda m: seen.append(("b", m)) or "refused",  # counted, passed on
         Control: lambda m: seen.append(("c", m))},
        {AgentStats: lambda m: seen.append(("d", m)) or [m.uav, "next"]}]),  # events
        {int: lambda n: delivered.append(("int", n)), str: lambda t: delivered.append(t)})
    assert set(node.subs) == {"zuav/r1/uav/*/stats", "zuav/r1/control"}
    st = AgentStats(run="r1", episode=0, uav=2, stats={})
    node.subs["zuav/r1/uav/*/stats"](_Sample("zuav/r1/uav/2/stats", st))
    assert [w for w, _ in seen] == ["a", "b", "d"] and all(m is st for _, m in seen)
    assert node.drops.as_dict() == {"stats:refused": 1}
    assert delivered == [("int", 2), "next"]  # each event to its type's handler, in order
    node.subs["zuav/r1/control"](_Sample("zuav/r1/control", b"bad"))  # not decoded
    assert len(seen) == 3


def test_the_parts_declare_the_kinds_they_handle_and_the_env_s_word_ends_the_run(
        tmp_path: Path) -> None:
    from zuav.mesh.messages import Action, AgentStats, Control, WorldState
    from zuav.nodes.checkpoint_store import CheckpointStore
    from zuav.nodes.routing import route
    from zuav.nodes.run_end import RunEnd
    from zuav.nodes.stats_ledger import StatsLedger
    from zuav.nodes.tape import Tape
    from zuav.nodes.world_ledger import WorldLedger

    s = Settings()
    s.world.uavs = 2
    rd = RunDir.create(tmp_path / "run", s.validate(), "r1")
    ledger = EpisodeLedger(0, list)
    store = CheckpointStore(rd, FaultLog(lambda *a: None), None, lambda j: None)  # type: ignore[arg-type]
    end = RunEnd(rd.settings, rd.path, ledger, store)
    recorded: list[object] = []
    recorder = SimpleNamespace(write_message=recorded.append)  # what the tape records with
    tape = Tape(recorder, None, rd, 1)  # type: ignore[arg-type]
    worlds = WorldLedger(lambda e: [], (0, -1))
    stats = StatsLedger(lambda j: None)
    table = route([tape.handles(), worlds.handles(), ledger.handles(), stats.handles(),
                   end.handles(), store.handles()])
    assert table[WorldState] == [worlds.on_world] and table[Episode] == [ledger.on_episode]
    assert table[AgentStats] == [stats.on_stats]  # handed on once, asked for if lost
    assert len(table[Control]) == 2  # recorded, then handled
    assert Action not in table  # the tape writes the actions from the world states
    ctl = Control(run="r1", command="stop", episode=-1, reason="x")
    table[Control][0](ctl)
    assert recorded == [ctl]  # recorded as it comes, on its kind's channel

    assert not end.finished and not end.over()
    end.on_control(Control(run="r1", command="stop", episode=0, reason="a bad file"))
    assert end.stopped == "the env stopped the run: a bad file" and not end.finished
    assert end.over()  # its agents leave on their own, saying why: not ended, not restarted
    end.on_control(Control(run="r1", command="done", episode=0, reason=""))
    assert end.finished and end.over() and end.status(None) == "interrupted"  # no lines
    rd.close("interrupted")


# -- the agents' statistics: handed on once, asked for when lost ----------------------

def test_lost_statistics_are_asked_for_then_given_up_and_a_late_copy_is_not_taken_twice(
        ) -> None:
    from zuav.mesh.messages import AgentStats
    from zuav.nodes import stats_ledger as sl

    now = [0.0]
    asked: list[int] = []
    ledger = sl.StatsLedger(asked.append, clock=lambda: now[0])

    def st(e: int, j: int) -> AgentStats:
        return AgentStats(run="r1", episode=e, uav=j, stats={"reward_sum": float(j)})

    assert ledger.on_stats(st(0, 0)) == [st(0, 0)]
    ledger.expect(0, {0, 1, 2})  # the line of episode 0: UAVs 1 and 2 lack theirs
    assert ledger.waiting(0) and ledger.first_awaited(1) == 0
    assert ledger.first_awaited(0) is None
    ledger.due()
    assert asked == []  # they may still come on their own
    now[0] = sl.ASK_AFTER_S
    ledger.due()
    assert asked == [1, 2]
    assert ledger.on_fetched(st(0, 0)) is None  # came already: not handed on again
    assert ledger.on_fetched(st(0, 1)) == [st(0, 1)]
    assert ledger.on_stats(st(0, 1)) is None  # its late copy on the stream
    now[0] += sl.ASK_AGAIN_S
    ledger.due()
    assert asked == [1, 2, 2]  # again, only the one still missing
    now[0] = sl.GIVE_UP_S
    ledger.due()
    assert not ledger.waiting(0) and ledger.given_up[0] == {2}
    assert ledger.report() == {"stats_fetched": 1, "stats_missing": [[0, 2]]}


def test_a_learning_record_waits_while_a_uavs_statistics_are_asked_for() -> None:
    from zuav.run.learning import Collector

    got: list[dict] = []
    asking = {0}
    c = Collector(2, got.append, waiting=lambda e: e in asking)
    c.add(0, 0, {"epsilon": 1.0})
    c.add(1, 0, {"epsilon": 0.5})
    c.add(1, 1, {"epsilon": 0.5})  # episode 1 complete, 0 short of UAV 1 and asked for
    assert got == []
    c.add(0, 1, {"epsilon": 1.0})  # it came: both, whole and in order
    assert [(x["episode"], len(x["uavs"])) for x in got] == [(0, 2), (1, 2)]
    asking.add(2)
    c.add(2, 0, {})
    c.add(3, 0, {})
    c.add(3, 1, {})
    assert len(got) == 2
    asking.clear()  # given up: written without it at the next look
    c.write_ready()
    assert [(x["episode"], len(x["uavs"])) for x in got][2:] == [(2, 1), (3, 2)]


def test_an_agent_whose_statistics_are_asked_for_is_told_to_stay(tmp_path: Path) -> None:
    from zuav.nodes.checkpoint_store import CheckpointStore

    s = Settings()
    s.world.uavs = 2
    rd = RunDir.create(tmp_path / "run", s.validate(), "r1")
    awaited = {1: 4}
    store = CheckpointStore(rd, FaultLog(lambda *a: None), None, lambda j: None,  # type: ignore[arg-type]
                            awaited=awaited.get)
    store.latest = {0: 4, 1: 4}
    replies: dict[str, bytes] = {}
    for j in (0, 1):
        key = f"zuav/r1/uav/{j}/stored"
        store.on_stored_query(SimpleNamespace(
            key_expr=key, reply=lambda k, body: replies.__setitem__(k, body)))
    assert replies == {"zuav/r1/uav/0/stored": b"4", "zuav/r1/uav/1/stored": b"3"}
    rd.close("interrupted")


def test_a_backup_the_disk_cannot_hold_leaves_no_half_copy(tmp_path: Path,
                                                          monkeypatch) -> None:
    """The disk full while a resume keeps its backup: the error goes up (one line at the
    CLI), the run directory is as it was, and no half-written backup is left in it."""
    import errno
    import shutil

    from zuav.run import resume

    path = killed_run(tmp_path)
    before = snapshot(path)
    copied: list[str] = []

    def full_after_one(src: str, dst: str, **kw: object) -> None:
        if copied:
            raise OSError(errno.ENOSPC, "No space left on device", str(dst))
        copied.append(str(dst))
        shutil.copyfile(src, dst)

    monkeypatch.setattr(resume.shutil, "copy2", full_after_one)
    with pytest.raises(OSError, match="No space left"):
        Resume.plan(path).apply()
    assert copied and snapshot(path) == before
    assert not (path / (resume.BACKUP + ".tmp")).exists()
