"""`zuav up` with real processes: the distributed run is the reference run, beacons stay
local, bad messages are dropped and counted, and nothing is left behind."""

from __future__ import annotations

import json
import os
import random
import signal
import subprocess
import sys
from pathlib import Path

import msgpack
import pytest
import zenoh
from mcap.reader import make_reader
from meshrun import SMALL, records, sim, start_logged, wait_for, wait_matched

from zuav.mesh import keys
from zuav.mesh.codec import encode
from zuav.mesh.messages import Action, Beacon, Control, Episode, Obs, WorldState
from zuav.mesh.session import make_config

pytestmark = pytest.mark.slow

def test_agents_as_peers_of_every_process_write_the_same_episodes_as_sim(
        tmp_path: Path, up_runs) -> None:
    # mesh.hub = false: every agent a peer of every process (the full mesh); by default
    # the env is a Zenoh router and the agents its clients (every other up test).
    from zuav.nodes.procgroup import command_line, node_pids

    args = [*SMALL, "--set", "mesh.hub=false"]
    run = up_runs(tmp_path / "up", *args)
    pids = wait_for(lambda: node_pids(run.pgid, "agent") or None, 120, "the agents")
    cmd = command_line(pids[0])
    assert cmd is not None and "--client" not in cmd, cmd
    rc, _, err = run.wait(timeout=240)
    assert rc == 0, err[-3000:]
    assert (tmp_path / "up" / "episodes.jsonl").read_bytes() == \
        (sim(tmp_path / "sim", *args) and (tmp_path / "sim" / "episodes.jsonl").read_bytes())
    assert run.run_json()["status"] == "complete"


def test_up_writes_the_same_episodes_as_sim(tmp_path: Path, up_runs) -> None:
    from zuav.nodes.procgroup import command_line, node_pids

    run = up_runs(tmp_path / "up", *SMALL)
    pids = wait_for(lambda: node_pids(run.pgid, "agent") or None, 120, "the agents")
    cmd = command_line(pids[0])  # a client of the env: one link (mesh.hub, the default)
    assert cmd is not None and "--client" in cmd and "--listen" not in cmd, cmd
    rc, _, err = run.wait(timeout=240)
    assert rc == 0, err[-3000:]
    assert run.members() == [], "processes left behind"
    expected = sim(tmp_path / "sim", *SMALL)
    got = [json.loads(x) for x in (tmp_path / "up" / "episodes.jsonl").read_text().splitlines()]
    assert got == expected
    # Byte for byte, not only equal after parsing.
    assert (tmp_path / "up" / "episodes.jsonl").read_bytes() == \
        (tmp_path / "sim" / "episodes.jsonl").read_bytes()
    assert run.run_json()["status"] == "complete"

    # The recording: every tick of every episode once, every action, the metrics.
    rec = tmp_path / "up" / "recording.mcap"
    worlds = records(rec, "/world")
    assert [(w["episode"], w["tick"]) for w in worlds] == \
        [(e, t) for e in range(2) for t in range(31)]
    actions = records(rec, "/action")
    assert len(actions) == 2 * 30 * 4
    assert {a["uav"] for a in actions} == set(range(4))
    assert [e["metrics"] for e in records(rec, "/episode")] == expected
    stats = records(rec, "/stats")
    assert sorted((s["uav"], s["episode"]) for s in stats) == \
        [(u, e) for u in range(4) for e in range(2)]
    # Learning happened in the agent processes: a batch of 16 is there from step 16.
    assert all(s["stats"]["updates"] > 0 for s in stats)
    assert all(s["stats"]["beacon_timeouts"] == 0 for s in stats)
    # Each agent heard its neighbours: all four are within range of each other.
    # (Delivered: those out of reach at a tick carry no MAC for it, and are not heard.)
    assert all(s["stats"]["beacons_received"] + s["stats"]["beacons_unaddressed"] >= 30 * 3
               for s in stats)


def spread_fleet(n_side: int, spacing: float) -> list[str]:
    """UAVs on an n x n grid `spacing` apart, never moving (step 0)."""
    side = spacing * n_side
    takeoff = [[spacing * (i + 0.5), spacing * (j + 0.5)]
               for i in range(n_side) for j in range(n_side)]
    return ["--uavs", str(n_side * n_side), "--episodes", "1", "--steps", "20", "--greedy",
            "--scenario", "clusters",
            "--set", f"world.width={side}", "--set", f"world.height={side}",
            "--set", "world.step_size=0.0", "--set", f"world.takeoff={json.dumps(takeoff)}",
            "--set", "scenario.users=200", "--set", "agent.hidden=[8]"]


def test_beacon_traffic_per_agent_does_not_grow_with_the_fleet(tmp_path: Path, up_runs) -> None:
    # UAVs 2500 m apart with a 1000 m range, not moving: cells are 1000 m wide and every
    # UAV sits in cell 1 + 2.5 k (floor), two or more cells from its grid neighbours, so
    # no other agent's beacon ever reaches it: Zenoh filters on the writer's side.
    received = {}
    for n_side in (2, 3):
        run = up_runs(tmp_path / f"fleet{n_side}", *spread_fleet(n_side, 2500.0))
        rc, _, err = run.wait(timeout=240)
        assert rc == 0, err[-3000:]
        stats = records(tmp_path / f"fleet{n_side}" / "recording.mcap", "/stats")
        assert len(stats) == n_side * n_side
        received[n_side] = {s["uav"]: s["stats"]["beacons_received"] for s in stats}
    # With a subscription to every beacon an agent would hear n - 1 per tick (3 in the
    # 2 x 2 fleet, 8 in the 3 x 3 one): here it hears none in either.
    for n_side, per_uav in received.items():
        assert set(per_uav.values()) == {0}, (n_side, per_uav)


def test_neighbours_in_adjacent_cells_are_heard(tmp_path: Path, up_runs) -> None:
    # The same grid 900 m apart: cells 0 and 1, so each agent's 3 x 3 block holds the
    # other three. The two at 900 m are in range: their beacons are waited for, every
    # tick (21 ticks), and carry a MAC for this agent. The diagonal one, 1273 m away, is
    # out of range and not waited for: delivered, but with no MAC for us (unaddressed),
    # and its beacon of the last tick may come after the agent's statistics left.
    run = up_runs(tmp_path / "near", *spread_fleet(2, 900.0))
    rc, _, err = run.wait(timeout=240)
    assert rc == 0, err[-3000:]
    stats = records(tmp_path / "near" / "recording.mcap", "/stats")
    assert len(stats) == 4
    for s in stats:
        st = s["stats"]
        assert 2 * 21 - 1 <= st["beacons_received"] <= 2 * 21, s
        assert 21 - 1 <= st["beacons_unaddressed"] <= 21, s
        assert s["stats"]["beacon_timeouts"] == 0


def _bad_payloads(run: str, uav: int) -> list[tuple[str, bytes]]:
    """One of every kind of malformed message, on every key a node listens to."""
    good_obs = Obs(run=run, episode=0, tick=1, uav=uav, x=10.0, y=10.0, h=120.0, connected=1,
                   energy=1.0, users=10, battery=1.0, last=False, terminal=False,
                   deadline_ms=1000.0, expect=[])
    good_action = Action(run=run, episode=0, tick=1, uav=uav, dx=0.0, dy=0.0, action=4)
    good_beacon = Beacon(run=run, episode=0, tick=1, uav=uav, x=10.0, y=10.0, connected=1,
                         energy=1.0, neighbourhood=1)
    rnd = random.Random(uav)
    junk = bytes(rnd.randrange(256) for _ in range(64))

    def tweak(msg, **fields) -> bytes:
        d = msgpack.unpackb(encode(msg))
        d.update(fields)
        return msgpack.packb(d)

    out = []
    for key, good in ((keys.obs(run, uav), good_obs), (keys.action(run, uav), good_action),
                      (keys.beacon(run, 0, 0, uav), good_beacon)):
        out += [
            (key, junk),
            (key, tweak(good, v=99)),                   # wrong schema version
            (key, tweak(good, tick="one")),             # wrong type
            (key, tweak(good, episode=-1)),             # out of range
            (key, tweak(good, uav=uav + 1)),            # id does not match the key
            (key, tweak(good, run="another-run")),      # another run's message
        ]
    out.append((keys.action(run, uav), tweak(good_action, dx=500.0)))  # move too long
    out.append((keys.action(run, uav), tweak(good_action, dx=float("nan"))))
    for key in (keys.world(run), keys.episode(run), keys.control(run),
                keys.agent_stats(run, uav)):
        out += [(key, junk), (key, tweak(good_action, k="world"))]
    out.append((keys.episode(run), tweak(Episode(run=run, episode=0, metrics={"cdr": 0.5}), v=0)))
    out.append((keys.control(run), tweak(Control(run=run, command="done"), command="explode")))
    out.append((keys.world(run), msgpack.packb({"k": WorldState.KIND, "v": 1})))
    return out


def test_malformed_messages_are_dropped_counted_and_the_run_completes(
        tmp_path: Path, up_runs) -> None:
    args = [*SMALL, "--episodes", "1"]
    run = up_runs(tmp_path / "up", *args)
    run_id = run.run_id()
    conf = make_config("peer", connect=run.endpoints(), listen=["tcp/127.0.0.1:0"],
                       scouting_delay_ms=0)
    sent = 0
    with zenoh.open(conf) as session:
        # Wait until the env runs (its token is up), then send garbage on every key.
        seen = []
        sub = session.liveliness().declare_subscriber(
            keys.alive(run_id, "env") + "/**", lambda s: seen.append(s), history=True)
        try:
            wait_for(lambda: seen, 120, "the env process")
            bad = [kb for u in range(4) for kb in _bad_payloads(run_id, u)]
            pubs = {k: session.declare_publisher(
                k, congestion_control=zenoh.CongestionControl.DROP)
                for k in {k for k, _ in bad}}
            # Zenoh filters on the writer's side: wait until each key has a subscriber.
            for key, pub in pubs.items():
                assert wait_matched(pub, 150.0), f"nobody subscribes to {key}"
            for key, payload in bad:
                pubs[key].put(payload)
                sent += 1
            for p in pubs.values():
                p.undeclare()
        finally:
            sub.undeclare()
    rc, _, err = run.wait(timeout=240)
    assert rc == 0, err[-3000:]
    line = json.loads((tmp_path / "up" / "episodes.jsonl").read_text().splitlines()[0])
    # Everything else is as in a clean run: the garbage changed nothing but the counters.
    clean = sim(tmp_path / "sim", *args)[0]
    assert line["bad_messages"] > 0
    assert {k: v for k, v in line.items() if k != "bad_messages"} == \
        {k: v for k, v in clean.items() if k != "bad_messages"}
    stats = records(tmp_path / "up" / "recording.mcap", "/stats")
    assert sum(s["stats"]["bad_messages"] for s in stats) > 0
    meta = run.run_json()
    assert meta["status"] == "complete"
    assert sum(meta["bad_messages"].values()) > 0
    assert "Traceback" not in err


@pytest.mark.parametrize("sig", [signal.SIGINT, signal.SIGTERM])
def test_interrupt_stops_everything_and_leaves_a_readable_recording(
        tmp_path: Path, up_runs, sig: signal.Signals) -> None:
    # Greedy (agents without torch start sooner), and longer than the test waits.
    run = up_runs(tmp_path / "up", *SMALL, "--episodes", "100000", "--greedy")
    # Wait until ticks are being recorded, i.e. every process is up and running.
    wait_for(lambda: (tmp_path / "up" / "episodes.jsonl").exists()
             and (tmp_path / "up" / "episodes.jsonl").stat().st_size > 0, 180,
             "the first episode")
    members = run.members()
    assert len(members) >= 1 + 1 + 1 + 4  # router, supervisor, env, agents
    os.kill(run.proc.pid, sig)
    rc, _, err = run.wait(timeout=30)
    assert rc != 0
    wait_for(lambda: run.members() == [], 10, "every process of the run to end")
    assert run.run_json()["status"] == "interrupted"
    with open(tmp_path / "up" / "recording.mcap", "rb") as f:
        summary = make_reader(f).get_summary()
    assert summary is not None and summary.statistics.message_count > 0
    episodes = records(tmp_path / "up" / "recording.mcap", "/episode")
    assert len(episodes) >= 1


def test_agents_started_by_hand_join_the_run(tmp_path: Path, up_runs) -> None:
    # Two of the four agents run under `zuav up`; the other two are started by hand with
    # --connect to the router and the env (run.json endpoints), as on other machines.
    # The run waits for them, then is the same run.
    run = up_runs(tmp_path / "up", *SMALL, "--local-agents", "0,1")
    run_id = run.run_id()
    hand = [start_logged(
        [sys.executable, "-m", "zuav", "agent", "--run", run_id, "--uav", str(u),
         "--key", str(tmp_path / "up" / "keys" / f"uav-{u}.key"), *run.connect_args()],
        tmp_path / f"agent-{u}.err") for u in (2, 3)]
    try:
        rc, _, err = run.wait(timeout=240)
        assert rc == 0, err[-3000:]
        for u, p in zip((2, 3), hand, strict=True):
            assert p.wait(timeout=30) == 0, (tmp_path / f"agent-{u}.err").read_text()[-2000:]
    finally:
        for p in hand:
            if p.poll() is None:
                os.killpg(p.pid, signal.SIGKILL)
                p.wait()
    assert (tmp_path / "up" / "episodes.jsonl").read_bytes() == \
        (sim(tmp_path / "sim", *SMALL) and (tmp_path / "sim" / "episodes.jsonl").read_bytes())


def test_bad_local_agents_is_a_one_line_error(tmp_path: Path) -> None:
    r = subprocess.run([sys.executable, "-m", "zuav", "up", "--uavs", "2", "--local-agents",
                        "0,5", "--out", str(tmp_path / "x")], capture_output=True, text=True,
                       timeout=60)
    assert r.returncode == 2
    assert r.stderr.count("\n") == 1 and "outside the fleet" in r.stderr
    assert not (tmp_path / "x").exists()


def test_statistics_lost_on_the_way_are_asked_for_and_the_records_stay_whole(
        tmp_path: Path, up_runs) -> None:
    # An agent publishes its statistics once per episode. One lost on the way (a link
    # made again on a busy machine) left its UAV out of the episode's learning record,
    # and the run's end waited 30 s for it. --chaos drop:stats loses half of them.
    lossy = [*SMALL, "--episodes", "3", "--chaos", "drop:stats:0.5,seed:3"]
    run = up_runs(tmp_path / "up", *lossy)
    rc, _, err = run.wait(timeout=240)
    assert rc == 0, err[-3000:]
    sim(tmp_path / "sim", *lossy)
    assert (tmp_path / "up" / "learning.jsonl").read_bytes() == \
        (tmp_path / "sim" / "learning.jsonl").read_bytes()
    meta = json.loads((tmp_path / "up" / "run.json").read_text())
    assert meta["status"] == "complete" and "stats_missing" not in meta
    assert meta["stats_fetched"] == 6  # the 6 of the 12 this seed loses
    stats = records(tmp_path / "up" / "recording.mcap", "/stats")
    assert sorted((s["episode"], s["uav"]) for s in stats) == \
        [(e, j) for e in range(3) for j in range(4)]  # each recorded once


def test_lossy_links_give_the_same_run_in_both_runners(tmp_path: Path, up_runs) -> None:
    # --chaos drop:beacon is a seeded draw per (receiver, sender, tick): zuav up and
    # zuav sim lose the same beacons, so the runs stay identical (that sim drops them is
    # tested in test_neighbours.py).
    lossy = [*SMALL, "--chaos", "drop:beacon:0.4,seed:3"]
    run = up_runs(tmp_path / "up", *lossy)
    rc, _, err = run.wait(timeout=240)
    assert rc == 0, err[-3000:]
    sim(tmp_path / "sim", *lossy)
    assert (tmp_path / "up" / "episodes.jsonl").read_bytes() == \
        (tmp_path / "sim" / "episodes.jsonl").read_bytes()
    stats = records(tmp_path / "up" / "recording.mcap", "/stats")
    dropped = sum(s["stats"]["beacons_dropped"] for s in stats)
    heard = sum(s["stats"]["beacons_received"] for s in stats)
    assert 0.25 < dropped / heard < 0.55  # about 40 % of what reached the agents
