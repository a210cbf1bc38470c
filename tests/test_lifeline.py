"""Issue #13, item 7: Ctrl-C stops `zuav up` however it was started (under a bash
script, `time ( ... )`, Python's `subprocess.run`), and a launcher killed outright
leaves no process behind, the router included. A terminal's Ctrl-C is a SIGINT to its
foreground process group: here the wrapper leads a new session's group and the test
sends that SIGINT with `killpg`. Every process of the run is found by its command line
(the run directory or run id) and ended at the end."""

from __future__ import annotations

import json
import os
import select
import shlex
import signal
import subprocess
import sys
import threading
from pathlib import Path

import pytest
from meshrun import SMALL, ZuavUp, wait_for

from zuav.inspect import run_alive, run_pids
from zuav.nodes.launcher import free_port
from zuav.nodes.procgroup import group_members

pytestmark = [pytest.mark.slow, pytest.mark.timeout(900)]

# Long enough that it is still going when the test stops it, however fast its ticks go;
# greedy: its agents need no torch, and start sooner (what it tests is the stopping).
ARGS = [*SMALL, "--uavs", "2", "--episodes", "100000", "--steps", "100", "--greedy"]


def status(out: Path) -> str | None:
    try:
        return json.loads((out / "run.json").read_text()).get("status")
    except (OSError, ValueError):
        return None


def run_id_of(out: Path) -> str | None:
    try:
        return json.loads((out / "run.json").read_text()).get("run")
    except (OSError, ValueError):
        return None


def learning(out: Path) -> bool:
    """The run is under way: an episode is done."""
    f = out / "episodes.jsonl"
    return f.exists() and f.read_text().count("\n") >= 1


def zuav_up(out: Path) -> list[str]:
    return [sys.executable, "-m", "zuav", "up", "--out", str(out), "--port", str(free_port()),
            "--quiet", *ARGS]


def stopped_cleanly(out: Path, wrapper: subprocess.Popen[bytes]) -> None:
    """The wrapper ended, every process of the run is gone, run.json says `interrupted`."""
    run_id = run_id_of(out)
    try:
        wait_for(lambda: wrapper.poll() is not None, 90, "the wrapper to end")
        wait_for(lambda: not run_pids(run_id, out), 60, "every process of the run to end")
        assert not run_alive(run_id, out)
        assert status(out) == "interrupted", status(out)
    finally:
        for pid in run_pids(run_id, out):
            os.kill(pid, signal.SIGKILL)
        if wrapper.poll() is None:
            os.killpg(wrapper.pid, signal.SIGKILL)
            wrapper.wait()


@pytest.mark.parametrize("wrapper", ["bash", "time", "python"])
def test_ctrl_c_stops_zuav_up_under_a_wrapper(tmp_path: Path, wrapper: str) -> None:
    out = tmp_path / "up"
    cmd = shlex.join(zuav_up(out))
    argv = {
        # Two commands: bash does not exec zuav up in its own place.
        "bash": ["bash", "-c", f"{cmd}; echo ended $?"],
        "time": ["bash", "-c", f"time ( {cmd} ); echo ended $?"],
        "python": [sys.executable, "-c", "import subprocess, sys; "
                   "subprocess.run(sys.argv[1:])", *zuav_up(out)],
    }[wrapper]
    # The wrapper leads a new session's process group, as a terminal's job does.
    proc = subprocess.Popen(argv, stdin=subprocess.DEVNULL, stdout=subprocess.DEVNULL,
                            stderr=subprocess.DEVNULL, start_new_session=True)
    try:
        wait_for(lambda: learning(out), 600, "an episode done")
    except AssertionError:
        stopped_cleanly(out, proc)
        raise
    os.killpg(proc.pid, signal.SIGINT)  # the terminal's Ctrl-C
    stopped_cleanly(out, proc)


@pytest.mark.parametrize("command", ["up", "sim"])
def test_a_closed_terminal_stops_the_run_cleanly(tmp_path: Path, command: str) -> None:
    # An SSH session that drops: the run's terminal hangs up (writing to it fails with
    # EIO from then on) and its shell sends SIGHUP to the job's process group. The run
    # stops as on Ctrl-C, though its lines on the way out ("stopping: ...", "interrupted
    # after ...") cannot be written: every process ends, run.json says `interrupted`.
    out = tmp_path / command
    argv = [sys.executable, "-m", "zuav", command, "--out", str(out), *ARGS]
    if command == "up":
        argv += ["--port", str(free_port())]
    # SIGHUP as a terminal's job has it, whatever this process has (`nohup ./.ci/run`
    # passes on an ignored one).
    argv = [sys.executable, "-c", "import os, signal, sys; "
            "signal.signal(signal.SIGHUP, signal.SIG_DFL); os.execv(sys.argv[1], sys.argv[1:])",
            *argv]
    master, terminal = os.openpty()
    proc = subprocess.Popen(argv, stdin=subprocess.DEVNULL, stdout=terminal, stderr=terminal,
                            start_new_session=True)
    os.close(terminal)
    shown = Terminal(master)
    try:
        wait_for(lambda: learning(out), 600, "an episode done")
    except AssertionError:
        stopped_cleanly(out, proc)
        raise
    finally:
        shown.hang_up()
    assert b"episode" in shown.text, shown.text  # it was writing to the terminal
    os.killpg(proc.pid, signal.SIGHUP)  # the shell's SIGHUP to its job
    stopped_cleanly(out, proc)


def test_a_run_under_nohup_outlives_its_terminal(tmp_path: Path) -> None:
    # `nohup zuav up ... &`: SIGHUP is ignored, and stays so in every process of the run
    # (the agents forked by the zygote included): a hang-up stops nothing.
    out = tmp_path / "up"
    proc = subprocess.Popen(["nohup", *zuav_up(out)], stdin=subprocess.DEVNULL,
                            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
                            start_new_session=True)
    try:
        wait_for(lambda: learning(out), 600, "an episode done")
        run_id = run_id_of(out)
        before = set(run_pids(run_id, out))
        assert len(before) >= 5, before  # the launcher, router, supervisor, env, agents
        os.killpg(proc.pid, signal.SIGHUP)
        done = (out / "episodes.jsonl").read_text().count("\n")
        wait_for(lambda: (out / "episodes.jsonl").read_text().count("\n") >= done + 2, 300,
                 "two more episodes after the hang-up")
        assert before <= set(run_pids(run_id, out)), "a process of the run ended on SIGHUP"
        assert status(out) == "running"
    except BaseException:
        stopped_cleanly(out, proc)
        raise
    os.killpg(proc.pid, signal.SIGINT)
    stopped_cleanly(out, proc)


@pytest.mark.parametrize("command", ["up", "sim"])
def test_a_console_that_goes_away_fails_no_run(tmp_path: Path, command: str) -> None:
    # `zuav sim ... 2>&1 | head -3`, or a `| tee` that ended: the reader of the run's
    # output is gone, and every write there fails (EPIPE). The run goes on to its end
    # (before: `zuav sim` failed on its next line, run.json `failed`).
    out = tmp_path / command
    argv = [sys.executable, "-m", "zuav", command, "--out", str(out), "--uavs", "2",
            "--episodes", "8", "--steps", "50", "--greedy", "--scenario", "clusters"]
    if command == "up":
        argv += ["--port", str(free_port())]
    proc = subprocess.Popen(argv, stdin=subprocess.DEVNULL, stdout=subprocess.PIPE,
                            stderr=subprocess.STDOUT, start_new_session=True)
    try:
        assert proc.stdout is not None
        for _ in range(3):
            proc.stdout.readline()  # `head -3`
        proc.stdout.close()
        assert proc.wait(timeout=300) == 0
    finally:
        if proc.poll() is None:
            os.killpg(proc.pid, signal.SIGKILL)
            proc.wait()
    assert status(out) == "complete"
    assert (out / "episodes.jsonl").read_text().count("\n") == 8


def _close_std_fds() -> None:
    for fd in (0, 1, 2):
        os.close(fd)


@pytest.mark.parametrize("command", ["up", "sim"])
def test_a_run_started_with_its_console_closed(tmp_path: Path, command: str) -> None:
    # `zuav up ... <&- >&- 2>&-`, as a daemon's launcher may start it: descriptors 0-2
    # closed. Before, the next files opened took their numbers: `zuav up` passed one of
    # its own pipes to its children as their output, and failed ("the router exited with
    # code 0 before listening"); `zuav sim` failed on a stderr Python had set to None.
    out = tmp_path / command
    argv = [sys.executable, "-m", "zuav", command, "--out", str(out), "--uavs", "2",
            "--episodes", "2", "--steps", "5", "--greedy", "--scenario", "clusters"]
    if command == "up":
        argv += ["--port", str(free_port())]
    proc = subprocess.Popen(argv, preexec_fn=_close_std_fds, start_new_session=True)
    try:
        assert proc.wait(timeout=300) == 0
    finally:
        if proc.poll() is None:
            os.killpg(proc.pid, signal.SIGKILL)
            proc.wait()
    assert status(out) == "complete"
    assert (out / "episodes.jsonl").read_text().count("\n") == 2


class Terminal:
    """A pty's master side: shows (keeps) what the run writes, until it hangs up."""

    def __init__(self, master: int) -> None:
        self.master = master
        self.text = b""
        self.closing = threading.Event()
        self.reader = threading.Thread(target=self._read, daemon=True)
        self.reader.start()

    def _read(self) -> None:
        while not self.closing.is_set():
            if select.select([self.master], [], [], 0.1)[0]:
                try:
                    self.text += os.read(self.master, 65536)
                except OSError:
                    return

    def hang_up(self) -> None:
        """Close the terminal: from now on the run's writes to it fail with EIO."""
        self.closing.set()
        self.reader.join(timeout=10)
        os.close(self.master)


def test_a_killed_launcher_leaves_nothing_behind(tmp_path: Path, up_runs) -> None:
    out = tmp_path / "up"
    run: ZuavUp = up_runs(out, *ARGS)
    wait_for(lambda: learning(out), 600, "an episode done")
    members = run.members()
    assert len(members) >= 5  # router, supervisor, env, two agents
    os.kill(run.proc.pid, signal.SIGKILL)  # the launcher only
    run.proc.wait(timeout=10)
    wait_for(lambda: group_members(run.pgid) == [], 60, "every process of the run to end")
    assert status(out) == "interrupted"


def test_a_ctrl_c_while_python_starts_ends_the_process_quietly() -> None:
    # A process of a run gets the terminal's Ctrl-C while Python is still starting
    # (site, imports). Its zuav parent starts it with the stop signals blocked, so the
    # Ctrl-C waits; `zuav.__main__.entry` unblocks them and ends with 130, no traceback.
    # Here the signal is made pending before exec, as the parent's block keeps it (with
    # its default action, as a parent's handler becomes in its child: pytest's workers
    # ignore SIGINT, and an ignored signal is discarded).
    pending = ("import os, signal, sys; signal.signal(signal.SIGINT, signal.SIG_DFL); "
               "signal.pthread_sigmask(signal.SIG_BLOCK, "
               "{signal.SIGINT}); os.kill(os.getpid(), signal.SIGINT); "
               "os.execv(sys.executable, [sys.executable, '-m', 'zuav', '--version'])")
    r = subprocess.run([sys.executable, "-c", pending], capture_output=True, text=True,
                       timeout=120)
    assert (r.returncode, r.stdout, r.stderr) == (130, "", "")


def _sigint_default() -> None:
    # A terminal's job has SIGINT at its default; pytest's workers ignore it, and their
    # children inherit that: a Ctrl-C before zuav has taken the signal would be lost.
    signal.signal(signal.SIGINT, signal.SIG_DFL)


@pytest.mark.parametrize("when", ["made", "running"])
def test_a_ctrl_c_as_the_run_starts_ends_it_interrupted(tmp_path: Path, when: str) -> None:
    # The terminal's Ctrl-C to every process as soon as the run directory is made (the
    # launcher and the router are starting), or as soon as the supervisor says the run
    # is running (the env, the zygote and the agents are starting). Before, some of
    # these ended with "the router exited with code 0 before listening" (exit code 2),
    # tracebacks of interrupted imports, or run.json left `starting` or `running`.
    out = tmp_path / "r"
    proc = subprocess.Popen([sys.executable, "-m", "zuav", "up", "--out", str(out),
                             "--port", str(free_port()), "--uavs", "4", "--episodes", "1",
                             "--steps", "50", "--greedy", "--scenario", "clusters"],
                            stdin=subprocess.DEVNULL, stdout=subprocess.DEVNULL,
                            stderr=subprocess.PIPE, text=True, start_new_session=True,
                            preexec_fn=_sigint_default)
    try:
        wait_for(lambda: proc.poll() is not None or (out / "run.json").exists() and (
            when == "made" or status(out) == "running"), 120, f"the run {when}")
        os.killpg(proc.pid, signal.SIGINT)
        _, err = proc.communicate(timeout=120)
    finally:
        if proc.poll() is None:
            os.killpg(proc.pid, signal.SIGKILL)
            proc.wait()
    assert proc.returncode == 130, err[-3000:]
    assert "Traceback" not in err and "Fatal Python error" not in err, err[-3000:]
    assert status(out) == "interrupted", err[-3000:]
