"""Helpers for tests that start a real `zuav up`: loopback only, a free port each,
multicast scouting off (zuav's default), bounded waits, and every process killed.

`ZuavUp` starts the launcher in a new session (so it leads its own process group, and
everything it starts inherits that group); `stop` kills whatever of that group is left,
by process group id, so a test never touches a process it did not start.
"""

from __future__ import annotations

import json
import os
import queue
import signal
import subprocess
import sys
import tempfile
import time
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import Any

import zenoh
from mcap.reader import make_reader

from zuav.nodes.launcher import free_port
from zuav.nodes.procgroup import group_members


def wait_for(cond: Callable[[], Any], timeout: float, what: str, step: float = 0.05) -> Any:
    """Poll `cond` until it returns something truthy; fail the test after `timeout`."""
    end = time.monotonic() + timeout
    while time.monotonic() < end:
        v = cond()
        if v:
            return v
        time.sleep(step)
    raise AssertionError(f"timed out after {timeout:.0f} s waiting for {what}")


def wait_matched(pub: zenoh.Publisher, timeout: float) -> bool:
    """True once a subscriber matches `pub` (within `timeout` s). Zenoh filters on the
    writer's side: a put before the subscriber's declaration reached the publisher goes
    nowhere."""
    changes: queue.Queue[zenoh.MatchingStatus] = queue.Queue()
    with pub.declare_matching_listener(changes.put):
        if pub.matching_status.matching:
            return True
        deadline = time.monotonic() + timeout
        while True:
            try:
                status = changes.get(timeout=max(0.0, deadline - time.monotonic()))
            except queue.Empty:
                return False
            if status.matching:  # type: ignore[attr-defined]
                return True


def _read(f: Any) -> str:
    try:
        return Path(f.name).read_bytes().decode(errors="replace")
    except OSError:
        return ""


def start_logged(cmd: list[str], err: Path) -> subprocess.Popen:
    """`cmd` in a new session (its own process group), stdout discarded, stderr to the
    file `err`: not a pipe, which nobody reads while the test waits on the run, and which
    fills (64 KiB of warnings) and then blocks the process in a write."""
    with open(err, "wb") as f:
        return subprocess.Popen(cmd, stdin=subprocess.DEVNULL, stdout=subprocess.DEVNULL,
                                stderr=f, start_new_session=True)


def end_group(proc: subprocess.Popen) -> None:
    """SIGKILL whatever is left of `proc`'s process group (started in a new session),
    and reap `proc`."""
    try:
        os.killpg(proc.pid, signal.SIGKILL)
    except ProcessLookupError:
        pass
    proc.wait(timeout=10)


class ZuavUp:
    """One `zuav up` run in a tmp directory."""

    def __init__(self, out: Path, *args: str, port: int | None = None,
                 quiet: bool = True) -> None:
        self.out = out
        self.port = port or free_port()
        where = [] if "--resume" in args else ["--out", str(out)]
        cmd = [sys.executable, "-m", "zuav", "up", *where, "--port", str(self.port),
               *(["--quiet"] if quiet else []), *args]
        # Output goes to files, not pipes: the run's processes all write to the launcher's
        # stderr, and a pipe nobody reads while the test polls fills (64 KiB of warnings
        # on a loaded machine) and then blocks every process of the run in a write.
        # In the system's temporary folder, not beside the run: a test may fill or unmount
        # the run's file system (test_lose_nothing's full disk).
        self.out_file = tempfile.NamedTemporaryFile(  # noqa: SIM115
            prefix="zuav-up-", suffix=".out", delete=False)
        self.err_file = tempfile.NamedTemporaryFile(  # noqa: SIM115
            prefix="zuav-up-", suffix=".err", delete=False)
        self.proc = subprocess.Popen(cmd, stdin=subprocess.DEVNULL, stdout=self.out_file,
                                     stderr=self.err_file, start_new_session=True)
        self.pgid = self.proc.pid

    def output(self) -> tuple[str, str]:
        """What the launcher (and every process of the run) wrote so far: stdout, stderr."""
        return _read(self.out_file), _read(self.err_file)

    @property
    def endpoint(self) -> str:
        return f"tcp/127.0.0.1:{self.port}"

    def run_json(self) -> dict[str, Any]:
        try:
            return json.loads((self.out / "run.json").read_text())
        except (OSError, ValueError):
            return {}

    def endpoints(self, timeout: float = 60.0) -> list[str]:
        """What a process of this host connects to, to reach every node of the run: the
        router and the env's own port (run.json `endpoints`; the env dials no peer)."""
        e = wait_for(lambda: self.run_json().get("endpoints"), timeout, "run.json endpoints")
        return [e["router"], e["env"]]

    def connect_args(self) -> list[str]:
        """`endpoints` as a node command's ``--connect`` options."""
        return [a for e in self.endpoints() for a in ("--connect", e)]

    def run_id(self, timeout: float = 30.0) -> str:
        return wait_for(lambda: self.run_json().get("run"), timeout, "run.json")

    def wait(self, timeout: float) -> tuple[int, str, str]:
        try:
            self.proc.wait(timeout=timeout)
        except subprocess.TimeoutExpired:
            self.stop()
            raise AssertionError(f"zuav up did not finish in {timeout:.0f} s:\n"
                                 f"{self.output()[1][-3000:]}") from None
        out, err = self.output()
        return self.proc.returncode, out, err

    def members(self) -> list[int]:
        return group_members(self.pgid)

    def stop(self) -> None:
        """Kill every process of this run's group (the launcher and all it started)."""
        try:
            os.killpg(self.pgid, signal.SIGKILL)
        except ProcessLookupError:
            pass
        if self.proc.poll() is None:
            self.proc.wait(timeout=10)
        self.out_file.close()
        self.err_file.close()

    def remove_output(self) -> None:
        """Delete the output files (once the fixture has shown them)."""
        for f in (self.out_file, self.err_file):
            Path(f.name).unlink(missing_ok=True)


# A small learning run: 4 UAVs in a 1500 m square (neighbours in range of each other),
# learning from the 16th step, an update every other step (the updates are most of an
# agent's CPU, and the suite runs dozens of these), target updates within the run.
SMALL = ["--uavs", "4", "--episodes", "2", "--steps", "30", "--scenario", "clusters",
         "--set", "world.width=1500.0", "--set", "world.height=1500.0",
         "--set", "scenario.users=300", "--set", "agent.batch_size=16",
         "--set", "agent.train_every=2", "--set", "agent.target_update=10",
         "--set", "agent.hidden=[32, 16]"]


@contextmanager
def by_hand(run: ZuavUp, *argv: str, **popen: Any) -> Iterator[subprocess.Popen[str]]:
    """A node of `run` started by hand, as on another host (`zuav ARGV --run RUN
    --connect ...`; its output to /dev/null unless `popen` says otherwise), ended at
    the end if it is still there."""
    kw: dict[str, Any] = {"stdout": subprocess.DEVNULL, "stderr": subprocess.DEVNULL,
                          "text": True, **popen}
    p = subprocess.Popen([sys.executable, "-m", "zuav", *argv, "--run", run.run_id(),
                          *run.connect_args()], stdin=subprocess.DEVNULL, **kw)
    try:
        yield p
    finally:
        if p.poll() is None:
            p.kill()
            p.wait(timeout=10)


def episode_lines(out: Path) -> list[dict]:
    """The episode lines of run folder `out` written so far (a line being written is
    left out)."""
    try:
        text = (out / "episodes.jsonl").read_text()
    except OSError:
        return []
    return [json.loads(x) for x in text.splitlines() if x.endswith("}")]


def sim(out: Path, *args: str) -> list[dict]:
    from click.testing import CliRunner

    from zuav.cli import cli

    r = CliRunner().invoke(cli, ["sim", "--out", str(out), "--quiet", *args])
    assert r.exit_code == 0, r.output
    return [json.loads(x) for x in (out / "episodes.jsonl").read_text().splitlines()]


def records(path: Path, topic: str) -> list[dict]:
    with open(path, "rb") as f:
        return [json.loads(m.data) for _, _, m in make_reader(f).iter_messages(topics=[topic])]




def record_times(path: Path, topic: str) -> list[int]:
    """Log times (ns) of a recording's messages on `topic`."""
    with open(path, "rb") as f:
        return [m.log_time for _, _, m in make_reader(f).iter_messages(topics=[topic])]
