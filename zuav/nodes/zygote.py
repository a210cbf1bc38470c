"""Agents forked from one warm process: starting an agent costs a fork, not an import.

Importing torch costs every agent process about 2 s of CPU (measured: 2.0 s user of
`python -c "import torch"` here), the most of an agent's start: 4 agents, 9 s of a small
run's 23 s of CPU; 100 agents on two cores, about 100 s before the first tick. The
supervisor therefore starts one *zygote* (`Zygote`, ``python -m zuav zygote``) that
imports what an agent needs (torch, numpy, zenoh, `zuav.nodes.agent`) and runs a
learner's first update once (`zuav.agents.learner.warm_up`: torch's first optimiser
imports its compiler, 1.4 s of CPU more per agent), starts no thread of its own and
opens no session, and forks each local agent from it (the way a
`multiprocessing` forkserver does; its own API cannot give the child a command line
and file descriptors of the supervisor's choosing). A fork of a process that has
imported torch but run nothing is what torch's DataLoader workers are.

The protocol is one Unix socket pair (SOCK_SEQPACKET: a message per packet). The
supervisor sends `{"argv", "env", "fds"}` with the file descriptors named in ``fds``
(its lifeline, `procgroup`) attached (SCM_RIGHTS); the zygote forks and answers
`{"pid"}`, or `{"error"}`. The child takes the command line it was given (setproctitle:
``ps`` and `procgroup.node_pids` see ``python -m zuav agent --uav N ...``), the
environment, the descriptors at their numbers and the default signal handlers, runs
`zuav.cli` on its arguments and exits with its code. The zygote reaps its children and
sends `{"exit", "code"}` for each (`Forked` answers as `subprocess.Popen` does, with
the real exit code). It leaves once its socket closes (its supervisor gone), and its
children go on: they are the run's, adopted by the next supervisor as before.

Any failure to start or to use the zygote falls back to a plain process per agent
(`Children._popen`); ``mesh.fork_agents = false`` never uses one.
"""

from __future__ import annotations

import json
import logging
import os
import queue
import selectors
import shlex
import signal
import socket
import subprocess
import sys
import threading
from typing import Any

from zuav import spawn
from zuav.interrupt import starting_children
from zuav.nodes.procgroup import NotOurChild, in_group

log = logging.getLogger("zuav.zygote")

READY_S = 120.0
"""How long the supervisor waits for the zygote's answer to a start: the first waits
for its imports (seconds; a loaded machine, tens of seconds); then the plain start."""
MAX_MESSAGE = 1 << 20
"""The longest request (an agent's command line and environment)."""
MAX_FDS = 16


class Zygote:
    """The supervisor's side: the zygote process, and the agents started from it."""

    def __init__(self, torch: bool = True) -> None:
        mine, theirs = socket.socketpair(socket.AF_UNIX, socket.SOCK_SEQPACKET)
        try:
            with starting_children():
                self.proc = subprocess.Popen(
                    spawn.command("zygote", "--fd", str(theirs.fileno()),
                                  *([] if torch else ["--no-torch"])),
                    stdin=subprocess.DEVNULL, env=spawn.environment(),
                    pass_fds=(theirs.fileno(),))
        except BaseException:
            mine.close()
            raise
        finally:
            theirs.close()
        self.sock = mine
        self.codes: dict[int, int] = {}
        """Exit codes of the children that ended, by pid (from the zygote)."""
        self.gone = threading.Event()
        """The zygote has ended (its socket closed)."""
        self._answers: queue.Queue[dict[str, Any] | None] = queue.Queue()
        self._lock = threading.Lock()
        threading.Thread(target=self._read, name="zuav-zygote", daemon=True).start()

    def _read(self) -> None:
        try:
            while True:
                data = self.sock.recv(MAX_MESSAGE)
                if not data:
                    break
                m = json.loads(data)
                if "exit" in m:
                    self.codes[int(m["exit"])] = int(m["code"])
                else:
                    self._answers.put(m)
        except (OSError, ValueError) as e:
            log.warning("the agents' zygote is unusable: %s", e)
        finally:
            self.gone.set()
            self._answers.put(None)

    def start(self, argv: list[str], fds: tuple[int, ...] = (),
              timeout: float = READY_S) -> Forked:
        """Fork a process running `argv` (``python -m zuav ...``) with this process's
        environment and the descriptors `fds` at the same numbers. OSError if the
        zygote cannot (gone, refused, no answer within `timeout`)."""
        req = json.dumps({"argv": argv, "env": dict(os.environ), "fds": list(fds)}).encode()
        with self._lock:
            if self.gone.is_set():
                raise OSError("the agents' zygote has ended")
            socket.send_fds(self.sock, [req], list(fds))
            try:
                m = self._answers.get(timeout=timeout)
            except queue.Empty:
                raise OSError(f"the agents' zygote did not answer within {timeout:g} s") \
                    from None
        if m is None or "pid" not in m:
            raise OSError(f"the agents' zygote could not start {argv[3:4]}: "
                          f"{(m or {}).get('error', 'it has ended')}")
        return Forked(int(m["pid"]), self)

    def close(self) -> None:
        """Close the socket: the zygote leaves, its children go on."""
        try:
            self.sock.shutdown(socket.SHUT_RDWR)
        except OSError:
            pass
        self.sock.close()
        try:
            self.proc.wait(timeout=5.0)
        except subprocess.TimeoutExpired:
            self.proc.kill()
            self.proc.wait()


class Forked(NotOurChild):
    """A process the zygote forked for us, its exit code from the zygote;
    `NotOurChild.UNKNOWN` if the zygote ended before it did."""

    def __init__(self, pid: int, zygote: Zygote) -> None:
        super().__init__(pid)
        self.zygote = zygote

    def poll(self) -> int | None:
        if self.returncode is None:
            code = self.zygote.codes.get(self.pid)
            if code is not None:
                self.returncode = code
            elif self.zygote.gone.is_set() and not in_group(self.pid, self.pgid):
                self.returncode = self.zygote.codes.get(self.pid, self.UNKNOWN)
        return self.returncode


# -- the zygote process ----------------------------------------------------------------
def serve(fd: int, torch: bool = True) -> int:
    """``zuav zygote``: import what an agent needs (torch unless not `torch`: the agents
    of a greedy fleet never import it), then fork one per request on socket `fd` until
    it closes."""
    sock = socket.socket(fileno=fd)
    hang_up = signal.getsignal(signal.SIGHUP)  # what its children get (SIG_IGN: nohup)
    for sig in (signal.SIGINT, signal.SIGHUP):  # a Ctrl-C or a hang-up: the supervisor's
        signal.signal(sig, signal.SIG_IGN)  # to handle; it ends when its socket closes
    import setproctitle

    # Its first call takes over the memory of argv (and moves environ): here, while both
    # are as the interpreter made them (a child's changed environment would defeat it).
    setproctitle.setproctitle(setproctitle.getproctitle())
    import numpy  # noqa: F401  (what every agent imports, once, here)
    import zenoh  # noqa: F401

    import zuav.cli  # noqa: F401
    import zuav.nodes.agent  # noqa: F401
    if torch:
        try:
            from zuav.agents.learner import warm_up
        except ImportError:  # a torch-free install: its agents need none
            pass
        else:
            warm_up()  # what each agent's first learner would do (1.4 s of CPU) done once
    wake_r, wake_w = os.pipe()
    os.set_blocking(wake_w, False)
    signal.set_wakeup_fd(wake_w)
    signal.signal(signal.SIGCHLD, lambda *_: None)  # wakes the selector
    children: set[int] = set()
    sel = selectors.DefaultSelector()
    sel.register(sock, selectors.EVENT_READ)
    sel.register(wake_r, selectors.EVENT_READ)
    try:
        while True:
            for key, _ in sel.select():
                if key.fileobj is wake_r:
                    os.read(wake_r, 4096)
                    continue
                try:
                    data, fds, _, _ = socket.recv_fds(sock, MAX_MESSAGE, MAX_FDS)
                except OSError:
                    data, fds = b"", []
                if not data:
                    return 0  # the supervisor is gone: our children go on
                pid = _fork(data, fds, sock, (wake_r, wake_w, sel.fileno()), hang_up)
                for f in fds:
                    os.close(f)
                if pid > 0:
                    children.add(pid)
                    _tell(sock, {"pid": pid})
                else:
                    _tell(sock, {"error": "fork failed"})
            _reap(sock, children)
    finally:
        _reap(sock, children)


def _tell(sock: socket.socket, m: dict[str, Any]) -> None:
    try:
        sock.send(json.dumps(m).encode())
    except OSError:
        pass  # the supervisor is gone: its successor adopts our children


def _reap(sock: socket.socket, children: set[int]) -> None:
    for pid in list(children):
        try:
            done, status = os.waitpid(pid, os.WNOHANG)
        except ChildProcessError:
            children.discard(pid)
            continue
        if done:
            children.discard(pid)
            _tell(sock, {"exit": pid, "code": os.waitstatus_to_exitcode(status)})


def _fork(data: bytes, fds: list[int], sock: socket.socket, close: tuple[int, ...],
          hang_up: Any) -> int:
    """Fork a child running the request, with SIGHUP as `hang_up` (as the zygote found
    it: ignored under nohup); its pid (-1 if the fork or the request failed)."""
    try:
        req = json.loads(data)
        argv, env, numbers = list(req["argv"]), dict(req["env"]), list(req["fds"])
        if len(numbers) != len(fds) or argv[1:3] != ["-m", "zuav"]:
            raise ValueError("a request this zygote cannot run")
        pid = os.fork()
    except (OSError, ValueError, KeyError, TypeError) as e:
        log.warning("zygote: %s", e)
        return -1
    if pid:
        return pid
    code = 1
    try:  # the child: never returns
        sock.close()
        signal.set_wakeup_fd(-1)
        for f in close:
            os.close(f)
        for sig in (signal.SIGCHLD, signal.SIGTERM):
            signal.signal(sig, signal.SIG_DFL)
        signal.signal(signal.SIGHUP, hang_up)
        signal.signal(signal.SIGINT, signal.default_int_handler)
        for number, f in zip(numbers, fds, strict=True):
            if f != number:
                os.dup2(f, number)
                os.close(f)
            os.set_inheritable(number, True)
        import setproctitle

        setproctitle.setproctitle(shlex.join(argv))
        os.environ.clear()
        os.environ.update(env)
        sys.argv = [argv[0], *argv[3:]]
        from zuav.cli import cli

        try:
            cli.main(args=argv[3:], prog_name="zuav")
            code = 0
        except SystemExit as e:
            code = e.code if isinstance(e.code, int) else (0 if e.code is None else 1)
    except BaseException:  # noqa: BLE001  (whatever it was, the child must exit here)
        import traceback

        traceback.print_exc()
    finally:
        try:
            sys.stdout.flush()
            sys.stderr.flush()
        finally:
            os._exit(code)
    raise AssertionError("unreachable")  # pragma: no cover
