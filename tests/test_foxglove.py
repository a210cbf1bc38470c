"""The fleet in Foxglove: the scene decodes against Foxglove's own schemas, a real
WebSocket client watching `zuav sim --live` receives scene updates while the run goes on,
and a run nobody watches is unaffected."""

from __future__ import annotations

import asyncio
import base64
import json
import os
import queue
import signal
import struct
import subprocess
import sys
import threading
import time
from pathlib import Path

import numpy as np
import pytest
import websockets
from click.testing import CliRunner
from google.protobuf import descriptor_pb2, descriptor_pool, message_factory
from mcap.reader import make_reader

from zuav import sim
from zuav.cli import cli, resolve_settings
from zuav.foxglove.feed import scene_state, watcher
from zuav.foxglove.scene import GREY, PALETTE, SceneState
from zuav.foxglove.sink import FoxgloveSink, parse_address

SMALL = ["--uavs", "3", "--scenario", "clusters", "--seed", "2", "--set", "scenario.users=80",
         "--set", "world.width=800", "--set", "world.height=800", "--set", "agent.hidden=[16]",
         "--set", "agent.batch_size=8", "--set", "agent.buffer_size=64"]


def decoder(name: str, fds: bytes):
    """The protobuf class of schema `name` from its FileDescriptorSet."""
    pool = descriptor_pool.DescriptorPool()
    for f in descriptor_pb2.FileDescriptorSet.FromString(fds).file:
        pool.Add(f)
    return message_factory.GetMessageClass(pool.FindMessageTypeByName(name))


def state() -> SceneState:
    return SceneState(
        episode=1, tick=7, uav_xy=np.array([[100.0, 200.0], [600.0, 500.0]]), altitude=120.0,
        connected=np.array([2, 1]), energy=np.array([150.0, 160.0]),
        bits=np.array([1e6, 2e6]), battery=np.array([1e5, 0.0]),
        users_xy=np.array([[90.0, 210.0], [110.0, 190.0], [610.0, 505.0], [400.0, 400.0]]),
        serving=np.array([0, 0, 1, -1]), comm_range=1000.0, coverage_radius=300.0,
        width=800.0, height=800.0)


def test_recorded_scene_decodes_against_its_schema(tmp_path):
    path = tmp_path / "scene.mcap"
    sink = FoxgloveSink(mcap=path)
    assert sink.publish(state(), time_ns=5_000_000_123)
    sink.close()
    got = {}
    with open(path, "rb") as f:  # the plain mcap reader, no zuav, no foxglove
        for schema, channel, message in make_reader(f).iter_messages():
            if channel.message_encoding == "protobuf":
                assert schema.encoding == "protobuf"
                got[channel.topic] = decoder(schema.name, schema.data).FromString(message.data)
            else:
                assert schema.encoding == "jsonschema"
                got[channel.topic] = json.loads(message.data)
    assert set(got) == {"/scene", "/users", "/tf", "/fleet", "/uavs"}
    scene = got["/scene"]
    assert [e.id for e in scene.entities] == ["uav_0", "uav_1", "area"]
    uav = scene.entities[1]
    assert uav.frame_id == "world" and uav.timestamp.seconds == 5
    p = uav.spheres[0].pose.position
    assert (p.x, p.y, p.z) == (600.0, 500.0, 120.0)
    assert uav.spheres[0].color.r == pytest.approx(0.3)  # an empty battery: grey
    assert uav.cylinders[0].size.x == 600.0  # the coverage disc: its diameter
    assert uav.cylinders[1].size.x == 2000.0  # the communication range
    cloud = got["/users"]
    assert cloud.point_stride == 16 and [f.name for f in cloud.fields] == [
        "x", "y", "z", "red", "green", "blue", "alpha"]
    pts = np.frombuffer(cloud.data, dtype=[("x", "<f4"), ("y", "<f4"), ("z", "<f4"),
                                           ("rgba", "u1", 4)])
    assert pts["x"].tolist() == [90.0, 110.0, 610.0, 400.0]
    assert [tuple(c[:3]) for c in pts["rgba"]] == [
        tuple(PALETTE[0]), tuple(PALETTE[0]), tuple(PALETTE[1]), GREY]
    tf = got["/tf"].transforms
    assert [t.child_frame_id for t in tf] == ["uav_0", "uav_1"] and tf[0].translation.z == 120
    assert got["/fleet"]["cdr"] == 0.75 and got["/fleet"]["tick"] == 7
    assert got["/uavs"]["uavs"][1]["connected"] == 1


def scene_messages(path: Path, topic: str) -> list:
    """Every message of `topic` in a scene file, decoded (protobuf or JSON)."""
    got = []
    with open(path, "rb") as f:
        for schema, _, message in make_reader(f).iter_messages(topics=[topic]):
            got.append(json.loads(message.data) if schema.encoding == "jsonschema"
                       else decoder(schema.name, schema.data).FromString(message.data))
    return got


@pytest.mark.parametrize("every", [1, 4, 0])
def test_sim_records_the_scene(tmp_path, every):
    """`zuav sim` writes scene.mcap as `zuav up` does: every mesh.scene_every-th tick of
    every episode (tick 0 included), the same channels; scene_every = 0: no file."""
    out = tmp_path / "run"
    r = CliRunner().invoke(cli, ["sim", "--quiet", "--out", str(out), "--episodes", "2",
                                 "--steps", "10", "--set", f"mesh.scene_every={every}",
                                 *SMALL])
    assert r.exit_code == 0, r.output
    if not every:
        assert not (out / "scene.mcap").exists()
        return
    ticks = [t for t in range(11) if t % every == 0]
    fleet = scene_messages(out / "scene.mcap", "/fleet")
    assert [(f["episode"], f["tick"]) for f in fleet] == [(e, t) for e in (0, 1) for t in ticks]
    scenes = scene_messages(out / "scene.mcap", "/scene")
    assert len(scenes) == 2 * len(ticks)
    assert all([e.id for e in s.entities] == ["uav_0", "uav_1", "uav_2", "area"] for s in scenes)
    with open(out / "scene.mcap", "rb") as f:
        topics = {c.topic for c in make_reader(f).get_summary().channels.values()}
    assert topics == {"/scene", "/users", "/tf", "/fleet", "/uavs"}
    # The file's positions are the run's: trajectory.csv.gz at the same ticks.
    import csv
    import gzip

    with gzip.open(out / "trajectory.csv.gz", "rt") as f:
        rows = {(int(r["episode"]), int(r["tick"]), int(r["uav"])): r for r in csv.DictReader(f)}
    for u in scene_messages(out / "scene.mcap", "/uavs"):
        for row in u["uavs"]:
            want = rows[(u["episode"], u["tick"], row["uav"])]
            assert row["x"] == pytest.approx(float(want["x"]), abs=0.051)  # the csv rounds to 0.1 m
            assert row["connected"] == int(want["connected"])


def test_scene_of_a_world_tick_colours_whom_each_uav_serves():
    from zuav.pettingzoo import parallel_env

    env = parallel_env(uavs=3, steps=5, scenario="clusters", seed=0,
                       overrides=["scenario.users=80", "world.width=800",
                                  "world.height=800"])
    env.reset(seed=0)
    s = scene_state(env.tick, env.world, 1000.0)
    served = s.serving[s.serving >= 0]
    assert np.array_equal(np.bincount(served, minlength=3), env.tick.connected)


def test_live_address():
    assert parse_address("9000") == ("127.0.0.1", 9000)
    assert parse_address("0.0.0.0:0") == ("0.0.0.0", 0)
    r = CliRunner().invoke(cli, ["sim", "--live", "localhost:http", "--out", "never"])
    assert r.exit_code == 2 and "--live" in r.output and not Path("never").exists()


@pytest.mark.parametrize("runner", ["sim", "up"])
def test_a_busy_live_port_is_bad_input(tmp_path, runner):
    # Both runners alike: one line, exit code 2, nothing written or started (zuav up
    # used to warn twice from its supervisor and run on unwatched).
    import socket

    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        s.listen()
        port = s.getsockname()[1]
        out = tmp_path / "run"
        r = CliRunner().invoke(cli, [runner, "--live", str(port), "--out", str(out), *SMALL])
    assert r.exit_code == 2 and "cannot listen" in r.output and len(r.output.splitlines()) == 1
    assert "Address already in use" in r.output
    assert not out.exists()


async def _hello(url: str, subprotocols: list[str] | None) -> tuple[str | None, dict]:
    """The subprotocol the server chose and its first message (serverInfo)."""
    async with websockets.connect(url, subprotocols=subprotocols, open_timeout=30) as ws:
        return ws.subprotocol, json.loads(await asyncio.wait_for(ws.recv(), 30))


@pytest.fixture
def live_sink(monkeypatch):
    from zuav.foxglove import sink as foxglove_sink

    monkeypatch.setattr(foxglove_sink, "REFUSALS", foxglove_sink._Refusals())
    monkeypatch.setattr(foxglove_sink._Front.__init__, "__defaults__",
                        (foxglove_sink.REFUSALS,))
    sink = FoxgloveSink(live=("127.0.0.1", 0))
    yield sink, f"ws://127.0.0.1:{sink.port}"
    sink.close()


@pytest.mark.parametrize("offer", [["foxglove.websocket.v1"], ["foxglove.sdk.v1"],
                                   ["foxglove.sdk.v1.1"],
                                   ["foxglove.websocket.v1", "foxglove.sdk.v1"]])
def test_live_serves_the_subprotocols_of_the_app_and_the_sdk_clients(live_sink, offer):
    # The Foxglove app before the SDK, Lichtblick and ws-protocol clients offer only
    # foxglove.websocket.v1, which the SDK's server alone refuses (a 400).
    _, url = live_sink
    chosen, hello = asyncio.run(_hello(url, offer))
    assert chosen in offer and hello["op"] == "serverInfo" and hello["name"] == "zuav"
    if offer == ["foxglove.websocket.v1"]:
        assert chosen == "foxglove.websocket.v1"


def test_a_refused_handshake_is_one_line_once(live_sink, capsys):
    import socket

    from zuav.foxglove import sink as foxglove_sink

    sink, url = live_sink
    for offer in (["ros1"], None):
        with pytest.raises(websockets.InvalidStatus) as e:
            asyncio.run(_hello(url, offer))
        assert e.value.response.status_code == 400
        assert b"foxglove.websocket.v1" in e.value.response.body  # it says what is served
    # A request the SDK's server refuses itself (no Sec-WebSocket-Key): its log is ours.
    with socket.create_connection(("127.0.0.1", sink.port), timeout=30) as c:
        c.sendall(b"GET / HTTP/1.1\r\nHost: x\r\nSec-WebSocket-Protocol: foxglove.sdk.v1"
                  b"\r\n\r\n")
        c.settimeout(30)
        assert not c.recv(100).startswith(b"HTTP/1.1 101")  # not upgraded (it just drops it)
    deadline = time.monotonic() + 30
    while foxglove_sink.REFUSALS.count < 3 and time.monotonic() < deadline:
        time.sleep(0.05)
    assert foxglove_sink.REFUSALS.count == 3
    err = capsys.readouterr().err
    assert err.count("handshake") == 1, err
    assert err.startswith("live: a client's WebSocket handshake was refused (it offered ros1)")
    assert "Dropping client" not in err


def test_a_note_is_printed_away_from_the_progress_bar():
    import io

    from zuav.progress import Bar, Progress, note

    class Tty(io.StringIO):
        def isatty(self) -> bool:
            return True

    f = Tty()
    s = resolve_settings(episodes=2, steps=10)
    with Bar(s, file=f) as bar:
        bar(Progress(0, 5, 5, None))
        drawn = f.getvalue()
        note("live: something")
        assert f.getvalue()[len(drawn):] == "\r\x1b[2Klive: something\n"
        bar(Progress(0, 5, 5, None))  # the same figures: drawn again below the note
        assert f.getvalue().endswith(drawn.rsplit("\r", 1)[-1])
    assert Bar.active is None


def test_a_run_nobody_watches_is_unaffected():
    settings = resolve_settings(episodes=2, steps=15, uavs=3, scenario="clusters", seed=2,
                                overrides=("scenario.users=80", "world.width=800",
                                           "world.height=800", "agent.batch_size=8"))
    plain = sim.run(settings)
    sink = FoxgloveSink(live=("127.0.0.1", 0))
    try:
        watched = sim.run(settings, watch=watcher(sink, 1000.0))
    finally:
        sink.close()
    assert watched == plain
    assert sink.published == 0  # nothing was built: nobody subscribed


def _stderr_lines(proc: subprocess.Popen) -> queue.Queue:
    q: queue.Queue = queue.Queue()

    def pump() -> None:
        for line in proc.stderr:
            q.put(line)
        q.put(None)

    threading.Thread(target=pump, daemon=True).start()
    return q


async def _watch(url: str, want: int, subprotocols: tuple[str, ...] = (
        "foxglove.sdk.v1", "foxglove.websocket.v1")) -> list[tuple[int, object]]:
    """Subscribe to /scene and /fleet as the Foxglove app does; the first `want` scene
    updates (decoded) and the fleet lines that came meanwhile."""
    async with websockets.connect(url, subprotocols=list(subprotocols),
                                  open_timeout=30) as ws:
        channels: dict[str, dict] = {}
        while not {"/scene", "/fleet"} <= set(channels):
            msg = json.loads(await asyncio.wait_for(ws.recv(), 30))
            if msg.get("op") == "advertise":
                channels.update({c["topic"]: c for c in msg["channels"]})
        scene_ch, fleet_ch = channels["/scene"], channels["/fleet"]
        assert scene_ch["schemaName"] == "foxglove.SceneUpdate"
        assert scene_ch["encoding"] == "protobuf"
        cls = decoder("foxglove.SceneUpdate", base64.b64decode(scene_ch["schema"]))
        await ws.send(json.dumps({"op": "subscribe", "subscriptions": [
            {"id": 1, "channelId": scene_ch["id"]}, {"id": 2, "channelId": fleet_ch["id"]}]}))
        got: list[tuple[int, object]] = []
        while sum(1 for s, _ in got if s == 1) < want:
            frame = await asyncio.wait_for(ws.recv(), 60)
            if isinstance(frame, bytes) and frame[0] == 1:  # Message Data
                sub, _ = struct.unpack_from("<IQ", frame, 1)
                payload = frame[13:]
                got.append((sub, cls.FromString(payload) if sub == 1 else json.loads(payload)))
        return got


@pytest.mark.slow
def test_a_websocket_client_watches_a_live_run(tmp_path):
    out = tmp_path / "run"
    proc = subprocess.Popen(
        [sys.executable, "-m", "zuav", "sim", "--live", "127.0.0.1:0", "--quiet", "--out",
         # a run that only the SIGINT below ends, however slow the watching is
         str(out), "--episodes", "100000", "--steps", "100", *SMALL],
        stderr=subprocess.PIPE, stdout=subprocess.DEVNULL, text=True,
        env={**os.environ, "PYTHONUNBUFFERED": "1"})
    try:
        lines = _stderr_lines(proc)
        port = None
        while port is None:
            line = lines.get(timeout=120)
            assert line is not None, "zuav sim ended before it said where it listens"
            if line.startswith("live:"):
                port = int(line.split("ws://127.0.0.1:")[1].split()[0])
        got = asyncio.run(_watch(f"ws://127.0.0.1:{port}", want=3))
        assert proc.poll() is None  # the run goes on while it is watched
        scenes = [m for s, m in got if s == 1]
        assert all([e.id for e in m.entities] == ["uav_0", "uav_1", "uav_2", "area"]
                   for m in scenes)
        assert all(e.spheres[0].pose.position.z == 120.0 for e in scenes[0].entities[:3])
        fleet = [m for s, m in got if s == 2]
        ticks = [(f["episode"], f["tick"]) for f in fleet]
        assert ticks == sorted(ticks)
    finally:
        proc.send_signal(signal.SIGINT)
        stuck = ""
        try:
            proc.wait(timeout=180)  # a loaded machine: 1 s alone
        except subprocess.TimeoutExpired:  # where it is stuck: zuav's SIGUSR1 dump
            proc.send_signal(signal.SIGUSR1)
            end = time.monotonic() + 10
            while time.monotonic() < end:
                try:
                    line = lines.get(timeout=max(0.0, end - time.monotonic()))
                except queue.Empty:
                    break
                if line is None:
                    break
                stuck += line
            proc.kill()
            proc.wait(timeout=30)
    status = json.loads((out / "run.json").read_text())["status"]
    print(stuck)  # (shown whole with a failure: an assertion's message is cut short)
    assert status == "interrupted", (status, proc.returncode)


async def _watch_when_up(url: str, want: int, timeout: float = 180.0, **kw):
    """`_watch`, once the server listens (the supervisor starts it; polled, bounded)."""
    loop = asyncio.get_running_loop()
    end = loop.time() + timeout
    while True:
        try:
            return await _watch(url, want, **kw)
        except OSError:
            if loop.time() > end:
                raise
            await asyncio.sleep(0.2)


@pytest.mark.slow
def test_up_records_the_scene_and_serves_it_live(tmp_path, up_runs):
    from meshrun import SMALL as UP_SMALL
    from meshrun import sim as sim_cli

    from zuav.nodes.launcher import free_port

    args = [*UP_SMALL, "--episodes", "3", "--greedy", "--set", "mesh.scene_every=1"]
    port = free_port()
    run = up_runs(tmp_path / "up", *args, "--live", f"127.0.0.1:{port}")
    # A client of the protocol's first name (the Foxglove app before the SDK, Lichtblick).
    got = asyncio.run(_watch_when_up(f"ws://127.0.0.1:{port}", want=3,
                                     subprotocols=("foxglove.websocket.v1",)))
    assert len([m for s, m in got if s == 1 and len(m.entities) == 5]) == 3  # 4 UAVs + area
    rc, _, err = run.wait(timeout=300)
    assert rc == 0, err[-3000:]
    assert "live: Foxglove WebSocket on ws://127.0.0.1:" in err
    # Watched or not, the run is the reference run.
    assert (tmp_path / "up" / "episodes.jsonl").read_bytes() == \
        (sim_cli(tmp_path / "sim", *args) and (tmp_path / "sim" / "episodes.jsonl").read_bytes())
    scenes = []
    with open(tmp_path / "up" / "scene.mcap", "rb") as f:
        for schema, _, message in make_reader(f).iter_messages(topics=["/scene"]):
            scenes.append(decoder(schema.name, schema.data).FromString(message.data))
    assert len(scenes) == 3 * 31  # every tick of every episode (mesh.scene_every = 1)
    assert all([e.id for e in s.entities][:4] == [f"uav_{j}" for j in range(4)]
               for s in scenes)
    # zuav sim's scene.mcap holds the same ticks with the same numbers.
    for topic in ("/fleet", "/uavs"):
        assert scene_messages(tmp_path / "sim" / "scene.mcap", topic) == \
            scene_messages(tmp_path / "up" / "scene.mcap", topic)


def test_the_layout_file_is_the_one_the_script_writes():
    import importlib.util

    script = Path(__file__).resolve().parents[1] / "scripts" / "make_foxglove_layout.py"
    spec = importlib.util.spec_from_file_location("make_foxglove_layout", script)
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    assert mod.OUT.read_text() == mod.text()
    layout = json.loads(mod.OUT.read_text())
    topics = layout["content"]["items"][0]["content"]["config"]["topics"]
    assert set(topics) == {"/scene", "/users"}  # the channels zuav publishes
