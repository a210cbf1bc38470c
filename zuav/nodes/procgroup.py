"""The run's process group, from /proc: who is in it, what they run, ending it.

`zuav up` puts every process of a run in one process group (the launcher leads it); the
launcher ends the group when the run ends, and a supervisor that replaces a dead one
finds the env and the agents in it (`node_pids`) and drives them as `Adopted`. Linux
only (/proc, PR_SET_CHILD_SUBREAPER).

Every process of a run is tied to the launcher's life by a *lifeline*: a pipe whose
write end only the launcher holds and whose read end every child inherits (its number
in ``ZUAV_LIFELINE_FD``). When the launcher dies, even by SIGKILL, the pipe reads as
ended and each process stops itself as on SIGTERM (`watch_lifeline`). A supervisor's
death closes nothing (it holds only a read end), so its successor still adopts the env
and the agents. Unlike a parent-death signal, the lifeline does not care which process
started whom.
"""

from __future__ import annotations

import ctypes
import os
import shlex
import signal
import subprocess
import threading
import time

PR_SET_CHILD_SUBREAPER = 36
END_GRACE_S = 5.0
"""How long `end_group` lets the group's processes end on SIGTERM before SIGKILL."""
POLL_S = 0.02
"""How often a wait on a process that is not our child looks again."""
LIFELINE_ENV = "ZUAV_LIFELINE_FD"
"""The environment variable that names the lifeline's read end (a file descriptor)."""
LIFELINE_GRACE_S = 30.0
"""After the launcher died: how long a process stopping on its own may take before it
exits outright."""
LIFELINE_CHILD_DELAY_S = 10.0
"""After the launcher died: how long the env and the agents leave the supervisor to stop
them (so that it sees a stop, not an env that failed) before they stop on their own."""


def _stat(pid: int | str) -> list[str]:
    """The fields of /proc/<pid>/stat after the command name (state, ppid, pgrp, ...);
    empty if the process is gone."""
    try:
        with open(f"/proc/{pid}/stat", "rb") as f:
            stat = f.read().decode(errors="replace")
    except OSError:
        return []
    return stat[stat.rfind(")") + 2:].split()


def state(pid: int | str) -> str | None:
    """The process's state letter from /proc (R running, S sleeping, T stopped, t traced,
    Z zombie, D disk wait, ...); None if it is gone."""
    fields = _stat(pid)
    return fields[0] if fields else None


def cpu_ticks(pid: int | str) -> int | None:
    """The CPU time the process has used (user and system, in clock ticks); None if it
    is gone."""
    fields = _stat(pid)
    return int(fields[11]) + int(fields[12]) if len(fields) > 12 else None


def stopped(pid: int | str) -> bool:
    """Whether the process is stopped (SIGSTOP, a debugger) or gone: it cannot answer,
    however long one waits. A process that is only slow (R, S, D) is neither."""
    return state(pid) in (None, "T", "t", "Z", "X")


def in_group(pid: int | str, pgid: int) -> bool:
    """Whether `pid` is a live (not zombie) process of process group `pgid`."""
    fields = _stat(pid)
    return len(fields) > 2 and int(fields[2]) == pgid and fields[0] != "Z"


def group_members(pgid: int) -> list[int]:
    """Pids of the processes in process group `pgid` (from /proc), except this one."""
    me = os.getpid()
    return [int(e) for e in os.listdir("/proc")
            if e.isdigit() and int(e) != me and in_group(e, pgid)]


def reap_orphans(keep: set[int]) -> None:
    """Reap our zombie children but those in `keep` (whose Popen objects reap them):
    the processes of a dead supervisor, which became ours (we are the subreaper)."""
    me = os.getpid()
    for entry in os.listdir("/proc"):
        if not entry.isdigit() or int(entry) in keep:
            continue
        fields = _stat(entry)
        if len(fields) > 1 and fields[0] == "Z" and int(fields[1]) == me:
            try:
                os.waitpid(int(entry), os.WNOHANG)
            except ChildProcessError:
                pass


def become_subreaper() -> None:
    """Orphaned descendants become our children instead of the init process's (Linux)."""
    try:
        ctypes.CDLL(None, use_errno=True).prctl(PR_SET_CHILD_SUBREAPER, 1, 0, 0, 0)
    except (OSError, AttributeError):
        pass


def command_line(pid: int | str) -> list[str] | None:
    """A process's arguments, from /proc (None if it is gone). A process forked from the
    agents' zygote (`zuav.nodes.zygote`) has its command line as one shell-quoted
    string (setproctitle): split back into its arguments."""
    try:
        with open(f"/proc/{pid}/cmdline", "rb") as f:
            args = [a.decode(errors="replace") for a in f.read().split(b"\0") if a]
    except OSError:
        return None
    if len(args) == 1 and " -m zuav " in args[0]:
        try:
            return shlex.split(args[0])
        except ValueError:
            return args
    return args


def node_pids(pgid: int, role: str, uav: int | None = None) -> list[int]:
    """Pids of the `zuav <role> [--uav N]` processes in process group `pgid`."""
    out = []
    for pid in group_members(pgid):
        args = command_line(pid)
        if args is None:
            continue
        if "zuav" not in args or args[args.index("zuav") + 1:][:1] != [role]:
            continue
        if uav is None or ("--uav" in args and args[args.index("--uav") + 1] == str(uav)):
            out.append(pid)
    return out


def end_group(grace_s: float = END_GRACE_S, pgid: int | None = None) -> list[int]:
    """SIGTERM, then SIGKILL, every other process of group `pgid` (default: ours);
    returns what was left."""
    pgid = os.getpgrp() if pgid is None else pgid
    left = group_members(pgid)
    if not left:
        return []
    for pid in left:
        send(pid, signal.SIGTERM)
    end = time.monotonic() + grace_s
    while time.monotonic() < end and group_members(pgid):
        time.sleep(0.05)
    for pid in group_members(pgid):
        send(pid, signal.SIGKILL)
    return left


def send(pid: int, sig: int) -> None:
    """Signal `pid`; one that is gone already is no error."""
    try:
        os.kill(pid, sig)
    except ProcessLookupError:
        pass


def lifeline() -> tuple[int, int]:
    """A new lifeline (read end, write end), both not inherited unless passed on: the
    launcher keeps the write end and passes the read end to its children."""
    return os.pipe()


def lifeline_fd() -> int | None:
    """The lifeline's read end this process holds (``ZUAV_LIFELINE_FD``), if any."""
    try:
        fd = int(os.environ.get(LIFELINE_ENV, ""))
        os.fstat(fd)
    except (ValueError, OSError):
        return None
    return fd


def lifeline_fds() -> tuple[int, ...]:
    """`pass_fds` for a child of this process: the lifeline's read end, if we hold one."""
    fd = lifeline_fd()
    return () if fd is None else (fd,)


def watch_lifeline(delay_s: float = 0.0, grace_s: float = LIFELINE_GRACE_S) -> bool:
    """If this process holds a lifeline, watch it on a thread: once it ends (the
    launcher is gone), wait `delay_s` (the supervisor's children: it stops them), then
    stop as on SIGTERM, and exit outright if that takes over `grace_s`. Returns whether
    there is a lifeline."""
    fd = lifeline_fd()
    if fd is None:
        return False

    def watch() -> None:
        while True:
            try:
                if not os.read(fd, 64):
                    break  # every write end is closed: the launcher is gone
            except InterruptedError:
                continue
            except OSError:
                return
        time.sleep(delay_s)
        os.kill(os.getpid(), signal.SIGTERM)
        time.sleep(grace_s)
        os._exit(1)

    threading.Thread(target=watch, name="lifeline", daemon=True).start()
    return True


class NotOurChild:
    """A process of our group that is not our child (we cannot wait for it): what a
    `subprocess.Popen` answers (pid, poll, wait, signals, returncode), by polling.
    A subclass says how `poll` learns that it ended, and with which code."""

    UNKNOWN = 255
    """The exit code of one that ended when it is not ours to see."""

    def __init__(self, pid: int) -> None:
        self.pid = pid
        self.pgid = os.getpgrp()
        self.returncode: int | None = None

    def poll(self) -> int | None:
        raise NotImplementedError

    def wait(self, timeout: float | None = None) -> int:
        end = None if timeout is None else time.monotonic() + timeout
        while self.poll() is None:
            if end is not None and time.monotonic() >= end:
                raise subprocess.TimeoutExpired(str(self.pid), timeout or 0.0)
            time.sleep(POLL_S)
        assert self.returncode is not None
        return self.returncode

    def send_signal(self, sig: int) -> None:
        if self.poll() is None:
            send(self.pid, sig)

    def kill(self) -> None:
        self.send_signal(signal.SIGKILL)

    def terminate(self) -> None:
        self.send_signal(signal.SIGTERM)


class Adopted(NotOurChild):
    """A process of this run that an earlier supervisor started, found by its command line
    in our process group. Its exit code is unknown (`UNKNOWN`)."""

    def poll(self) -> int | None:
        if self.returncode is None and not in_group(self.pid, self.pgid):
            self.returncode = self.UNKNOWN
        return self.returncode


Child = subprocess.Popen[bytes] | NotOurChild
"""A process the supervisor drives: one it started, or one it adopted."""
