"""Ctrl-C, SIGTERM and SIGHUP for a run in this process (`zuav sim`, `zuav eval`): kept on
record. The signals that stop a run as Ctrl-C does (`STOP_SIGNALS`) are named here for
every zuav process.

Python turns SIGINT into a KeyboardInterrupt raised wherever the main thread is. Raised
inside a C extension's callback into Python (a library's logging hook, a listener), it
can be swallowed there, and the run would go on as if nothing was asked (on CI, a
`zuav sim --live` ran on for minutes after its Ctrl-C). So the handlers here also keep
the request (`requested`), and the run loop asks `check` at every tick: a request whose
KeyboardInterrupt was lost still stops the run, at the next tick.
"""

from __future__ import annotations

import os
import signal
import stat
import threading
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from typing import Any

from zuav.console import silence

__all__ = ["STOP_SIGNALS", "check", "hung_up", "kept", "on_stop_signals", "requested",
           "starting_children", "stop_signals"]

STOP_SIGNALS = (signal.SIGINT, signal.SIGTERM, signal.SIGHUP)
"""What stops a run as Ctrl-C does: Ctrl-C (SIGINT), SIGTERM (a timeout, a job scheduler,
`docker stop`) and SIGHUP (its terminal closed: an SSH session that dropped; the shell
sends it to the job's processes). Without a handler SIGHUP killed every process outright:
`run.json` stayed `running` and the recording unclosed."""


def stop_signals() -> tuple[signal.Signals, ...]:
    """`STOP_SIGNALS` but SIGHUP when this process ignores it: started under `nohup` (or
    by a zuav process that was), the run is meant to outlive its terminal."""
    if signal.getsignal(signal.SIGHUP) == signal.SIG_IGN:
        return tuple(s for s in STOP_SIGNALS if s != signal.SIGHUP)
    return STOP_SIGNALS

@contextmanager
def starting_children() -> Iterator[None]:
    """Start zuav processes inside this: the stop signals are blocked in this thread
    meanwhile, so that each child begins with them blocked (a signal mask outlives
    exec) and a Ctrl-C that reaches it while Python is still starting (the terminal
    sends it to the whole process group) waits, instead of breaking an import with a
    traceback or "Fatal Python error: init_import_site". The child unblocks them first
    thing (`zuav.__main__.entry`), and one that came meanwhile ends it there, quietly;
    here, one that came is taken once the block ends."""
    if not hasattr(signal, "pthread_sigmask"):
        yield
        return
    before = signal.pthread_sigmask(signal.SIG_BLOCK, STOP_SIGNALS)
    try:
        yield
    finally:
        signal.pthread_sigmask(signal.SIG_SETMASK, before)


_requested = threading.Event()


class RunInterrupted(KeyboardInterrupt):
    """Ctrl-C during a run, after the runner said where it stopped (the run directory
    is marked interrupted and keeps the episodes done; `zuav.sim.train`)."""


def hung_up(signum: int) -> None:
    """After SIGHUP, what this process writes to a terminal (now hung up: every write
    fails with EIO) goes to /dev/null instead, Zenoh's own writes included, so that a line
    on the way out cannot turn a clean stop into an error (`zuav.console`). Standard
    output and error that are files or pipes are kept."""
    if signum != signal.SIGHUP:
        return
    for fd in (1, 2):
        try:
            if stat.S_ISCHR(os.fstat(fd).st_mode):
                silence(fd)
        except OSError:
            pass  # closed: nothing writes there


def on_stop_signals(handler: Callable[[int, Any], None]) -> dict[int, Any]:
    """Install `handler` for every stop signal (`stop_signals`), called after `hung_up`;
    returns the handlers it replaced, to put back. The one way a zuav process takes them
    (`kept`, every node, the launcher)."""
    def on_signal(signum: int, frame: Any) -> None:
        hung_up(signum)
        handler(signum, frame)

    return {s: signal.signal(s, on_signal) for s in stop_signals()}


def _handler(signum: int, frame: Any) -> None:
    _requested.set()
    raise KeyboardInterrupt


def requested() -> bool:
    """Whether a stop signal (`STOP_SIGNALS`) came since `kept` began."""
    return _requested.is_set()


def check() -> None:
    """Raise KeyboardInterrupt if a stop was asked (its first one may have been lost)."""
    if _requested.is_set():
        raise KeyboardInterrupt


@contextmanager
def kept() -> Iterator[None]:
    """The stop signals (`stop_signals`) raise KeyboardInterrupt and are kept on record
    while inside; the previous handlers come back after."""
    _requested.clear()
    old = on_stop_signals(_handler)
    try:
        yield
    finally:
        for s, h in old.items():
            signal.signal(s, h)
        _requested.clear()
