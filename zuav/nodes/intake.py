"""What a node does with what it receives: the checks after Zenoh's, in one place.

A mixin of `zuav.nodes.actor.Node` (whose `identity`, `drops`, `run`, `role`,
`max_message` and `settings` it reads). A payload is checked in this order, each failure
dropped, counted and logged (once per kind, reason and sender): on Zenoh's thread,
before it is queued, the cheap checks (`identity_admit`: its tag for us, a copy, its
signer's budget); then on the node's thread its signature (`decode`, `reply_body`), the
message itself (`zuav.mesh.codec`), and whether its episode and tick fit the run
(`absurd`). A payload Zenoh delivered under another key than the one it was sealed for
(`misrouted`) is not a forgery: taken under its own key if it is of the handler's kind,
else lost, as with a link.
"""

from __future__ import annotations

import logging
import struct
import time
from typing import Any

from zuav.config import Settings
from zuav.mesh import codec, keys
from zuav.mesh.handles import CLOCK_REPLY, QUERY_WINDOW_S
from zuav.mesh.identity import DUPLICATE, NOT_ADDRESSED, Identity, Refused

log = logging.getLogger("zuav.node")

MAX_MESSAGE = 4 * 1024 * 1024
"""The largest publication a node takes, bytes (4 MiB: a world state of some 170 000
users); a larger one is refused on arrival, before it is queued or decoded."""
MAX_REPLY = 256 * 1024 * 1024
"""The largest query reply a node takes, bytes (a checkpoint with its replay buffer:
2.3 MiB with the paper's settings)."""


def kind_of(key: str) -> str:
    """The kind of a zuav key (``obs``, ``beacon``...), ``unknown`` for another."""
    try:
        return keys.parse_key(key).kind
    except ValueError:
        return "unknown"


def other_version_line(expect: type, version: str, key: str) -> str:
    """What a message of another schema version means, and what to do, in one line."""
    from zuav.version import __version__

    sender = "/".join(expect.SENDER) if isinstance(expect.SENDER, tuple) else expect.SENDER
    return (f"the {sender}'s {expect.KIND} messages on {key} are of message schema "
            f"{version}, and this zuav ({__version__}) speaks {codec.SCHEMA_VERSION}: "
            "run one zuav version on every host of a run")


class Intake:
    """`Node`'s checks of what it receives (see the module's docstring)."""

    run: str
    role: str
    identity: Identity | None
    drops: codec.DropCounter
    max_message: int
    clock_off: float | None
    _other_versions: set[str]

    def identity_admit(self, key: str, payload: bytes, size: int) -> bool:
        """The cheap checks of a payload on `key` (`Identity.admit`), on Zenoh's thread:
        True if it may be queued; a refusal is counted (an ignored one is not). A
        payload sealed for another key (`misrouted`) is queued: its handler's `decode`
        sorts it, as it does what comes straight from Zenoh."""
        ident = self.identity
        if ident is None:
            return True
        try:
            ident.admit(key, payload)
        except Refused as e:
            if self.misrouted(key, e, payload) is not None:
                return True  # its handler's `decode` takes it, or drops it as lost
            self.refused(kind_of(key), key, e, size)
            return False
        return True

    def refused(self, kind: str, key: str, e: Refused, size: int) -> None:
        """Count a refusal of a `kind` payload: a bad message, or one meant for others
        (`on_unaddressed`), or a copy of one already taken (ignored)."""
        if e.reason == NOT_ADDRESSED:
            self.on_unaddressed(kind, size)
        elif e.reason != DUPLICATE:
            self.drops.drop(kind, e.reason, key, sender=e.signer)

    def misrouted(self, key: str, e: Refused, payload: bytes,
                  cell_size: float | None = None) -> str | None:
        """The key a payload refused on `key` was sealed for, if it is another one
        (`Identity.misrouted`: Zenoh delivered it under a key it was not put on); None
        for any other refusal."""
        if e.reason != "bad_tag" or self.identity is None:
            return None
        return self.identity.misrouted(key, payload, cell_size)

    def reply_body(self, reply: Any, key: str, kind: str) -> bytes | None:
        """The checked body of a reply to a query on `key` (None for an error reply;
        one on another key, unsigned, or not its sender's to give is dropped and
        counted as `kind`)."""
        if reply.ok is None:
            skew = self.clock_skew_of(reply, key)
            if skew is not None and self.clock_off is None:
                self.clock_off = skew
                log.error("%s: this host's clock is %+.0f s off the clock of the node that "
                          "answers on %s (more than %.0f s): its answers are refused; the "
                          "hosts' clocks must agree (NTP)", self.role, skew, key,
                          QUERY_WINDOW_S)
            return None
        got = str(reply.ok.key_expr)
        if got != key:
            self.drops.drop(kind, "wrong_key", got)
            return None
        payload = reply.ok.payload
        if len(payload) > MAX_REPLY:
            self.drops.drop(kind, "too_large", key)
            return None
        try:
            assert self.identity is not None
            return self.identity.open_reply(key, payload.to_bytes())
        except Refused as e:
            self.refused(kind, key, e, len(payload))
            return None

    def reply_message(self, reply: Any, key: str, expect: type) -> Any | None:
        """One reply to a query on `key` (the queryable's sender's, signed), decoded as
        `expect` and fitting the run (`absurd`); None for a bad one, dropped, counted and
        logged."""
        body = self.reply_body(reply, key, expect.KIND)
        if body is None:
            return None
        try:
            msg = codec.decode(body, expect, run=self.run)
        except codec.BadMessage as err:
            self.drops.drop(expect.KIND, err.reason, key)
            return None
        return self._fitting(msg, expect, key)

    def _fitting(self, msg: Any, expect: type, key: str) -> Any | None:
        """`msg` if it fits the run (`absurd`); else None, dropped and counted."""
        why = self.absurd(msg)
        if why is not None:
            self.drops.drop(expect.KIND, why, key)
            return None
        return msg

    def clock_skew_of(self, reply: Any, key: str) -> float | None:
        """From an error reply to our query on `key`, sealed by the queryable's node:
        how far (s) our clock is ahead of its (`_tell_the_time`), or None."""
        err = getattr(reply, "err", None)
        if err is None or self.identity is None:
            return None
        try:
            body = self.identity.open_reply(key, err.payload.to_bytes())
        except Refused:
            return None
        if len(body) != len(CLOCK_REPLY) + 8 or not body.startswith(CLOCK_REPLY):
            return None
        return (time.time_ns() - struct.unpack(">Q", body[len(CLOCK_REPLY):])[0]) / 1e9

    def decode(self, sample: Any, expect: type, **checks: Any) -> Any | None:
        """Check and decode a sample: its size, its signature and signer, the message,
        and that it fits the run (`absurd`); a bad one is dropped, counted and logged."""
        key = str(sample.key_expr)
        payload = sample.payload
        if len(payload) > self.max_message:
            self.drops.drop(expect.KIND, "too_large", key)
            return None
        raw = payload.to_bytes()
        assert self.identity is not None
        try:
            try:
                body = self.identity.open(key, raw)
            except Refused as e:
                own = self.misrouted(key, e, raw, checks.get("cell_size"))
                if own is None:
                    raise
                # Under another key of its own kind (a beacon of another cell, the
                # action of another UAV), it is taken under the key it was made for;
                # of another kind, it is lost, as with a link.
                taken = kind_of(own) == expect.KIND
                self.drops.misrouted(kind_of(own), key, own, taken=taken)
                if not taken:
                    return None
                key, body = own, self.identity.open(own, raw)
            msg = codec.decode(body, expect, key, run=self.run, **checks)
        except Refused as e:
            self.refused(expect.KIND, key, e, len(payload))
            return None
        except codec.BadMessage as e:
            self.drops.drop(expect.KIND, e.reason, key)
            if e.reason == "wrong_version":
                self.other_version(expect, e.detail, key)
            return None
        return self._fitting(msg, expect, key)

    def other_version(self, expect: type, version: str, key: str) -> None:
        """A message whose sender passed every check of its identity (the seal comes
        before the codec) but speaks another message schema: another zuav on its host.
        Said once per kind, in words, beside the drop's count; a node that cannot go on
        without that sender stops here (`AgentNode`)."""
        if expect.KIND in self._other_versions:
            return
        self._other_versions.add(expect.KIND)
        log.error("%s: %s", self.role, other_version_line(expect, version, key))

    def on_unaddressed(self, kind: str, size: int) -> None:
        """A `kind` message of `size` bytes with a MAC for other receivers only (a
        beacon of a UAV out of reach): ignored; a node that counts its traffic counts it
        here."""

    def absurd(self, msg: Any) -> str | None:
        """Why a valid message cannot belong to this run (an episode past the run's
        last, a tick past an episode's last), or None. Checked once the node knows the
        run's settings."""
        s: Settings | None = getattr(self, "settings", None)
        if s is None:
            return None
        if getattr(msg, "episode", -1) >= s.run.episodes:
            return "absurd_episode"
        if getattr(msg, "tick", 0) > s.run.steps:
            return "absurd_tick"
        return None
