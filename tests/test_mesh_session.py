"""Zenoh sessions over loopback: config, pub/sub, a router, liveliness, shutdown.

Every session runs with multicast scouting off, on a free port found by binding a
socket to port 0, and is closed by a ``with`` block. Waits are on events with a
timeout, never a sleep that hopes.
"""

from __future__ import annotations

import json
import socket
import threading
import time
from collections.abc import Iterator

import pytest
import zenoh

from zuav.mesh import codec, keys
from zuav.mesh.messages import Action, Obs
from zuav.mesh.session import (
    DELETE,
    PUT,
    Delivery,
    Inbox,
    MeshClosed,
    Subscription,
    alive_keys,
    check_endpoint,
    close_session,
    declare_publisher,
    declare_token,
    make_config,
    open_session,
    parse_endpoint,
)

RUN = "t1"
WAIT = 5.0  # seconds: an upper bound on events that take milliseconds


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def local() -> str:
    return f"tcp/127.0.0.1:{free_port()}"


def peer(listen: list[str] | None = None, connect: list[str] | None = None,
         **kw: object) -> zenoh.Config:
    return make_config("peer", listen=listen if listen is not None else [],
                       connect=connect or [], scouting_delay_ms=0, **kw)  # type: ignore[arg-type]


def wait_until(predicate: object, timeout: float = WAIT) -> bool:
    """Poll a condition until it holds or `timeout` passes."""
    deadline = time.monotonic() + timeout
    while not predicate():  # type: ignore[operator]
        if time.monotonic() > deadline:
            return False
        time.sleep(0.002)
    return True


def recv_kind(sub: Subscription, kind: str, timeout: float = WAIT) -> Delivery:
    """The next delivery of `kind` (duplicates of the other kind are skipped)."""
    deadline = time.monotonic() + timeout
    while True:
        d = sub.recv(max(0.0, deadline - time.monotonic()))
        assert d is not None, f"no {kind} within {timeout} s"
        if d.kind == kind:
            return d


@pytest.fixture
def pair() -> Iterator[tuple[zenoh.Session, zenoh.Session]]:
    """Two peers on loopback: `a` listens on a free port, `b` connects to it."""
    ep = local()
    with open_session(peer(listen=[ep])) as a, open_session(peer(connect=[ep])) as b:
        yield a, b


# -- endpoints and config ---------------------------------------------------------------

@pytest.mark.parametrize("text,canonical", [
    ("tcp/127.0.0.1:7447", "tcp/127.0.0.1:7447"),
    ("udp/10.0.0.2:1", "udp/10.0.0.2:1"),
    ("tcp/[::1]:7447", "tcp/[::1]:7447"),
    ("tcp/[0:0::1]:7447", "tcp/[::1]:7447"),
    ("tcp/localhost:7447", "tcp/localhost:7447"),
    ("tcp/uav-3.fleet.example:65535", "tcp/uav-3.fleet.example:65535"),
    ("tcp/192.168.0.1:7447#iface=eth0", "tcp/192.168.0.1:7447#iface=eth0"),
    ("unixsock-stream//tmp/zuav.sock", "unixsock-stream//tmp/zuav.sock"),
])
def test_valid_endpoints(text: str, canonical: str) -> None:
    assert check_endpoint(text) == canonical
    assert str(parse_endpoint(canonical)) == canonical


@pytest.mark.parametrize("text", [
    "", "127.0.0.1:7447", "tcp:127.0.0.1:7447", "tcp/127.0.0.1", "tcp/127.0.0.1:",
    "tcp/127.0.0.1:65536", "tcp/127.0.0.1:-1", "tcp/127.0.0.1:07447", "tcp/127.0.0.1:abc",
    "tcp/127.0.0.1:0", "tcp/300.0.0.1:7447", "tcp/1.2.3:7447", "tcp/::1:7447",
    "tcp/[::g]:7447", "tcp/:7447", "tcp/bad_host:7447", "tcp/-a:7447", "foo/1.2.3.4:1",
    "tcp/1.2.3.4:1 ", "tcp/1.2.3.4:1#", "unixsock-stream/", None, 7447,
])
def test_invalid_endpoints(text: object) -> None:
    with pytest.raises(ValueError, match="invalid endpoint"):
        check_endpoint(text)  # type: ignore[arg-type]


def test_port_zero_only_for_listening() -> None:
    assert parse_endpoint("tcp/127.0.0.1:0", listen=True).port == 0
    with pytest.raises(ValueError, match="port 0"):
        parse_endpoint("tcp/127.0.0.1:0")


def test_make_config_sets_the_keys() -> None:
    cfg = make_config("peer", listen=["tcp/127.0.0.1:0"], connect=["tcp/127.0.0.1:7447"],
                      lease_ms=1500, timeout_ms=-1, scouting_delay_ms=0)

    def get(key: str) -> object:
        return json.loads(cfg.get_json(key))

    assert get("mode") == "peer"
    assert get("listen/endpoints") == ["tcp/127.0.0.1:0"]
    assert get("connect/endpoints") == ["tcp/127.0.0.1:7447"]
    assert get("scouting/multicast/enabled") is False
    assert get("transport/link/tx/lease") == 1500
    assert get("connect/timeout_ms") == -1
    assert get("scouting/delay") == 0
    assert get("scouting/gossip/enabled") is True
    assert get("scouting/gossip/target") == {"router": ["router", "peer"],
                                             "peer": ["router", "peer"]}
    assert get("scouting/gossip/autoconnect") == {"router": [], "peer": ["router", "peer"]}
    off = make_config("router", listen=["tcp/127.0.0.1:0"], gossip=False)
    assert json.loads(off.get_json("scouting/gossip/enabled")) is False
    assert json.loads(off.get_json("mode")) == "router"
    extra = make_config(extra={"transport/link/tx/keep_alive": 8})
    assert json.loads(extra.get_json("transport/link/tx/keep_alive")) == 8


@pytest.mark.parametrize("kwargs", [
    {"mode": "server"},
    {"lease_ms": 0}, {"lease_ms": 1000.0}, {"lease_ms": True},
    {"timeout_ms": -2}, {"timeout_ms": 1.5}, {"scouting_delay_ms": -1},
    {"listen": "tcp/127.0.0.1:0"},
    {"listen": ["tcp/127.0.0.1"]},
    {"connect": ["tcp/127.0.0.1:0"]},
    {"mode": "client", "connect": ["tcp/127.0.0.1:7447"], "listen": ["tcp/127.0.0.1:0"]},
    {"mode": "client"},
    {"extra": {"no/such/key": 1}},
])
def test_make_config_rejects(kwargs: dict) -> None:
    with pytest.raises(ValueError):
        make_config(**kwargs)


# -- inbox (no zenoh) -------------------------------------------------------------------

def _d(i: int) -> Delivery:
    return Delivery(f"k/{i}", bytes([i]), PUT)


def test_inbox_fifo_timeout_and_close() -> None:
    box = Inbox(8)
    assert box.get(0) is None
    t0 = time.monotonic()
    assert box.get(0.05) is None
    assert time.monotonic() - t0 >= 0.045
    for i in range(5):
        assert box.put(_d(i))
    assert len(box) == 5
    assert box.get(1.0) == _d(0)
    assert box.drain(2) == [_d(1), _d(2)]
    box.close()
    assert not box.put(_d(9))
    assert box.drain() == [_d(3), _d(4)]
    for _ in range(2):  # closed stays closed for every reader
        with pytest.raises(MeshClosed):
            box.get(1.0)
    assert box.drain() == []


def test_inbox_ring_drops_oldest() -> None:
    box = Inbox(3, ring=True)
    for i in range(5):
        box.put(_d(i))
    assert box.dropped == 2
    assert box.drain() == [_d(2), _d(3), _d(4)]


def test_inbox_fifo_holds_the_producer_when_full() -> None:
    box = Inbox(2)
    box.put(_d(0))
    box.put(_d(1))
    done = threading.Event()

    def produce() -> None:
        box.put(_d(2))
        done.set()

    threading.Thread(target=produce, daemon=True).start()
    assert not done.wait(0.05)  # held: the inbox is full
    assert box.get(0) == _d(0)
    assert done.wait(WAIT)
    assert box.drain() == [_d(1), _d(2)]


def test_inbox_get_wakes_on_close_from_another_thread() -> None:
    box = Inbox()
    threading.Timer(0.05, box.close).start()
    with pytest.raises(MeshClosed):
        box.get(WAIT)


def test_inbox_rejects_bad_capacity() -> None:
    with pytest.raises(ValueError):
        Inbox(0)


# -- session lifetime -------------------------------------------------------------------

class _HangingSession:
    def __init__(self, error: Exception | None = None) -> None:
        self.release = threading.Event()
        self.error = error

    def is_closed(self) -> bool:
        return False

    def close(self) -> None:
        if self.error is not None:
            raise self.error
        self.release.wait(WAIT)


def test_close_session_gives_up_after_its_timeout() -> None:
    s = _HangingSession()
    t0 = time.monotonic()
    assert close_session(s, timeout_s=0.1) is False  # type: ignore[arg-type]
    assert time.monotonic() - t0 < 1.0
    s.release.set()
    assert close_session(_HangingSession(RuntimeError("close operation timed out")),  # type: ignore[arg-type]
                         timeout_s=1.0) is False


def test_close_session_real() -> None:
    s = zenoh.open(peer())
    assert close_session(s, timeout_s=WAIT) is True
    assert s.is_closed()
    assert close_session(s) is True  # already closed


def test_client_without_router_fails_at_once() -> None:
    cfg = make_config("client", connect=[local()])
    t0 = time.monotonic()
    with pytest.raises(zenoh.ZError):
        zenoh.open(cfg)
    assert time.monotonic() - t0 < 2.0


# -- pub/sub ----------------------------------------------------------------------------

def test_pub_sub_between_two_peers(pair: tuple[zenoh.Session, zenoh.Session]) -> None:
    a, b = pair
    obs = Obs(RUN, 0, 1, 2, 10.0, 20.0, 120.0, 3, 168.48, 100, 1e6, False, False, 500.0)
    with Subscription(b, keys.obs(RUN, 2)) as sub, \
            declare_publisher(a, keys.obs(RUN, 2)) as pub:
        assert pub.wait_matched(WAIT)
        payload = codec.encode(obs)
        for _ in range(3):
            pub.put(payload)
        got = [sub.recv(WAIT) for _ in range(3)]
        for d in got:
            assert d is not None and d.kind == PUT and d.key == keys.obs(RUN, 2)
            assert codec.decode(d.payload, Obs, d.key, run=RUN) == obs
        assert sub.try_recv() is None
        assert sub.recv(0.02) is None
        assert pub.sent == 3 and pub.sent_bytes == 3 * len(payload)
        assert sub.received == 3 and sub.received_bytes == 3 * len(payload)
    assert sub.closed and pub.closed
    with pytest.raises(MeshClosed):
        sub.recv(WAIT)
    with pytest.raises(MeshClosed):
        pub.put(b"x")


def test_shared_inbox_and_wildcards(pair: tuple[zenoh.Session, zenoh.Session]) -> None:
    a, b = pair
    inbox = Inbox()
    with Subscription(a, keys.action_all(RUN), inbox=inbox, tag="actions"), \
            Subscription(a, keys.beacon_cell(RUN, 1, 1), inbox=inbox, tag=(1, 1)), \
            declare_publisher(b, keys.action(RUN, 4)) as act, \
            declare_publisher(b, keys.beacon(RUN, 1, 1, 4)) as bea, \
            declare_publisher(b, keys.beacon(RUN, 2, 1, 4)) as far:
        assert act.wait_matched(WAIT) and bea.wait_matched(WAIT)
        assert not far.matched  # nobody listens to cell (2, 1): never sent
        far.put(b"never delivered")
        act.put(codec.encode(Action(RUN, 0, 0, 4, 20.0, 0.0, 0)))
        bea.put(b"beacon")
        got = {}
        for _ in range(2):
            d = inbox.get(WAIT)
            assert d is not None
            got[d.tag] = d
        assert set(got) == {"actions", (1, 1)}
        assert codec.decode(got["actions"].payload, Action, got["actions"].key,
                            max_step=20.0).uav == 4
        assert got[(1, 1)].payload == b"beacon"
        assert inbox.get(0.05) is None
    assert not inbox.closed  # a shared inbox belongs to its owner


def test_ring_subscription_keeps_the_newest(pair: tuple[zenoh.Session, zenoh.Session]) -> None:
    a, b = pair
    with Subscription(b, "t1/ring", capacity=4, ring=True) as sub, \
            declare_publisher(a, "t1/ring") as pub:
        assert pub.wait_matched(WAIT)
        for i in range(200):
            pub.put(bytes([i]))
        batches: list[list[Delivery]] = []

        def newest_seen() -> bool:
            batch = sub.drain()
            if batch:
                batches.append(batch)
            return bool(batches) and batches[-1][-1].payload == bytes([199])

        assert wait_until(newest_seen)  # the newest sample always gets through
        assert max(len(b) for b in batches) <= 4  # and no more than the ring holds


def test_session_close_ends_the_subscription() -> None:
    ep = local()
    with open_session(peer(listen=[ep])) as a:
        sub = Subscription(a, "t1/x")
        pub = declare_publisher(a, "t1/x")
        blocked = threading.Event()
        outcome: list[str] = []

        def reader() -> None:
            blocked.set()
            try:
                sub.recv(WAIT)
                outcome.append("returned")
            except MeshClosed:
                outcome.append("closed")

        t = threading.Thread(target=reader, daemon=True)
        t.start()
        assert blocked.wait(WAIT)
        assert close_session(a, WAIT)
        t.join(WAIT)
        assert outcome == ["closed"]
        assert sub.closed
        sub.close()  # idempotent after the session closed
        with pytest.raises(MeshClosed):
            pub.put(b"x")
        pub.close()


def test_close_frees_a_pump_held_by_a_full_inbox(
        pair: tuple[zenoh.Session, zenoh.Session]) -> None:
    a, b = pair
    inbox = Inbox(1)
    sub = Subscription(b, "t1/full", inbox=inbox)
    with declare_publisher(a, "t1/full") as pub:
        assert pub.wait_matched(WAIT)
        for i in range(3):
            pub.put(bytes([i]))
        assert wait_until(lambda: sub.received >= 2)  # the pump holds sample 1
        t0 = time.monotonic()
        sub.close()
        assert time.monotonic() - t0 < 0.5
    assert inbox.get(0) == Delivery("t1/full", b"\x00", PUT)


def test_subscription_rejects_bad_arguments(pair: tuple[zenoh.Session, zenoh.Session]) -> None:
    a, _ = pair
    with pytest.raises(ValueError):
        Subscription(a, "t1/x", capacity=0)
    with pytest.raises(ValueError):
        Subscription(a, "t1/x", history=True)


# -- a router ---------------------------------------------------------------------------

def test_clients_through_a_python_router() -> None:
    ep = local()
    with open_session(make_config("router", listen=[ep], scouting_delay_ms=0)) as router, \
            open_session(make_config("client", connect=[ep])) as c1, \
            open_session(make_config("client", connect=[ep])) as c2:
        assert c1.info.routers_zid() == [router.zid()]
        assert c1.info.peers_zid() == []
        with Subscription(c2, keys.world(RUN)) as sub, \
                declare_publisher(c1, keys.world(RUN)) as pub:
            assert pub.wait_matched(WAIT)
            pub.put(b"via the router")
            d = sub.recv(WAIT)
            assert d is not None and d.payload == b"via the router"


def test_peers_form_a_mesh_through_a_router_with_gossip() -> None:
    ep = local()
    lo = "tcp/127.0.0.1:0"
    with open_session(make_config("router", listen=[ep], scouting_delay_ms=0)) as router, \
            open_session(make_config(listen=[lo], connect=[ep], scouting_delay_ms=0)) as p1, \
            open_session(make_config(listen=[lo], connect=[ep], scouting_delay_ms=0)) as p2, \
            open_session(make_config(listen=[lo], connect=[ep], scouting_delay_ms=0)) as p3:
        peers = (p1, p2, p3)
        for p in peers:  # each peer is linked to the router and, directly, to the others
            others = {q.zid() for q in peers if q is not p}
            assert wait_until(lambda p=p, o=others: o <= set(p.info.peers_zid())), \
                "no full mesh"
            assert p.info.routers_zid() == [router.zid()]
        with Subscription(p3, keys.control(RUN)) as sub, \
                declare_publisher(p1, keys.control(RUN)) as pub:
            assert pub.wait_matched(WAIT)
            pub.put(b"start")
            d = sub.recv(WAIT)
            assert d is not None and d.payload == b"start"


# -- liveliness -------------------------------------------------------------------------

def test_liveliness_token_appears_and_disappears(
        pair: tuple[zenoh.Session, zenoh.Session]) -> None:
    a, b = pair
    key = keys.alive(RUN, "agent", 3)
    with Subscription(a, keys.alive_all(RUN), liveliness=True) as watch:
        with declare_token(b, key):
            d = recv_kind(watch, PUT)
            assert d.key == key and keys.parse_alive(d.key) == ("agent", 3)
        d = recv_kind(watch, DELETE)
        assert d.key == key


def test_liveliness_history_and_session_death(
        pair: tuple[zenoh.Session, zenoh.Session]) -> None:
    a, b = pair
    ep = local()
    with declare_token(b, keys.alive(RUN, "env")):
        with open_session(peer(listen=[ep], connect=[])) as c, \
                open_session(peer(connect=[ep])) as d:
            token = declare_token(d, keys.alive(RUN, "supervisor"))
            assert wait_until(lambda: alive_keys(c, keys.alive_all(RUN))
                              == [keys.alive(RUN, "supervisor")])
            with Subscription(c, keys.alive_all(RUN), liveliness=True, history=True) as w:
                d_put = recv_kind(w, PUT)  # already alive when the watch began
                assert d_put.key == keys.alive(RUN, "supervisor")
                assert close_session(d, WAIT)  # the process goes away: its token too
                assert recv_kind(w, DELETE).key == keys.alive(RUN, "supervisor")
            token.undeclare()  # a no-op on a closed session
        # `a` and `b` never saw c/d's tokens: separate meshes stay separate
        assert alive_keys(a, keys.alive_all(RUN)) == [keys.alive(RUN, "env")]
