"""The wire form of a sealed payload: its bytes, its hashes, its parsing. No keys here:
who seals and who may open is `zuav.mesh.identity`; a node's keys are
`zuav.mesh.credentials`.

Envelopes
---------
A payload is ``body || signer (4 bytes) [|| signature (64 bytes)] || m entries of
(receiver id (4 bytes) || tag (16 bytes)) || m (2 bytes) || magic``: ``b"s2"`` with the
Ed25519 signature, ``b"t2"`` without. `signer` is the UAV id, or `ENV` / `SUPERVISOR`;
each tag is a keyed BLAKE2b, under the directional key of the signer toward that
receiver, of the BLAKE2b digest of ``key || 0x00 || signer || body``; the signature
covers ``key || 0x00 || signer || body``. `key` is the concrete key the payload travels
on (a reply's: the query's key), which holds the run id: nothing sealed for one key or
run opens on any other.

A batch (`Identity.seal_batch`: the env's Obs of a tick) is signed once: ``b"b2"``, the
signature over ``b"zuav root\\0" || root`` of a Merkle tree of the batch's digests, and
``path || index (2 bytes) || depth (1 byte)`` after it, so a receiver climbs from its
digest to the root and checks that signature (`merkle`, `merkle_root`).

The receivers of a kind are declared where it is registered (``@message(..., to=...)``
in `zuav.mesh.messages`), or given by the sender (a beacon: the UAVs its Obs says wait
for it); a query's receiver is the node that answers on its key (`query_answerer`), a
reply's the one that asked.
"""

from __future__ import annotations

import hashlib
from dataclasses import dataclass

__all__ = ["BATCHED", "DUPLICATE", "IGNORED", "NOT_ADDRESSED", "SIGNED", "TAGGED",
           "Refused", "merkle", "merkle_root", "unverified_body"]

SIGNED = b"s2"
"""Last two bytes of a signed, addressed payload."""
TAGGED = b"t2"
"""Last two bytes of an addressed payload without a signature (``auth="mac"`` kinds)."""
BATCHED = b"b2"
"""The magic of a payload signed as one of a batch: the signature is over the root of a
Merkle tree of the batch's digests, and the payload carries its path to that root."""
SIG_LEN = 64
HASH_LEN = 32
MAX_DEPTH = 16
TAG_LEN = 16
ENTRY = 4 + TAG_LEN
"""Bytes per receiver: its id and its tag."""
MAX_RECEIVERS = 65535
NOT_ADDRESSED = "not_addressed"
"""A payload with tags for other receivers only: meant for others, not a bad message."""
DUPLICATE = "duplicate"
"""A payload already taken: a replay or a deliberate repeat, not a bad message."""
IGNORED = frozenset({NOT_ADDRESSED, DUPLICATE})
"""Refusals that nodes ignore rather than count as bad messages."""


class Refused(Exception):
    """A payload not meant for us, not good, or not its sender's to make."""

    def __init__(self, reason: str, signer: str = "?") -> None:
        super().__init__(reason, signer)
        self.reason = reason
        self.signer = signer


def _digest(key: bytes, signer: bytes, body: bytes) -> bytes:
    h = hashlib.blake2b(key, digest_size=32)
    h.update(b"\0")
    h.update(signer)
    h.update(body)
    return h.digest()


def _tag(mac_key: bytes, digest: bytes) -> bytes:
    return hashlib.blake2b(digest, key=mac_key, digest_size=TAG_LEN).digest()


_ROOT = b"zuav root\0"  # what a batch's signature covers: this, then the root (never a
# key: every key starts with ``zuav/``, so no payload's signed bytes are a root's)
_EMPTY = hashlib.blake2b(b"\2", digest_size=HASH_LEN).digest()  # the padding leaves


def _leaf(digest: bytes) -> bytes:
    return hashlib.blake2b(b"\0" + digest, digest_size=HASH_LEN).digest()


def _node(left: bytes, right: bytes) -> bytes:
    return hashlib.blake2b(b"\1" + left + right, digest_size=HASH_LEN).digest()


def merkle(digests: list[bytes]) -> tuple[bytes, list[bytes]]:
    """The root of the Merkle tree of `digests` (padded to a power of two, leaves and
    nodes hashed apart) and each digest's path to it (its siblings, leaf first, joined)."""
    level = [_leaf(d) for d in digests]
    depth = max(0, (len(level) - 1).bit_length())
    level += [_EMPTY] * ((1 << depth) - len(level))
    paths: list[list[bytes]] = [[] for _ in digests]
    span = 1  # leaves under each node of this level
    while len(level) > 1:
        for i in range(len(digests)):
            paths[i].append(level[(i // span) ^ 1])
        level = [_node(level[k], level[k + 1]) for k in range(0, len(level), 2)]
        span *= 2
    return level[0], [b"".join(p) for p in paths]


def merkle_root(digest: bytes, index: int, path: bytes) -> bytes:
    """The root a digest's `path` leads to from leaf `index`."""
    h = _leaf(digest)
    for k in range(0, len(path), HASH_LEN):
        sib = path[k:k + HASH_LEN]
        h = _node(sib, h) if index & 1 else _node(h, sib)
        index >>= 1
    return h


@dataclass(frozen=True)
class _Parsed:
    signed: bool
    signer: int
    raw_signer: bytes
    body_end: int
    sig: bytes | None
    tag: bytes | None  # ours, if any
    path: bytes | None = None  # a batch's: the path to the signed root
    index: int = 0


def _parse(payload: bytes, me: bytes) -> _Parsed:
    """The envelope of a payload, not yet checked (`Refused` ``unsigned`` if it is none
    of ours)."""
    n = len(payload)
    magic = payload[-2:]
    if n < 8 or magic not in (SIGNED, TAGGED, BATCHED):
        raise Refused("unsigned")
    m = int.from_bytes(payload[n - 4:n - 2], "big")
    start = n - 4 - ENTRY * m
    path = None
    index = 0
    if magic == BATCHED:  # ... || signature || path || index (2) || depth (1) || entries
        if start < 3:
            raise Refused("unsigned")
        depth, index = payload[start - 1], int.from_bytes(payload[start - 3:start - 1], "big")
        if depth > MAX_DEPTH or index >> depth:
            raise Refused("unsigned")
        end = start - 3
        start = end - HASH_LEN * depth
        path = payload[start:end]
    head = 4 + (SIG_LEN if magic != TAGGED else 0)
    if start < head:
        raise Refused("unsigned")
    tag = None
    for i in range(n - 4 - ENTRY * m, n - 4, ENTRY):
        if payload[i:i + 4] == me:
            tag = payload[i + 4:i + ENTRY]
            break
    sig = payload[start - SIG_LEN:start] if magic != TAGGED else None
    body_end = start - head
    raw = payload[body_end:body_end + 4]
    return _Parsed(magic != TAGGED, int.from_bytes(raw, "big"), raw, body_end, sig, tag,
                   path, index)


def unverified_body(payload: bytes) -> bytes:
    """A sealed payload's body, NOT checked: for an observer that holds no credentials
    (a test watching a run). Nodes use `Identity.open`. A reply's body is encrypted."""
    p = _parse(payload, b"")
    return payload[:p.body_end]


