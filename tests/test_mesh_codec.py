"""msgpack codec of the mesh messages: round trips, rejection of bad input, drop counts."""

from __future__ import annotations

import dataclasses
import logging
import math
import random
from typing import Any

import msgpack
import numpy as np
import pytest

from zuav.mesh import codec, keys
from zuav.mesh.codec import BadMessage, DropCounter, decode, encode
from zuav.mesh.messages import (
    KINDS,
    SCHEMA_VERSION,
    Action,
    AgentStats,
    Beacon,
    Control,
    Episode,
    Obs,
    Share,
    Starting,
    WorldState,
)

RUN = "r1"


def _world(n: int = 4, m: int | None = 6, seed: int = 0) -> WorldState:
    rng = np.random.default_rng(seed)
    xy = rng.uniform(0, 3000, (n, 2))
    energy = rng.uniform(100, 200, n)
    bits = rng.uniform(0, 1e9, n)
    if n:
        xy[0, 0] = 0.1 + 0.2  # not representable in decimal: a bit-exactness probe
        energy[-1] = 5e-324  # the smallest subnormal
        bits[0] = -0.0  # the sign bit of zero must survive
    return WorldState(
        run=RUN, episode=2, tick=7, uav_xy=xy, connected=rng.integers(0, 50, n),
        energy=energy, bits=bits, battery=rng.uniform(0, 1.2787e6, n), users=1000,
        connected_total=123, missed=[1, 3] if n > 3 else [],
        user_ids=None if m is None else np.arange(m, dtype=np.int64) * 7,
        user_xy=None if m is None else rng.uniform(0, 3000, (m, 2)).astype(np.float32),
        moves=rng.uniform(-20, 20, (n, 2)), actions=rng.integers(-1, 5, n),
        goals=[0, 2] if n > 2 else [])


def _share(uav: int = 3) -> Share:
    return Share(run=RUN, episode=0, tick=5, uav=uav, obs=np.array([0.1, 0.2, 0.3, 1.0, 0.9, 0.5],
                                                                   dtype=np.float32),
                 action=np.array([-1.0, 0.25], dtype=np.float32), target=np.array([1.0, -0.5],
                                                                                  dtype=np.float32))


def samples() -> list[tuple[Any, str | None]]:
    """One message of every kind, with the key it travels on."""
    return [
        (Obs(run=RUN, episode=0, tick=5, uav=3, x=100.5, y=2999.0, h=120.0, connected=17,
             energy=168.48, users=1000, battery=1.2787e6, last=False, terminal=False,
             deadline_ms=250.0), keys.obs(RUN, 3)),
        (Action(run=RUN, episode=0, tick=5, uav=3, dx=-20.0, dy=0.0, action=1), keys.action(RUN,
                                                                                            3)),
        (Action(run=RUN, episode=1, tick=0, uav=0, dx=12.0, dy=-16.0, action=-1), keys.action(RUN,
                                                                                              0)),
        (Beacon(run=RUN, episode=0, tick=5, uav=3, x=1500.0, y=200.0, connected=17, energy=160.25,
                neighbourhood=50), keys.beacon(RUN, 1, 0, 3)),
        (_share(), keys.share(RUN, 3)),
        (Obs(run=RUN, episode=1, tick=0, uav=2, x=0.0, y=0.0, h=120.0, connected=0, energy=0.0,
             users=0, battery=0.0, last=True, terminal=True, deadline_ms=1.0, expect=[0, 5],
             covered=31, fairness=0.75, live=[0, 1, 4]), keys.obs(RUN, 2)),
        (_world(), keys.world(RUN)),
        (_world(m=None), keys.world(RUN)),
        (_world(n=0, m=0), keys.world(RUN)),
        (Episode(run=RUN, episode=4, metrics={"cdr": 0.51, "ee": 1.5e6, "approach": "dacemad",
                                              "users": 1000,
                          "note": None, "learn": True}), keys.episode(RUN)),
        (AgentStats(run=RUN, uav=3, episode=4, stats={"loss": 0.02, "epsilon": 0.5,
                                                      "bytes_sent": 12345}),
         keys.agent_stats(RUN, 3)),
        (Control(run=RUN, command="done", episode=3), keys.control(RUN)),
        (Control(run=RUN, command="stop", episode=12, reason="battery empty"), keys.control(RUN)),
        (Starting(run=RUN, uavs=[1, 3], waited_s=95.0), keys.message_key("starting", RUN)),
    ]


def _tamper(payload: bytes, drop: tuple[str, ...] = (), **changes: Any) -> bytes:
    d = msgpack.unpackb(payload, raw=False)
    for k in drop:
        del d[k]
    d.update(changes)
    return msgpack.packb(d, use_bin_type=True)


def _names(msg: Any) -> list[str]:
    return [f.name for f in dataclasses.fields(msg)]


def _reason(payload: bytes, cls: type, key: str | None = None, **kw: Any) -> str:
    with pytest.raises(BadMessage) as info:
        decode(payload, cls, key, **kw)
    return info.value.reason


# -- round trips ------------------------------------------------------------------------

@pytest.mark.parametrize("msg,key", samples(), ids=lambda x: getattr(x, "KIND", None))
def test_round_trip(msg: Any, key: str) -> None:
    payload = encode(msg, check=True)
    out = decode(payload, type(msg), key, run=RUN, max_step=20.0, cell_size=1000.0)
    assert type(out) is type(msg)
    assert out == msg
    assert encode(out) == payload  # decode . encode is the identity on the wire


def test_every_kind_is_covered() -> None:
    own = {c for c in KINDS.values() if c.__module__ == "zuav.mesh.messages"}
    assert {type(m) for m, _ in samples()} == own


def test_world_arrays_are_bit_identical() -> None:
    w = _world(n=10, m=50, seed=3)
    out = decode(encode(w), WorldState)
    for name in ("uav_xy", "connected", "energy", "bits", "battery", "user_ids", "user_xy"):
        a, b = getattr(w, name), getattr(out, name)
        assert b.dtype == a.dtype and b.shape == a.shape, name
        assert b.tobytes() == a.tobytes(), name
    assert out.uav_xy.dtype == np.dtype("<f8") and out.connected.dtype == np.dtype("<i8")
    assert math.copysign(1.0, out.bits[0]) == -1.0
    assert out.energy[-1] == 5e-324
    assert not out.uav_xy.flags.writeable  # a view of the payload


def test_scalars_keep_their_python_types() -> None:
    msg, key = samples()[0]
    out = decode(encode(msg), Obs, key)
    for name in ("episode", "tick", "uav", "connected", "users"):
        assert type(getattr(out, name)) is int
    for name in ("x", "y", "h", "energy", "battery", "deadline_ms"):
        assert type(getattr(out, name)) is float
    assert type(out.last) is bool


def test_encode_converts_numpy_scalars_and_lossless_dtypes() -> None:
    b = Beacon(run=RUN, episode=np.int64(0), tick=np.int64(5), uav=np.int64(3),  # type: ignore[arg-type]
               x=np.float64(1500.0), y=np.float32(200.5),  # type: ignore[arg-type]
               connected=np.int32(17), energy=160.0,  # type: ignore[arg-type]
               neighbourhood=np.uint8(50))  # type: ignore[arg-type]
    out = decode(encode(b), Beacon, keys.beacon(RUN, 1, 0, 3), cell_size=1000.0)
    assert out == Beacon(run=RUN, episode=0, tick=5, uav=3, x=1500.0, y=200.5, connected=17,
                         energy=160.0, neighbourhood=50)
    assert type(out.tick) is int and type(out.y) is float
    w = _world()
    w32 = WorldState(**{**{f: getattr(w, f) for f in _names(w)},
                        "connected": w.connected.astype(np.int32),
                        "missed": [np.int64(1)]})
    out_w = decode(encode(w32), WorldState)
    assert out_w.connected.dtype == np.dtype("<i8")
    assert np.array_equal(out_w.connected, w.connected) and out_w.missed == [1]


def test_ints_are_accepted_for_floats() -> None:
    out = decode(encode(Action(run=RUN, episode=0, tick=0, uav=0, dx=20, dy=0, action=0)),
                 Action)  # type: ignore[arg-type]
    assert type(out.dx) is float and out.dx == 20.0


def test_encode_rejects_what_cannot_be_sent() -> None:
    with pytest.raises(TypeError):
        encode({"k": "obs"})
    w = _world()
    with pytest.raises(TypeError):  # float64 does not fit int64 losslessly
        encode(WorldState(**{**{f: getattr(w, f) for f in _names(w)},
                             "connected": w.connected.astype(np.float64)}))
    with pytest.raises(TypeError):
        encode(WorldState(**{**{f: getattr(w, f) for f in _names(w)},
                             "uav_xy": w.uav_xy.reshape(-1)}))
    with pytest.raises(TypeError):
        encode(Control(run=RUN, command="stop", reason=object()))  # type: ignore[arg-type]
    bad = Obs(run=RUN, episode=0, tick=0, uav=0, x=math.nan, y=0.0, h=120.0, connected=0,
              energy=0.0, users=0, battery=0.0, last=False, terminal=False, deadline_ms=1.0)
    encode(bad)  # no check by default: cheap for the sender
    with pytest.raises(ValueError, match="bad_field:x"):
        encode(bad, check=True)


def test_control_commands_are_the_ones_sent() -> None:
    # Nobody sends "start" (the env starts when every agent's token is up).
    payload = _tamper(encode(Control(run=RUN, command="done")), command="start")
    assert _reason(payload, Control) == "bad_field:command"


# -- malformed payloads -----------------------------------------------------------------

def test_random_bytes_are_rejected() -> None:
    rng = random.Random(7)
    for _ in range(3000):
        payload = bytes(rng.randrange(256) for _ in range(rng.randrange(0, 64)))
        for cls in (Obs, Beacon, WorldState):
            with pytest.raises(BadMessage):
                decode(payload, cls)


def test_random_bit_flips_never_crash() -> None:
    rng = random.Random(11)
    for msg, key in samples():
        payload = bytearray(encode(msg))
        for _ in range(300):
            p = bytearray(payload)
            for _ in range(rng.randrange(1, 4)):
                p[rng.randrange(len(p))] ^= 1 << rng.randrange(8)
            try:
                decode(bytes(p), type(msg), key, run=RUN, max_step=20.0, cell_size=1000.0)
            except BadMessage:
                pass


@pytest.mark.parametrize("payload", [b"", b"\xc1", b"\x92\x01", b"\xde\xff"])
def test_not_msgpack(payload: bytes) -> None:
    assert _reason(payload, Obs) == "not_msgpack"


def test_truncated_and_trailing_bytes() -> None:
    for msg, _ in samples():
        payload = encode(msg)
        for cut in range(len(payload)):
            assert _reason(payload[:cut], type(msg)) == "not_msgpack"
        assert _reason(payload + b"\x00", type(msg)) == "not_msgpack"


def test_not_a_map_too_large_and_buffer_types() -> None:
    assert _reason(msgpack.packb([1, 2]), Obs) == "not_a_map"
    assert _reason(msgpack.packb(5), Obs) == "not_a_map"
    assert _reason(msgpack.packb({1: 2}), Obs) == "not_msgpack"  # non-str map key
    assert _reason(b"\x00" * (codec.MAX_PAYLOAD + 1), Obs) == "too_large"
    msg, key = samples()[0]
    payload = encode(msg)
    assert decode(bytearray(payload), Obs, key) == msg
    assert decode(memoryview(payload), Obs, key) == msg
    with pytest.raises(TypeError):
        decode(payload, dict)  # type: ignore[arg-type]


def test_wrong_version_and_kind() -> None:
    for msg, _ in samples():
        p = encode(msg)
        cls = type(msg)
        assert _reason(_tamper(p, v=SCHEMA_VERSION + 1), cls) == "wrong_version"
        assert _reason(_tamper(p, v=True), cls) == "wrong_version"
        assert _reason(_tamper(p, v="1"), cls) == "wrong_version"
        assert _reason(_tamper(p, drop=("v",)), cls) == "wrong_version"
        assert _reason(_tamper(p, drop=("k",)), cls) == "wrong_kind"
        assert _reason(_tamper(p, k=[1]), cls) == "wrong_kind"
        other = Action if cls is not Action else Obs
        assert _reason(p, other) == "wrong_kind"


def test_missing_and_extra_fields() -> None:
    for msg, _ in samples():
        p = encode(msg)
        for name in _names(msg):
            assert _reason(_tamper(p, drop=(name,)), type(msg)) == f"missing_field:{name}"
        assert _reason(_tamper(p, extra=1), type(msg)) == "extra_field:extra"


OBS_BAD = [
    ("run", "a/b"), ("run", 3), ("run", ""), ("run", None),
    ("episode", -1), ("episode", True), ("episode", 1.0), ("episode", "1"),
    ("tick", False), ("tick", -5), ("uav", -1), ("uav", None),
    ("x", math.nan), ("x", math.inf), ("y", -math.inf), ("x", -1.0), ("h", "120"),
    ("x", True), ("x", None), ("x", [1.0]),
    ("connected", -1), ("connected", 2.5), ("energy", -0.5), ("energy", math.nan),
    ("users", True), ("battery", -1.0), ("last", 1), ("last", None), ("terminal", "no"),
    ("deadline_ms", 0.0), ("deadline_ms", -5.0), ("deadline_ms", math.inf),
]


@pytest.mark.parametrize("name,value", OBS_BAD)
def test_obs_bad_fields(name: str, value: Any) -> None:
    msg, key = samples()[0]
    assert _reason(_tamper(encode(msg), **{name: value}), Obs, key) == f"bad_field:{name}"


@pytest.mark.parametrize("name,value", [
    ("dx", math.nan), ("dy", math.inf), ("dx", "1"), ("action", 5), ("action", -2),
    ("action", True), ("action", 1.0), ("tick", -1),
])
def test_action_bad_fields(name: str, value: Any) -> None:
    msg = Action(run=RUN, episode=0, tick=5, uav=3, dx=0.0, dy=0.0, action=4)
    assert _reason(_tamper(encode(msg), **{name: value}), Action) == f"bad_field:{name}"


def test_action_range() -> None:
    def act(dx: float, dy: float) -> bytes:
        return encode(Action(run=RUN, episode=0, tick=0, uav=0, dx=dx, dy=dy, action=-1))

    for dx, dy in [(20.0, 0.0), (0.0, -20.0), (12.0, 16.0), (20.0 + 5e-10, 0.0), (0.0, 0.0)]:
        decode(act(dx, dy), Action, max_step=20.0)
    for dx, dy in [(20.001, 0.0), (14.15, 14.15), (-20.0, 1.0), (1e300, 1e300)]:
        assert _reason(act(dx, dy), Action, max_step=20.0) == "action_out_of_range"
    decode(act(100.0, 0.0), Action)  # no max_step: no range check
    assert _reason(act(0.1, 0.0), Action, max_step=0.0) == "action_out_of_range"


def _array(values: list[float]) -> dict:
    a = np.array(values, dtype="<f4")
    return {"dtype": "<f4", "shape": [len(values)], "data": a.tobytes()}


@pytest.mark.parametrize("name,value", [
    ("action", _array([0.0, 1.5])), ("target", _array([-1.01, 0.0])),
    ("action", _array([0.0, 0.0, 0.0])), ("target", _array([math.nan, 0.0])),
    ("obs", _array([math.inf])), ("obs", [0.1, 0.2])])
def test_share_bad_fields(name: str, value: Any) -> None:
    """A share's actions are two numbers in [-1, 1]; every array finite."""
    p = _tamper(encode(_share()), **{name: value})
    assert _reason(p, Share, keys.share(RUN, 3)) == f"bad_field:{name}"


def test_obs_fairness_at_most_one() -> None:
    msg, key = samples()[0]
    assert _reason(_tamper(encode(msg), fairness=1.0001), Obs, key) == "bad_field:fairness"
    assert _reason(_tamper(encode(msg), live=[1, -2]), Obs, key) == "bad_field:live"


@pytest.mark.parametrize("name,value", [("x", -1.0), ("neighbourhood", -1), ("energy", math.inf),
                                        ("connected", True)])
def test_beacon_bad_fields(name: str, value: Any) -> None:
    msg, key = samples()[3]
    assert _reason(_tamper(encode(msg), **{name: value}), Beacon, key) == f"bad_field:{name}"


def test_uav_id_must_match_the_key() -> None:
    cases = [
        (Obs(run=RUN, episode=0, tick=0, uav=3, x=1.0, y=1.0, h=120.0, connected=0, energy=0.0,
             users=0, battery=0.0, last=False, terminal=False, deadline_ms=1.0),
         keys.obs(RUN, 4)),
        (Action(run=RUN, episode=0, tick=0, uav=3, dx=0.0, dy=0.0, action=4), keys.action(RUN, 2)),
        (AgentStats(run=RUN, uav=3, episode=0, stats={}), keys.agent_stats(RUN, 30)),
        (Beacon(run=RUN, episode=0, tick=0, uav=3, x=10.0, y=10.0, connected=0, energy=0.0,
                neighbourhood=0), keys.beacon(RUN, 0, 0, 4)),
        (_share(3), keys.share(RUN, 4)),
    ]
    for msg, key in cases:
        assert _reason(encode(msg), type(msg), key) == "id_mismatch"


def test_key_must_be_of_the_kind_and_run() -> None:
    obs_msg, obs_key = samples()[0]
    p = encode(obs_msg)
    assert _reason(p, Obs, keys.action(RUN, 3)) == "wrong_key"
    assert _reason(p, Obs, keys.beacon(RUN, 0, 0, 3)) == "wrong_key"
    assert _reason(p, Obs, "some/other/key") == "wrong_key"
    assert _reason(p, Obs, keys.message_all("obs", RUN)) == "wrong_key"  # a pattern, not a key
    assert _reason(p, Obs, keys.obs("r2", 3)) == "wrong_run"
    assert _reason(encode(Control(run=RUN, command="done")), Control,
                   keys.world(RUN)) == "wrong_key"
    assert _reason(encode(_world()), WorldState, keys.world("r2")) == "wrong_run"
    decode(p, Obs, obs_key)


def test_wrong_run() -> None:
    for msg, key in samples():
        assert _reason(encode(msg), type(msg), run="r2") == "wrong_run"
        decode(encode(msg), type(msg), key, run=RUN)


def test_beacon_cell_must_match_its_position() -> None:
    b = Beacon(run=RUN, episode=0, tick=0, uav=3, x=1500.0, y=200.0, connected=1, energy=1.0,
               neighbourhood=1)
    p = encode(b)
    assert decode(p, Beacon, keys.beacon(RUN, 1, 0, 3), cell_size=1000.0) == b
    assert decode(p, Beacon, keys.beacon(RUN, 3, 0, 3), cell_size=500.0) == b
    assert _reason(p, Beacon, keys.beacon(RUN, 0, 0, 3), cell_size=1000.0) == "cell_mismatch"
    assert _reason(p, Beacon, keys.beacon(RUN, -1, 0, 3), cell_size=1000.0) == "cell_mismatch"
    assert decode(p, Beacon, keys.beacon(RUN, 0, 0, 3)) == b  # no cell size: not checked


def _arr(a: np.ndarray, **over: Any) -> dict[str, Any]:
    d = {"dtype": a.dtype.str, "shape": list(a.shape), "data": a.tobytes()}
    d.update(over)
    return d


def test_world_bad_arrays() -> None:
    w = _world(n=4, m=6)
    p = encode(w)
    xy, f8 = w.uav_xy, w.energy
    bad: list[tuple[str, Any]] = [
        ("uav_xy", _arr(xy, shape=[4, 3])),                      # data length vs shape
        ("uav_xy", _arr(xy, shape=[10**12, 2])),                 # oversized shape
        ("uav_xy", _arr(xy, shape=[8])),                         # wrong rank
        ("uav_xy", _arr(xy.reshape(2, 4), shape=[2, 4])),        # not (n, 2)
        ("uav_xy", _arr(xy, shape=[-4, -2])),
        ("uav_xy", _arr(xy, shape={"n": 4})),
        ("uav_xy", _arr(xy, shape=[4.0, 2])),
        ("uav_xy", _arr(xy, dtype=">f8")),
        ("uav_xy", _arr(xy, dtype="<f4")),
        ("uav_xy", _arr(xy, dtype="float64")),
        ("uav_xy", _arr(xy, data="x" * 64)),
        ("uav_xy", {**_arr(xy), "order": "C"}),
        ("uav_xy", {"dtype": "<f8", "shape": [4, 2]}),
        ("uav_xy", xy.tolist()),
        ("uav_xy", None),
        ("uav_xy", _arr(np.full((4, 2), -1.0))),                 # negative position
        ("connected", _arr(w.connected[:3])),                    # n - 1 entries
        ("connected", _arr(w.connected.astype(np.float64))),
        ("connected", _arr(-w.connected - 1)),
        ("energy", _arr(f8.astype(np.float32))),
        ("energy", _arr(np.append(f8, 1.0))),
        ("bits", _arr(np.array([1.0, math.nan, 2.0, 3.0]))),
        ("battery", _arr(np.array([1.0, -1.0, 2.0, 3.0]))),
        ("battery", _arr(np.array([1.0, math.inf, 2.0, 3.0]))),
        ("user_xy", _arr(np.array([[math.nan, 0.0]] * 6))),
        ("user_xy", None),                                       # user_ids without user_xy
        ("user_xy", _arr(np.zeros((5, 2)))),                     # length differs
        ("user_ids", _arr(np.arange(6, dtype=np.int32))),
        ("missed", [4]), ("missed", [1, 1]), ("missed", [-1]), ("missed", [True]),
        ("missed", {"a": 1}), ("missed", None),
        ("moves", None), ("actions", None),                     # go together
        ("moves", _arr(w.moves[:3])), ("actions", _arr(w.actions[:3])),  # n rows each
        ("moves", _arr(np.full((4, 2), math.nan))),
        ("actions", _arr(np.array([0, 1, 5, 2]))), ("actions", _arr(np.array([0, -2, 1, 2]))),
        ("goals", [4]), ("goals", [0, 0]),
        ("users", -1), ("connected_total", 1.5),
    ]
    for name, value in bad:
        try:
            decode(_tamper(p, **{name: value}), WorldState)
        except BadMessage as e:
            assert e.reason == f"bad_field:{name}", (name, value, e)
        else:
            raise AssertionError(f"accepted {name} = {value!r}")


def test_flat_dicts() -> None:
    ep = encode(Episode(run=RUN, episode=0, metrics={"a": 1}))
    for value in [{"a": {"b": 1}}, {"a": [1]}, {"a": math.nan}, {"a": math.inf}, [1], None,
                  {b"a": 1}]:
        assert _reason(_tamper(ep, metrics=value), Episode) == "bad_field:metrics", value
    st = encode(AgentStats(run=RUN, uav=0, episode=0, stats={"a": 1}))
    for value in [{"a": True}, {"a": "x"}, {"a": None}, {"a": math.nan}, {"a": {"b": 1}}]:
        assert _reason(_tamper(st, stats=value), AgentStats) == "bad_field:stats", value
    assert decode(_tamper(st, stats={}), AgentStats).stats == {}


def test_control_bad_fields() -> None:
    p = encode(Control(run=RUN, command="stop", episode=3, reason="why"))
    for name, value in [("command", "pause"), ("command", None), ("episode", -2),
                        ("episode", True), ("reason", None), ("reason", 3)]:
        assert _reason(_tamper(p, **{name: value}), Control) == f"bad_field:{name}"


# -- drop accounting --------------------------------------------------------------------

def test_drop_counter_counts() -> None:
    dc = DropCounter("agent-3")
    assert dc.total == 0 and dc.as_dict() == {}
    dc.drop("obs", "id_mismatch", "k1")
    dc.drop(Obs, "id_mismatch", "k1")
    dc.drop("beacon", BadMessage("bad_field:x", "nan"), "k2")
    assert dc.total == 3
    assert dc.count("obs", "id_mismatch") == 2
    assert dc.as_dict() == {"beacon:bad_field:x": 1, "obs:id_mismatch": 2}


def test_drop_counter_rate_limits_logging(caplog: pytest.LogCaptureFixture) -> None:
    dc = DropCounter("env", first=5, every=1000)
    with caplog.at_level(logging.WARNING, logger="zuav.mesh"):
        for _ in range(2500):
            dc.drop("action", "action_out_of_range", "zuav/r1/uav/0/action")
        dc.drop("action", "wrong_run", "zuav/r2/uav/0/action")
    records = [r for r in caplog.records if r.name == "zuav.mesh"]
    assert all(r.levelno == logging.WARNING for r in records)
    out_of_range = [r for r in records if "action_out_of_range" in r.getMessage()]
    # the first 5, then the 1000th and the 2000th
    assert len(out_of_range) == 7
    assert "(1000 so far)" in out_of_range[5].getMessage()
    assert sum("wrong_run" in r.getMessage() for r in records) == 1
    assert dc.total == 2501
    assert dc.as_dict() == {"action:action_out_of_range": 2500, "action:wrong_run": 1}


def test_drop_counter_with_decode_errors() -> None:
    dc = DropCounter()
    msg, key = samples()[0]
    for payload in (b"\xc1", _tamper(encode(msg), v=9), encode(msg)):
        try:
            decode(payload, Obs, keys.obs(RUN, 4))
        except BadMessage as e:
            dc.drop(Obs, e, key)
    assert dc.as_dict() == {"obs:id_mismatch": 1, "obs:not_msgpack": 1,
                            "obs:wrong_version": 1}


def test_bad_message_is_a_value_error_that_pickles() -> None:
    import pickle

    e = BadMessage("bad_field:x", "nan")
    assert isinstance(e, ValueError) and str(e) == "bad_field:x: nan"
    assert str(BadMessage("not_msgpack")) == "not_msgpack"
    back = pickle.loads(pickle.dumps(e))
    assert (back.reason, back.detail) == ("bad_field:x", "nan")


def test_zuav_messages_are_made_by_field_name_only() -> None:
    # A field inserted mid-class must break a call that relied on the order, not shift
    # every later value silently into the next field.
    from zuav.mesh.messages import KINDS

    ours = [c for c in KINDS.values() if c.__module__ == "zuav.mesh.messages"]
    assert len(ours) >= 9
    for cls in ours:
        with pytest.raises(TypeError, match="positional"):
            cls(RUN)
