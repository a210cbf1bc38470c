"""Why a message is dropped (`BadMessage`, a stable reason slug) and the count of the
drops of a node (`DropCounter`: per kind and reason, logged rate-limited). Every node
counts what it drops with one; run.json's ``bad_messages`` is its count."""

from __future__ import annotations

import logging
import threading

log = logging.getLogger("zuav.mesh")


class BadMessage(ValueError):
    """A payload that is not a valid message; `reason` is a short stable slug."""

    def __init__(self, reason: str, detail: str = "") -> None:
        super().__init__(reason, detail)
        self.reason = reason
        """Short stable slug, e.g. ``bad_field:x`` (see the module docstring)."""
        self.detail = detail
        """Free text for logs; not stable."""

    def __str__(self) -> str:
        return f"{self.reason}: {self.detail}" if self.detail else self.reason


class DropCounter:
    """Counts rejected messages per (kind, reason) and logs them, rate-limited.

    The first `first` drops of each (kind, reason) are logged at WARNING, then only
    every `every`-th, so a flood of bad messages cannot flood the log. A drop that names
    its `sender` (a refused signature, `zuav.mesh.identity`) is logged once per (kind,
    reason, sender) only. At most `MAX_REASONS` (kind, reason) pairs are told apart (a
    sender can make up reasons: ``extra_field:<any name>``); further ones count as
    ``(kind, "other")``. Thread-safe.
    """

    MAX_REASONS = 1024
    MAX_SENDERS = 4096

    def __init__(self, name: str = "", *, first: int = 5, every: int = 1000,
                 logger: logging.Logger | None = None) -> None:
        self.name = name
        self.first = first
        self.every = every
        self._log = logger or log
        self._counts: dict[tuple[str, str], int] = {}
        self._told: set[tuple[str, str, str]] = set()
        self._lock = threading.Lock()
        self.total = 0
        """Drops of every kind and reason so far."""
        self._misrouted: dict[str, int] = {}

    def drop(self, kind: str | type, reason: str | BadMessage, key: str | None = None,
             *, sender: str | None = None) -> int:
        """Count one dropped message; returns the count of its (kind, reason)."""
        if isinstance(kind, type):
            kind = getattr(kind, "KIND", kind.__name__)
        detail = ""
        if isinstance(reason, BadMessage):
            reason, detail = reason.reason, reason.detail
        with self._lock:
            if (kind, reason) not in self._counts and len(self._counts) >= self.MAX_REASONS:
                reason = "other"
            n = self._counts.get((kind, reason), 0) + 1
            self._counts[(kind, reason)] = n
            self.total += 1
            tell = False
            if sender is not None:
                told = (kind, reason, sender)
                tell = told not in self._told and len(self._told) < self.MAX_SENDERS
                if tell:
                    self._told.add(told)
        if sender is not None:
            if tell:
                who = f"{self.name}: " if self.name else ""
                self._log.warning("%srefused %s message on %s from %s: %s (logged once "
                                  "per kind, reason and sender)", who, kind, key, sender,
                                  reason)
            return n
        if n <= self.first or n % self.every == 0:
            who = f"{self.name}: " if self.name else ""
            more = (f" (from now on logged every {self.every}th)"
                    if n == self.first else "")
            self._log.warning("%sdropped %s message on %s: %s%s (%d so far)%s", who, kind,
                              key, reason, f" ({detail})" if detail else "", n, more)
        return n

    def misrouted(self, kind: str, key: str, own: str, *, taken: bool) -> int:
        """Count a `kind` payload that arrived under `key` though sealed for `own`, its
        own key (`zuav.mesh.identity.Identity.misrouted`): `taken` under its own key,
        or dropped as a message lost with a link; never a bad message (`total` is not
        moved). Said once per kind, at INFO. Returns that kind's count."""
        with self._lock:
            if kind not in self._misrouted and len(self._misrouted) >= self.MAX_REASONS:
                kind = "other"
            n = self._misrouted[kind] = self._misrouted.get(kind, 0) + 1
        if n == 1:
            who = f"{self.name}: " if self.name else ""
            self._log.info("%sa %s message sealed for %s arrived under %s (Zenoh delivered "
                           "it under another key, as it can while links are made again): "
                           "%s", who, kind, own, key,
                           "taken under its own key" if taken
                           else "dropped, as a message lost with a link")
        return n

    def misrouted_as_dict(self) -> dict[str, int]:
        """``{"<kind>": count}`` of the payloads that arrived under another key, sorted."""
        with self._lock:
            return dict(sorted(self._misrouted.items()))

    def count(self, kind: str, reason: str) -> int:
        """Drops of one (kind, reason) so far."""
        with self._lock:
            return self._counts.get((kind, reason), 0)

    def as_dict(self) -> dict[str, int]:
        """``{"<kind>:<reason>": count}``, sorted by key."""
        with self._lock:
            return {f"{k}:{r}": n for (k, r), n in sorted(self._counts.items())}

    def __repr__(self) -> str:
        return f"DropCounter({self.name!r}, total={self.total})"

