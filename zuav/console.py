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

__all__ = ["guard", "silence"]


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
