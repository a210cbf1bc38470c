"""Who sent a message: per-node keys, addressed envelopes, and who may send what.

Every process of a run holds its own credential file: its Ed25519 private key, the run's
roster (every node's public key), and the pair keys it shares with the nodes it talks to
(below). Every payload a node puts on the mesh (a publication, a query, a query reply)
is sealed for the nodes meant to receive it, and every receiver checks, before it
decodes anything, that the payload is meant for it, that it is good and that its sender
may send on that key. So the rules hold on every link, peer to peer included, whatever
Zenoh's access control says.

Principals
----------
``env``, ``supervisor`` and ``uav/<j>`` (the agent of UAV j, j in 0..n-1). The router
runs no zuav logic and has none.

Pair keys
---------
Every two nodes of a run share a 32-byte pair key: the env and each other node (derived
from the env's master, which only the env holds), the supervisor and each UAV (from the
supervisor's master), and each two UAVs (dealt from a master used once and kept
nowhere). A node's file holds its masters and its pair keys; no node holds another
pair's key. Each pair key gives two directional keys (HMAC-SHA256 of the pair key over
``a>b``), so a tag one end makes toward the other is never the other end's.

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
signature over ``b"zuav root\0" || root`` of a Merkle tree of the batch's digests, and
``path || index (2 bytes) || depth (1 byte)`` after it, so a receiver climbs from its
digest to the root and checks that signature (`merkle`, `merkle_root`).

The receivers of a kind are declared where it is registered (``@message(..., to=...)``
in `zuav.mesh.messages`), or given by the sender (a beacon: the UAVs its Obs says wait
for it); a query's receiver is the node that answers on its key (`query_answerer`), a
reply's the one that asked.

Checks, cheapest first
----------------------
`admit` (on Zenoh's thread, before the payload is queued; about 3 us): the envelope's
form, the signer's right to send on the key, this node's tag (absent:
``not_addressed``; wrong: ``bad_tag``), whether the same payload was already taken
(``duplicate``: a replay, or a sender's deliberate repeat), and whether this signer's
failed signature checks are over their budget (``over_budget``). A node without
credentials can make no tag, so its flood is refused here and never reaches a
signature check or the node's inbox. `open` then checks the signature (``s2``), at
most `REFUSALS_PER_S` failures a second per signer, and records the payload as taken.

What a tag proves: that the payload comes from the signer or from the receiver itself
(the two holders of that pair key). So a tag is enough for the kinds UAVs send to one
another and to the env every tick (``auth="mac"``: actions, beacons), and a signature is
required for every kind that only the env or the supervisor may send (an Obs, a
`Control`, the world state): UAV 5's credentials make no Obs that agent 5 takes, and a
budget spent by a forger is that signer's toward this node only.

Queries and replies
-------------------
A query's payload is ``time (8 bytes, big endian, Unix ns) || nonce (16 random bytes)``
sealed like any payload for the query's key and the node that answers there
(`Identity.seal_query`). The queryable answers only a query whose asker may ask there
(`query_askers`), whose time is within `QUERY_WINDOW_S` of its own clock, and whose nonce
it has not seen in that window (`QueryCheck`). Its reply is encrypted for the asker
(ChaCha20-Poly1305 under a key derived from their directional key) and then sealed for
it: a query relayed by someone else gets a reply only the asker reads, and the asker's
own copy of the query is then a ``duplicate``, ignored (as a copy that came by two
routes is); a query asked again once its copy is forgotten is refused as ``replayed``.

A refusal raises `Refused` with a reason (``unsigned``, ``bad_tag``, ``bad_signature``,
``not_addressed``, ``duplicate``, ``over_budget``, ``needs_signature``,
``wrong_sender``, ``unknown_signer``; for a query also ``stale``, ``replayed``; for a
reply ``bad_seal``) and the signer it names, which the nodes count and log like a
`zuav.mesh.codec.BadMessage` (``not_addressed`` and ``duplicate`` are not bad messages:
they are ignored, not counted as such).

Liveliness tokens carry no payload: a node's token key ends with a proof chunk, the
base64url signature of the token key without it (``zuav/<run>/alive/agent/3/<proof>``),
checked under the same failure budget. Ed25519 is deterministic, so a restarted agent
declares the same key as before.

Files
-----
`make_run_credentials` writes ``<run dir>/keys/{env,supervisor,uav-<j>}.key`` (the
folder 0700, the files 0600), one JSON object each (`Identity.to_json`). `load` reads
one. The crypto is `cryptography`'s (OpenSSL's Ed25519 and ChaCha20-Poly1305) and
hashlib's BLAKE2b and HMAC: no hand-made primitive here.
"""

from __future__ import annotations

import base64
import hashlib
import hmac
import json
import os
import struct
import threading
import time
from collections import OrderedDict, deque
from collections.abc import Callable, Iterable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from cryptography.exceptions import InvalidSignature, InvalidTag
from cryptography.hazmat.primitives.asymmetric.ed25519 import (
    Ed25519PrivateKey,
    Ed25519PublicKey,
)
from cryptography.hazmat.primitives.ciphers.aead import ChaCha20Poly1305
from cryptography.hazmat.primitives.serialization import Encoding, PublicFormat

from zuav.errors import InputError
from zuav.mesh import keys

__all__ = [
    "DUPLICATE",
    "ENV",
    "IGNORED",
    "NOT_ADDRESSED",
    "REFUSALS_PER_S",
    "SUPERVISOR",
    "Identity",
    "QueryCheck",
    "Refused",
    "Roster",
    "SignedPublisher",
    "SignedQuery",
    "credential_path",
    "load",
    "make_run_credentials",
    "query_answerer",
    "query_askers",
]

ENV = 0xFFFFFFFF
"""Signer code of the env."""
SUPERVISOR = 0xFFFFFFFE
"""Signer code of the supervisor."""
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
KEY_LEN = 32
MAX_RECEIVERS = 65535
NOT_ADDRESSED = "not_addressed"
"""A payload with tags for other receivers only: meant for others, not a bad message."""
DUPLICATE = "duplicate"
"""A payload already taken: a replay or a deliberate repeat, not a bad message."""
IGNORED = frozenset({NOT_ADDRESSED, DUPLICATE})
"""Refusals that nodes ignore rather than count as bad messages."""
REFUSALS_PER_S = 50.0
"""Failed signature checks (bad signatures, bad token proofs) a node spends on one
signer per second, with as many in a burst; past it, that signer's payloads that need
one are refused unchecked (``over_budget``) until the budget refills."""
TAKEN_CAP = 8192
"""How many taken payloads (their tags) a node remembers, to refuse their copies."""
FORMAT = 2
"""Version of the credential file."""


def query_answerer(kind: str) -> str | tuple[str, ...] | None:
    """Who may answer on a queryable's keys (`zuav.mesh.keys.QUERYABLES`): also whom a
    query there is sealed for; None for a kind that is no queryable."""
    q = keys.QUERYABLES.get(kind)
    return None if q is None else q.answers


def query_askers(kind: str) -> str | tuple[str, ...] | None:
    """Who may ask on a queryable's keys (``uav``: the UAV in the key; ``any_uav``: any
    UAV of the run); None (a query there is refused) for any other kind."""
    q = keys.QUERYABLES.get(kind)
    return None if q is None else q.asks


QUERY_WINDOW_S = 300.0
"""How far a query's time may be from the queryable's clock, either way: the hosts'
clocks must agree to within this (NTP does far better); a replay is refused by its
nonce within it, and by its time after it."""
QUERY_BODY = 8 + 16
"""A signed query's body: its time (Unix ns) and a random nonce."""
NONCE_LEN = 12
"""A sealed reply's nonce (ChaCha20-Poly1305)."""


class Refused(Exception):
    """A payload not meant for us, not good, or not its sender's to make."""

    def __init__(self, reason: str, signer: str = "?") -> None:
        super().__init__(reason, signer)
        self.reason = reason
        self.signer = signer


def principal_name(code: int) -> str:
    return "env" if code == ENV else "supervisor" if code == SUPERVISOR else f"uav/{code}"


def principal_code(name: str) -> int:
    if name == "env":
        return ENV
    if name == "supervisor":
        return SUPERVISOR
    role, _, j = name.partition("/")
    if role != "uav" or not j.isdigit() or str(int(j)) != j:
        raise ValueError(f"not a principal: {name!r} (env, supervisor or uav/<j>)")
    return int(j)


def _pub_raw(k: Ed25519PublicKey) -> bytes:
    return k.public_bytes(Encoding.Raw, PublicFormat.Raw)


def _b64(b: bytes) -> str:
    return base64.b64encode(b).decode("ascii")


def _unb64(s: Any, what: str, size: int) -> bytes:
    try:
        b = base64.b64decode(s, validate=True)
    except (ValueError, TypeError):
        raise InputError(f"{what} is not base64") from None
    if len(b) != size:
        raise InputError(f"{what} is {len(b)} bytes, expected {size}")
    return b


@dataclass(frozen=True)
class Roster:
    """The public keys of one run's nodes."""

    run: str
    env: bytes
    supervisor: bytes
    uavs: tuple[bytes, ...]

    def __post_init__(self) -> None:
        keys_ = {ENV: self.env, SUPERVISOR: self.supervisor,
                 **dict(enumerate(self.uavs))}
        object.__setattr__(self, "_keys", {c: Ed25519PublicKey.from_public_bytes(k)
                                           for c, k in keys_.items()})

    def key(self, code: int) -> Ed25519PublicKey | None:
        return self._keys.get(code)  # type: ignore[attr-defined]

    def codes(self) -> list[int]:
        """Every node's code: the env, the supervisor, the UAVs."""
        return [ENV, SUPERVISOR, *range(len(self.uavs))]

    def to_dict(self) -> dict[str, Any]:
        return {"env": _b64(self.env), "supervisor": _b64(self.supervisor),
                "uavs": [_b64(k) for k in self.uavs]}

    @classmethod
    def from_dict(cls, run: str, d: Any, what: str) -> Roster:
        if not isinstance(d, dict) or not isinstance(d.get("uavs"), list):
            raise InputError(f"{what}: the roster is not a map with a uavs list")
        return cls(run, _unb64(d.get("env"), f"{what}: roster env", 32),
                   _unb64(d.get("supervisor"), f"{what}: roster supervisor", 32),
                   tuple(_unb64(k, f"{what}: roster uav {j}", 32)
                         for j, k in enumerate(d["uavs"])))


Rule = tuple[str | tuple[str, ...] | None, int | None]
"""Who may send on a key (a sender rule) and the UAV id in the key."""


def _allowed(rule: str | tuple[str, ...], signer: int, uav: int | None) -> bool:
    for r in (rule,) if isinstance(rule, str) else rule:
        if (r == "uav" and uav is not None and signer == uav) or (
                r == "any_uav" and signer not in (ENV, SUPERVISOR)) or (
                r == "env" and signer == ENV) or (r == "supervisor" and signer == SUPERVISOR):
            return True
    return False


def _uav_may_send(rule: str | tuple[str, ...] | None) -> bool:
    return rule is not None and bool({"uav", "any_uav"} & set(
        (rule,) if isinstance(rule, str) else rule))


def sender_rule(kind: str) -> str | tuple[str, ...] | None:
    """Who may send on keys of this kind (a message kind or a queryable's)."""
    from zuav.mesh.messages import KINDS

    cls = KINDS.get(kind)
    if cls is not None:
        return cls.SENDER  # type: ignore[attr-defined,no-any-return]
    return query_answerer(kind)


def _resolve(to: str | tuple[str, ...], uav: int | None, roster: Roster) -> list[int]:
    """The codes a receiver rule names (``uav``: the key's UAV; ``uavs``: every UAV;
    ``all``: every node; ``env``, ``supervisor``)."""
    out: list[int] = []
    for r in (to,) if isinstance(to, str) else to:
        if r == "uav" and uav is not None:
            out.append(uav)
        elif r == "uavs":
            out.extend(range(len(roster.uavs)))
        elif r == "all":
            out.extend(roster.codes())
        elif r == "env":
            out.append(ENV)
        elif r == "supervisor":
            out.append(SUPERVISOR)
    return list(dict.fromkeys(out))


def link_key(master: bytes, run: str, peer: int) -> bytes:
    """The pair key of the env and node `peer` (a UAV id or `SUPERVISOR`), from the
    env's master."""
    return hmac.digest(master, f"zuav link\0{run}\0{principal_name(peer)}".encode(),
                       "sha256")


def supervisor_key(master: bytes, run: str, uav: int) -> bytes:
    """The pair key of the supervisor and UAV `uav`, from the supervisor's master."""
    return hmac.digest(master, f"zuav supervisor\0{run}\0{uav}".encode(), "sha256")


def pair_key(master: bytes, run: str, a: int, b: int) -> bytes:
    """The pair key of UAVs a and b (either order), from the dealer's master."""
    lo, hi = min(a, b), max(a, b)
    return hmac.digest(master, f"zuav pair\0{run}\0{lo}\0{hi}".encode(), "sha256")


def directed(pair: bytes, a: int, b: int) -> bytes:
    """The key of node a toward node b, from their pair key."""
    return hmac.digest(pair, b"zuav dir\0" + struct.pack(">II", a, b), "sha256")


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


class _Budget:
    """Per-signer token buckets of failed signature checks."""

    def __init__(self, rate: float = REFUSALS_PER_S, clock: Callable[[], float] = time.monotonic
                 ) -> None:
        self.rate, self.clock = rate, clock
        self.left: dict[int, tuple[float, float]] = {}  # code: (tokens, when)

    def _now(self, code: int) -> float:
        tokens, when = self.left.get(code, (self.rate, 0.0))
        now = self.clock()
        return min(self.rate, tokens + (now - when) * self.rate) if when else tokens

    def spent(self, code: int) -> bool:
        return self._now(code) < 1.0

    def charge(self, code: int) -> None:
        self.left[code] = (self._now(code) - 1.0, self.clock())


class Identity:
    """One node's credentials: it seals what it sends and checks what it receives.

    `master`: the env's (pair keys with every node) or the supervisor's (with every UAV);
    `pairs`: the pair keys given outright, by the other node's code."""

    def __init__(self, run: str, principal: str, private: Ed25519PrivateKey,
                 roster: Roster, master: bytes | None = None,
                 pairs: dict[int, bytes] | None = None) -> None:
        self.run = keys.check_run(run)
        self.principal = principal
        self.code = principal_code(principal)
        self._sk = private
        self.roster = roster
        own = roster.key(self.code)
        if own is None or _pub_raw(own) != _pub_raw(private.public_key()):
            raise InputError(f"credentials of {principal}: the private key is not the "
                             "roster's key of that node")
        if master is not None and (len(master) != KEY_LEN or self.code not in (
                ENV, SUPERVISOR)):
            raise InputError(f"credentials of {principal}: a master key is the env's or "
                             f"the supervisor's, {KEY_LEN} bytes")
        self._master = master
        self._pairs = dict(pairs or {})
        if any(len(k) != KEY_LEN or c == self.code or roster.key(c) is None
               for c, k in self._pairs.items()):
            raise InputError(f"credentials of {principal}: pair keys are {KEY_LEN} bytes, "
                             "one per other node of the run")
        self._signer = struct.pack(">I", self.code)
        self._rules: dict[str, Rule] = {}
        self._dirs: dict[tuple[int, int], bytes] = {}  # (from, to): directional key
        self._ids: dict[int, bytes] = {}
        self._to: dict[str, tuple[list[int], bool]] = {}
        self._lock = threading.Lock()
        self._taken: set[bytes] = set()
        self._taken_order: deque[bytes] = deque()
        self.budget = _Budget()

    # -- keys -------------------------------------------------------------------------
    def pair_with(self, code: int) -> bytes | None:
        """The pair key this node shares with node `code`, if any."""
        got = self._pairs.get(code)
        if got is None and self._master is not None and code != self.code and \
                self.roster.key(code) is not None:
            if self.code == ENV:
                got = link_key(self._master, self.run, code)
            elif self.code == SUPERVISOR and code not in (ENV, SUPERVISOR):
                got = supervisor_key(self._master, self.run, code)
            if got is not None:
                self._pairs[code] = got
        return got

    def _directed(self, a: int, b: int) -> bytes | None:
        """The key of node a toward node b, one of them this node (cached)."""
        got = self._dirs.get((a, b))
        if got is None:
            pair = self.pair_with(b if a == self.code else a)
            if pair is not None:
                got = self._dirs[a, b] = directed(pair, a, b)
        return got

    def _key_out(self, code: int) -> bytes | None:
        return self._directed(self.code, code)

    def _key_in(self, code: int) -> bytes | None:
        return self._directed(code, self.code)

    def _id(self, code: int) -> bytes:
        got = self._ids.get(code)
        if got is None:
            got = self._ids[code] = struct.pack(">I", code)
        return got

    def receivers(self, key: str) -> tuple[list[int], bool]:
        """Whom a payload on `key` is sealed for (the kind's ``to``, or for a
        queryable's key the node that answers there), and whether it is signed."""
        got = self._to.get(key)
        if got is None:
            from zuav.mesh.messages import KINDS

            try:
                pk = keys.parse_key(key)
            except ValueError:
                pk = None
            cls = None if pk is None else KINDS.get(pk.kind)
            if cls is not None:
                to = _resolve(cls.TO, pk.uav, self.roster)  # type: ignore[attr-defined,union-attr]
                signed = cls.AUTH != "mac"  # type: ignore[attr-defined]
            elif pk is not None and (rule := query_answerer(pk.kind)) is not None:
                to = _resolve(rule, pk.uav, self.roster)
                signed = True
            else:
                to, signed = [c for c in self.roster.codes()], True
            got = ([c for c in to if c != self.code], signed)
            if len(self._to) < 4096:
                self._to[key] = got
        return got

    # -- sending ----------------------------------------------------------------------
    def _seal(self, key: str, body: bytes, to: Iterable[int], signed: bool) -> bytes:
        signer = self._signer
        kb = key.encode()
        parts = [body, signer]
        if signed:
            parts.append(self._sk.sign(b"".join((kb, b"\0", signer, body))))
        return self._close(parts, _digest(kb, signer, body), to, SIGNED if signed else TAGGED)

    def _close(self, parts: list[bytes], d: bytes, to: Iterable[int], magic: bytes) -> bytes:
        """`parts` (body, signer, any proof) closed with a tag of digest `d` for each
        receiver of `to`, their count and `magic`."""
        m = 0
        for r in to:
            k = self._key_out(r)
            if k is None:
                continue
            parts.append(self._id(r))
            parts.append(_tag(k, d))
            m += 1
        if m > MAX_RECEIVERS:
            raise ValueError(f"at most {MAX_RECEIVERS} receivers")
        parts.append(struct.pack(">H", m))
        parts.append(magic)
        return b"".join(parts)

    def seal_batch(self, items: Sequence[tuple[str, bytes]]) -> list[bytes]:
        """Each (key, body) of `items` sealed for its key's receivers (`receivers`) and
        signed, all of them with one signature: over the root of a Merkle tree of their
        digests, each payload carrying its path to it (``BATCHED``). A receiver checks
        what it would check of a payload signed alone, at the same cost; the sender
        signs once for the whole batch (the env's Obs of a tick)."""
        if not items:
            return []
        if len(items) > 1 << MAX_DEPTH:
            raise ValueError(f"at most {1 << MAX_DEPTH} payloads in a batch")
        signer = self._signer
        digests = [_digest(k.encode(), signer, body) for k, body in items]
        root, paths = merkle(digests)
        sig = self._sk.sign(_ROOT + root)
        depth = len(paths[0]) // HASH_LEN
        out = []
        for i, ((key, body), d) in enumerate(zip(items, digests, strict=True)):
            proof = b"".join((sig, paths[i], struct.pack(">HB", i, depth)))
            out.append(self._close([body, signer, proof], d, self.receivers(key)[0], BATCHED))
        return out

    def seal(self, key: str, body: bytes, to: Iterable[int] | None = None) -> bytes:
        """`body` signed for `key` and sealed for `to` (default: the key's receivers,
        `receivers`): what goes on the wire."""
        return self._seal(key, body, self.receivers(key)[0] if to is None else to, True)

    def seal_to(self, key: str, body: bytes, receivers: Iterable[int]) -> bytes:
        """`body` for `key` with a tag for each of `receivers` (UAV ids: those that wait
        for it), signed unless its kind is authenticated by tags alone."""
        return self._seal(key, body, receivers, self.receivers(key)[1])

    def sealer(self, key: str) -> Callable[[bytes], bytes]:
        """What seals the payloads of a publisher on `key`, for the kind's receivers."""
        to, signed = self.receivers(key)
        return lambda body: self._seal(key, body, to, signed)

    def token_key(self, key: str) -> str:
        """A liveliness token key with its proof chunk."""
        sig = self._sk.sign(key.encode())
        return f"{key}/{base64.urlsafe_b64encode(sig).rstrip(b'=').decode('ascii')}"

    def seal_query(self, key: str) -> bytes:
        """The payload of a query on `key`: its time and a fresh nonce, signed and
        sealed for the node that answers there."""
        return self.seal(key, struct.pack(">Q", time.time_ns()) + os.urandom(16))

    def _aead(self, a: int, b: int) -> ChaCha20Poly1305 | None:
        k = self._key_out(b) if a == self.code else self._key_in(a)
        if k is None:
            return None
        return ChaCha20Poly1305(hmac.digest(k, b"zuav seal", "sha256"))

    def seal_reply(self, key: str, body: bytes, asker: int) -> bytes:
        """A reply on `key` to `asker`: encrypted for it, then signed and sealed for it."""
        aead = self._aead(self.code, asker)
        if aead is None:
            raise Refused("not_linked", principal_name(asker))
        nonce = os.urandom(NONCE_LEN)
        aad = key.encode() + b"\0" + self._signer + self._id(asker)
        return self.seal(key, nonce + aead.encrypt(nonce, body, aad), (asker,))

    # -- receiving --------------------------------------------------------------------
    def _rule(self, key: str) -> Rule:
        got = self._rules.get(key)
        if got is None:
            try:
                pk = keys.parse_key(key)
            except ValueError:
                raise Refused("wrong_key") from None
            got = (sender_rule(pk.kind), pk.uav)
            if len(self._rules) >= 4096:
                self._rules.clear()
            self._rules[key] = got
        return got

    def _admit(self, key: str, payload: bytes, rule_uav: Rule) -> tuple[_Parsed, bytes]:
        p = _parse(payload, self._signer)
        rule, uav = rule_uav
        if rule is None or not _allowed(rule, p.signer, uav):
            raise Refused("wrong_sender", principal_name(p.signer))
        # (The signer's name is made only for a refusal: this runs for every payload.)
        if not p.signed and not _uav_may_send(rule):
            raise Refused("needs_signature", principal_name(p.signer))
        if self.roster.key(p.signer) is None:
            raise Refused("unknown_signer", principal_name(p.signer))
        if p.tag is None:
            raise Refused(NOT_ADDRESSED, principal_name(p.signer))
        k = self._key_in(p.signer)
        if k is None:
            raise Refused("not_linked", principal_name(p.signer))
        d = _digest(key.encode(), p.raw_signer, payload[:p.body_end])
        if not hmac.compare_digest(p.tag, _tag(k, d)):
            raise Refused("bad_tag", principal_name(p.signer))
        if p.tag in self._taken:
            raise Refused(DUPLICATE, principal_name(p.signer))
        if p.signed and self.budget.spent(p.signer):
            raise Refused("over_budget", principal_name(p.signer))
        return p, d

    def admit(self, key: str, payload: bytes) -> None:
        """The cheap checks (no public-key operation), for Zenoh's thread: nothing if
        the payload may be opened, `Refused` otherwise."""
        self._admit(key, payload, self._rule(key))

    def admit_query(self, key: str, payload: bytes | None) -> None:
        """`admit` for a query's payload on a queryable's `key`."""
        if payload is None:
            raise Refused("unsigned")
        try:
            pk = keys.parse_key(key)
        except ValueError:
            raise Refused("wrong_key") from None
        self._admit(key, payload, (query_askers(pk.kind), pk.uav))

    def _take(self, tag: bytes) -> None:
        with self._lock:
            if tag in self._taken:
                raise Refused(DUPLICATE)
            self._taken.add(tag)
            self._taken_order.append(tag)
            while len(self._taken_order) > TAKEN_CAP:
                self._taken.discard(self._taken_order.popleft())

    def _open(self, key: str, payload: bytes, rule_uav: Rule) -> tuple[int, bytes]:
        p, d = self._admit(key, payload, rule_uav)
        body = payload[:p.body_end]
        if p.signed:
            pub = self.roster.key(p.signer)
            assert pub is not None and p.sig is not None
            signed = (_ROOT + merkle_root(d, p.index, p.path) if p.path is not None
                      else b"".join((key.encode(), b"\0", p.raw_signer, body)))
            try:
                pub.verify(p.sig, signed)
            except InvalidSignature:
                with self._lock:
                    self.budget.charge(p.signer)
                raise Refused("bad_signature", principal_name(p.signer)) from None
        assert p.tag is not None
        self._take(p.tag)
        return p.signer, body

    def open(self, key: str, payload: bytes) -> bytes:
        """The body of a payload received on `key`, once it is checked (`admit`, then its
        signature) and taken; `Refused` otherwise."""
        return self._open(key, payload, self._rule(key))[1]

    def open_query(self, key: str, payload: bytes) -> tuple[int, int, bytes]:
        """The (asker's code, time ns, nonce) of a query on `key`, once it is checked and
        its asker may ask there (`query_askers`); `Refused` otherwise."""
        try:
            pk = keys.parse_key(key)
        except ValueError:
            raise Refused("wrong_key") from None
        asker, body = self._open(key, payload, (query_askers(pk.kind), pk.uav))
        if len(body) != QUERY_BODY:
            raise Refused("bad_query")
        return asker, struct.unpack(">Q", body[:8])[0], body[8:]

    def open_reply(self, key: str, payload: bytes) -> bytes:
        """The body of a reply to our query on `key`: checked like a payload (`open`),
        then decrypted (``bad_seal`` if it was not sealed for us)."""
        signer, sealed = self._open(key, payload, self._rule(key))
        aead = self._aead(signer, self.code)
        if aead is None or len(sealed) < NONCE_LEN + 16:
            raise Refused("bad_seal", principal_name(signer))
        aad = key.encode() + b"\0" + self._id(signer) + self._signer
        try:
            return aead.decrypt(sealed[:NONCE_LEN], sealed[NONCE_LEN:], aad)
        except InvalidTag:
            raise Refused("bad_seal", principal_name(signer)) from None

    def check_token(self, key: str) -> None:
        """A liveliness token key's proof is its node's; `Refused` otherwise."""
        try:
            p = keys.parse_key(key)
        except ValueError:
            raise Refused("wrong_key") from None
        if p.proof is None:
            raise Refused("unsigned")
        code = {"env": ENV, "supervisor": SUPERVISOR}.get(p.role or "", p.uav)
        pub = None if code is None else self.roster.key(code)
        if pub is None or code is None:
            raise Refused("unknown_signer")
        if self.budget.spent(code):
            raise Refused("over_budget", principal_name(code))
        try:
            sig = base64.urlsafe_b64decode(p.proof + "=" * (-len(p.proof) % 4))
            pub.verify(sig, key[:-len(p.proof) - 1].encode())
        except (InvalidSignature, ValueError):
            with self._lock:
                self.budget.charge(code)
            raise Refused("bad_signature", principal_name(code)) from None

    # -- files ------------------------------------------------------------------------
    def to_json(self) -> str:
        from cryptography.hazmat.primitives.serialization import NoEncryption, PrivateFormat

        raw = self._sk.private_bytes(Encoding.Raw, PrivateFormat.Raw, NoEncryption())
        d: dict[str, Any] = {"zuav_credentials": FORMAT, "run": self.run,
                             "principal": self.principal, "private_key": _b64(raw),
                             "roster": self.roster.to_dict()}
        if self._master is not None:
            d["master"] = _b64(self._master)
        given = {c: k for c, k in self._pairs.items() if self._master is None or (
            self.code == SUPERVISOR and c == ENV)}
        if given:
            d["pairs"] = {principal_name(c): _b64(k) for c, k in sorted(given.items())}
        return json.dumps(d, indent=1) + "\n"

    def write(self, path: str | Path) -> Path:
        """Write the credential file, readable by its owner only (0600)."""
        p = Path(path)
        fd = os.open(p, os.O_WRONLY | os.O_CREAT | os.O_TRUNC, 0o600)
        with os.fdopen(fd, "w", encoding="utf-8") as f:
            os.fchmod(f.fileno(), 0o600)
            f.write(self.to_json())
        return p

    def __repr__(self) -> str:
        return f"Identity({self.run!r}, {self.principal!r})"


class QueryCheck:
    """A queryable node's check of the queries it receives: signed by one who may ask
    (`Identity.open_query`), timed within `window_s` of our clock, and not seen before
    (the nonces of the window are kept, at most `cap`: past it the oldest go, and so
    does the window's start, so nothing older than what is kept is taken). One per node,
    used from the node's own thread."""

    def __init__(self, identity: Identity, window_s: float = QUERY_WINDOW_S,
                 cap: int = 1 << 16, clock: Callable[[], int] = time.time_ns) -> None:
        self.identity, self.cap, self.clock = identity, cap, clock
        self.window = int(window_s * 1e9)
        self.seen: OrderedDict[bytes, int] = OrderedDict()  # nonce: time, in arrival order
        self.floor = 0  # queries older than this are refused (past the evicted ones)

    def __call__(self, key: str, payload: bytes | None) -> int:
        """The asker's code if the query may be answered; `Refused` otherwise."""
        if payload is None:
            raise Refused("unsigned")
        asker, t, nonce = self.identity.open_query(key, payload)  # (a copy: `duplicate`)
        now = self.clock()
        floor = max(self.floor, now - self.window)
        if t < floor or t > now + self.window:
            raise Refused("stale", principal_name(asker))
        if nonce in self.seen:
            raise Refused("replayed", principal_name(asker))
        while self.seen:  # forget what the window has left behind, and past the cap
            old, ot = next(iter(self.seen.items()))
            if len(self.seen) >= self.cap:
                self.floor = max(self.floor, ot + 1)  # its replay would now be stale
            elif ot >= now - self.window:
                break
            del self.seen[old]
        self.seen[nonce] = t
        return asker


# -- senders' handles: what a node puts is sealed on the way out -------------------

class SignedPublisher:
    """A Zenoh publisher whose `put` seals the payload for its key (`seal`: one of
    `Identity.sealer`'s)."""

    __slots__ = ("_pub", "_seal", "_seal_to")

    def __init__(self, pub: Any, seal: Callable[[bytes], bytes],
                 seal_to: Callable[[bytes, Iterable[int]], bytes] | None = None) -> None:
        self._pub, self._seal, self._seal_to = pub, seal, seal_to

    def put(self, payload: bytes, **kw: Any) -> None:
        self._pub.put(self._seal(payload), **kw)

    def put_sealed(self, payload: bytes, **kw: Any) -> None:
        """Put a payload sealed already (one of `Identity.seal_batch`'s)."""
        self._pub.put(payload, **kw)

    def put_to(self, payload: bytes, receivers: Iterable[int], **kw: Any) -> None:
        """Put `payload` with a tag for each of `receivers` (`Identity.seal_to`)."""
        assert self._seal_to is not None
        self._pub.put(self._seal_to(payload, receivers), **kw)

    def undeclare(self) -> None:
        self._pub.undeclare()

    def __getattr__(self, name: str) -> Any:  # matching_status, key_expr...
        return getattr(self._pub, name)


class SignedQuery:
    """A Zenoh query whose `reply` seals the payload for the reply's key and the asker
    (`Identity.seal_reply`)."""

    __slots__ = ("_q", "_seal", "asker")

    def __init__(self, q: Any, seal: Callable[[str, bytes], bytes], asker: int = -1) -> None:
        self._q, self._seal, self.asker = q, seal, asker

    def reply(self, key_expr: Any, payload: bytes, **kw: Any) -> None:
        self._q.reply(key_expr, self._seal(str(key_expr), payload), **kw)

    def __getattr__(self, name: str) -> Any:  # key_expr, selector, parameters...
        return getattr(self._q, name)


def unverified_body(payload: bytes) -> bytes:
    """A sealed payload's body, NOT checked: for an observer that holds no credentials
    (a test watching a run). Nodes use `Identity.open`. A reply's body is encrypted."""
    p = _parse(payload, b"")
    return payload[:p.body_end]


def generate(run: str, uavs: int) -> dict[str, Identity]:
    """Fresh credentials of every node of a run of `uavs` UAVs, by principal."""
    names = ["env", "supervisor", *(f"uav/{j}" for j in range(uavs))]
    sks = {n: Ed25519PrivateKey.generate() for n in names}
    pub = {n: _pub_raw(k.public_key()) for n, k in sks.items()}
    roster = Roster(run, pub["env"], pub["supervisor"],
                    tuple(pub[f"uav/{j}"] for j in range(uavs)))
    env_master, sup_master = os.urandom(KEY_LEN), os.urandom(KEY_LEN)
    dealer = os.urandom(KEY_LEN)  # the UAV pairs' master: used here, kept nowhere
    out = {"env": Identity(run, "env", sks["env"], roster, env_master),
           "supervisor": Identity(run, "supervisor", sks["supervisor"], roster, sup_master,
                                  {ENV: link_key(env_master, run, SUPERVISOR)})}
    for j in range(uavs):
        pairs = {ENV: link_key(env_master, run, j),
                 SUPERVISOR: supervisor_key(sup_master, run, j),
                 **{k: pair_key(dealer, run, j, k) for k in range(uavs) if k != j}}
        out[f"uav/{j}"] = Identity(run, f"uav/{j}", sks[f"uav/{j}"], roster, None, pairs)
    return out


def credential_path(run_dir: str | Path, principal: str) -> Path:
    """``<run dir>/keys/<env|supervisor|uav-j>.key``."""
    return Path(run_dir) / "keys" / (principal.replace("/", "-") + ".key")


def _current(path: Path) -> bool:
    try:
        return json.loads(path.read_text(encoding="utf-8")).get("zuav_credentials") == FORMAT
    except (OSError, ValueError, AttributeError):
        return False


def make_run_credentials(run_dir: str | Path, run: str, uavs: int,
                         fresh: bool = False) -> list[Path]:
    """Write the credentials of every node of the run into ``<run dir>/keys/`` unless
    they are there already (of this format), or with `fresh`, anew (a resumed run: what
    the earlier processes signed is then refused, so nothing of theirs can be replayed
    into it). Returns the files."""
    folder = Path(run_dir) / "keys"
    names = ["env", "supervisor", *(f"uav/{j}" for j in range(uavs))]
    paths = [credential_path(run_dir, n) for n in names]
    if not fresh and all(p.exists() and _current(p) for p in paths):
        return paths
    folder.mkdir(mode=0o700, exist_ok=True)
    os.chmod(folder, 0o700)
    for n, ident in generate(run, uavs).items():
        ident.write(credential_path(run_dir, n))
    return paths


def load(path: str | Path, *, run: str | None = None,
         principal: str | None = None) -> Identity:
    """Read a credential file; `InputError` (one line) if it is unusable, of another
    run or of another node than `principal`."""
    p = Path(path)
    what = f"credential file {p}"
    try:
        d = json.loads(p.read_text(encoding="utf-8"))
    except FileNotFoundError:
        raise InputError(f"{what} does not exist") from None
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as e:
        raise InputError(f"{what} cannot be read: {e}") from None
    if isinstance(d, dict) and d.get("zuav_credentials") == 1:
        raise InputError(f"{what} was made by an older zuav: make the run's credentials "
                         "anew (`zuav up --resume` does)")
    if not isinstance(d, dict) or d.get("zuav_credentials") != FORMAT:
        raise InputError(f"{what} is not a zuav credential file (format {FORMAT})")
    r, who = d.get("run"), d.get("principal")
    if not keys.is_valid_run(r) or not isinstance(who, str):
        raise InputError(f"{what}: no valid run id and principal")
    if run is not None and r != run:
        raise InputError(f"{what} belongs to run {r!r}, not {run!r}")
    if principal is not None and who != principal:
        raise InputError(f"{what} is {who}'s, not {principal}'s")
    try:
        principal_code(who)
    except ValueError as e:
        raise InputError(f"{what}: {e}") from None
    sk = Ed25519PrivateKey.from_private_bytes(_unb64(d.get("private_key"),
                                                     f"{what}: private_key", 32))
    master = None if d.get("master") is None else _unb64(d["master"], f"{what}: master",
                                                         KEY_LEN)
    given = d.get("pairs") or {}
    if not isinstance(given, dict):
        raise InputError(f"{what}: pairs is not a map")
    pairs = {}
    for name, k in given.items():
        try:
            code = principal_code(name)
        except ValueError as e:
            raise InputError(f"{what}: pairs: {e}") from None
        pairs[code] = _unb64(k, f"{what}: pairs[{name}]", KEY_LEN)
    return Identity(r, who, sk, Roster.from_dict(r, d.get("roster"), what), master, pairs)


def principals(uavs: int) -> Iterable[str]:
    yield "env"
    yield "supervisor"
    yield from (f"uav/{j}" for j in range(uavs))
