"""`zuav eval --mesh` (issue #15): a trained run's policies fly over the mesh, one
process per UAV (greedy DQN agents, no torch), served by the supervisor, and the
evaluation writes what the in-process one writes, byte for byte.

Loopback only (the launcher's), a free port, bounded waits; every process ended."""

from __future__ import annotations

import json
import subprocess
import sys
import tempfile
from pathlib import Path

from click.testing import CliRunner
from meshrun import SMALL, end_group, records, sim

from zuav.cli import cli
from zuav.run import checkpoint
from zuav.run.policies import read_manifest, read_policy


def _eval_mesh(train: Path, out: Path, timeout: float = 300.0) -> tuple[int, str]:
    cmd = [sys.executable, "-m", "zuav", "eval", str(train), "--mesh", "--episodes", "2",
           "--out", str(out), "--quiet"]
    with tempfile.TemporaryFile() as err:
        proc = subprocess.Popen(cmd, stdin=subprocess.DEVNULL, stdout=err, stderr=err,
                                start_new_session=True)
        try:
            rc = proc.wait(timeout=timeout)
        finally:
            end_group(proc)
        err.seek(0)
        return rc, err.read().decode(errors="replace")


def test_eval_over_the_mesh_flies_the_trained_policies_as_the_in_process_eval(
        tmp_path: Path) -> None:
    train = tmp_path / "train"
    sim(train, *SMALL)  # DACEMAD, learning: the policies are not a fresh agent's
    local = tmp_path / "local"
    r = CliRunner().invoke(cli, ["eval", str(train), "--episodes", "2", "--out", str(local),
                                 "--quiet"])
    assert r.exit_code == 0, r.output
    mesh = tmp_path / "mesh"
    rc, err = _eval_mesh(train, mesh)
    assert rc == 0, err[-3000:]
    assert (mesh / "episodes.jsonl").read_bytes() == (local / "episodes.jsonl").read_bytes()
    meta = json.loads((mesh / "run.json").read_text())
    assert meta["status"] == "complete" and meta["evaluates"] == read_manifest(train)["run"]
    # Every agent was served its policy, loaded it (its digest) and flew it without torch.
    assert sorted(x["uav"] for x in meta["restored"] if x.get("policy")) == [0, 1, 2, 3]
    stats = records(mesh / "recording.mcap", "/stats")
    first = {s["uav"]: s["stats"] for s in stats if s["episode"] == 0}
    m = read_manifest(train)
    for j in range(4):
        want = checkpoint.digest(read_policy(train / "policies" / m["files"][j], m["schema"]))
        assert first[j]["restored_episode"] == -1
        assert first[j]["restored_digest"] == want
    assert all(s["stats"]["torch_loaded"] == 0 for s in stats)
    # Greedy: no exploration, no learning.
    assert all(s["stats"].get("updates", 0) == 0 for s in stats)


def test_eval_over_the_mesh_refuses_bad_input_before_anything_starts(tmp_path: Path) -> None:
    r = CliRunner().invoke(cli, ["eval", str(tmp_path / "nothing"), "--mesh"])
    assert r.exit_code == 2 and "is not a run directory" in r.output
    assert len(r.output.strip().splitlines()) == 1
    train = tmp_path / "train"
    sim(train, "--uavs", "2", "--episodes", "1", "--steps", "5", "--scenario", "clusters",
        "--set", "scenario.users=50", "--set", "agent.hidden=[8]")
    out = tmp_path / "taken"
    out.mkdir()
    (out / "keep.txt").write_text("a finished result")
    r = CliRunner().invoke(cli, ["eval", str(train), "--mesh", "--out", str(out)])
    assert r.exit_code == 2 and "not empty" in r.output, r.output
    assert (out / "keep.txt").read_text() == "a finished result"
    (train / "policies" / "uav-1.state").unlink()
    r = CliRunner().invoke(cli, ["eval", str(train), "--mesh", "--out", str(tmp_path / "e")])
    assert r.exit_code == 2 and "uav-1.state is missing" in r.output, r.output
    assert not (tmp_path / "e").exists()  # refused before anything was written
