"""Extensions from a test file alone (tests/zuav_toy_plugin.py, named in run.plugins): a
toy approach and a toy message kind run through `zuav sim` and `zuav up`."""

from __future__ import annotations

import csv
import gzip
import json
import os
import signal
import sys
from pathlib import Path

import pytest
import zenoh
from click.testing import CliRunner
from meshrun import records, start_logged, wait_for, wait_matched

from zuav import registry
from zuav.cli import cli
from zuav.mesh import identity, keys
from zuav.mesh.codec import BadMessage, decode, encode
from zuav.mesh.session import make_config

HERE = Path(__file__).parent
TOY = ["--uavs", "2", "--episodes", "2", "--steps", "10", "--scenario", "clusters",
       "--set", "scenario.users=50", "--set", 'run.plugins=["zuav_toy_plugin"]',
       "--set", "run.approach=toy_east", "--set", "world.takeoff=[[100.0, 500.0], [300.0, 900.0]]"]


def _sim(out: Path, *args: str) -> None:
    r = CliRunner().invoke(cli, ["sim", "--out", str(out), "--quiet", *args])
    assert r.exit_code == 0, r.output


def _xs(run_dir: Path, uav: int) -> list[float]:
    with gzip.open(run_dir / "trajectory.csv.gz", "rt") as f:
        rows = list(csv.DictReader(f))
    return [float(r["x"]) for r in rows if int(r["uav"]) == uav and int(r["episode"]) == 0]


def test_a_plugin_approach_runs_in_sim(tmp_path: Path) -> None:
    _sim(tmp_path / "sim", *TOY)
    xs = _xs(tmp_path / "sim", 0)
    assert xs[:3] == [100.0, 120.0, 140.0]  # east, a step a tick: the toy agent flew
    assert registry.label("toy_east") == "Toy east"
    assert "plugins = [\"zuav_toy_plugin\"]" in (tmp_path / "sim" / "config.toml").read_text()


def test_a_plugin_scenario_with_its_own_area_runs_in_sim(tmp_path: Path) -> None:
    # Registered by the plugin alone: its users, and its area, which the settings take
    # (a size the user gives is refused, as with a SUMO network's).
    from zuav_toy_plugin import STRIP

    args = ["--uavs", "2", "--episodes", "1", "--steps", "4", "--set",
            'run.plugins=["zuav_toy_plugin"]', "--set", "scenario.name=toy_strip",
            "--set", "scenario.users=40", "--set", "world.takeoff=[[100.0, 250.0], [900.0, 250.0]]"]
    _sim(tmp_path / "sim", *args)
    config = (tmp_path / "sim" / "config.toml").read_text()
    assert f"width = {STRIP[0]}" in config and f"height = {STRIP[1]}" in config
    [line] = [json.loads(x) for x in (tmp_path / "sim" / "episodes.jsonl").read_text().splitlines()]
    assert line["users_mean"] == 40 and line["connected_mean"] > 0
    # what its first tick waits for, in its own words, at start-up
    r = CliRunner().invoke(cli, ["sim", "--out", str(tmp_path / "said"), *args])
    assert r.exit_code == 0 and "the strip lines up its 40 users" in r.output, r.output
    r = CliRunner().invoke(cli, ["sim", "--out", str(tmp_path / "x"), "--quiet", *args,
                                 "--set", "world.width=5000.0"])
    assert r.exit_code == 2 and "world.width is the scenario's own area" in r.output


def test_a_plugin_that_does_not_import_is_a_one_line_error(tmp_path: Path) -> None:
    r = CliRunner().invoke(cli, ["sim", "--out", str(tmp_path / "x"), "--quiet",
                                 "--set", 'run.plugins=["no_such_zuav_plugin"]'])
    assert r.exit_code == 2
    assert "run.plugins" in r.output and "no_such_zuav_plugin" in r.output
    assert not (tmp_path / "x").exists()


def test_a_sharing_agent_registered_as_not_sharing_is_a_one_line_error(
        tmp_path: Path) -> None:
    args = [a if a != "run.approach=toy_east" else "run.approach=toy_gossip" for a in TOY]
    r = CliRunner().invoke(cli, ["sim", "--out", str(tmp_path / "x"), "--quiet", *args])
    assert r.exit_code == 2, r.output
    assert "toy_gossip" in r.output and "shares=True" in r.output
    assert len(r.output.strip().splitlines()) == 1


def test_a_plugin_message_kind_is_encoded_and_validated() -> None:
    from zuav_toy_plugin import Ping

    key = keys.message_key("ping", "r1", 3)
    assert key == "zuav/r1/uav/3/ping"
    p = Ping("r1", 3, 2.5, "hi")
    assert decode(encode(p), Ping, key, run="r1") == p
    with pytest.raises(BadMessage) as e:
        decode(encode(Ping("r1", 3, 11.0)), Ping, key)
    assert e.value.reason == "bad_field:loudness"
    with pytest.raises(BadMessage) as e:
        decode(encode(p), Ping, keys.message_key("ping", "r1", 4))
    assert e.value.reason == "id_mismatch"


@pytest.mark.slow
def test_a_plugin_approach_and_message_kind_run_in_up(tmp_path: Path, up_runs,
                                                      monkeypatch: pytest.MonkeyPatch) -> None:
    from zuav_toy_plugin import Ping

    # Every process the run starts imports the plugin: it must find it.
    monkeypatch.setenv("PYTHONPATH", os.pathsep.join(
        [str(HERE), *filter(None, [os.environ.get("PYTHONPATH")])]))
    # Agent 1 is started by hand once the toy messages are sent: the run waits for it.
    run = up_runs(tmp_path / "up", *TOY, "--local-agents", "0")
    run_id = run.run_id()
    conf = make_config("peer", connect=run.endpoints(), listen=["tcp/127.0.0.1:0"],
                       scouting_delay_ms=0)
    key_file = tmp_path / "up" / "keys" / "uav-1.key"
    one = identity.load(key_file, principal="uav/1")  # the kind's sender: UAV 1 on its key
    key = keys.message_key("ping", run_id, 1)
    with zenoh.open(conf) as session:
        pub = session.declare_publisher(key)
        assert wait_matched(pub, 120.0), "the supervisor does not record ping messages"
        pub.put(one.seal(key, encode(Ping(run_id, 1, 3.0, "hello"))))
        pub.put(one.seal(key, encode(Ping(run_id, 1, 99.0, "too loud"))))  # dropped, counted
        pub.put(one.seal(key, encode(Ping(run_id, 0, 1.0))))  # not the key's UAV: dropped
        pub.put(encode(Ping(run_id, 1, 2.0, "unsigned")))  # refused, counted
        pub.undeclare()
    hand = start_logged([sys.executable, "-m", "zuav", "agent", "--run", run_id, "--uav",
                         "1", "--key", str(key_file), *run.connect_args()],
                        tmp_path / "agent-1.err")
    try:
        rc, _, err = run.wait(timeout=240)
        assert rc == 0, err[-3000:]
        assert hand.wait(timeout=30) == 0, (tmp_path / "agent-1.err").read_text()[-2000:]
    finally:
        if hand.poll() is None:
            os.killpg(hand.pid, signal.SIGKILL)
            hand.wait()
    _sim(tmp_path / "sim", *TOY)
    assert (tmp_path / "up" / "episodes.jsonl").read_bytes() == \
        (tmp_path / "sim" / "episodes.jsonl").read_bytes()
    assert _xs(tmp_path / "up", 1)[:3] == [300.0, 320.0, 340.0]
    pings = records(tmp_path / "up" / "recording.mcap", "/ping")
    assert pings == [{"run": run_id, "uav": 1, "loudness": 3.0, "note": "hello"}]
    meta = json.loads((tmp_path / "up" / "run.json").read_text())
    assert meta["status"] == "complete"
    assert meta["bad_messages"] == {"ping:bad_field:loudness": 1, "ping:id_mismatch": 1,
                                    "ping:unsigned": 1}
    wait_for(lambda: run.members() == [], 10, "every process of the run to end")
