"""`zuav prepare`: a run for processes started by hand. The commands it prints, run as
printed (on loopback), make the same run as `zuav sim`. Real processes; every process
the test starts is ended by it."""

from __future__ import annotations

import json
import os
import shlex
import signal
import socket
import subprocess
import sys
from pathlib import Path

import pytest
from click.testing import CliRunner
from meshrun import SMALL, sim, wait_for

from zuav.cli import cli
from zuav.nodes.launcher import free_port


def prepare(*args: str) -> tuple[int, str, str]:
    r = CliRunner().invoke(cli, ["prepare", *args])
    return r.exit_code, r.stdout, r.stderr


def accepts(port: int) -> bool:
    try:
        with socket.create_connection(("127.0.0.1", port), timeout=1):
            return True
    except OSError:
        return False


DEPLOY = Path(__file__).resolve().parents[1] / "deploy"
ACL = DEPLOY / "router-acl.json5"


@pytest.mark.slow
@pytest.mark.parametrize("acl", [False, True], ids=["plain", "acl-on-every-process"])
def test_the_printed_commands_run_the_same_run_as_sim(tmp_path: Path, acl: bool) -> None:
    port = free_port("127.0.0.1")
    out = tmp_path / "run"
    rc, stdout, stderr = prepare(*SMALL, "--out", str(out), "--router",
                                 f"tcp/127.0.0.1:{port}", "--listen-host", "127.0.0.1",
                                 *(["--zenoh-config", str(ACL)] if acl else []))
    assert rc == 0, stderr
    meta = json.loads((out / "run.json").read_text())
    assert meta["status"] == "starting" and meta["run"] in stderr
    commands = [shlex.split(line) for line in stdout.splitlines()]
    assert [c[1] for c in commands] == ["router", "supervisor", "env", *["agent"] * 4]
    for c in commands[2:]:  # each node's own key file, as made for the run
        key = Path(c[c.index("--key") + 1])
        assert key.parent == (out / "keys").resolve() and key.is_file()
    for c in commands:  # the ACL binds only a process that holds it: every one does
        assert (c[c.index("--zenoh-config") + 1] if "--zenoh-config" in c else None) == \
            (str(ACL) if acl else None)

    procs: list[subprocess.Popen[bytes]] = []
    logs: list[Path] = []  # files, not pipes: a pipe nobody reads can fill and block
    try:
        for i, argv in enumerate(commands):
            logs.append(tmp_path / f"{i}-{argv[1]}.err")
            with open(logs[-1], "wb") as err:
                procs.append(subprocess.Popen(
                    [sys.executable, "-m", "zuav", *argv[1:]], stdin=subprocess.DEVNULL,
                    stdout=subprocess.DEVNULL, stderr=err, start_new_session=True))
            if i == 0:  # the router first, as an operator starts it
                wait_for(lambda: accepts(port), 30, "the router to listen")
        for p, log in list(zip(procs, logs, strict=True))[1:]:  # the supervisor, then the rest
            assert p.wait(timeout=300) == 0, log.read_text()[-3000:]
    finally:
        for p in procs:
            if p.poll() is None:
                os.killpg(p.pid, signal.SIGKILL)
            p.wait(timeout=30)
    assert json.loads((out / "run.json").read_text())["status"] == "complete"
    assert "leaving" in logs[2].read_text().splitlines()[-1]  # the env says it left
    sim(tmp_path / "sim", *SMALL)
    assert (out / "episodes.jsonl").read_bytes() == \
        (tmp_path / "sim" / "episodes.jsonl").read_bytes()


# The env's asks for `written` never leave it: the supervisor, its complete run closed,
# never hears the env ask whether every line is written, and leaves without a word.
NO_WRITTEN = """{ access_control: { enabled: true, default_permission: "allow",
  rules: [{ id: "no-written", messages: ["query"], flows: ["egress"], permission: "deny",
            key_exprs: ["zuav/*/written"] }],
  subjects: [{ id: "anyone" }], policies: [{ rules: ["no-written"], subjects: ["anyone"] }],
} }"""
ENV_LEAVES_S = 60.0
"""The longest the env may stay after the supervisor ended the run: ALONE_GONE_S and a
busy machine's slack; well under WRITTEN_WAIT_S (120 s), which it waited before."""


@pytest.mark.slow
def test_the_env_leaves_a_run_the_supervisor_ended_without_telling_it(tmp_path: Path) -> None:
    port = free_port("127.0.0.1")
    out = tmp_path / "run"
    args = [*SMALL, "--greedy"]
    rc, stdout, stderr = prepare(*args, "--out", str(out), "--router",
                                 f"tcp/127.0.0.1:{port}", "--listen-host", "127.0.0.1")
    assert rc == 0, stderr
    commands = [shlex.split(line) for line in stdout.splitlines()]
    assert commands[2][1] == "env"
    (tmp_path / "no-written.json5").write_text(NO_WRITTEN)
    commands[2] += ["--zenoh-config", str(tmp_path / "no-written.json5")]
    procs: list[subprocess.Popen[bytes]] = []
    logs: list[Path] = []
    try:
        for i, argv in enumerate(commands):
            logs.append(tmp_path / f"{i}-{argv[1]}.err")
            with open(logs[-1], "wb") as err:
                procs.append(subprocess.Popen(
                    [sys.executable, "-m", "zuav", *argv[1:]], stdin=subprocess.DEVNULL,
                    stdout=subprocess.DEVNULL, stderr=err, start_new_session=True))
            if i == 0:
                wait_for(lambda: accepts(port), 30, "the router to listen")
        assert procs[1].wait(timeout=300) == 0, logs[1].read_text()[-3000:]
        assert json.loads((out / "run.json").read_text())["status"] == "complete"
        try:  # the supervisor has ended the run: the env follows, on its own
            assert procs[2].wait(timeout=ENV_LEAVES_S) == 0, logs[2].read_text()[-3000:]
        except subprocess.TimeoutExpired:
            raise AssertionError(f"the env was still there {ENV_LEAVES_S:.0f} s after the "
                                 "supervisor ended the run") from None
        for p, log in list(zip(procs, logs, strict=True))[3:]:
            assert p.wait(timeout=60) == 0, log.read_text()[-3000:]
    finally:
        for p in procs:
            if p.poll() is None:
                os.killpg(p.pid, signal.SIGKILL)
            p.wait(timeout=30)
    said = [x for x in logs[2].read_text().splitlines() if x.startswith("zuav env:")]
    # (the first two: what it joined, and that it is in)
    assert len(said) == 3 and said[0].startswith("zuav env: joining run ") \
        and "the supervisor has been gone" in said[2] \
        and said[2].endswith("; leaving"), logs[2].read_text()[-3000:]


def test_a_greedy_fleet_s_agents_are_told_to_skip_torch(tmp_path: Path) -> None:
    rc, stdout, _ = prepare("--uavs", "2", "--approach", "hover", "--out", str(tmp_path / "h"))
    assert rc == 0
    agents = [c for c in map(shlex.split, stdout.splitlines()) if c[1] == "agent"]
    assert len(agents) == 2 and all("--no-torch" in c for c in agents)
    rc, stdout, _ = prepare("--uavs", "2", "--out", str(tmp_path / "d"))  # dacemad learns
    assert rc == 0 and "--no-torch" not in stdout


def test_tls_commands_name_a_zenoh_config_on_every_node(tmp_path: Path) -> None:
    rc, stdout, _ = prepare("--uavs", "1", "--out", str(tmp_path / "t"),
                            "--router", "tls/10.0.0.1:7447")
    assert rc == 0
    for c in map(shlex.split, stdout.splitlines()):
        assert c[c.index("--zenoh-config") + 1] == "HOST.json5"
        assert c[c.index("--listen") + 1] in ("tls/10.0.0.1:7447", "tls/0.0.0.0:0")


def test_bad_input_is_one_line_and_writes_nothing(tmp_path: Path) -> None:
    rc, stdout, stderr = prepare("--out", str(tmp_path / "x"), "--router", "tcp/host")
    assert rc == 2 and "--router" in stderr and not (tmp_path / "x").exists()
    bad = tmp_path / "bad.json5"
    bad.write_text("{ access_control: [")
    for config in (bad, tmp_path / "missing.json5"):
        rc, stdout, stderr = prepare("--out", str(tmp_path / "x"), "--zenoh-config",
                                     str(config))
        assert rc == 2 and stderr.count("\n") == 1 and str(config) in stderr, stderr
        assert not (tmp_path / "x").exists() and stdout == ""
    kept = tmp_path / "kept"
    kept.mkdir()
    (kept / "episodes.jsonl").write_text("finished\n")
    rc, stdout, stderr = prepare("--out", str(kept))
    assert rc == 2 and stderr.count("\n") == 1 and "already exists" in stderr
    assert (kept / "episodes.jsonl").read_text() == "finished\n" and stdout == ""
