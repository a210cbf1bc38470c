"""A zuav process's standard output and error when their reader goes away.

A run's lines on the console say how it goes; its run directory holds what it gives. So
when the console stops taking them (a terminal hung up: EIO; `| tee log` or `| head`
ended: EPIPE), a run must go on, or stop as it was asked to, not fail on a line it could
not print. `guard` wraps `sys.stdout` and `sys.stderr` so that the first write that fails
points that descriptor at /dev/null (`silence`) and the rest of the process writes there,
Zenoh's own log lines included. No imports beyond the standard library.
"""

from __future__ import annotations

import os
import sys
from typing import Any, TextIO

__all__ = ["guard", "open_std_fds", "silence"]


def open_std_fds() -> None:
    """Descriptors 0, 1 and 2 open, on /dev/null where they were closed (a caller that
    closed them: `zuav up >&-`, a daemon's launcher), and `sys.stdin`, `stdout` and
    `stderr` on them where Python found none. Else the next files the process opens get
    those numbers: its output goes into a socket or a pipe of its own, and so does the
    output of every child it starts (a router that printed into the launcher's
    lifeline). First thing in a process, before it opens anything."""
    for fd, name, mode in ((0, "stdin", "r"), (1, "stdout", "w"), (2, "stderr", "w")):
        try:
            os.fstat(fd)
        except OSError:
            null = os.open(os.devnull, os.O_RDWR)
            if null != fd:
                os.dup2(null, fd)
                os.close(null)
        if getattr(sys, name) is None:
            setattr(sys, name, open(fd, mode, encoding="utf-8", closefd=False,
                                    errors="backslashreplace" if fd == 2 else "strict"))


def silence(fd: int) -> None:
    """Point descriptor `fd` at /dev/null (its reader is gone)."""
    null = os.open(os.devnull, os.O_WRONLY)
    try:
        os.dup2(null, fd)
    except OSError:
        pass  # closed: nothing writes there
    finally:
        os.close(null)


class Guarded:
    """A text stream whose writes never fail for want of a reader: see the module."""

    def __init__(self, stream: TextIO) -> None:
        self._stream = stream

    def _gone(self) -> None:
        try:
            silence(self._stream.fileno())
        except (OSError, ValueError):
            pass  # no descriptor (a test's capture): the text is dropped

    def write(self, text: str) -> int:
        try:
            return self._stream.write(text)
        except OSError:
            self._gone()
            return len(text)

    def flush(self) -> None:
        try:
            self._stream.flush()
        except OSError:
            self._gone()
            try:
                self._stream.flush()  # what was buffered goes to /dev/null
            except OSError:
                pass

    def __getattr__(self, name: str) -> Any:
        return getattr(self._stream, name)


def guard() -> None:
    """Wrap this process's `sys.stdout` and `sys.stderr` (once)."""
    for name in ("stdout", "stderr"):
        stream = getattr(sys, name)
        if stream is not None and not isinstance(stream, Guarded):
            setattr(sys, name, Guarded(stream))
