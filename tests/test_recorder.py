"""The MCAP recorder: what it writes is the messages' fields, as JSON any reader takes."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
from mcap.reader import make_reader

from zuav.mesh import codec
from zuav.mesh.messages import Action, AgentStats, WorldState
from zuav.run.recording import Recorder, read_messages, to_json


def world() -> WorldState:
    return WorldState(run="r1", episode=2, tick=7, uav_xy=np.array([[10.5, 20.25], [3000.0, 0.0]]),
                      connected=np.array([4, 0]),
                      energy=np.array([1234.5678, 0.1]), bits=np.array([1e6, 0.0]),
                      battery=np.array([5e5, 4.99e5]), users=30, connected_total=4, missed=[1],
                      user_ids=np.array([3, 9, 11]),
                      user_xy=np.array([[0.1, 0.2], [1.5, -3.0], [7.0, 8.0]], dtype=np.float32),
                      serving=np.array([0] * 4 + [-1] * 26, dtype=np.int16))


def test_to_json_is_every_field_with_arrays_as_lists() -> None:
    w = codec.decode(codec.encode(world()), WorldState)  # arrays as the wire gives them
    d = json.loads(to_json(w))
    assert list(d) == ["run", "episode", "tick", "uav_xy", "connected", "energy", "bits",
                       "battery", "users", "connected_total", "missed", "user_ids", "user_xy",
                       "moves", "actions", "goals", "serving", "previous"]
    assert d["uav_xy"] == [[10.5, 20.25], [3000.0, 0.0]]
    assert d["energy"] == [1234.5678, 0.1]  # float64: exact
    assert d["connected"] == [4, 0] and d["user_ids"] == [3, 9, 11]
    assert d["serving"] == [0] * 4 + [-1] * 26  # int16 on the wire, numbers here
    # float32 positions read back as the same float32 values
    assert np.array_equal(np.asarray(d["user_xy"], dtype=np.float32), w.user_xy)
    assert json.loads(to_json(Action(run="r1", episode=0, tick=3, uav=1, dx=20.0, dy=-0.0,
                                     action=2))) == {
        "run": "r1", "episode": 0, "tick": 3, "uav": 1, "dx": 20.0, "dy": -0.0, "action": 2,
        "goal": False}


def test_to_json_takes_dicts_non_contiguous_arrays_and_non_finite_floats() -> None:
    d = json.loads(to_json({"a": np.arange(6)[::2], 3: float("nan"), "x": np.float64(2.5)}))
    assert d == {"a": [0, 2, 4], "3": None, "x": 2.5}


def test_recording_round_trip(tmp_path: Path) -> None:
    path = tmp_path / "rec.mcap"
    rec = Recorder(path, "r1", "[run]\n", [WorldState, Action, AgentStats])
    rec.write("world", world(), log_time_ns=1000)
    rec.write("action", Action(run="r1", episode=2, tick=7, uav=0, dx=1.0, dy=2.0, action=3),
              log_time_ns=2000)
    rec.write("stats", AgentStats(run="r1", uav=0, episode=2, stats={"updates": 5,
                                                                     "loss_sum": 0.25}),
              log_time_ns=3000)
    rec.close()
    got = list(read_messages(path, ["/world", "/action", "/stats"]))
    assert [(t, ns) for t, ns, _ in got] == [("/world", 1000), ("/action", 2000),
                                             ("/stats", 3000)]
    assert got[0][2]["missed"] == [1] and got[0][2]["battery"] == [5e5, 4.99e5]
    assert got[1][2]["dy"] == 2.0
    assert got[2][2]["stats"] == {"updates": 5, "loss_sum": 0.25}
    with open(path, "rb") as f:  # a schema per channel, JSON Schema, JSON messages
        summary = make_reader(f).get_summary()
    assert summary is not None
    channels = {c.topic: c for c in summary.channels.values()}
    assert set(channels) == {"/world", "/action", "/stats"}
    assert all(c.message_encoding == "json" for c in channels.values())
    assert {summary.schemas[c.schema_id].encoding for c in channels.values()} == {"jsonschema"}
