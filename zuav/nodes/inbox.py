"""A node's inbox: a FIFO bounded in items and in payload bytes (issue #18).

Zenoh's callbacks put what arrives here and the node's thread takes it out (`Node.pump`,
`zuav.nodes.actor`). A node that falls behind, or a flood, cannot grow it without
bound: a put beyond either bound drops the oldest items first, and counts them.
"""

from __future__ import annotations

import collections
import queue
import threading
from collections.abc import Callable
from typing import Any

import zenoh

__all__ = ["INBOX_BYTES", "INBOX_ITEMS", "Inbox", "payload_size"]

INBOX_ITEMS = 100_000
"""The most items an inbox holds; beyond it the oldest is dropped (and counted)."""
INBOX_BYTES = 256 * 1024 * 1024
"""The most payload bytes an inbox holds (the oldest items go first beyond it)."""


class Inbox:
    """A FIFO bounded in items and in payload bytes: a put beyond either bound drops the
    oldest items first (`dropped` counts them, `on_drop` hears of each)."""

    def __init__(self, max_items: int = INBOX_ITEMS, max_bytes: int = INBOX_BYTES,
                 on_drop: Callable[[Any], None] | None = None) -> None:
        self.max_items, self.max_bytes = max_items, max_bytes
        self.on_drop = on_drop
        self._q: collections.deque[tuple[Any, int]] = collections.deque()
        # Reentrant: a signal handler (`request_stop`) may put while this thread holds it.
        self._cv = threading.Condition(threading.RLock())
        self.bytes = 0
        """Payload bytes held now."""
        self.dropped = 0
        self.peak_bytes = 0

    def put(self, item: Any, size: int = 0) -> None:
        gone = []
        with self._cv:
            q = self._q
            while q and (len(q) >= self.max_items or self.bytes + size > self.max_bytes):
                old, n = q.popleft()
                self.bytes -= n
                gone.append(old)
            q.append((item, size))
            self.bytes += size
            self.peak_bytes = max(self.peak_bytes, self.bytes)
            self.dropped += len(gone)
            self._cv.notify()
        if self.on_drop is not None:
            for old in gone:
                self.on_drop(old)

    def get(self, timeout: float | None = None) -> Any:
        """The oldest item; `queue.Empty` after `timeout` seconds (None: no limit)."""
        with self._cv:
            if not self._q and not self._cv.wait_for(lambda: bool(self._q), timeout):
                raise queue.Empty
            item, n = self._q.popleft()
            self.bytes -= n
            return item

    def __len__(self) -> int:
        return len(self._q)


def payload_size(item: Any) -> int:
    """Payload bytes of a sample or a reply (0 for a query, a token, a wake-up)."""
    if isinstance(item, zenoh.Sample):
        return len(item.payload)
    if isinstance(item, zenoh.Reply):
        return len(item.ok.payload) if item.ok is not None else 0
    return 0
