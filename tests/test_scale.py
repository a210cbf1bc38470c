"""A 30-UAV greedy fleet over the mesh runs to the end, and at constant density (the area
grows with the fleet) each agent's traffic per tick is the 10-UAV fleet's (issue #15):
Zenoh filters beacons on the writer's side by grid cell, so an agent hears the UAVs
around it, not the fleet. (scripts/bench_mesh.py --scale measures the same with a seeded
layout over a square area, where a small fleet's agents lose neighbours to the edge.)"""

from __future__ import annotations

from pathlib import Path

import pytest
from meshrun import records

# 40 processes start on 2 cores: minutes of CPU. Not in the default run (`-m "not scale"`
# in pyproject.toml); `pytest -m scale` runs it.
pytestmark = [pytest.mark.slow, pytest.mark.scale, pytest.mark.timeout(900)]

STEPS = 5
TILE_M, GAP_M = 3000.0, 3000.0
"""The 10-UAV fleet flies over 3 km x 3 km; the 30-UAV fleet is three such fleets, each
3 km from the next (three cells of the beacon grid, which is 1 km wide here): the same
density and the same neighbourhood around every UAV, so the same traffic per agent if
and only if no beacon travels beyond the cells around its sender."""
TOLERANCE = 0.10
"""How far a 30-UAV agent's mean messages and bytes per tick, sent and received, may be
from the 10-UAV fleet's (the issue's target). Messages are the same in number; bytes
differ only as msgpack numbers vary in size. A subscription to every beacon would give
an agent 29 beacons a tick instead of at most 9, +200 %."""


LOADED = ["--set", "mesh.lease_ms=5000", "--set", "mesh.deadline_ms=20000",
          "--set", "mesh.beacon_wait_ms=10000", "--set", "mesh.start_timeout_s=600"]
"""Thirty processes starting on two busy cores can starve one another's 1 s lease
keep-alives (judged frozen, killed, restarted): a longer lease and deadlines keep the
run what it is meant to be. Traffic counts do not depend on them."""


def layout() -> list[list[float]]:
    """The seeded take-off layout of 10 UAVs over one tile."""
    from zuav.config import Settings

    s = Settings()
    s.world.uavs, s.world.width, s.world.height = 10, TILE_M, TILE_M
    return s.takeoff_positions().tolist()


def fleet(tiles: int) -> list[str]:
    """10 greedy UAVs per tile, tiles side by side along x with gaps, not moving (step
    0: the neighbourhoods stay as laid out), 20 users per UAV (users change no message
    count)."""
    import json

    width = tiles * TILE_M + (tiles - 1) * GAP_M
    takeoff = [[x + t * (TILE_M + GAP_M), y] for t in range(tiles) for x, y in layout()]
    return ["--uavs", str(10 * tiles), "--episodes", "1", "--steps", str(STEPS), "--greedy",
            "--scenario", "clusters", "--set", f"world.width={width}",
            "--set", f"world.height={TILE_M}", "--set", f"scenario.users={200 * tiles}",
            "--set", "world.step_size=0.0", "--set", f"world.takeoff={json.dumps(takeoff)}",
            "--set", "agent.hidden=[16]", *LOADED]


def per_agent_per_tick(stats: list[dict]) -> dict[str, float]:
    ticks = STEPS + 1  # an Obs per tick (0..STEPS), a beacon per tick, an action per step
    n = len(stats)
    return {
        "msgs_sent": sum(s["beacons_sent"] + STEPS for s in stats) / n / ticks,
        "msgs_received": sum(s["beacons_received"] + s["beacons_fetched"]
                             + s["beacons_unaddressed"] + ticks
                             for s in stats) / n / ticks,
        "bytes_sent": sum(s["bytes_sent"] for s in stats) / n / ticks,
        "bytes_received": sum(s["bytes_received"] for s in stats) / n / ticks,
    }


def test_a_30_uav_fleet_completes_with_the_traffic_per_agent_of_10(tmp_path: Path,
                                                                   up_runs) -> None:
    traffic = {}
    for n in (10, 30):
        for attempt in range(3):
            out = tmp_path / f"fleet{n}-{attempt}"
            run = up_runs(out, *fleet(n // 10))
            rc, _, err = run.wait(timeout=400)  # start-up of 30 processes on a loaded machine
            # The launcher gives its router 20 s to listen: on a crushed machine, try again
            # (the run under test never started).
            if not (rc == 2 and "router did not listen" in err):
                break
        assert rc == 0, err[-3000:]
        assert run.members() == [], "processes left behind"
        assert run.run_json()["status"] == "complete"
        stats = [s["stats"] for s in records(out / "recording.mcap", "/stats")]
        assert len(stats) == n
        traffic[n] = per_agent_per_tick(stats)
    small, big = traffic[10], traffic[30]
    for key in small:
        assert abs(big[key] / small[key] - 1) <= TOLERANCE, (key, small, big)
    # Every agent heard someone: the fleet is a mesh, not 30 loners.
    assert big["msgs_received"] > 1.5 and small["msgs_received"] > 1.5
