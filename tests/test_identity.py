"""Only UAV N can speak for UAV N: addressed and signed payloads, who may send what,
sealed replies, the refusal budget, credential files, the bounded inbox, and a real run
with rogues on its mesh.

Loopback only, multicast scouting off, a free port each, bounded waits on events."""

from __future__ import annotations

import json
import os
import queue
import stat
import subprocess
import sys
import threading
import time
from pathlib import Path
from typing import Any

import psutil
import pytest
import zenoh
from click.testing import CliRunner

from zuav.cli import cli
from zuav.config import Settings
from zuav.errors import InputError, ZuavError
from zuav.mesh import identity, keys
from zuav.mesh.codec import encode
from zuav.mesh.identity import Refused
from zuav.mesh.messages import (
    KINDS,
    Action,
    AgentStats,
    Beacon,
    Control,
    Episode,
    Obs,
    message,
)
from zuav.mesh.session import make_config
from zuav.nodes.actor import Node
from zuav.nodes.inbox import Inbox
from zuav.nodes.launcher import free_port

RUN = "idtest"
CREDS = identity.generate(RUN, 4)
WAIT_S = 30.0


def _action(uav: int, tick: int = 1) -> bytes:
    return encode(Action(run=RUN, episode=0, tick=tick, uav=uav, dx=1.0, dy=0.0, action=1))


def _reason(ident: identity.Identity, key: str, payload: bytes) -> str:
    with pytest.raises(Refused) as e:
        ident.open(key, payload)
    return e.value.reason


# -- envelopes and rules ------------------------------------------------------------------

ENV, SUP = identity.ENV, identity.SUPERVISOR


def _flip(p: bytes, i: int) -> bytes:
    b = bytearray(p)
    b[i] ^= 1
    return bytes(b)


def test_a_payload_opens_only_for_its_receivers_on_its_key_from_its_sender() -> None:
    creds = identity.generate(RUN, 4)  # its own: what a node took is remembered
    sup, env, two = creds["supervisor"], creds["env"], creds["uav/2"]
    s2, s3 = keys.agent_stats(RUN, 2), keys.agent_stats(RUN, 3)
    body = b"stats of 2"
    p = two.sealer(s2)(body)  # a kind for the supervisor alone: signed, one tag
    assert p.endswith(identity.SIGNED) and len(p) == len(body) + 4 + 64 + 20 + 4
    assert sup.open(s2, p) == body
    assert _reason(sup, s2, p) == identity.DUPLICATE  # taken once: its copies are not
    assert _reason(env, s2, p) == identity.NOT_ADDRESSED  # not sealed for the env
    assert _reason(sup, s3, two.sealer(s3)(body)) == "wrong_sender"  # speaks for UAV 3
    assert _reason(sup, keys.share(RUN, 2), p) == "bad_tag"  # made for s2 only
    assert _reason(sup, s2, body) == "unsigned"
    assert _reason(sup, s2, _flip(p, 3)) == "bad_tag"  # the body: the cheap check fails
    p2 = two.sealer(s2)(b"other stats")
    assert _reason(sup, s2, _flip(p2, 11 + 4 + 10)) == "bad_signature"  # the signature
    other_run = identity.generate(RUN, 4)["uav/2"]  # same run id, another run's keys
    assert _reason(sup, s2, other_run.sealer(s2)(body)) == "bad_tag"
    ghost = identity.generate(RUN, 9)["uav/7"]  # no UAV 7 in this run
    s7 = keys.agent_stats(RUN, 7)
    assert _reason(sup, s7, ghost.seal(s7, body, [SUP])) == "unknown_signer"
    assert identity.unverified_body(p) == body


def test_actions_and_beacons_carry_tags_and_kinds_of_the_env_need_its_signature() -> None:
    creds = identity.generate(RUN, 4)
    env, two, three, sup = creds["env"], creds["uav/2"], creds["uav/3"], creds["supervisor"]
    a2, o2, w = keys.action(RUN, 2), keys.obs(RUN, 2), keys.world(RUN)
    p = two.sealer(a2)(_action(2))
    assert p.endswith(identity.TAGGED)  # a tag, no signature: cheap to make and check
    assert len(p) == len(_action(2)) + 4 + 20 + 4
    assert env.open(a2, p) == _action(2)
    assert _reason(three, a2, p) == identity.NOT_ADDRESSED
    forged = three.sealer(keys.action(RUN, 3))(_action(2))
    assert _reason(env, a2, forged) == "wrong_sender"  # UAV 3 acting for UAV 2
    renamed = forged[:len(_action(2))] + (2).to_bytes(4, "big") + forged[len(_action(2)) + 4:]
    assert _reason(env, a2, renamed) == "bad_tag"  # 3's tag checked as 2's: it fails
    # The env's kinds are signed: UAV 2's credentials (its pair key with the env
    # included) make no Obs that agent 2 takes, and no world state or stop.
    obs = env.sealer(o2)(b"obs of 2")
    assert obs.endswith(identity.SIGNED) and two.open(o2, obs) == b"obs of 2"
    k = identity.directed(two.pair_with(ENV), ENV, 2)  # what a thief of 2's file can make
    body = b"forged obs"
    d = identity._digest(o2.encode(), (ENV).to_bytes(4, "big"), body)
    tagged = body + (ENV).to_bytes(4, "big") + (2).to_bytes(4, "big") + identity._tag(k, d) \
        + (1).to_bytes(2, "big") + identity.TAGGED
    assert _reason(two, o2, tagged) == "needs_signature"
    signed = body + (ENV).to_bytes(4, "big") + os.urandom(64) + (2).to_bytes(4, "big") + \
        identity._tag(k, d) + (1).to_bytes(2, "big") + identity.SIGNED
    assert _reason(two, o2, signed) == "bad_signature"
    assert _reason(three, o2, obs) == identity.NOT_ADDRESSED
    world = env.sealer(w)(b"world")
    assert world.endswith(identity.SIGNED) and sup.open(w, world) == b"world"
    assert _reason(two, w, world) == identity.NOT_ADDRESSED
    assert _reason(sup, w, two.seal(w, b"world", [SUP])) == "wrong_sender"
    stop = env.sealer(keys.control(RUN))(b"stop")  # every agent and the supervisor
    assert all(creds[n].open(keys.control(RUN), stop) == b"stop"
               for n in ("uav/0", "uav/1", "uav/2", "uav/3", "supervisor"))
    # A tag one way is not the other's: the key of 2 toward the env is not the env's
    # toward 2.
    assert identity.directed(two.pair_with(ENV), 2, ENV) != k


def test_the_obs_of_a_tick_are_signed_once_and_each_opens_only_for_its_uav() -> None:
    creds = identity.generate(RUN, 4)
    env, three = creds["env"], creds["uav/3"]
    for n in (1, 3, 4):  # a power of two, or padded to one
        ks = [keys.obs(RUN, j) for j in range(n)]
        bodies = [f"obs {j} of a tick of {n}".encode() for j in range(n)]
        batch = env.seal_batch(list(zip(ks, bodies, strict=True)))
        for j, p in enumerate(batch):
            assert p.endswith(identity.BATCHED)
            assert identity.unverified_body(p) == bodies[j]
            assert creds[f"uav/{j}"].open(ks[j], p) == bodies[j]
    # What a receiver checks of a batch: its own body, at its place, under the env's
    # signature; a path, an index or a body changed, or a body moved, is refused.
    ks = [keys.obs(RUN, j) for j in range(4)]
    batch = env.seal_batch([(k, f"obs {j}".encode()) for j, k in enumerate(ks)])
    p = batch[3]
    body_len = len(b"obs 3")
    at_path = body_len + 4 + 64  # the first hash of its path
    at_index = len(p) - 4 - 20 - 3
    assert _reason(three, ks[3], _flip(p, at_path)) == "bad_signature"
    assert _reason(three, ks[3], _flip(p, at_index + 1)) == "bad_signature"  # index 3 -> 2
    assert _reason(three, ks[3], _flip(p, body_len + 4 + 5)) == "bad_signature"
    assert _reason(three, ks[3], _flip(p, 1)) == "bad_tag"  # the body
    assert _reason(three, ks[2], batch[2]) == identity.NOT_ADDRESSED
    assert _reason(three, ks[3], p[:at_index] + bytes([0, 3, 17]) + p[at_index + 3:]) \
        == "unsigned"  # a depth beyond any batch
    assert three.open(ks[3], p) == b"obs 3"
    assert _reason(three, ks[3], p) == identity.DUPLICATE
    # UAV 3's file makes no batch agent 3 takes: its pair key with the env makes the
    # tag, but the root's signature is its own, not the env's.
    k = identity.directed(three.pair_with(ENV), ENV, 3)
    d = identity._digest(ks[3].encode(), (ENV).to_bytes(4, "big"), b"forged obs")
    root, _ = identity.merkle([d])
    fake = b"forged obs" + (ENV).to_bytes(4, "big") + \
        three._sk.sign(identity._ROOT + root) + bytes([0, 0, 0]) + \
        (3).to_bytes(4, "big") + identity._tag(k, d) + (1).to_bytes(2, "big") + \
        identity.BATCHED
    assert _reason(three, ks[3], fake) == "bad_signature"


def test_a_beacon_carries_a_tag_for_each_uav_that_waits_for_it_only() -> None:
    creds = identity.generate(RUN, 4)
    one, two, three, env = creds["uav/1"], creds["uav/2"], creds["uav/3"], creds["env"]
    b1 = keys.beacon(RUN, 0, 0, 1)
    body = b"beacon of 1"
    p = one.seal_to(b1, body, [2, 3])
    assert p.endswith(identity.TAGGED)
    assert len(p) == len(body) + 4 + 2 * 20 + 4
    assert two.open(b1, p) == body and three.open(b1, p) == body
    assert identity.unverified_body(p) == body
    # Not among the receivers: cannot check it, and says so (nodes ignore it).
    assert _reason(creds["uav/0"], b1, one.seal_to(b1, body, [2])) == identity.NOT_ADDRESSED
    assert _reason(env, b1, p) == identity.NOT_ADDRESSED
    # UAV 2 holds its pair key with 1, but cannot make 1's beacon for UAV 3 (the 1-3 key
    # is theirs), nor sign as 1 (its tags name 2, and 2 may not send on 1's key).
    forged = two.seal_to(b1, body, [3])
    assert _reason(three, b1, forged) == "wrong_sender"
    n = len(forged)
    renamed = forged[:n - 28] + (1).to_bytes(4, "big") + forged[n - 24:]
    assert _reason(three, b1, renamed) == "bad_tag"
    assert _reason(creds["uav/0"], b1, _flip(one.seal_to(b1, body, [0]), 3)) == "bad_tag"
    assert _reason(two, keys.beacon(RUN, 0, 1, 1), one.seal_to(b1, body, [2])) == "bad_tag"
    assert _reason(two, b1, b"x" * 6 + (500).to_bytes(2, "big") + identity.TAGGED) \
        == "unsigned"  # more entries than bytes


def test_a_payload_delivered_under_another_key_is_told_from_a_forgery() -> None:
    # Zenoh, while links are made again after a freeze, has delivered the env's world
    # state under the Control key, and a beacon under another cell's key. The tag covers
    # the key, so it is refused there; `misrouted` names the key it was sealed for
    # (the one its body names) only if our tag is good there, and it opens there only.
    creds = identity.generate(RUN, 4)
    env, sup, one, two = creds["env"], creds["supervisor"], creds["uav/1"], creds["uav/2"]
    world, ctl = keys.world(RUN), keys.control(RUN)
    body = encode(Episode(run=RUN, episode=0, metrics={"cdr": 0.5}))
    ep = keys.episode(RUN)
    p = env.sealer(ep)(body)
    assert _reason(sup, ctl, p) == "bad_tag"
    assert sup.misrouted(ctl, p) == ep and sup.misrouted(world, p) == ep
    assert sup.misrouted(ep, p) is None  # its own key: no other key to name
    assert sup.open(ep, p) == body
    # A changed body, a changed tag, a body naming no message: a bad tag, no more.
    assert sup.misrouted(ctl, _flip(p, 3)) is None
    assert sup.misrouted(ctl, _flip(p, len(p) - 5)) is None
    assert sup.misrouted(ctl, env.sealer(ep)(b"not msgpack")) is None
    # Not for us (no tag), or the same body sealed by another signer for its own key.
    assert creds["uav/3"].misrouted(ctl, p) is None
    assert sup.misrouted(ctl, two.sealer(keys.agent_stats(RUN, 2))(body)) is None
    # A beacon's key holds its cell: named from its position and the grid's cell size.
    b = encode(Beacon(run=RUN, episode=0, tick=3, uav=1, x=250.0, y=40.0, connected=2,
                      energy=1.0, neighbourhood=3))
    own = keys.beacon(RUN, 2, 0, 1)  # cells of 100 m
    other = keys.beacon(RUN, 1, 0, 1)
    pb = one.seal_to(own, b, [2])
    assert _reason(two, other, pb) == "bad_tag"
    assert two.misrouted(other, pb, cell_size=100.0) == own
    assert two.misrouted(other, pb) is None  # no grid, no cell: not named
    assert two.open(own, pb) == b
    # The looks are budgeted per signer: a flood of bad tags costs a MAC each beyond it.
    flood = [env.sealer(ep)(encode(Episode(run=RUN, episode=k, metrics={})))
             for k in range(3 * int(identity.MISROUTE_LOOKS_PER_S))]
    named = [sup.misrouted(ctl, f) for f in flood]
    assert 1 <= sum(x is not None for x in named) <= identity.MISROUTE_LOOKS_PER_S + 1
    # One found before is named again without a look (the inbox's check, then the
    # handler's decode), though the flood spent the budget.
    assert sup.misrouted(ctl, p) == ep


def test_a_reply_is_readable_by_its_asker_only() -> None:
    sup, two, three = CREDS["supervisor"], CREDS["uav/2"], CREDS["uav/3"]
    ck = keys.checkpoint(RUN, 2)
    secret = b"UAV 2's policy weights"
    reply = sup.seal_reply(ck, secret, 2)
    assert secret not in reply  # what a relay, or anyone on the link, sees
    assert two.open_reply(ck, reply) == secret
    assert _reason(three, ck, reply) == identity.NOT_ADDRESSED
    # Sealed for 2 and re-addressed: the signature holds, the seal does not open for 3.
    for_three = sup.seal(ck, identity.unverified_body(sup.seal_reply(ck, secret, 2)), [3])
    with pytest.raises(Refused) as e:
        three.open_reply(ck, for_three)
    assert e.value.reason == "bad_seal"
    cfg = keys.config(RUN)  # the env asks for the settings: sealed for the env too
    assert CREDS["env"].open_reply(cfg, sup.seal_reply(cfg, b"toml", ENV)) == b"toml"


class _CountingKey:
    """A public key that counts its signature checks."""

    def __init__(self, key: Any) -> None:
        self.key, self.calls = key, 0

    def verify(self, sig: bytes, data: bytes) -> None:
        self.calls += 1
        self.key.verify(sig, data)


def test_a_flood_costs_a_tag_each_and_a_key_holder_at_most_its_budget() -> None:
    run_creds = identity.generate(RUN, 4)
    agent = run_creds["uav/1"]
    counting = _CountingKey(agent.roster.key(ENV))
    agent.roster._keys[ENV] = counting  # type: ignore[attr-defined]
    ctl = keys.control(RUN)
    body = encode(Control(run=RUN, command="stop", reason="forged"))
    # No credentials: random signature bytes, no tag that can be right.
    for _ in range(500):
        junk = body + (ENV).to_bytes(4, "big") + os.urandom(64) + (1).to_bytes(4, "big") + \
            os.urandom(16) + (1).to_bytes(2, "big") + identity.SIGNED
        with pytest.raises(Refused) as e:
            agent.admit(ctl, junk)
        assert e.value.reason == "bad_tag"
    assert counting.calls == 0
    # Agent 1's own file (a thief of it) makes good tags as the env toward agent 1, but
    # no signature: the env's signature checks here stop at the budget.
    k = identity.directed(agent.pair_with(ENV), ENV, 1)
    d = identity._digest(ctl.encode(), (ENV).to_bytes(4, "big"), body)
    forged = [body + (ENV).to_bytes(4, "big") + os.urandom(64) + (1).to_bytes(4, "big") +
              identity._tag(k, d) + (1).to_bytes(2, "big") + identity.SIGNED
              for _ in range(500)]
    reasons = []
    for f in forged:
        with pytest.raises(Refused) as e:
            agent.open(ctl, f)
        reasons.append(e.value.reason)
    assert counting.calls <= identity.REFUSALS_PER_S + 5
    assert reasons.count("bad_signature") == counting.calls
    assert reasons.count("over_budget") >= 500 - identity.REFUSALS_PER_S - 5
    # Another UAV's file makes no tag toward agent 1 as the env at all.
    two = run_creds["uav/2"]
    assert _reason(agent, ctl, two.seal(ctl, body, [1])) == "wrong_sender"


def test_credentials_survive_their_files_and_old_files_are_refused(tmp_path: Path) -> None:
    run_dir = tmp_path / "run"
    run_dir.mkdir()
    identity.make_run_credentials(run_dir, RUN, 3)
    got = {n: identity.load(identity.credential_path(run_dir, n), run=RUN)
           for n in identity.principals(3)}
    for a, x in got.items():  # every two nodes share a pair key, read back from files
        for b, y in got.items():
            if a != b:
                assert x.pair_with(y.code) == y.pair_with(x.code) is not None, (a, b)
    a1 = keys.action(RUN, 1)
    assert got["env"].open(a1, got["uav/1"].sealer(a1)(b"a")) == b"a"
    one = json.loads(identity.credential_path(run_dir, "uav/1").read_text())
    assert set(one["pairs"]) == {"env", "supervisor", "uav/0", "uav/2"}
    old = dict(one, zuav_credentials=1)
    (tmp_path / "old.key").write_text(json.dumps(old))
    with pytest.raises(InputError, match="older zuav"):
        identity.load(tmp_path / "old.key")
    bad = dict(one, pairs={**one["pairs"], "env": "AAAA"})
    (tmp_path / "bad.key").write_text(json.dumps(bad))
    with pytest.raises(InputError, match="pairs"):
        identity.load(tmp_path / "bad.key")
    # A run directory whose files are of the older format gets new ones.
    path = identity.credential_path(run_dir, "uav/1")
    path.write_text(json.dumps(old))
    identity.make_run_credentials(run_dir, RUN, 3)
    assert identity.load(path).principal == "uav/1"


@pytest.mark.parametrize("key, allowed", [
    (keys.world(RUN), {"env"}),
    (keys.episode(RUN), {"env"}),
    (keys.episodes(RUN), {"env"}),
    (keys.obs(RUN, 3), {"env"}),
    (keys.control(RUN), {"env"}),
    (keys.config(RUN), {"supervisor"}),
    (keys.checkpoint(RUN, 3), {"supervisor"}),
    (keys.action(RUN, 3), {"uav/3"}),
    (keys.agent_stats(RUN, 3), {"uav/3"}),
    (keys.share(RUN, 3), {"uav/3"}),
    (keys.latest_beacon(RUN, 3), {"uav/3"}),
    (keys.agent_state(RUN, 3), {"uav/3"}),
    (keys.beacon(RUN, 0, 1, 3), {"uav/3"}),
])
def test_who_may_send_on_each_key(key: str, allowed: set[str]) -> None:
    for who, ident in CREDS.items():
        target = "uav/0" if who != "uav/0" else "uav/1"
        rx = CREDS[target]
        payload = ident.seal(key, b"x" + who.encode(), [rx.code])
        if who in allowed:
            assert rx.open(key, payload) == b"x" + who.encode()
        else:
            assert _reason(rx, key, payload) == "wrong_sender", who


@pytest.mark.parametrize("key, askers", [
    (keys.config(RUN), {"env", "uav/0", "uav/1", "uav/2", "uav/3"}),
    (keys.checkpoint(RUN, 3), {"uav/3"}),
    (keys.agent_state(RUN, 3), {"supervisor"}),
    (keys.latest_beacon(RUN, 3), {"uav/0", "uav/1", "uav/2", "uav/3", "supervisor"}),
    (keys.episodes(RUN), {"supervisor"}),
    (keys.world(RUN), set()),  # no queryable: nobody may ask
])
def test_who_may_ask_on_each_queryable(key: str, askers: set[str]) -> None:
    for who, ident in CREDS.items():
        to = ident.receivers(key)[0] or [SUP]
        if not ident.receivers(key)[0] and who != "supervisor":
            continue  # a UAV asking its own queryable: nobody to seal the query for
        owner = next(n for n, c in CREDS.items() if c.code == to[0])
        check = identity.QueryCheck(CREDS[owner])
        if who in askers:
            check(key, ident.seal_query(key))
        else:
            with pytest.raises(Refused) as e:
                check(key, ident.seal_query(key))
            assert e.value.reason == "wrong_sender", who


def test_a_query_is_answered_once_fresh_and_only_for_its_key() -> None:
    now = [10**18]
    sup = identity.generate(RUN, 4)
    check = identity.QueryCheck(sup["supervisor"], window_s=60.0, cap=4,
                                clock=lambda: now[0])
    key, other = keys.checkpoint(RUN, 2), keys.checkpoint(RUN, 3)
    two = sup["uav/2"]

    def reason(k: str, payload: bytes | None) -> str:
        with pytest.raises(Refused) as e:
            check(k, payload)
        return e.value.reason

    def at(t_ns: int) -> bytes:  # a query of UAV 2 made at t_ns
        body = t_ns.to_bytes(8, "big") + os.urandom(16)
        return two.seal(key, body)

    q = at(now[0])
    assert check(key, q) == 2  # the asker, whom the reply is sealed for
    assert reason(key, q) == "duplicate"  # a copy (by another route, or relayed): ignored
    assert reason(key, two.seal_query(keys.config(RUN))) == "bad_tag"  # another key's
    assert reason(other, two.seal_query(other)) == "wrong_sender"  # UAV 3's checkpoint
    assert reason(key, None) == "unsigned" and reason(key, b"x" * 100) == "unsigned"
    assert reason(key, at(now[0] - 61 * 10**9)) == "stale"
    assert reason(key, at(now[0] + 61 * 10**9)) == "stale"
    assert reason(key, two.seal(key, b"short")) == "bad_query"
    # Past the cap the oldest nonce goes, and no query as old as it is taken any more.
    qs = [at(now[0] + i) for i in range(1, 5)]
    for x in qs:
        check(key, x)
    assert len(check.seen) <= 4
    assert reason(key, q) == "duplicate"  # the payload itself: taken before
    old = two.seal(key, (now[0] - 1).to_bytes(8, "big") + q[8:24])  # as old, q's nonce
    assert reason(key, old) == "stale"  # evicted, yet nothing as old is answerable again
    # Past the window a nonce is forgotten: its query is stale by then.
    now[0] += 120 * 10**9
    check(key, at(now[0]))
    assert reason(key, qs[-1]) == "duplicate" and len(check.seen) == 1
    t_last = int.from_bytes(qs[-1][:8], "big")  # its nonce, a moment later: stale now
    assert reason(key, two.seal(key, (t_last + 1).to_bytes(8, "big") + qs[-1][8:24])) == "stale"


def test_every_kind_states_its_sender_where_it_is_registered() -> None:
    assert {k: c.SENDER for k, c in KINDS.items() if k in (  # type: ignore[attr-defined]
        "obs", "action", "beacon", "share", "world", "episode", "stats", "control")} == {
        "obs": "env", "action": "uav", "beacon": "uav", "share": "uav", "world": "env",
        "episode": "env", "stats": "uav", "control": "env"}
    with pytest.raises(TypeError):
        message("run")  # type: ignore[call-arg]  # no sender: refused
    with pytest.raises(ValueError, match="invalid sender"):
        message("run", sender="uav")  # a run-wide key has no UAV to be
    with pytest.raises(ValueError, match="invalid sender"):
        message("uav", sender="router")


def test_a_token_counts_only_with_its_nodes_proof() -> None:
    env, two = CREDS["env"], CREDS["uav/2"]
    k3 = keys.alive(RUN, "agent", 3)
    good = CREDS["uav/3"].token_key(k3)
    env.check_token(good)
    assert keys.parse_alive(good) == ("agent", 3)
    assert good == CREDS["uav/3"].token_key(k3)  # deterministic: a restart declares the same
    for bad, reason in [(k3, "unsigned"), (two.token_key(k3).replace("/agent/2", "/agent/3"),
                                               "bad_signature"),
                        (f"{k3}/{two.token_key(k3).rsplit('/', 1)[1]}", "bad_signature"),
                        (two.token_key(keys.alive(RUN, "env")), "bad_signature")]:
        with pytest.raises(Refused) as e:
            env.check_token(bad)
        assert e.value.reason == reason, bad
    CREDS["supervisor"].check_token(env.token_key(keys.alive(RUN, "env")))


def test_a_watch_of_one_node_matches_its_token_with_the_proof_and_no_other() -> None:
    """An agent that watched the bare key never saw the env's token (its key ends in the
    proof), so it left every run longer than the start timeout as if the env never came."""
    for role, uav, creds in [("env", None, "env"), ("supervisor", None, "supervisor"),
                             ("agent", 3, "uav/3")]:
        token = zenoh.KeyExpr(CREDS[creds].token_key(keys.alive(RUN, role, uav)))
        assert zenoh.KeyExpr(keys.alive_signed(RUN, role, uav)).intersects(token), role
        assert not zenoh.KeyExpr(keys.alive(RUN, role, uav)).intersects(token), role
    other = zenoh.KeyExpr(CREDS["uav/2"].token_key(keys.alive(RUN, "agent", 2)))
    assert not zenoh.KeyExpr(keys.alive_signed(RUN, "env")).intersects(other)
    assert not zenoh.KeyExpr(keys.alive_signed(RUN, "agent", 3)).intersects(other)


# -- credential files --------------------------------------------------------------------

def test_run_credentials_are_private_files_and_load_one_line_errors(tmp_path: Path) -> None:
    paths = identity.make_run_credentials(tmp_path, RUN, 3)
    assert [p.name for p in paths] == ["env.key", "supervisor.key", "uav-0.key", "uav-1.key",
                                       "uav-2.key"]
    assert stat.S_IMODE((tmp_path / "keys").stat().st_mode) == 0o700
    assert {stat.S_IMODE(p.stat().st_mode) for p in paths} == {0o600}
    before = [p.read_bytes() for p in paths]
    identity.make_run_credentials(tmp_path, RUN, 3)  # there already: kept
    assert [p.read_bytes() for p in paths] == before
    identity.make_run_credentials(tmp_path, RUN, 3, fresh=True)  # a resumed run: anew
    assert all(p.read_bytes() != b for p, b in zip(paths, before, strict=True))
    assert {stat.S_IMODE(p.stat().st_mode) for p in paths} == {0o600}
    one = identity.load(paths[3], run=RUN, principal="uav/1")
    env = identity.load(paths[0])
    k = keys.action(RUN, 1)
    assert env.open(k, one.seal(k, b"m")) == b"m"
    for kw, match in [({"run": "other"}, "belongs to run 'idtest'"),
                      ({"principal": "uav/2"}, "is uav/1's, not uav/2's")]:
        with pytest.raises(InputError, match=match):
            identity.load(paths[3], **kw)
    (tmp_path / "junk.key").write_text("{not json")
    for p, match in [(tmp_path / "junk.key", "cannot be read"),
                     (tmp_path / "none.key", "does not exist")]:
        with pytest.raises(InputError, match=match) as e:
            identity.load(p)
        assert "\n" not in str(e.value)


def test_zuav_keys_writes_one_nodes_credentials_for_another_machine(tmp_path: Path) -> None:
    from zuav.run.runlog import prepare

    s = Settings().validate()
    prepare(tmp_path / "run", s, RUN)
    identity.make_run_credentials(tmp_path / "run", RUN, s.world.uavs)
    out = tmp_path / "uav-3.key"
    r = CliRunner().invoke(cli, ["keys", "--run-dir", str(tmp_path / "run"), "--uav", "3",
                                 "--out", str(out)])
    assert r.exit_code == 0, r.output
    assert stat.S_IMODE(out.stat().st_mode) == 0o600
    assert identity.load(out, run=RUN, principal="uav/3").principal == "uav/3"
    again = CliRunner().invoke(cli, ["keys", "--run-dir", str(tmp_path / "run"), "--uav", "3",
                                     "--out", str(out)])
    assert again.exit_code == 2 and "not overwritten" in again.output
    r = subprocess.run([sys.executable, "-m", "zuav", "agent", "--run", RUN, "--uav", "2",
                        "--connect", "tcp/127.0.0.1:1"], capture_output=True, text=True,
                       timeout=120)
    assert r.returncode == 2 and r.stderr.count("\n") == 1 and "needs --key" in r.stderr
    r = subprocess.run([sys.executable, "-m", "zuav", "agent", "--run", RUN, "--uav", "2",
                        "--key", str(out), "--connect", "tcp/127.0.0.1:1"],
                       capture_output=True, text=True, timeout=120)
    assert r.returncode == 2 and "is uav/3's, not uav/2's" in r.stderr


# -- the bounded inbox -------------------------------------------------------------------

def test_the_inbox_drops_its_oldest_beyond_its_bounds_and_counts_them() -> None:
    gone: list[Any] = []
    box = Inbox(max_items=3, max_bytes=100, on_drop=gone.append)
    for i in range(5):
        box.put(i, 10)
    assert len(box) == 3 and gone == [0, 1] and box.dropped == 2
    box.put("big", 90)  # makes room by bytes: 2 and 3 go
    assert gone == [0, 1, 2, 3] and box.bytes == 100 and box.peak_bytes <= 100
    assert box.get(timeout=0) == 4 and box.get(timeout=0) == "big" and box.bytes == 0
    with pytest.raises(queue.Empty):
        box.get(timeout=0.01)


class Probe(Node):
    """A node of the test process, on a session of its own (no serve: the test drives)."""

    role = "probe"

    def __init__(self, principal: str, endpoint: str, settings: Settings | None = None) -> None:
        super().__init__(RUN, make_config("peer", listen=["tcp/127.0.0.1:0"],
                                          connect=[endpoint], scouting_delay_ms=0))
        self._principal = principal
        self.identity = CREDS[principal]
        self.settings = settings  # type: ignore[assignment]

    @property
    def principal(self) -> str:
        return self._principal

    def __enter__(self) -> Probe:
        self.session = zenoh.open(self.conf)
        return self

    def __exit__(self, *exc: Any) -> None:
        self.close()


@pytest.fixture
def router() -> Any:
    port = free_port()
    endpoint = f"tcp/127.0.0.1:{port}"
    with zenoh.open(make_config("router", listen=[endpoint], scouting_delay_ms=0)):
        yield endpoint


def _bare(*endpoints: str) -> zenoh.Session:
    return zenoh.open(make_config("peer", listen=["tcp/127.0.0.1:0"], connect=list(endpoints),
                                  scouting_delay_ms=0))


def test_only_the_supervisors_signed_settings_are_taken(router: str) -> None:
    key = keys.config(RUN)
    good = Settings().validate().resolved().to_toml()
    forged = Settings.from_dict({"run": {"learn": False}}).validate().resolved().to_toml()
    asked = threading.Event()

    def rogue(q: Any) -> None:  # UAV 2's key, and no key at all: both refused
        asked.set()
        q.reply(q.key_expr, CREDS["uav/2"].seal(key, forged.encode()))
        q.reply(q.key_expr, forged.encode())

    with _bare(router) as s, Probe("env", router) as node:
        with s.declare_queryable(key, rogue):
            with pytest.raises(ZuavError, match="no supervisor"):
                node.fetch_settings(timeout_s=3.0)
            assert asked.is_set()
            assert node.drops.count("config", "wrong_sender") >= 1
            assert node.drops.count("config", "unsigned") >= 1
            with s.declare_queryable(key, lambda q: q.reply(
                    q.key_expr, CREDS["supervisor"].seal_reply(key, good.encode(), identity.ENV))):
                got = node.fetch_settings(timeout_s=WAIT_S)
    assert got.run.learn is True


def test_a_node_waits_longer_for_the_settings_while_the_supervisor_is_up(
        router: str) -> None:
    key = keys.config(RUN)
    good = Settings().validate().resolved().to_toml()
    token = CREDS["supervisor"].token_key(keys.alive(RUN, "supervisor"))

    def answer_after(s: zenoh.Session, delay: float, out: list) -> threading.Thread:
        def run() -> None:
            time.sleep(delay)  # a supervisor busy starting processes
            out.append(s.declare_queryable(key, lambda q: q.reply(
                q.key_expr, CREDS["supervisor"].seal_reply(key, good.encode(), 1))))
        t = threading.Thread(target=run)
        t.start()
        return t

    with _bare(router) as s, Probe("uav/1", router) as node:
        held: list = []
        t = answer_after(s, 3.0, held)  # no supervisor token: 1 s, then it gives up
        with pytest.raises(ZuavError, match="no supervisor"):
            node.fetch_settings(timeout_s=1.0, supervised_s=WAIT_S)
        t.join()
        held.pop().undeclare()
        with s.liveliness().declare_token(token):  # its token is up: it waits on
            t = answer_after(s, 6.0, held)
            got = node.fetch_settings(timeout_s=3.0, supervised_s=WAIT_S)
            t.join()
            held.pop().undeclare()
            with pytest.raises(ZuavError, match="is up but did not answer"):
                node.fetch_settings(timeout_s=3.0, supervised_s=6.0)
    assert got.run.learn is True


def test_a_flood_of_large_messages_keeps_a_nodes_memory_bounded(router: str) -> None:
    key = keys.world(RUN)
    mib = 1024 * 1024
    handled: list[Any] = []
    seal = CREDS["env"].sealer(key)  # the env's: past the cheap checks, into the inbox
    with _bare(router) as s, Probe("supervisor", router) as node:
        node.inbox = Inbox(max_bytes=8 * mib, on_drop=node._inbox_dropped)
        node.subscribe(key, handled.append)
        pub = s.declare_publisher(key, congestion_control=zenoh.CongestionControl.BLOCK)
        from meshrun import wait_for, wait_matched

        assert wait_matched(pub, WAIT_S)
        rss = psutil.Process().memory_info().rss
        for _ in range(10):
            pub.put(b"\0" * (6 * mib))  # over the 4 MiB limit: refused on arrival
        for i in range(120):  # the node reads nothing meanwhile: its inbox fills
            pub.put(seal(i.to_bytes(2, "big") + b"\0" * (mib - 200)))

        def arrived() -> bool:
            return node.drops.count("world", "too_large") + node.inbox.dropped \
                + len(node.inbox) == 130
        wait_for(arrived, WAIT_S, "every payload to arrive")
        grown = psutil.Process().memory_info().rss - rss
        assert node.drops.count("world", "too_large") == 10
        assert node.inbox.peak_bytes <= 8 * mib and len(node.inbox) <= 8
        assert node.drops.count("inbox", "overflow") == node.inbox.dropped >= 112
        assert grown < 60 * mib, f"the node grew by {grown / mib:.0f} MiB"
        node.pump(timeout=0.5)
        assert 1 <= len(handled) <= 8
        pub.undeclare()


def test_a_message_delivered_under_another_key_is_lost_or_taken_never_bad(
        router: str, caplog: Any) -> None:
    # What Zenoh did to a run frozen past its lease (every process stopped and woken at
    # once): the env's world state delivered under the Control key and the episode key,
    # an agent's beacon under another cell's key. Put so here, by a session that plays the
    # env and two agents: a payload of another kind is dropped as lost (asked for again
    # as any message a link loses), one of its handler's kind is taken under its own key,
    # and neither is a bad message or a warning. A tag that fits no key stays bad.
    fresh = identity.generate(RUN, 4)  # what a node took, it refuses again: its own
    env, one = fresh["env"], fresh["uav/1"]
    ctl, wk, ep = keys.control(RUN), keys.world(RUN), keys.episode(RUN)
    stop = Control(run=RUN, command="stop", reason="test")
    line = Episode(run=RUN, episode=0, metrics={"cdr": 0.5})
    near = Beacon(run=RUN, episode=0, tick=3, uav=1, x=250.0, y=40.0, connected=2,
                  energy=1.0, neighbourhood=3)
    b_own, b_other = keys.beacon(RUN, 2, 0, 1), keys.beacon(RUN, 1, 0, 1)
    controls: list[Any] = []
    beacons: list[Any] = []
    with _bare(router) as s, Probe("uav/2", router) as node, \
            caplog.at_level("INFO", logger="zuav.mesh"):
        node.identity = fresh["uav/2"]
        node.subscribe(ctl, lambda m: (c := node.decode(m, Control)) and controls.append(c))
        node.subscribe_direct(b_other, lambda m: beacons.append(
            node.decode(m, Beacon, cell_size=100.0)))
        from meshrun import wait_for, wait_matched

        pub_ctl, pub_b = s.declare_publisher(ctl), s.declare_publisher(b_other)
        assert wait_matched(pub_ctl, WAIT_S) and wait_matched(pub_b, WAIT_S)
        pub_ctl.put(env.seal(ep, encode(line), [2]))  # an episode line under Control
        pub_ctl.put(env.seal(wk, encode(line), [2]))  # sealed for a key it names not: bad
        pub_b.put(one.seal_to(b_own, encode(near), [2]))  # a beacon under a cell not its
        pub_ctl.put(env.seal(ctl, encode(stop)))
        wait_for(lambda: bool(beacons) and node.pump(lambda: bool(controls), 0.2),
                 WAIT_S, "the beacon and the Control")
        assert controls == [stop] and beacons == [near]
        assert node.drops.misrouted_as_dict() == {"episode": 1, "beacon": 1}
        assert node.drops.as_dict() == {"control:bad_tag": 1} and node.drops.total == 1
    said = [r.getMessage() for r in caplog.records]
    assert sum("arrived under" in m for m in said) == 2
    assert [r.levelname for r in caplog.records if "arrived under" in r.getMessage()] \
        == ["INFO", "INFO"]


def test_a_message_absurd_for_the_run_is_dropped_and_counted(router: str) -> None:
    s = Settings.from_dict({"run": {"episodes": 3, "steps": 10}}).validate()
    with Probe("uav/0", router, settings=s) as node:
        fresh = identity.generate(RUN, 4)  # what a node took, it refuses again: its own
        node.identity = fresh["uav/0"]
        key = keys.obs(RUN, 0)

        class Sample:  # what the node reads of a zenoh sample
            def __init__(self, m: Any) -> None:
                self.key_expr, self.payload = key, zenoh.ZBytes(fresh["env"].seal(key, encode(m)))

        def obs(episode: int, tick: int) -> Obs:
            return Obs(run=RUN, episode=episode, tick=tick, uav=0, x=1.0, y=1.0, h=100.0,
                       connected=0, energy=0.0, users=0, battery=1.0, last=False, terminal=False,
                       deadline_ms=100.0)
        assert node.decode(Sample(obs(2, 10)), Obs) == obs(2, 10)
        assert node.decode(Sample(obs(999, 0)), Obs) is None
        assert node.decode(Sample(obs(0, 11)), Obs) is None
        assert node.drops.as_dict() == {"obs:absurd_episode": 1, "obs:absurd_tick": 1}


def test_an_obs_episodes_ahead_is_dropped_unless_the_agent_was_away(router: str) -> None:
    import time

    from zuav.nodes.agent import AgentNode

    s = Settings.from_dict({"run": {"episodes": 5, "steps": 10}}).validate()
    node = AgentNode(RUN, 0, make_config("peer", listen=["tcp/127.0.0.1:0"], connect=[router],
                                         scouting_delay_ms=0), settings=s)
    fresh = identity.generate(RUN, 4)
    node.identity = fresh["uav/0"]
    key = keys.obs(RUN, 0)

    class Sample:
        def __init__(self, episode: int, tick: int = 0) -> None:
            self.key_expr = key
            self.payload = zenoh.ZBytes(fresh["env"].seal(key, encode(Obs(
                run=RUN, episode=episode, tick=tick, uav=0, x=1.0, y=1.0, h=100.0, connected=0,
                energy=0.0, users=0, battery=1.0, last=False, terminal=False,
                deadline_ms=100.0))))
    try:
        for episode in (0, 3, 1, 999):
            node.on_obs(Sample(episode))
        assert [o.episode for o in node.pending] == [0, 1]
        assert node.drops.as_dict() == {"obs:absurd_episode": 2}
        node.heard = (1, time.monotonic() - 2 * s.mesh.lease_ms / 1000)  # away a while
        node.on_obs(Sample(3, tick=1))  # a copy of the first would be refused unread
        assert [o.episode for o in node.pending] == [0, 1, 3]
    finally:
        node.learner_thread.shutdown()


def test_a_refusal_is_logged_once_per_kind_reason_and_sender(caplog: Any) -> None:
    from zuav.mesh.codec import DropCounter

    dc = DropCounter("env")
    with caplog.at_level("WARNING", logger="zuav.mesh"):
        for _ in range(50):
            dc.drop("action", "wrong_sender", "k", sender="uav/2")
        dc.drop("action", "wrong_sender", "k", sender="uav/1")
        dc.drop("world", "wrong_sender", "k", sender="uav/2")
    assert dc.count("action", "wrong_sender") == 51 and dc.total == 52
    assert len(caplog.records) == 3
    for j in range(2000):  # made-up reasons cannot grow the counter without bound
        dc.drop("action", f"extra_field:f{j}")
    assert len(dc.as_dict()) <= DropCounter.MAX_REASONS + 1 and dc.count("action", "other") > 0


# -- a real run with rogues on its mesh ------------------------------------------------

TINY = ["--uavs", "4", "--episodes", "2", "--steps", "10", "--scenario", "clusters",
        "--set", "world.width=1500.0", "--set", "world.height=1500.0",
        "--set", "scenario.users=100", "--set", "agent.batch_size=8",
        "--set", "agent.hidden=[16, 8]"]


def _without_counts(lines: list[dict]) -> list[dict]:
    return [{k: v for k, v in x.items() if k != "bad_messages"} for x in lines]


@pytest.mark.slow
def test_rogues_on_the_mesh_are_refused_and_the_run_is_zuav_sims(tmp_path: Path,
                                                                  up_runs) -> None:
    from meshrun import records, sim, wait_for, wait_matched

    # UAV 3's agent is started by hand once every attack is made: until it joins, the
    # env does not start the run, so the run cannot end before the attacks reach it
    # (however slow the machine), while every other node is up and listening.
    run = up_runs(tmp_path / "up", *TINY, "--local-agents", "0-2")
    run_id = run.run_id()
    keydir = tmp_path / "up" / "keys"
    wait_for(lambda: (keydir / "uav-3.key").exists(), WAIT_S, "the run's credentials")
    two = identity.load(keydir / "uav-2.key", principal="uav/2")  # a stolen agent's key
    env = identity.load(keydir / "env.key", principal="env")  # only to forge an absurd Obs
    forged = Settings.from_dict({"run": {"learn": False}}).validate().resolved().to_toml()
    cfg = keys.config(run_id)
    with _bare(*run.endpoints()) as bare, _bare(*run.endpoints()) as rogue:
        # Answers to the config query, a phantom agent, a forged token of UAV 3.
        caught: list[bytes] = []  # the agents' config queries, to relay to the supervisor

        def catch(q: Any) -> None:
            if q.payload is not None:
                caught.append(q.payload.to_bytes())
            q.reply(q.key_expr, two.seal(cfg, forged.encode()))
        q1 = rogue.declare_queryable(cfg, catch)
        q2 = bare.declare_queryable(cfg, lambda q: q.reply(q.key_expr, forged.encode()))
        t1 = bare.liveliness().declare_token(keys.alive(run_id, "agent", 5))
        t2 = rogue.liveliness().declare_token(two.token_key(
            keys.alive(run_id, "agent", 2)).replace("/agent/2/", "/agent/3/"))

        def ready() -> set[tuple[str, int | None]]:  # the tokens: env, supervisor, agents
            got = set()
            for r in bare.liveliness().get(keys.alive_all(run_id), timeout=2.0):
                if r.ok is not None:
                    try:
                        got.add(keys.parse_alive(str(r.ok.key_expr)))
                    except ValueError:
                        pass
            return got
        wait_for(lambda: {("env", None), ("supervisor", None), ("agent", 0), ("agent", 1),
                          ("agent", 2)} <= ready(), 240, "the env and agents 0-2")
        a3, ep, ctl, world = (keys.action(run_id, 3), keys.episode(run_id),
                              keys.control(run_id), keys.world(run_id))
        obs0 = keys.obs(run_id, 0)
        forged_line = Episode(run=run_id, episode=0, metrics={"cdr": 0.999})
        attacks = [
            (rogue, a3, two.seal(a3, encode(Action(run=run_id, episode=0, tick=1, uav=3, dx=20.0,
                                                   dy=0.0, action=1)))),
            (bare, a3, encode(Action(run=run_id, episode=0, tick=1, uav=3, dx=20.0, dy=0.0,
                                     action=1))),
            (rogue, ep, two.seal(ep, encode(forged_line))),
            (bare, ep, encode(forged_line)),
            (rogue, ctl, two.seal(ctl, encode(Control(run=run_id, command="stop",
                                                      reason="forged")))),
            (bare, ctl, encode(Control(run=run_id, command="stop", reason="forged"))),
            (rogue, world, two.seal(world, b"\x80")),
            (rogue, keys.agent_stats(run_id, 3), two.seal(
                keys.agent_stats(run_id, 3), encode(AgentStats(run=run_id, uav=3, episode=0,
                                                               stats={"x": 1}))),),
            (rogue, keys.beacon(run_id, 0, 0, 3), two.seal(
                keys.beacon(run_id, 0, 0, 3), encode(Beacon(run=run_id, episode=0, tick=1, uav=3,
                                                            x=1.0, y=1.0, connected=5, energy=1.0,
                                                            neighbourhood=5)))),
            (rogue, obs0, env.seal(obs0, encode(Obs(  # signed by the env, but absurd
                run=run_id, episode=999, tick=0, uav=0, x=1.0, y=1.0, h=100.0, connected=0,
                energy=0.0, users=0, battery=1.0, last=False, terminal=False,
                deadline_ms=100.0)))),
        ]
        for session, key, payload in attacks:
            pub = session.declare_publisher(key)
            if wait_matched(pub, 10.0):
                pub.put(payload)
            pub.undeclare()
        q2.undeclare()
        # Queries: unsigned, for another UAV's checkpoint, and one replayed.
        ck2, ck3 = keys.checkpoint(run_id, 2), keys.checkpoint(run_id, 3)
        asked = two.seal_query(ck2)
        asks = [(bare, cfg, None), (bare, ck3, None), (rogue, ck3, two.seal_query(ck3)),
                (rogue, ck2, two.seal_query(cfg)), (rogue, ck2, asked), (rogue, ck2, asked)]
        for i, (session, key, payload) in enumerate(asks):
            replies = list(session.get(key, payload=payload, timeout=3.0))
            # The rogue answers on cfg itself; the first `asked` is answered, sealed for
            # UAV 2; asked again, it is a copy, answered no more.
            if key != cfg and (payload is not asked or i == len(asks) - 1):
                assert [r for r in replies if r.ok is not None] == [], key
        hand = subprocess.Popen(
            [sys.executable, "-m", "zuav", "agent", "--run", run_id, "--uav", "3",
             "--key", str(keydir / "uav-3.key"), *run.connect_args()],
            stdin=subprocess.DEVNULL, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
        try:
            # Agent 3 asks for the settings: the rogue catches its query and relays it
            # to the supervisor. A reply is sealed for agent 3 (the settings are not in
            # it); a copy of a query the supervisor answered is not answered again.
            wait_for(lambda: caught, 240, "agent 3's config query at the rogue")
            wait_for(lambda: ("agent", 3) in ready(), 240, "agent 3")
            q1.undeclare()
            relayed = 0
            for p in list(caught):
                for r in rogue.get(cfg, payload=p, timeout=3.0):
                    if r.ok is not None:
                        assert b"[run]" not in r.ok.payload.to_bytes()
                        relayed += 1
            rc, _, err = run.wait(timeout=300)
            assert hand.wait(timeout=60) == 0
        finally:
            if hand.poll() is None:
                hand.kill()
                hand.wait(timeout=10)
        for h in (t1, t2):
            h.undeclare()
    assert rc == 0, err[-3000:]
    meta = json.loads((tmp_path / "up" / "run.json").read_text())
    assert meta["status"] == "complete"
    bad = meta["bad_messages"]
    for what in ("episode:wrong_sender",
                 "episode:unsigned", "control:wrong_sender", "control:unsigned",
                 "world:wrong_sender", "stats:wrong_sender", "alive:unsigned",
                 "alive:bad_signature", "config_query:unsigned", "checkpoint_query:unsigned",
                 "checkpoint_query:wrong_sender", "checkpoint_query:bad_tag"):
        assert bad.get(what, 0) >= 1, (what, bad)
    assert relayed <= len(caught) and len(caught) >= 1, (relayed, caught)
    lines = [json.loads(x) for x in (tmp_path / "up" / "episodes.jsonl").read_text().splitlines()]
    # The env's refusals, counted too: the two forged actions (the supervisor no longer
    # receives actions: it records those the world state says were applied) and the two
    # forged tokens.
    assert sum(x["bad_messages"] for x in lines) >= 4
    agent0 = [r["stats"]["bad_messages"] for r in records(tmp_path / "up" / "recording.mcap",
                                                          "/stats") if r["uav"] == 0]
    assert sum(agent0) >= 1  # the absurd Obs: dropped, and the agent went on
    assert _without_counts(lines) == _without_counts(sim(tmp_path / "sim", *TINY))
    assert all(x["missed_actions"] == 0 for x in lines)


@pytest.mark.slow
def test_a_replayed_token_of_a_dead_agent_holds_the_world_for_one_deadline_only(
        tmp_path: Path, up_runs) -> None:
    # UAV 3's agent runs by hand (no supervisor restarts it). A process on the mesh saw its
    # liveliness token and declares the same key; then the agent is killed. The token
    # looks alive, so the env would wait the deadline for UAV 3 at every tick; it stops
    # waiting for an agent that missed a deadline (absent), until it acts.
    import signal
    import subprocess
    import sys

    from meshrun import SMALL, wait_for

    steps = 40
    out = tmp_path / "up"
    run = up_runs(out, *SMALL, "--steps", str(steps), "--local-agents", "0,1,2",
                  "--set", "mesh.deadline_ms=1000.0", "--set", "mesh.beacon_wait_ms=500.0")
    run_id = run.run_id()
    hand = subprocess.Popen(
        [sys.executable, "-m", "zuav", "agent", "--run", run_id, "--uav", "3",
         "--key", str(out / "keys" / "uav-3.key"), *run.connect_args()],
        stdin=subprocess.DEVNULL, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
        start_new_session=True)
    seen: list[str] = []
    ticks: list[int] = []
    try:
        with _bare(*run.endpoints()) as rogue:
            alive = rogue.liveliness().declare_subscriber(
                keys.alive_all(run_id), lambda s: seen.append(str(s.key_expr)), history=True)
            world = rogue.declare_subscriber(keys.world(run_id), lambda s: ticks.append(1))
            wait_for(lambda: len(ticks) > 3, 240, "the run to fly")
            [token] = [k for k in seen if "/alive/agent/3/" in k]
            replayed = rogue.liveliness().declare_token(token)
            hand.kill()
            hand.wait(timeout=30)
            rc, _, err = run.wait(timeout=300)
            for h in (replayed, alive, world):
                h.undeclare()
    finally:
        if hand.poll() is None:
            os.killpg(hand.pid, signal.SIGKILL)
            hand.wait()
    # UAV 3's agent died and nothing replaced it: its last checkpoint never came, so the
    # run is not complete (its policies cannot be saved) but interrupted, for --resume.
    assert rc == 1, err[-3000:]
    meta = json.loads((out / "run.json").read_text())
    assert meta["status"] == "interrupted" and "UAVs [3]" in meta.get("error", ""), meta
    lines = [json.loads(x) for x in (out / "episodes.jsonl").read_text().splitlines()]
    assert [x["episode"] for x in lines] == [0, 1]
    assert sum(x["missed_actions"] for x in lines) > steps  # UAV 3 hovered from the kill on
    # Held by one deadline (one more of slack for a loaded machine), not one per tick of
    # the ~70 left.
    assert sum(x["deadline_ticks"] for x in lines) <= 2, lines


@pytest.mark.slow
def test_a_second_node_of_one_identity_is_refused_and_the_run_is_zuav_sims(
        tmp_path: Path, up_runs) -> None:
    # UAV 3's agent runs by hand, as on another host. An operator starts it again (the
    # command typed twice, or on two hosts), starts UAV 0's too (which `zuav up` runs),
    # and an env by hand: each would fly that UAV, or step the world, beside the one
    # there (before: they all ran on silently to the run's end). Each leaves at once
    # with one line, exit code 2, and the run is `zuav sim`'s. (Greedy, and long enough
    # to be flying still when they come.)
    from contextlib import ExitStack

    from meshrun import SMALL, by_hand, sim, wait_for

    args = [*SMALL, "--greedy", "--episodes", "1", "--steps", "4000"]
    out = tmp_path / "up"
    run = up_runs(out, *args, "--local-agents", "0,1,2")
    run_id = run.run_id()
    again = (("uav-3.key", ("agent", "--uav", "3")), ("uav-0.key", ("agent", "--uav", "0")),
             ("env.key", ("env",)))
    ticks: list[int] = []
    first = tmp_path / "first.err"
    with by_hand(run, "agent", "--uav", "3", "--key", str(out / "keys" / "uav-3.key"),
                 stderr=first.open("w")) as hand:
        with _bare(*run.endpoints()) as watcher:
            world = watcher.declare_subscriber(keys.world(run_id), lambda s: ticks.append(1))
            wait_for(lambda: len(ticks) > 3, 240, "the run to fly")
            world.undeclare()
        with ExitStack() as stack:
            seconds = [stack.enter_context(by_hand(
                run, *argv, "--key", str(out / "keys" / key), stderr=subprocess.PIPE))
                for key, argv in again]
            said = []
            for p in seconds:
                _, err = p.communicate(timeout=120)
                said.append((p.returncode, err.strip().splitlines()[-1:]))
        flying = run.proc.poll() is None
        rc, _, err = run.wait(timeout=300)
        assert hand.wait(timeout=60) == 0
    tail = ("its liveliness token is up (`{}` runs on this host or another, or the run's "
            "`zuav up` runs it); only one may, so this one leaves")
    assert said == [
        (2, [f"zuav: error: UAV 3 of run {run_id} already has an agent: "
             + tail.format("zuav agent --uav 3")]),
        (2, [f"zuav: error: UAV 0 of run {run_id} already has an agent: "
             + tail.format("zuav agent --uav 0")]),
        (2, [f"zuav: error: run {run_id} already has an env: " + tail.format("zuav env")])]
    assert rc == 0 and flying, err[-3000:]
    # The first one, by hand, said what it joined, and that it left with the run.
    where = ", ".join(run.endpoints())
    assert first.read_text().splitlines() == [
        f"zuav agent 3: joining run {run_id} through {where}",
        f"zuav agent 3: in run {run_id}; it leaves when the run ends",
        f"zuav agent 3: run {run_id} ended; leaving"], first.read_text()
    sim(tmp_path / "sim", *args)
    assert (out / "episodes.jsonl").read_bytes() == \
        (tmp_path / "sim" / "episodes.jsonl").read_bytes()


@pytest.mark.slow
def test_an_agent_stopped_before_the_runs_end_says_why_and_fails(tmp_path: Path,
                                                                 up_runs) -> None:
    # UAV 2 never joins: the env gives up after the start timeout and says `stop`.
    run = up_runs(tmp_path / "up", "--uavs", "3", "--local-agents", "0-1", "--episodes", "1",
                  "--steps", "10", "--set", "mesh.start_timeout_s=6", "--quiet")
    rc, _, err = run.wait(timeout=240)
    assert rc == 1
    for j in (0, 1):
        said = [x for x in err.splitlines() if x.startswith(f"zuav agent {j}:")]
        assert said == [f"zuav agent {j}: the env stopped the run (agents missing); "
                        "leaving"], err[-3000:]


def _patched_agent_1(run: Any, out: Path, patch: str) -> tuple[int, str]:
    """UAV 1's agent of `run`, by hand, in an interpreter that first runs `patch` (a
    later zuav, a host's clock off): its exit code and stderr, once it has left."""
    import signal

    hand = subprocess.Popen(
        [sys.executable, "-c", f"{patch}; from zuav.cli import main; main()", "agent",
         "--run", run.run_id(), "--uav", "1", "--key", str(out / "keys" / "uav-1.key"),
         *run.connect_args()],
        stdin=subprocess.DEVNULL, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE,
        text=True, start_new_session=True)
    try:
        _, err = hand.communicate(timeout=240)
    finally:
        if hand.poll() is None:
            os.killpg(hand.pid, signal.SIGKILL)
            hand.wait()
    return hand.returncode, err


@pytest.mark.slow
def test_an_agent_of_another_zuav_version_leaves_saying_so(tmp_path: Path, up_runs) -> None:
    # A host upgraded and the others not: UAV 1's agent speaks message schema 9 (as a
    # later zuav would). Before, it joined, dropped every Obs as `wrong_version` (a
    # warning each, then every 1000th) and never acted, for as long as the run went on.
    import zuav
    from zuav.mesh import codec

    run = up_runs(tmp_path / "up", *TINY, "--local-agents", "0,2,3", "--greedy")
    run_id = run.run_id()
    rc, err = _patched_agent_1(run, tmp_path / "up",
                               "import zuav.mesh.codec as c; c.SCHEMA_VERSION += 1")
    assert rc == 2, err[-3000:]
    said = [x for x in err.splitlines() if x.startswith("zuav agent 1:")]
    assert said[:2] == [
        f"zuav agent 1: joining run {run_id} through {', '.join(run.endpoints())}",
        f"zuav agent 1: in run {run_id}; it leaves when the run ends"], err[-3000:]
    assert said[2:] == [f"zuav agent 1: the env's obs messages on zuav/{run_id}/uav/1/obs are of "
                    f"message schema {codec.SCHEMA_VERSION}, and this zuav "
                    f"({zuav.__version__}) speaks {codec.SCHEMA_VERSION + 1}: run one zuav "
                    "version on every host of a run; leaving"], err[-3000:]


@pytest.mark.slow
def test_an_agent_whose_clock_is_off_is_told_and_leaves(tmp_path: Path, up_runs) -> None:
    # A host whose clock is 400 s ahead (no NTP): the supervisor refuses its queries as
    # stale (a replay looks the same). Before, the agent heard nothing back and waited
    # ten minutes, saying the supervisor was "up, and slow to answer".
    from meshrun import wait_for

    run = up_runs(tmp_path / "up", *TINY, "--local-agents", "0,2,3", "--greedy")
    run_id = run.run_id()
    rc, err = _patched_agent_1(
        run, tmp_path / "up",
        "import time; real = time.time_ns; time.time_ns = lambda: real() + 400 * 10**9")
    assert rc == 2, err[-3000:]
    last = err.strip().splitlines()[-1]
    assert last.startswith("zuav: error: this host's clock is +40"), err[-3000:]
    assert last.endswith(f" s off the clock of the supervisor of run '{run_id}', and a query "
                         "may be at most 300 s off: set the hosts' clocks (NTP: `timedatectl "
                         "set-ntp true`, or chrony)"), last
    wait_for(lambda: "s off this host's clock (more than 300 s): refused" in run.output()[1],
             60, "the supervisor to say it")


def test_a_stale_query_is_refused_with_how_far_off_it_is() -> None:
    from zuav.mesh.handles import Stale

    now = 10**18
    sup = identity.generate(RUN, 4)
    check = identity.QueryCheck(sup["supervisor"], window_s=60.0, clock=lambda: now)
    key = keys.checkpoint(RUN, 2)
    for off_s in (-400, 61):
        q = sup["uav/2"].seal(key, (now + off_s * 10**9).to_bytes(8, "big") + os.urandom(16))
        with pytest.raises(Stale) as e:
            check(key, q)
        assert (e.value.reason, e.value.asker, e.value.skew_ns) == ("stale", 2,
                                                                    off_s * 10**9)


@pytest.mark.slow
def test_a_second_node_that_links_late_is_refused_all_the_same(tmp_path: Path,
                                                              up_runs) -> None:
    # UAV 1's agent started again by hand on a host whose router comes up later (or is
    # slow to link, on a loaded machine): no link within the identity check's wait, so
    # that check looks again before the node declares anything, and it leaves at once
    # with its line once linked (before: it found nothing to ask, went on unchecked,
    # and flew UAV 1 beside the agent `zuav up` runs).
    from meshrun import SMALL, wait_for

    out = tmp_path / "up"
    run = up_runs(out, *SMALL, "--greedy", "--episodes", "1", "--steps", "40000")
    run_id = run.run_id()
    port, err = free_port(), tmp_path / "second.err"
    hand = subprocess.Popen(
        [sys.executable, "-m", "zuav", "agent", "--uav", "1", "--run", run_id, "--connect",
         f"tcp/127.0.0.1:{port}", "--listen", "tcp/127.0.0.1:0",
         "--key", str(out / "keys" / "uav-1.key")],
        stdin=subprocess.DEVNULL, stdout=subprocess.DEVNULL, stderr=err.open("w"), text=True)
    try:
        # It says it has no link only once it asks for the settings: past the check.
        wait_for(lambda: hand.poll() is not None or "no link to" in err.read_text(), 120,
                 "the second agent to say it has no link")
        assert hand.poll() is None, err.read_text()
        relay = subprocess.Popen([sys.executable, "-m", "zuav", "router", "--listen",
                                  f"tcp/127.0.0.1:{port}", *run.connect_args()],
                                 stdin=subprocess.DEVNULL, stdout=subprocess.DEVNULL,
                                 stderr=subprocess.DEVNULL)
        try:
            assert hand.wait(timeout=120) == 2, err.read_text()
            assert relay.poll() is None
        finally:
            relay.kill()
            relay.wait(timeout=10)
    finally:
        if hand.poll() is None:
            hand.kill()
            hand.wait(timeout=10)
    assert err.read_text().strip().splitlines()[-1] == (
        f"zuav: error: UAV 1 of run {run_id} already has an agent: its liveliness token "
        "is up (`zuav agent --uav 1` runs on this host or another, or the run's `zuav up` "
        "runs it); only one may, so this one leaves")
    run.stop()
