"""Zenoh over loopback, as the design relies on it: config, pub/sub, a router,
liveliness, shutdown.

The processes use the zenoh API directly (`zuav.nodes.actor.Node`); these tests do the
same, on sessions built by `make_config`. Every session runs with multicast scouting
off, on loopback (a free port found by binding a socket to port 0), and is closed by a
``with`` block, as is every subscriber. Handlers only put into a `queue.Queue`; waits
are bounded gets on queues, never a sleep that hopes.
"""

from __future__ import annotations

import json
import queue
import socket
import threading
import time
from collections.abc import Iterator
from pathlib import Path

import pytest
import zenoh
from meshrun import wait_matched

from zuav.mesh import codec, keys
from zuav.mesh.messages import Action, Obs
from zuav.mesh.session import check_endpoint, close_session, make_config, parse_endpoint

RUN = "t1"
WAIT = 5.0  # seconds: an upper bound on events that take milliseconds
QUIET = 0.05  # seconds: how long "nothing more arrives" is watched for
PUT = zenoh.SampleKind.PUT
DELETE = zenoh.SampleKind.DELETE
DROP = zenoh.CongestionControl.DROP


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


def get(q: queue.Queue, timeout: float) -> object:
    """The next item of `q` within `timeout` s (>= 0); None if none came."""
    try:
        return q.get(timeout=max(0.0, timeout))
    except queue.Empty:
        return None


def next_sample(q: queue.Queue, kind: zenoh.SampleKind = PUT,
                timeout: float = WAIT) -> zenoh.Sample:
    """The next sample of `kind` in `q` (samples of the other kind are skipped: a
    liveliness PUT may come twice)."""
    deadline = time.monotonic() + timeout
    while True:
        sample = get(q, deadline - time.monotonic())
        assert sample is not None, f"no {kind} within {timeout} s"
        if sample.kind == kind:  # type: ignore[attr-defined]
            return sample  # type: ignore[return-value]


def wait_linked_peers(session: zenoh.Session, zids: set[str],
                      timeout: float = WAIT) -> bool:
    """True once `session` has a transport (a direct link) to each peer in `zids`."""
    events: queue.Queue[zenoh.TransportEvent] = queue.Queue()
    linked: set[str] = set()
    with session.info.declare_transport_events_listener(events.put, history=True):
        deadline = time.monotonic() + timeout
        while not zids <= linked:
            event = get(events, deadline - time.monotonic())
            if event is None:
                return False
            t = event.transport  # type: ignore[attr-defined]
            if t.whatami == zenoh.WhatAmI.PEER:
                if event.kind == PUT:  # type: ignore[attr-defined]
                    linked.add(str(t.zid))
                else:
                    linked.discard(str(t.zid))
    return True


def alive_now(session: zenoh.Session, pattern: str) -> list[str]:
    """The keys of the liveliness tokens alive now that match `pattern`, sorted."""
    replies = session.liveliness().get(pattern, timeout=1.0)
    return sorted(str(r.ok.key_expr) for r in replies if r.ok is not None)


@pytest.fixture
def pair() -> Iterator[tuple[zenoh.Session, zenoh.Session]]:
    """Two peers on loopback: `a` listens on a free port, `b` connects to it."""
    ep = local()
    with zenoh.open(peer(listen=[ep])) as a, zenoh.open(peer(connect=[ep])) as b:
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


def test_the_printed_commands_placeholder_is_named_as_one() -> None:
    # deploy/README.md's and `zuav up`'s command for another host, pasted as it is.
    from zuav.nodes.launcher import HOST_PLACEHOLDER

    with pytest.raises(ValueError, match=f"{HOST_PLACEHOLDER} is a placeholder: put the "
                       "address of the run's host there"):
        check_endpoint(f"tcp/{HOST_PLACEHOLDER}:7447")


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
    assert get("transport/shared_memory/enabled") is False
    # The env takes the links others open and dials only its connect endpoints.
    hub = make_config("peer", connect=["tcp/127.0.0.1:7447"], dial_peers=False)
    assert json.loads(hub.get_json("scouting/gossip/autoconnect")) == {"router": [],
                                                                        "peer": ["router"]}
    assert json.loads(hub.get_json("scouting/gossip/target")) == get("scouting/gossip/target")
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
        self.release.wait(HANG)


HANG = 60.0  # a close that hangs this long, far over any delay a loaded machine adds


def test_close_session_gives_up_after_its_timeout() -> None:
    s = _HangingSession()
    t0 = time.monotonic()
    assert close_session(s, timeout_s=0.1) is False  # type: ignore[arg-type]
    assert time.monotonic() - t0 < HANG / 2
    s.release.set()
    assert close_session(_HangingSession(RuntimeError("close operation timed out")),
                          # type: ignore[arg-type]
                         timeout_s=1.0) is False


def test_close_session_real() -> None:
    s = zenoh.open(peer())
    assert close_session(s, timeout_s=WAIT) is True
    assert s.is_closed()
    assert close_session(s) is True  # already closed


RX_COUNT = """
import glob, sys, time, zenoh
from zuav.mesh.session import make_config
port = int(sys.argv[1])
a = zenoh.open(make_config(listen=[f"tcp/127.0.0.1:{port}"], scouting_delay_ms=0))
b = zenoh.open(make_config(listen=[], connect=[f"tcp/127.0.0.1:{port}"], scouting_delay_ms=0))
def rx():
    return sum(open(f).read().startswith("rx-") for f in glob.glob("/proc/self/task/*/comm"))
end = time.monotonic() + 30  # the link, and with it the receiving runtime's threads
while rx() == 0 and time.monotonic() < end:
    time.sleep(0.05)
time.sleep(0.5)  # its threads all start with the runtime; a margin for a loaded machine
print(rx())
a.close()
b.close()
"""


def rx_threads(environ: dict[str, str]) -> int:
    """How many threads of Zenoh's receiving runtime a process that opens two linked
    sessions with `make_config` runs (Linux: thread names in /proc)."""
    import os
    import subprocess
    import sys

    r = subprocess.run([sys.executable, "-c", RX_COUNT, str(free_port())], env=environ,
                       capture_output=True, text=True, timeout=120, check=True,
                       cwd=os.getcwd())
    return int(r.stdout.split()[-1])


@pytest.mark.skipif(not Path("/proc/self/task").is_dir(), reason="needs Linux's /proc")
def test_a_process_has_enough_receiving_threads_for_cut_peers() -> None:
    # Closing a link to a cut-off peer blocks one receiving thread for up to 10 s (Zenoh's
    # SO_LINGER): make_config gives every process RX_THREADS of them, Zenoh's 2 would
    # stall it once two of its peers are cut; a ZENOH_RUNTIME of the user's is kept.
    import os

    from zuav.mesh.session import RX_THREADS

    env = {k: v for k, v in os.environ.items() if k != "ZENOH_RUNTIME"}
    assert rx_threads(env) >= RX_THREADS
    assert rx_threads({**env, "ZENOH_RUNTIME": "(rx: (worker_threads: 3))"}) == 3


def test_client_without_router_fails_at_once() -> None:
    cfg = make_config("client", connect=[local()])
    t0 = time.monotonic()
    with pytest.raises(zenoh.ZError):
        zenoh.open(cfg)
    assert time.monotonic() - t0 < 10.0  # at once: no retrying for a router (load aside)


# -- pub/sub ----------------------------------------------------------------------------

def test_pub_sub_between_two_peers(pair: tuple[zenoh.Session, zenoh.Session]) -> None:
    a, b = pair
    key = keys.obs(RUN, 2)
    obs = Obs(run=RUN, episode=0, tick=1, uav=2, x=10.0, y=20.0, h=120.0, connected=3,
              energy=168.48, users=100, battery=1e6, last=False, terminal=False, deadline_ms=500.0)
    got: queue.Queue[zenoh.Sample] = queue.Queue()
    with b.declare_subscriber(key, got.put), \
            a.declare_publisher(key, congestion_control=DROP) as pub:
        assert wait_matched(pub, WAIT)
        payload = codec.encode(obs)
        for _ in range(3):
            pub.put(payload)
        for _ in range(3):
            s = next_sample(got)
            assert str(s.key_expr) == key
            assert codec.decode(s.payload.to_bytes(), Obs, str(s.key_expr), run=RUN) == obs
        assert get(got, QUIET) is None  # each put arrives once


def test_wildcards_deliver_only_matching_keys(
        pair: tuple[zenoh.Session, zenoh.Session]) -> None:
    a, b = pair
    got: queue.Queue[tuple[object, zenoh.Sample]] = queue.Queue()
    with a.declare_subscriber(keys.action_all(RUN), lambda s: got.put(("actions", s))), \
            a.declare_subscriber(keys.beacon_cell(RUN, 1, 1), lambda s: got.put(((1, 1), s))), \
            b.declare_publisher(keys.action(RUN, 4), congestion_control=DROP) as act, \
            b.declare_publisher(keys.beacon(RUN, 1, 1, 4), congestion_control=DROP) as bea, \
            b.declare_publisher(keys.beacon(RUN, 2, 1, 4), congestion_control=DROP) as far:
        assert wait_matched(act, WAIT) and wait_matched(bea, WAIT)
        assert not far.matching_status.matching  # nobody listens to cell (2, 1)
        far.put(b"never delivered")  # first: it would arrive before the others
        act.put(codec.encode(Action(run=RUN, episode=0, tick=0, uav=4, dx=20.0, dy=0.0, action=0)))
        bea.put(b"beacon")
        samples = {}
        for _ in range(2):
            item = get(got, WAIT)
            assert item is not None
            tag, s = item  # type: ignore[misc]
            samples[tag] = s
        assert set(samples) == {"actions", (1, 1)}
        action = samples["actions"]
        assert str(action.key_expr) == keys.action(RUN, 4)  # the concrete key
        assert codec.decode(action.payload.to_bytes(), Action, str(action.key_expr),
                            max_step=20.0).uav == 4
        assert str(samples[(1, 1)].key_expr) == keys.beacon(RUN, 1, 1, 4)
        assert samples[(1, 1)].payload.to_bytes() == b"beacon"
        assert get(got, QUIET) is None


# -- a router ---------------------------------------------------------------------------

def test_clients_through_a_python_router() -> None:
    ep = local()
    with zenoh.open(make_config("router", listen=[ep], scouting_delay_ms=0)) as router, \
            zenoh.open(make_config("client", connect=[ep])) as c1, \
            zenoh.open(make_config("client", connect=[ep])) as c2:
        assert c1.info.routers_zid() == [router.zid()]
        assert c1.info.peers_zid() == []  # a client links to its router only
        got: queue.Queue[zenoh.Sample] = queue.Queue()
        with c2.declare_subscriber(keys.world(RUN), got.put), \
                c1.declare_publisher(keys.world(RUN), congestion_control=DROP) as pub:
            assert wait_matched(pub, WAIT)
            pub.put(b"via the router")
            assert next_sample(got).payload.to_bytes() == b"via the router"


def test_peers_form_a_mesh_through_a_router_with_gossip() -> None:
    ep = local()
    lo = "tcp/127.0.0.1:0"
    with zenoh.open(make_config("router", listen=[ep], scouting_delay_ms=0)) as router, \
            zenoh.open(make_config(listen=[lo], connect=[ep], scouting_delay_ms=0)) as p1, \
            zenoh.open(make_config(listen=[lo], connect=[ep], scouting_delay_ms=0)) as p2, \
            zenoh.open(make_config(listen=[lo], connect=[ep], scouting_delay_ms=0)) as p3:
        peers = (p1, p2, p3)
        for p in peers:  # each peer is linked to the router and, directly, to the others
            others = {str(q.zid()) for q in peers if q is not p}
            assert wait_linked_peers(p, others), "no full mesh"
            assert others <= {str(z) for z in p.info.peers_zid()}
            assert p.info.routers_zid() == [router.zid()]
        got: queue.Queue[zenoh.Sample] = queue.Queue()
        with p3.declare_subscriber(keys.control(RUN), got.put), \
                p1.declare_publisher(keys.control(RUN), congestion_control=DROP) as pub:
            assert wait_matched(pub, WAIT)
            pub.put(b"start")
            assert next_sample(got).payload.to_bytes() == b"start"


# -- liveliness -------------------------------------------------------------------------

def test_liveliness_token_appears_and_disappears(
        pair: tuple[zenoh.Session, zenoh.Session]) -> None:
    a, b = pair
    key = keys.alive(RUN, "agent", 3)
    seen: queue.Queue[zenoh.Sample] = queue.Queue()
    with a.liveliness().declare_subscriber(keys.alive_all(RUN), seen.put):
        with b.liveliness().declare_token(key):
            s = next_sample(seen, PUT)
            assert str(s.key_expr) == key
            assert keys.parse_alive(str(s.key_expr)) == ("agent", 3)
        assert str(next_sample(seen, DELETE).key_expr) == key  # undeclared: gone


def test_liveliness_history_and_session_death(
        pair: tuple[zenoh.Session, zenoh.Session]) -> None:
    a, b = pair
    ep = local()
    env, sup, own = (keys.alive(RUN, "env"), keys.alive(RUN, "supervisor"),
                     keys.alive(RUN, "router"))
    with b.liveliness().declare_token(env), \
            zenoh.open(peer(listen=[ep])) as c, zenoh.open(peer(connect=[ep])) as d:
        live: queue.Queue[zenoh.Sample] = queue.Queue()
        with c.liveliness().declare_subscriber(keys.alive_all(RUN), live.put), \
                c.liveliness().declare_token(own), d.liveliness().declare_token(sup):
            assert str(next_sample(live, PUT).key_expr) in (sup, own)
            assert str(next_sample(live, PUT).key_expr) in (sup, own)  # both reached c
            history: queue.Queue[zenoh.Sample] = queue.Queue()
            with c.liveliness().declare_subscriber(keys.alive_all(RUN), history.put,
                                                   history=True):
                # Both were alive before this watch began: history reports them.
                first = str(next_sample(history, PUT).key_expr)
                second = str(next_sample(history, PUT).key_expr)
                assert {first, second} == {sup, own}
                # `a` and `b` never see c/d's tokens: separate meshes stay separate.
                assert alive_now(a, keys.alive_all(RUN)) == [env]
                assert close_session(d, WAIT)  # the process goes away: its token too
                assert str(next_sample(history, DELETE).key_expr) == sup
                assert str(next_sample(live, DELETE).key_expr) == sup
            after: queue.Queue[zenoh.Sample] = queue.Queue()
            with c.liveliness().declare_subscriber(keys.alive_all(RUN), after.put,
                                                   history=True):
                # The dead session's token is not in the history of a later watch.
                assert str(next_sample(after, PUT).key_expr) == own
                assert get(after, QUIET) is None


def test_a_client_gets_few_receiving_threads_and_a_users_choice_is_kept() -> None:
    # A client has one link: Zenoh's 2 receiving threads do. A value of ours inherited
    # from the process that started this one (a supervisor, a peer) is replaced; the
    # user's own ZENOH_RUNTIME never is.
    from zuav.mesh.session import CLIENT_RX_THREADS, RX_THREADS, runtime_env

    env: dict[str, str] = {}
    assert runtime_env("peer", env) == f"(rx: (worker_threads: {RX_THREADS}))"
    assert runtime_env("client", env) == f"(rx: (worker_threads: {CLIENT_RX_THREADS}))"
    assert runtime_env("router", env) == f"(rx: (worker_threads: {RX_THREADS}))"
    mine = {"ZENOH_RUNTIME": "(rx: (worker_threads: 7))"}
    assert runtime_env("client", mine) == "(rx: (worker_threads: 7))"
