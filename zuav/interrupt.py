"""Ctrl-C and SIGTERM for a run in this process (`zuav sim`, `zuav eval`): kept on record.

Python turns SIGINT into a KeyboardInterrupt raised wherever the main thread is. Raised
inside a C extension's callback into Python (a library's logging hook, a listener), it
can be swallowed there, and the run would go on as if nothing was asked (on CI, a
`zuav sim --live` ran on for minutes after its Ctrl-C). So the handlers here also keep
the request (`requested`), and the run loop asks `check` at every tick: a request whose
KeyboardInterrupt was lost still stops the run, at the next tick.
"""

from __future__ import annotations

import signal
import threading
from collections.abc import Iterator
from contextlib import contextmanager
from typing import Any

__all__ = ["check", "kept", "requested"]

_requested = threading.Event()


def _handler(signum: int, frame: Any) -> None:
    _requested.set()
    raise KeyboardInterrupt


def requested() -> bool:
    """Whether Ctrl-C or SIGTERM came since `kept` began."""
    return _requested.is_set()


def check() -> None:
    """Raise KeyboardInterrupt if a stop was asked (its first one may have been lost)."""
    if _requested.is_set():
        raise KeyboardInterrupt


@contextmanager
def kept() -> Iterator[None]:
    """SIGINT and SIGTERM raise KeyboardInterrupt and are kept on record while inside;
    the previous handlers come back after."""
    _requested.clear()
    old = {s: signal.signal(s, _handler) for s in (signal.SIGINT, signal.SIGTERM)}
    try:
        yield
    finally:
        for s, h in old.items():
            signal.signal(s, h)
        _requested.clear()
