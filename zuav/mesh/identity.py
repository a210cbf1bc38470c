"""Who sent a message: per-node keys, addressed envelopes, and who may send what.

Every process of a run holds its own credential file: its Ed25519 private key, the run's
roster (every node's public key), and the pair keys it shares with the nodes it talks to
(below). Every payload a node puts on the mesh (a publication, a query, a query reply)
is sealed for the nodes meant to receive it, and every receiver checks, before it
decodes anything, that the payload is meant for it, that it is good and that its sender
may send on that key. So the rules hold on every link, peer to peer included, whatever
Zenoh's access control says.

The payload's bytes are `zuav.mesh.envelope`'s; the principals, the roster, the pair
keys and the credential files `zuav.mesh.credentials`'s; who may send and receive on
each key `zuav.mesh.rules`'s; the sealed publisher and query `zuav.mesh.handles`'s
(their public names are re-exported here).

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

A tag covers the key, so a payload delivered under another key than its own is refused
(``bad_tag``) wherever it arrives: a world state under the `Control` key is never taken
for one. Zenoh does deliver so, rarely, while links are made again after every process
of a run was frozen past its lease (docs/reliability.md); `misrouted` tells such a
payload (our tag good for the key its body names) from a forgery, and nodes drop it as
a message lost with a link, not as a bad one.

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
from collections import deque
from collections.abc import Callable, Iterable, Sequence
from pathlib import Path
from typing import Any

from zuav.errors import InputError
from zuav.mesh import keys
from zuav.mesh.credentials import (
    ENV,
    FORMAT,
    KEY_LEN,
    SUPERVISOR,
    Roster,
    _b64,
    credential_path,
    directed,
    generate,
    link_key,
    load,
    make_run_credentials,
    pair_key,
    principal_code,
    principal_name,
    principals,
    supervisor_key,
)
from zuav.mesh.crypto import Aead, BadSeal, BadSignature, SigningKey
from zuav.mesh.envelope import (
    _ROOT,
    BATCHED,
    DUPLICATE,
    HASH_LEN,
    IGNORED,
    MAX_DEPTH,
    MAX_RECEIVERS,
    NOT_ADDRESSED,
    SIGNED,
    TAGGED,
    Refused,
    _digest,
    _parse,
    _Parsed,
    _tag,
    merkle,
    merkle_root,
    unverified_body,
)
from zuav.mesh.handles import QueryCheck, SignedPublisher, SignedQuery
from zuav.mesh.rules import (
    Rule,
    _allowed,
    _resolve,
    _uav_may_send,
    query_answerer,
    query_askers,
    sender_rule,
)

__all__ = [
    "BATCHED",
    "DUPLICATE",
    "ENV",
    "IGNORED",
    "MISROUTES_KEPT",
    "MISROUTE_LOOKS_PER_S",
    "NOT_ADDRESSED",
    "REFUSALS_PER_S",
    "SIGNED",
    "SUPERVISOR",
    "TAGGED",
    "Identity",
    "QueryCheck",
    "Refused",
    "Roster",
    "SignedPublisher",
    "SignedQuery",
    "credential_path",
    "directed",
    "generate",
    "link_key",
    "load",
    "make_run_credentials",
    "merkle",
    "merkle_root",
    "pair_key",
    "principals",
    "query_answerer",
    "query_askers",
    "supervisor_key",
    "unverified_body",
]

MISROUTE_LOOKS_PER_S = 10.0
"""Payloads refused as ``bad_tag`` whose body a node reads per signer per second, with
as many in a burst, to see whether another key's tag fits (`Identity.misrouted`); past
it they are refused as they are."""
MISROUTES_KEPT = 64
"""The last misrouted payloads found that a node remembers (by the key they came on, the
beacon grid asked with and a hash of all of the payload), so that the second look at
one (the inbox's check on Zenoh's thread, then its handler's decode) reads no body and
spends no look."""

REFUSALS_PER_S = 50.0
"""Failed signature checks (bad signatures, bad token proofs) a node spends on one
signer per second, with as many in a burst; past it, that signer's payloads that need
one are refused unchecked (``over_budget``) until the budget refills."""
TAKEN_CAP = 8192
"""How many taken payloads (their tags) a node remembers, to refuse their copies."""


QUERY_BODY = 8 + 16
"""A signed query's body: its time (Unix ns) and a random nonce."""
NONCE_LEN = 12
"""A sealed reply's nonce (ChaCha20-Poly1305)."""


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

    def __init__(self, run: str, principal: str, private: SigningKey,
                 roster: Roster, master: bytes | None = None,
                 pairs: dict[int, bytes] | None = None) -> None:
        self.run = keys.check_run(run)
        self.principal = principal
        self.code = principal_code(principal)
        self._sk = private
        self.roster = roster
        own = roster.key(self.code)
        if own is None or own.raw != private.public.raw:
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
        self._looks = _Budget(MISROUTE_LOOKS_PER_S)
        self._misroutes: dict[tuple[str, float | None, bytes], str] = {}
        """(key, cell size, the payload's hash) -> its own key: `misrouted`'s finds."""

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

    def _aead(self, a: int, b: int) -> Aead | None:
        k = self._key_out(b) if a == self.code else self._key_in(a)
        if k is None:
            return None
        return Aead(hmac.digest(k, b"zuav seal", "sha256"))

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

    def misrouted(self, key: str, payload: bytes, cell_size: float | None = None
                  ) -> str | None:
        """For a payload refused on `key` as ``bad_tag``: the key it was sealed for, if
        that is another key and our tag is good there, else None. Such a payload is its
        signer's, unchanged, made for another key: Zenoh delivered it under a key it was
        not put on (which it can do while links are made again, after a freeze), or
        someone who holds it put it there. It opens on its own key only. The key is the
        one its body names (`zuav.mesh.codec.own_key`; `cell_size`, a beacon's grid);
        at most `MISROUTE_LOOKS_PER_S` looks a second per signer; one found is
        remembered (`MISROUTES_KEPT`), and named again without a look."""
        from zuav.mesh.codec import own_key

        try:
            p = _parse(payload, self._signer)
        except Refused:
            return None
        k = self._key_in(p.signer)
        if p.tag is None or k is None:
            return None
        seen = (key, cell_size, hashlib.blake2b(payload, digest_size=16).digest())
        with self._lock:
            found = self._misroutes.get(seen)
            if found is not None:
                return found
            if self._looks.spent(p.signer):
                return None
            self._looks.charge(p.signer)
        body = payload[:p.body_end]
        other = own_key(body, cell_size)
        if other is None or other == key:
            return None
        if not hmac.compare_digest(p.tag, _tag(k, _digest(other.encode(), p.raw_signer,
                                                          body))):
            return None
        with self._lock:
            self._misroutes[seen] = other
            while len(self._misroutes) > MISROUTES_KEPT:
                del self._misroutes[next(iter(self._misroutes))]
        return other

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
            except BadSignature:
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
        except BadSeal:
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
        except (BadSignature, ValueError):
            with self._lock:
                self.budget.charge(code)
            raise Refused("bad_signature", principal_name(code)) from None

    # -- files ------------------------------------------------------------------------
    def to_json(self) -> str:
        raw = self._sk.raw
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
