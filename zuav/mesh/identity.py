"""Who sent a message: per-node Ed25519 keys, signed payloads, and who may send what.

Every process of a run holds its own credential file: its private key and the run's
roster (every node's public key), and the MAC keys it shares (below). Every payload a
node puts on the mesh (a publication, a query reply) is signed, or for the kinds sent
every tick to known receivers carries a MAC per receiver, and every receiver checks,
before it decodes anything, that it is good and that its sender may send on that key.
So the rules hold on every link, peer to peer included, whatever Zenoh's access control
says.

Principals
----------
``env``, ``supervisor`` and ``uav/<j>`` (the agent of UAV j, j in 0..n-1). The router
runs no zuav logic and has none.

Signed payload
--------------
``body || signer (4 bytes, big endian) || signature (64 bytes) || b"z1"`` where `body`
is the payload as before (a msgpack message, TOML text, a checkpoint), signer is the
UAV id, or `ENV` / `SUPERVISOR`, and the Ed25519 signature covers
``key || 0x00 || signer || body``, `key` being the concrete key the payload travels on
(a reply's: the query's key). The key holds the run id, so a payload signed for one key
or run is refused on any other; the message inside holds its episode and tick, and the
nodes refuse what is stale or out of order, which makes a replayed payload harmless.
Keys are made per run, so a credential of one run is worth nothing in another.

Who may send what
-----------------
A message kind declares its sender where it is registered
(``@message(scope, sender=...)`` in `zuav.mesh.messages`): ``"uav"`` (the UAV whose id
is in the key), ``"env"``, ``"supervisor"``, or a tuple of those. Keys that carry no
message kind (the queryables') have their rule in `KEY_SENDERS`. A liveliness token
is its node's own: ``alive/env``, ``alive/supervisor``, ``alive/agent/<j>`` (UAV j).

Links: the env and each agent, a MAC instead of a signature
-------------------------------------------------------------
The kinds that travel every tick on one of the env's links, each way (`Obs` and
`Action` between the env and one agent, `WorldState` from the env to the supervisor:
`LINK_KINDS`) are authenticated by a MAC under a key only that pair holds, not by a
signature: ``body || signer (4 bytes) || tag (16 bytes) || b"m1"``, the tag a keyed
BLAKE2b, under the link key of the env and its peer, of the BLAKE2b digest of
``key || 0x00 || signer || body`` (the same construction as a beacon's, below). A
peer's link key is derived from the env's link master (HMAC-SHA256 of the run id and the
peer's name): the env holds the master, every other node its own key. An Ed25519
check costs about 150-300 us of CPU and a keyed BLAKE2b about 3 (issue #15: two of
every five checks of a greedy tick), and nothing is lost: a MAC under the
pair's key is made by one of the two ends only, so UAV 2 still cannot act for UAV 3
nor a rogue forge an Obs; only the receiver can check it, and on these keys the
receiver is the only other end. A node without a link key (credentials from before
this) signs, and a signature is accepted on every key.

Beacons: a MAC for each neighbour that waits for it
----------------------------------------------------
A beacon (`PEER_KINDS`) has one sender and a few receivers, the UAVs its Obs says it is
waited for by (`Obs.expect` is symmetric): ``body || signer (4 bytes) || m entries of
(receiver id (4 bytes) || tag (16 bytes)) || m (2 bytes) || b"t1"``, each tag a keyed
BLAKE2b, under the pair key of the sender and that receiver, of the BLAKE2b digest of
``key || 0x00 || signer || body``. The pair keys are dealt when the run's credentials
are made (HMAC-SHA256 of a master that is then thrown away): agent j's file holds its
key with every other UAV, and no one holds another pair's. A receiver not among the m
(a UAV in the sender's 3 x 3 cells but out of reach, or quiet) cannot check it: the
refusal is ``not_addressed``, which a node ignores rather than counts, and a beacon it
waits for and cannot check it fetches from the sender's ``latest`` queryable, whose
replies are signed.

Liveliness tokens carry no payload: a node's token key ends with a proof chunk, the
base64url signature of the token key without it (``zuav/<run>/alive/agent/3/<proof>``).
A watcher ignores (and counts) a token whose proof is missing or wrong. Ed25519 is
deterministic, so a restarted agent declares the same key as before.

Queries are signed too
----------------------
A query's payload is ``time (8 bytes, big endian, Unix ns) || nonce (16 random bytes)``
signed like any payload for the query's key (`Identity.seal_query`). The queryable
answers only a query whose asker may ask there (`QUERY_ASKERS`), whose time is within
`QUERY_WINDOW_S` of its own clock, and whose nonce it has not seen in that window
(`QueryCheck`): a rogue without credentials reads neither the settings nor a
checkpoint, UAV 2's credentials fetch only UAV 2's checkpoint, and a query seen on the
mesh cannot be asked again. (What a reply holds is still readable by whoever can read
the link: TLS keeps the links private, deploy/.)

A refusal raises `Refused` with a reason (``unsigned``, ``bad_signature`` (a bad MAC too),
``not_linked`` (a MAC from a node we share no link with),
``wrong_sender``, ``unknown_signer``; for a query also ``stale``, ``replayed``) and the
signer it names, which the nodes count and log like a `zuav.mesh.codec.BadMessage`.

Files
-----
`make_run_credentials` writes ``<run dir>/keys/{env,supervisor,uav-<j>}.key`` (the
folder 0700, the files 0600), one JSON object each (`Identity.to_json`). `load` reads
one. The crypto is `cryptography`'s Ed25519 (OpenSSL): no hand-made primitive here.
"""

from __future__ import annotations

import base64
import hashlib
import hmac
import json
import os
import struct
import time
from collections import OrderedDict
from collections.abc import Callable, Iterable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from cryptography.exceptions import InvalidSignature
from cryptography.hazmat.primitives.asymmetric.ed25519 import (
    Ed25519PrivateKey,
    Ed25519PublicKey,
)
from cryptography.hazmat.primitives.serialization import Encoding, PublicFormat

from zuav.errors import InputError
from zuav.mesh import keys

__all__ = [
    "ENV",
    "SUPERVISOR",
    "KEY_SENDERS",
    "QUERY_ASKERS",
    "Identity",
    "QueryCheck",
    "Refused",
    "Roster",
    "SignedPublisher",
    "SignedQuery",
    "credential_path",
    "load",
    "make_run_credentials",
]

ENV = 0xFFFFFFFF
"""Signer code of the env."""
SUPERVISOR = 0xFFFFFFFE
"""Signer code of the supervisor."""
MAGIC = b"z1"
"""Last two bytes of a signed payload (version 1 of this envelope)."""
SIG_LEN = 64
TRAILER = 4 + SIG_LEN + len(MAGIC)
"""Bytes a signature adds to a payload."""
LINK_MAGIC = b"m1"
"""Last two bytes of a payload authenticated by a link MAC."""
TAG_LEN = 16
LINK_TRAILER = 4 + TAG_LEN + len(LINK_MAGIC)
"""Bytes a link MAC adds to a payload."""
LINK_KINDS: dict[str, str] = {"obs": "uav", "action": "uav", "world": "supervisor"}
"""Kinds that travel on one link of the env, each with the env's peer there: the UAV of
the key (an Obs, an action) or the supervisor (the world state). Authenticated by that
link's MAC."""
LINK_KEY_LEN = 32
TAGS_MAGIC = b"t1"
"""Last two bytes of a payload with one MAC per receiver (a beacon)."""
PEER_KINDS = frozenset({"beacon"})
"""Kinds sent to the few UAVs that wait for them: a MAC for each (`Identity.seal_to`)."""
MAX_RECEIVERS = 4096
NOT_ADDRESSED = "not_addressed"
"""The refusal of a payload with per-receiver MACs, none of them for this node: not a
bad message (it was meant for others), so nodes ignore it rather than count it."""
FORMAT = 1
"""Version of the credential file."""

KEY_SENDERS: dict[str, str | tuple[str, ...]] = {
    "latest": "uav",        # an agent's latest beacon or share (queryable)
    "state": "uav",         # an agent's snapshot (queryable)
    "checkpoint": "supervisor",  # a stored checkpoint, for a restarted agent
    "config": "supervisor",  # the run's settings
    "episodes": "env",      # every Episode the env published
    "written": "supervisor",  # how many episode lines it has written
}
"""Who may answer on the keys that carry no message kind (queryables)."""

QUERY_ASKERS: dict[str, str | tuple[str, ...]] = {
    "latest": ("any_uav", "supervisor"),  # a neighbour's beacon or share
    "state": "supervisor",  # an agent's snapshot, for its checkpoint
    "checkpoint": "uav",  # the UAV's own, when its agent restarts
    "config": ("env", "any_uav"),  # every node but the supervisor, at start
    "episodes": "supervisor",  # the lines a dead supervisor missed
    "written": "env",  # the env, before it leaves a run it ended
}
"""Who may ask on each queryable's keys (``uav``: the UAV in the key; ``any_uav``: any
UAV of the run). A query on any other key is refused."""
QUERY_WINDOW_S = 300.0
"""How far a query's time may be from the queryable's clock, either way: the hosts'
clocks must agree to within this (NTP does far better); a replay is refused by its
nonce within it, and by its time after it."""
QUERY_BODY = 8 + 16
"""A signed query's body: its time (Unix ns) and a random nonce."""


class Refused(Exception):
    """A payload whose signature is missing, bad, or not its sender's to make."""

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


def _allowed(rule: str | tuple[str, ...], signer: int, uav: int | None) -> bool:
    for r in (rule,) if isinstance(rule, str) else rule:
        if (r == "uav" and uav is not None and signer == uav) or (
                r == "any_uav" and signer not in (ENV, SUPERVISOR)) or (
                r == "env" and signer == ENV) or (r == "supervisor" and signer == SUPERVISOR):
            return True
    return False


def _sender(raw_signer: bytes, rule_uav: tuple[str | tuple[str, ...] | None, int | None]
            ) -> int:
    """The signer code of a payload, if it may send on its key (`Refused` otherwise)."""
    signer = int.from_bytes(raw_signer, "big")
    rule, uav = rule_uav
    if rule is None or not _allowed(rule, signer, uav):
        raise Refused("wrong_sender", principal_name(signer))
    return signer


def sender_rule(kind: str) -> str | tuple[str, ...] | None:
    """Who may send on keys of this kind (a message kind or a queryable's)."""
    from zuav.mesh.messages import KINDS

    cls = KINDS.get(kind)
    if cls is not None:
        return cls.SENDER  # type: ignore[attr-defined,no-any-return]
    return KEY_SENDERS.get(kind)


def link_key(master: bytes, run: str, peer: int) -> bytes:
    """The link key of the env and node `peer` (a UAV id or `SUPERVISOR`), from the
    env's link master."""
    return hmac.digest(master, f"zuav link\0{run}\0{principal_name(peer)}".encode(),
                       "sha256")


def pair_key(master: bytes, run: str, a: int, b: int) -> bytes:
    """The pair key of UAVs a and b (either order), from the dealer's master."""
    lo, hi = min(a, b), max(a, b)
    return hmac.digest(master, f"zuav pair\0{run}\0{lo}\0{hi}".encode(), "sha256")


def _digest(key: bytes, signer: bytes, body: bytes) -> bytes:
    h = hashlib.blake2b(key, digest_size=32)
    h.update(b"\0")
    h.update(signer)
    h.update(body)
    return h.digest()


def _tag(mac_key: bytes, digest: bytes) -> bytes:
    """The MAC of a payload's `_digest` under a link or pair key."""
    return hashlib.blake2b(digest, key=mac_key, digest_size=TAG_LEN).digest()


class Identity:
    """One node's credentials: it signs what it sends and checks what it receives.

    `link` is the env's link master or an agent's link key (`link_key`); `peers`, an
    agent's pair key with each UAV (None at its own index). Both None for the
    supervisor, or credentials made before them (they sign everything)."""

    def __init__(self, run: str, principal: str, private: Ed25519PrivateKey,
                 roster: Roster, link: bytes | None = None,
                 peers: tuple[bytes | None, ...] | None = None) -> None:
        self.run = keys.check_run(run)
        self.principal = principal
        self.code = principal_code(principal)
        self._sk = private
        self.roster = roster
        own = roster.key(self.code)
        if own is None or _pub_raw(own) != _pub_raw(private.public_key()):
            raise InputError(f"credentials of {principal}: the private key is not the "
                             "roster's key of that node")
        self._signer = struct.pack(">I", self.code)
        self._rules: dict[str, tuple[str | tuple[str, ...] | None, int | None]] = {}
        if link is not None and len(link) != LINK_KEY_LEN:
            raise InputError(f"credentials of {principal}: a link key is "
                             f"{LINK_KEY_LEN} bytes")
        self._link = link
        self._links: dict[int, bytes] = {}  # the link key shared with each peer code
        if peers is not None and (self.code in (ENV, SUPERVISOR) or len(peers) != len(
                roster.uavs) or peers[self.code] is not None or any(
                k is not None and len(k) != LINK_KEY_LEN
                for j, k in enumerate(peers) if j != self.code)):
            raise InputError(f"credentials of {principal}: pair keys are an agent's, one "
                             f"of {LINK_KEY_LEN} bytes per other UAV of the run")
        self._peers = peers
        self._tag_entries: dict[int, bytes] = {}

    def seal_to(self, key: str, body: bytes, receivers: Iterable[int]) -> bytes:
        """`body` for `key` with a MAC for each of `receivers` (UAV ids: those that wait
        for it), for a kind of `PEER_KINDS`; signed if this node holds no pair keys."""
        peers = self._peers
        if peers is None:
            return self.seal(key, body)
        signer = self._signer
        d = _digest(key.encode(), signer, body)
        parts = [body, signer]
        m = 0
        for r in receivers:
            k = peers[r] if 0 <= r < len(peers) else None
            if k is None:
                continue
            rid = self._tag_entries.get(r)
            if rid is None:
                rid = self._tag_entries[r] = struct.pack(">I", r)
            parts.append(rid)
            parts.append(_tag(k, d))
            m += 1
        if m > MAX_RECEIVERS:
            raise ValueError(f"at most {MAX_RECEIVERS} receivers")
        parts.append(struct.pack(">H", m))
        parts.append(TAGS_MAGIC)
        return b"".join(parts)

    def link_with(self, code: int) -> bytes | None:
        """The link key this node shares with node `code`, if any: the env shares one
        with every UAV and the supervisor, the others with the env only."""
        got = self._links.get(code)
        if got is None and self._link is not None:
            if self.code == ENV and code != ENV and self.roster.key(code) is not None:
                got = self._links[code] = link_key(self._link, self.run, code)
            elif self.code != ENV and code == ENV:
                got = self._links[code] = self._link
        return got

    def sealer(self, key: str) -> Callable[[bytes], bytes]:
        """What seals the payloads of a publisher on `key`: a link MAC for a link kind
        between this node and its peer there (`LINK_KINDS`), else a signature."""
        try:
            pk = keys.parse_key(key)
        except ValueError:
            pk = None
        link = None
        side = None if pk is None else LINK_KINDS.get(pk.kind)
        peer: int | None = None
        if side == "uav" and pk is not None and pk.uav is not None:
            peer = pk.uav if self.code == ENV else ENV if self.code == pk.uav else None
        elif side == "supervisor" and self.code == ENV:
            peer = SUPERVISOR
        if peer is not None:
            link = self.link_with(peer)
        if link is None:
            return lambda body: self.seal(key, body)
        kb, signer = key.encode(), self._signer

        def mac(body: bytes) -> bytes:
            return b"".join((body, signer, _tag(link, _digest(kb, signer, body)), LINK_MAGIC))
        return mac

    # -- sending ----------------------------------------------------------------------
    def seal(self, key: str, body: bytes) -> bytes:
        """`body` signed for `key`: what goes on the wire."""
        sig = self._sk.sign(b"".join((key.encode(), b"\0", self._signer, body)))
        return b"".join((body, self._signer, sig, MAGIC))

    def token_key(self, key: str) -> str:
        """A liveliness token key with its proof chunk."""
        sig = self._sk.sign(key.encode())
        return f"{key}/{base64.urlsafe_b64encode(sig).rstrip(b'=').decode('ascii')}"

    # -- receiving --------------------------------------------------------------------
    def _rule(self, key: str) -> tuple[str | tuple[str, ...] | None, int | None]:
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

    def seal_query(self, key: str) -> bytes:
        """The payload of a query on `key`: its time and a fresh nonce, signed."""
        return self.seal(key, struct.pack(">Q", time.time_ns()) + os.urandom(16))

    def open(self, key: str, payload: bytes) -> bytes:
        """The body of a payload received on `key`, once its signature is checked and
        its signer may send there; `Refused` otherwise."""
        return self._open(key, payload, self._rule(key))

    def open_query(self, key: str, payload: bytes) -> tuple[int, bytes]:
        """The (time ns, nonce) of a query on `key`, once its signature is checked and
        its asker may ask there (`QUERY_ASKERS`); `Refused` otherwise."""
        try:
            pk = keys.parse_key(key)
        except ValueError:
            raise Refused("wrong_key") from None
        body = self._open(key, payload, (QUERY_ASKERS.get(pk.kind), pk.uav))
        if len(body) != QUERY_BODY:
            raise Refused("bad_query")
        return struct.unpack(">Q", body[:8])[0], body[8:]

    def _open(self, key: str, payload: bytes,
              rule_uav: tuple[str | tuple[str, ...] | None, int | None]) -> bytes:
        n = len(payload)
        if n >= LINK_TRAILER and payload[-2:] == LINK_MAGIC:
            return self._open_link(key, payload, rule_uav)
        if n >= 8 and payload[-2:] == TAGS_MAGIC:
            return self._open_tags(key, payload, rule_uav)
        if n < TRAILER or payload[-2:] != MAGIC:
            raise Refused("unsigned")
        signer = _sender(payload[n - TRAILER:n - TRAILER + 4], rule_uav)
        pub = self.roster.key(signer)
        if pub is None:
            raise Refused("unknown_signer", principal_name(signer))
        body = payload[:n - TRAILER]
        try:
            pub.verify(payload[n - SIG_LEN - 2:n - 2],
                       b"".join((key.encode(), b"\0", payload[n - TRAILER:n - TRAILER + 4],
                                 body)))
        except InvalidSignature:
            raise Refused("bad_signature", principal_name(signer)) from None
        return body

    def _open_link(self, key: str, payload: bytes,
                   rule_uav: tuple[str | tuple[str, ...] | None, int | None]) -> bytes:
        n = len(payload)
        raw_signer = payload[n - LINK_TRAILER:n - LINK_TRAILER + 4]
        signer = _sender(raw_signer, rule_uav)
        link = self.link_with(signer)
        if link is None:  # no link with the signer: a MAC we cannot check
            raise Refused("not_linked", principal_name(signer))
        body = payload[:n - LINK_TRAILER]
        if not hmac.compare_digest(payload[n - 2 - TAG_LEN:n - 2],
                                   _tag(link, _digest(key.encode(), raw_signer, body))):
            raise Refused("bad_signature", principal_name(signer))
        return body

    def _open_tags(self, key: str, payload: bytes,
                   rule_uav: tuple[str | tuple[str, ...] | None, int | None]) -> bytes:
        n = len(payload)
        m = int.from_bytes(payload[n - 4:n - 2], "big")
        start = n - 4 - 20 * m  # the entries
        if m > MAX_RECEIVERS or start < 4:
            raise Refused("unsigned")
        raw_signer = payload[start - 4:start]
        signer = _sender(raw_signer, rule_uav)
        me = self._signer
        tag = None
        for i in range(start, n - 4, 20):
            if payload[i:i + 4] == me:
                tag = payload[i + 4:i + 20]
                break
        if tag is None:
            raise Refused(NOT_ADDRESSED, principal_name(signer))
        peers = self._peers
        k = peers[signer] if peers is not None and signer < len(peers) else None
        if k is None:
            raise Refused("not_linked", principal_name(signer))
        body = payload[:start - 4]
        if not hmac.compare_digest(tag, _tag(k, _digest(key.encode(), raw_signer, body))):
            raise Refused("bad_signature", principal_name(signer))
        return body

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
        if pub is None:
            raise Refused("unknown_signer")
        try:
            sig = base64.urlsafe_b64decode(p.proof + "=" * (-len(p.proof) % 4))
            pub.verify(sig, key[:-len(p.proof) - 1].encode())
        except (InvalidSignature, ValueError):
            raise Refused("bad_signature", principal_name(code)) from None

    # -- files ------------------------------------------------------------------------
    def to_json(self) -> str:
        from cryptography.hazmat.primitives.serialization import NoEncryption, PrivateFormat

        raw = self._sk.private_bytes(Encoding.Raw, PrivateFormat.Raw, NoEncryption())
        d = {"zuav_credentials": FORMAT, "run": self.run, "principal": self.principal,
             "private_key": _b64(raw), "roster": self.roster.to_dict()}
        if self._link is not None:
            d["link_key"] = _b64(self._link)
        if self._peers is not None:
            d["pair_keys"] = [None if k is None else _b64(k) for k in self._peers]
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

    def __call__(self, key: str, payload: bytes | None) -> None:
        """Nothing if the query may be answered; `Refused` otherwise."""
        if payload is None:
            raise Refused("unsigned")
        t, nonce = self.identity.open_query(key, payload)
        now = self.clock()
        floor = max(self.floor, now - self.window)
        if t < floor or t > now + self.window:
            raise Refused("stale")
        if nonce in self.seen:
            raise Refused("replayed")
        while self.seen:  # forget what the window has left behind, and past the cap
            old, ot = next(iter(self.seen.items()))
            if len(self.seen) >= self.cap:
                self.floor = max(self.floor, ot + 1)  # its replay would now be stale
            elif ot >= now - self.window:
                break
            del self.seen[old]
        self.seen[nonce] = t


# -- senders' handles: what a node puts is signed on the way out -------------------

class SignedPublisher:
    """A Zenoh publisher whose `put` seals the payload for its key (`seal`: one of
    `Identity.sealer`'s)."""

    __slots__ = ("_pub", "_seal", "_seal_to")

    def __init__(self, pub: Any, seal: Callable[[bytes], bytes],
                 seal_to: Callable[[bytes, Iterable[int]], bytes] | None = None) -> None:
        self._pub, self._seal, self._seal_to = pub, seal, seal_to

    def put(self, payload: bytes, **kw: Any) -> None:
        self._pub.put(self._seal(payload), **kw)

    def put_to(self, payload: bytes, receivers: Iterable[int], **kw: Any) -> None:
        """Put `payload` with a MAC for each of `receivers` (`Identity.seal_to`)."""
        assert self._seal_to is not None
        self._pub.put(self._seal_to(payload, receivers), **kw)

    def undeclare(self) -> None:
        self._pub.undeclare()

    def __getattr__(self, name: str) -> Any:  # matching_status, key_expr...
        return getattr(self._pub, name)


class SignedQuery:
    """A Zenoh query whose `reply` signs the payload for the reply's key."""

    __slots__ = ("_q", "_seal")

    def __init__(self, q: Any, seal: Callable[[str, bytes], bytes]) -> None:
        self._q, self._seal = q, seal

    def reply(self, key_expr: Any, payload: bytes, **kw: Any) -> None:
        self._q.reply(key_expr, self._seal(str(key_expr), payload), **kw)

    def __getattr__(self, name: str) -> Any:  # key_expr, selector, parameters...
        return getattr(self._q, name)


def unverified_body(payload: bytes) -> bytes:
    """A signed (or link-authenticated) payload's body, NOT checked: for an observer
    that holds no credentials (a test watching a run). Nodes use `Identity.open`."""
    if len(payload) >= LINK_TRAILER and payload[-2:] == LINK_MAGIC:
        return payload[:-LINK_TRAILER]
    if len(payload) >= 8 and payload[-2:] == TAGS_MAGIC:
        m = int.from_bytes(payload[-4:-2], "big")
        if len(payload) >= 8 + 20 * m:
            return payload[:len(payload) - 8 - 20 * m]
    if len(payload) < TRAILER or payload[-2:] != MAGIC:
        raise Refused("unsigned")
    return payload[:-TRAILER]


def generate(run: str, uavs: int) -> dict[str, Identity]:
    """Fresh credentials of every node of a run of `uavs` UAVs, by principal."""
    names = ["env", "supervisor", *(f"uav/{j}" for j in range(uavs))]
    sks = {n: Ed25519PrivateKey.generate() for n in names}
    pub = {n: _pub_raw(k.public_key()) for n, k in sks.items()}
    roster = Roster(run, pub["env"], pub["supervisor"],
                    tuple(pub[f"uav/{j}"] for j in range(uavs)))
    master = os.urandom(LINK_KEY_LEN)
    links = {"env": master, "supervisor": link_key(master, run, SUPERVISOR),
             **{f"uav/{j}": link_key(master, run, j) for j in range(uavs)}}
    dealer = os.urandom(LINK_KEY_LEN)  # the pairs' master: used here, kept nowhere
    pairs: dict[tuple[int, int], bytes] = {}
    for a in range(uavs):
        for b in range(a + 1, uavs):
            pairs[a, b] = pair_key(dealer, run, a, b)
    peers: dict[str, tuple[bytes | None, ...] | None] = {"env": None, "supervisor": None}
    for j in range(uavs):
        peers[f"uav/{j}"] = tuple(None if k == j else pairs[min(j, k), max(j, k)]
                                  for k in range(uavs))
    return {n: Identity(run, n, k, roster, links[n], peers[n]) for n, k in sks.items()}


def credential_path(run_dir: str | Path, principal: str) -> Path:
    """``<run dir>/keys/<env|supervisor|uav-j>.key``."""
    return Path(run_dir) / "keys" / (principal.replace("/", "-") + ".key")


def make_run_credentials(run_dir: str | Path, run: str, uavs: int,
                         fresh: bool = False) -> list[Path]:
    """Write the credentials of every node of the run into ``<run dir>/keys/`` unless
    they are there already, or with `fresh`, anew (a resumed run: what the earlier
    processes signed is then refused, so nothing of theirs can be replayed into it).
    Returns the files."""
    folder = Path(run_dir) / "keys"
    names = ["env", "supervisor", *(f"uav/{j}" for j in range(uavs))]
    paths = [credential_path(run_dir, n) for n in names]
    if not fresh and all(p.exists() for p in paths):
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
    link = None if d.get("link_key") is None else _unb64(d["link_key"], f"{what}: link_key",
                                                         LINK_KEY_LEN)
    peers = d.get("pair_keys")
    if peers is not None:
        if not isinstance(peers, list):
            raise InputError(f"{what}: pair_keys is not a list")
        peers = tuple(None if k is None else _unb64(k, f"{what}: pair_keys[{j}]",
                                                    LINK_KEY_LEN) for j, k in enumerate(peers))
    return Identity(r, who, sk, Roster.from_dict(r, d.get("roster"), what), link, peers)


def principals(uavs: int) -> Iterable[str]:
    yield "env"
    yield "supervisor"
    yield from (f"uav/{j}" for j in range(uavs))
