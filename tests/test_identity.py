"""Only UAV N can speak for UAV N (issue #18): signed payloads, who may send what,
credential files, the bounded inbox, and a real run with rogues on its mesh.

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
    return encode(Action(RUN, 0, tick, uav, 1.0, 0.0, 1))


def _reason(ident: identity.Identity, key: str, payload: bytes) -> str:
    with pytest.raises(Refused) as e:
        ident.open(key, payload)
    return e.value.reason


# -- signatures and rules ----------------------------------------------------------------

def test_a_payload_opens_only_on_its_key_signed_by_its_sender() -> None:
    env, two = CREDS["env"], CREDS["uav/2"]
    a2, a3 = keys.action(RUN, 2), keys.action(RUN, 3)
    p = two.seal(a2, _action(2))
    assert env.open(a2, p) == _action(2)
    assert len(p) == len(_action(2)) + identity.TRAILER
    assert _reason(env, a3, two.seal(a3, _action(3))) == "wrong_sender"  # acts for UAV 3
    assert _reason(env, a3, p) == "wrong_sender"  # UAV 2's own payload, replayed on 3's key
    assert _reason(env, keys.agent_stats(RUN, 2), p) == "bad_signature"  # signed for a2 only
    assert _reason(env, a2, _action(2)) == "unsigned"
    tampered = bytearray(p)
    tampered[10] ^= 1
    assert _reason(env, a2, bytes(tampered)) == "bad_signature"
    other_run = identity.generate(RUN, 4)["uav/2"]  # same run id, another run's keys
    assert _reason(env, a2, other_run.seal(a2, _action(2))) == "bad_signature"
    ghost = identity.generate(RUN, 9)["uav/7"]  # no UAV 7 in this run
    a7 = keys.action(RUN, 7)
    assert _reason(env, a7, ghost.seal(a7, _action(7))) == "unknown_signer"


def test_obs_and_actions_are_authenticated_by_their_link_and_no_one_else() -> None:
    env, two, three, sup = CREDS["env"], CREDS["uav/2"], CREDS["uav/3"], CREDS["supervisor"]
    a2, o2 = keys.action(RUN, 2), keys.obs(RUN, 2)
    p = two.sealer(a2)(_action(2))
    assert p.endswith(identity.LINK_MAGIC)  # a MAC, not a signature: cheap to check
    assert len(p) == len(_action(2)) + identity.LINK_TRAILER
    assert env.open(a2, p) == _action(2)
    obs = env.sealer(o2)(b"obs of 2")
    assert two.open(o2, obs) == b"obs of 2"
    # Only the two ends of the link hold its key: a third node can check neither way
    # (UAV 3 checks with its own link to the env, which is not 2's).
    assert _reason(three, o2, obs) == "bad_signature"
    assert _reason(sup, a2, p) == "not_linked"  # the supervisor links with the env only
    # The world state: the env's link with the supervisor; no agent can check it, and
    # no agent can make one (only the env may send on that key).
    w = keys.world(RUN)
    world = env.sealer(w)(b"world")
    assert world.endswith(identity.LINK_MAGIC) and sup.open(w, world) == b"world"
    assert _reason(two, w, world) == "bad_signature"
    assert _reason(sup, w, two.sealer(w)(b"world")) == "wrong_sender"
    assert _reason(CREDS["uav/0"], a2, p) == "not_linked"  # UAVs link with the env only
    assert _reason(identity.generate(RUN, 4)["supervisor"], w, world) == "bad_signature"
    # UAV 3 cannot act for UAV 2 with its own link, nor replay 2's action on its key.
    forged = three.sealer(keys.action(RUN, 3))(_action(2))
    assert _reason(env, a2, forged) == "wrong_sender"
    assert _reason(env, keys.action(RUN, 3), p) == "wrong_sender"
    # A MAC made with UAV 3's key but naming UAV 2 as its sender: the env checks it
    # with 2's link key, and it fails.
    n = len(forged)
    renamed = forged[:n - identity.LINK_TRAILER] + (2).to_bytes(4, "big") + \
        forged[n - identity.LINK_TRAILER + 4:]
    assert _reason(env, a2, renamed) == "bad_signature"
    tampered = bytearray(p)
    tampered[10] ^= 1
    assert _reason(env, a2, bytes(tampered)) == "bad_signature"
    assert _reason(env, keys.agent_stats(RUN, 2), p) == "bad_signature"  # made for a2 only
    assert _reason(env, keys.action(RUN, 2).replace(RUN, "other"), p) in (
        "bad_signature", "wrong_key")
    other_run = identity.generate(RUN, 4)  # same run id and UAV, another run's keys
    assert _reason(env, a2, other_run["uav/2"].sealer(a2)(_action(2))) == "bad_signature"
    # Every other key is signed; a signature is still good on a link key (credentials
    # without links), and so is one read back from its credential file.
    assert not two.sealer(keys.agent_stats(RUN, 2))(b"x").endswith(identity.LINK_MAGIC)
    assert env.open(a2, two.seal(a2, _action(2))) == _action(2)
    assert identity.unverified_body(p) == _action(2)


def test_a_beacon_carries_a_mac_for_each_uav_that_waits_for_it_only() -> None:
    one, two, three, env = CREDS["uav/1"], CREDS["uav/2"], CREDS["uav/3"], CREDS["env"]
    b1 = keys.beacon(RUN, 0, 0, 1)
    body = b"beacon of 1"
    p = one.seal_to(b1, body, [2, 3])
    assert p.endswith(identity.TAGS_MAGIC)
    assert len(p) == len(body) + 4 + 2 * 20 + 4
    assert two.open(b1, p) == body and three.open(b1, p) == body
    assert identity.unverified_body(p) == body
    # Not among the receivers: cannot check it, and says so (nodes ignore it).
    assert _reason(CREDS["uav/0"], b1, one.seal_to(b1, body, [2])) == identity.NOT_ADDRESSED
    assert _reason(env, b1, p) == identity.NOT_ADDRESSED
    # UAV 2 holds its pair key with 1, but cannot make 1's beacon for UAV 3 (the 1-3 key
    # is theirs), nor sign as 1 (its MACs name 2, and 2 may not send on 1's key).
    forged = two.seal_to(b1, body, [3])
    assert _reason(three, b1, forged) == "wrong_sender"
    n = len(forged)
    renamed = forged[:n - 28] + (1).to_bytes(4, "big") + forged[n - 24:]
    assert _reason(three, b1, renamed) == "bad_signature"
    tampered = bytearray(p)
    tampered[3] ^= 1
    assert _reason(two, b1, bytes(tampered)) == "bad_signature"
    assert _reason(two, keys.beacon(RUN, 0, 1, 1), p) == "bad_signature"  # made for b1
    assert _reason(two, b1, b"x" * 6 + (500).to_bytes(2, "big") + identity.TAGS_MAGIC) \
        == "unsigned"  # more entries than bytes
    # No pair keys (credentials of before): signed, and understood by everyone.
    legacy = identity.Identity(RUN, "uav/1", one._sk, one.roster)
    signed = legacy.seal_to(b1, body, [2])
    assert signed.endswith(identity.MAGIC) and CREDS["uav/0"].open(b1, signed) == body


def test_link_keys_survive_the_credential_file_and_old_files_still_load(tmp_path: Path) -> None:
    run_dir = tmp_path / "run"
    run_dir.mkdir()
    identity.make_run_credentials(run_dir, RUN, 3)
    env = identity.load(identity.credential_path(run_dir, "env"), run=RUN)
    one = identity.load(identity.credential_path(run_dir, "uav/1"), run=RUN)
    sup = identity.load(identity.credential_path(run_dir, "supervisor"), run=RUN)
    a1 = keys.action(RUN, 1)
    assert env.open(a1, one.sealer(a1)(b"a")) == b"a"
    w = keys.world(RUN)
    assert sup.open(w, env.sealer(w)(b"world")) == b"world"  # the env-supervisor link
    assert not sup.sealer(keys.config(RUN))(b"x").endswith(identity.LINK_MAGIC)
    # A credential file of before links: no link_key; it signs, and is understood.
    old = json.loads(identity.credential_path(run_dir, "uav/1").read_text())
    del old["link_key"]
    (tmp_path / "old.key").write_text(json.dumps(old))
    legacy = identity.load(tmp_path / "old.key", run=RUN)
    p = legacy.sealer(a1)(b"a")
    assert p.endswith(identity.MAGIC) and env.open(a1, p) == b"a"
    assert len(old["pair_keys"]) == 3 and old["pair_keys"][1] is None
    two = identity.load(identity.credential_path(run_dir, "uav/2"), run=RUN)
    b1 = keys.beacon(RUN, 0, 0, 1)
    assert two.open(b1, one.seal_to(b1, b"b", [0, 2])) == b"b"  # pair keys read back
    bad = dict(old, link_key="AAAA")
    (tmp_path / "bad.key").write_text(json.dumps(bad))
    with pytest.raises(InputError, match="link_key"):
        identity.load(tmp_path / "bad.key")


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
    checker = CREDS["uav/0"]
    for who, ident in CREDS.items():
        payload = ident.seal(key, b"x")
        if who in allowed:
            assert checker.open(key, payload) == b"x"
        else:
            assert _reason(checker, key, payload) == "wrong_sender", who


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
        check = identity.QueryCheck(CREDS["supervisor"])
        if who in askers:
            check(key, ident.seal_query(key))
        else:
            with pytest.raises(Refused) as e:
                check(key, ident.seal_query(key))
            assert e.value.reason == "wrong_sender", who


def test_a_query_is_answered_once_fresh_and_only_for_its_key() -> None:
    now = [10**18]
    check = identity.QueryCheck(CREDS["supervisor"], window_s=60.0, cap=4,
                                clock=lambda: now[0])
    key, other = keys.checkpoint(RUN, 2), keys.checkpoint(RUN, 3)
    two = CREDS["uav/2"]

    def reason(k: str, payload: bytes | None) -> str:
        with pytest.raises(Refused) as e:
            check(k, payload)
        return e.value.reason

    def at(t_ns: int) -> bytes:  # a query of UAV 2 made at t_ns
        body = t_ns.to_bytes(8, "big") + os.urandom(16)
        return two.seal(key, body)

    q = at(now[0])
    check(key, q)
    assert reason(key, q) == "replayed"  # seen on the mesh, asked again
    assert reason(key, two.seal_query(keys.config(RUN))) == "bad_signature"  # another key's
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
    assert reason(key, q) == "stale"  # evicted, yet not answerable again
    # Past the window a nonce is forgotten: its query is stale by then.
    now[0] += 120 * 10**9
    check(key, at(now[0]))
    assert reason(key, qs[-1]) == "stale" and len(check.seen) == 1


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
    from zuav.runlog import prepare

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
                    q.key_expr, CREDS["supervisor"].seal(key, good.encode()))):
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
                q.key_expr, CREDS["supervisor"].seal(key, good.encode()))))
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
    with _bare(router) as s, Probe("supervisor", router) as node:
        node.inbox = Inbox(max_bytes=8 * mib, on_drop=node._inbox_dropped)
        node.subscribe(key, handled.append)
        pub = s.declare_publisher(key, congestion_control=zenoh.CongestionControl.BLOCK)
        from meshrun import wait_for, wait_matched

        assert wait_matched(pub, WAIT_S)
        rss = psutil.Process().memory_info().rss
        for _ in range(10):
            pub.put(b"\0" * (6 * mib))  # over the 4 MiB limit: refused on arrival
        for _ in range(120):
            pub.put(b"\0" * mib)  # the node reads nothing meanwhile: its inbox fills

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


def test_a_message_absurd_for_the_run_is_dropped_and_counted(router: str) -> None:
    s = Settings.from_dict({"run": {"episodes": 3, "steps": 10}}).validate()
    with Probe("uav/0", router, settings=s) as node:
        key = keys.obs(RUN, 0)

        class Sample:  # what the node reads of a zenoh sample
            def __init__(self, m: Any) -> None:
                self.key_expr, self.payload = key, zenoh.ZBytes(CREDS["env"].seal(key, encode(m)))

        def obs(episode: int, tick: int) -> Obs:
            return Obs(RUN, episode, tick, 0, 1.0, 1.0, 100.0, 0, 0.0, 0, 1.0, False, False,
                       100.0)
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
    node.identity = CREDS["uav/0"]
    key = keys.obs(RUN, 0)

    class Sample:
        def __init__(self, episode: int) -> None:
            self.key_expr = key
            self.payload = zenoh.ZBytes(CREDS["env"].seal(key, encode(Obs(
                RUN, episode, 0, 0, 1.0, 1.0, 100.0, 0, 0.0, 0, 1.0, False, False, 100.0))))
    try:
        for episode in (0, 3, 1, 999):
            node.on_obs(Sample(episode))
        assert [o.episode for o in node.pending] == [0, 1]
        assert node.drops.as_dict() == {"obs:absurd_episode": 2}
        node.heard = (1, time.monotonic() - 2 * s.mesh.lease_ms / 1000)  # away a while
        node.on_obs(Sample(3))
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
        q1 = rogue.declare_queryable(cfg, lambda q: q.reply(
            q.key_expr, two.seal(cfg, forged.encode())))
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
        forged_line = Episode(run_id, 0, {"cdr": 0.999})
        attacks = [
            (rogue, a3, two.seal(a3, encode(Action(run_id, 0, 1, 3, 20.0, 0.0, 1)))),
            (bare, a3, encode(Action(run_id, 0, 1, 3, 20.0, 0.0, 1))),
            (rogue, ep, two.seal(ep, encode(forged_line))),
            (bare, ep, encode(forged_line)),
            (rogue, ctl, two.seal(ctl, encode(Control(run_id, "stop", reason="forged")))),
            (bare, ctl, encode(Control(run_id, "stop", reason="forged"))),
            (rogue, world, two.seal(world, b"\x80")),
            (rogue, keys.agent_stats(run_id, 3), two.seal(
                keys.agent_stats(run_id, 3), encode(AgentStats(run_id, 3, 0, {"x": 1}))),),
            (rogue, keys.beacon(run_id, 0, 0, 3), two.seal(
                keys.beacon(run_id, 0, 0, 3), encode(Beacon(run_id, 0, 1, 3, 1.0, 1.0, 5, 1.0,
                                                            5)))),
            (rogue, obs0, env.seal(obs0, encode(Obs(  # signed by the env, but absurd
                run_id, 999, 0, 0, 1.0, 1.0, 100.0, 0, 0.0, 0, 1.0, False, False, 100.0)))),
        ]
        for session, key, payload in attacks:
            pub = session.declare_publisher(key)
            if wait_matched(pub, 10.0):
                pub.put(payload)
            pub.undeclare()
        q1.undeclare()
        q2.undeclare()
        # Queries: unsigned, for another UAV's checkpoint, and one replayed.
        ck2, ck3 = keys.checkpoint(run_id, 2), keys.checkpoint(run_id, 3)
        asked = two.seal_query(ck2)
        for session, key, payload in [(bare, cfg, None), (bare, ck3, None),
                                      (rogue, ck3, two.seal_query(ck3)),
                                      (rogue, ck2, two.seal_query(cfg)),
                                      (rogue, ck2, asked), (rogue, ck2, asked)]:
            replies = list(session.get(key, payload=payload, timeout=3.0))
            if payload is not asked:
                assert [r for r in replies if r.ok is not None] == [], key
        hand = subprocess.Popen(
            [sys.executable, "-m", "zuav", "agent", "--run", run_id, "--uav", "3",
             "--key", str(keydir / "uav-3.key"), *run.connect_args()],
            stdin=subprocess.DEVNULL, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
        try:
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
                 "checkpoint_query:wrong_sender", "checkpoint_query:bad_signature",
                 "checkpoint_query:replayed"):
        assert bad.get(what, 0) >= 1, (what, bad)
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
def test_a_replayed_token_of_a_dead_agent_holds_the_world_for_a_few_deadlines_only(
        tmp_path: Path, up_runs) -> None:
    # UAV 3's agent runs by hand (no supervisor restarts it). A process on the mesh saw its
    # liveliness token and declares the same key; then the agent is killed. The token
    # looks alive, so the env would wait the deadline for UAV 3 at every tick; it stops
    # waiting for an agent silent for QUIET_AFTER deadlines in a row, until it acts.
    import signal
    import subprocess
    import sys

    from meshrun import SMALL, wait_for

    from zuav.nodes.env import QUIET_AFTER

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
    assert rc == 0, err[-3000:]
    lines = [json.loads(x) for x in (out / "episodes.jsonl").read_text().splitlines()]
    assert [x["episode"] for x in lines] == [0, 1]
    assert sum(x["missed_actions"] for x in lines) > steps  # UAV 3 hovered from the kill on
    # Held by a few deadlines in all, not one per tick of the ~70 left.
    assert sum(x["deadline_ticks"] for x in lines) <= QUIET_AFTER + 2, lines
