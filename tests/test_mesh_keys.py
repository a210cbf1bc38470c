"""Key expressions of the mesh: builders, parsers, run ids, grid cells."""

from __future__ import annotations

import math
import random
import subprocess
import sys

import pytest
import zenoh

from zuav.mesh import keys

RUN = "run-1_A"


def test_builders_give_canonical_keys() -> None:
    assert keys.obs(RUN, 3) == "zuav/run-1_A/uav/3/obs"
    assert keys.message_all("obs", RUN) == "zuav/run-1_A/uav/*/obs"
    assert keys.action(RUN, 0) == "zuav/run-1_A/uav/0/action"
    assert keys.action_all(RUN) == "zuav/run-1_A/uav/*/action"
    assert keys.agent_stats(RUN, 12) == "zuav/run-1_A/uav/12/stats"
    assert keys.agent_stats_all(RUN) == "zuav/run-1_A/uav/*/stats"
    assert keys.beacon(RUN, 1, 2, 7) == "zuav/run-1_A/beacon/1/2/7"
    assert keys.beacon(RUN, -1, 0, 7) == "zuav/run-1_A/beacon/-1/0/7"
    assert keys.beacon_cell(RUN, 1, 2) == "zuav/run-1_A/beacon/1/2/*"
    assert keys.world(RUN) == "zuav/run-1_A/world"
    assert keys.episode(RUN) == "zuav/run-1_A/episode"
    assert keys.control(RUN) == "zuav/run-1_A/control"
    assert keys.config(RUN) == "zuav/run-1_A/config"
    assert keys.alive(RUN, "env") == "zuav/run-1_A/alive/env"
    assert keys.alive(RUN, "supervisor") == "zuav/run-1_A/alive/supervisor"
    assert keys.alive(RUN, "router") == "zuav/run-1_A/alive/router"
    assert keys.alive(RUN, "agent", 4) == "zuav/run-1_A/alive/agent/4"
    assert keys.alive_all(RUN) == "zuav/run-1_A/alive/**"


def _all_keys(run: str) -> list[str]:
    return [keys.obs(run, 1), keys.message_all("obs", run), keys.action(run, 1),
            keys.action_all(run), keys.agent_stats(run, 1), keys.agent_stats_all(run),
            keys.beacon(run, 0, -1, 1), keys.beacon_cell(run, -1, 0), keys.world(run),
            keys.episode(run), keys.control(run), keys.config(run), keys.alive(run, "agent", 1),
            keys.alive(run, "env"), keys.alive_all(run)]


def test_keys_are_canonical_zenoh_key_expressions() -> None:
    for k in _all_keys(RUN):
        assert str(zenoh.KeyExpr(k)) == k
        assert "$*" not in k and "//" not in k and not k.endswith("/")


def test_patterns_match_their_keys_and_runs_are_isolated() -> None:
    def hit(pattern: str, key: str) -> bool:
        return zenoh.KeyExpr(pattern).intersects(zenoh.KeyExpr(key))

    assert hit(keys.message_all("obs", RUN), keys.obs(RUN, 5))
    assert hit(keys.action_all(RUN), keys.action(RUN, 5))
    assert not hit(keys.action_all(RUN), keys.obs(RUN, 5))
    assert hit(keys.agent_stats_all(RUN), keys.agent_stats(RUN, 5))
    assert hit(keys.beacon_cell(RUN, 2, 3), keys.beacon(RUN, 2, 3, 9))
    assert not hit(keys.beacon_cell(RUN, 2, 3), keys.beacon(RUN, 3, 2, 9))
    for role in ("env", "supervisor", "router"):
        assert hit(keys.alive_all(RUN), keys.alive(RUN, role))  # type: ignore[arg-type]
    assert hit(keys.alive_all(RUN), keys.alive(RUN, "agent", 2))
    for a in _all_keys(RUN):
        for b in _all_keys("other"):
            assert not hit(a, b)


@pytest.mark.parametrize("run", ["", "a" * 65, "a/b", "a*", "a b", "r\u00e9", "a.b", "$*",
                                 None, 3, b"run"])
def test_invalid_run_ids_are_rejected(run: object) -> None:
    assert not keys.is_valid_run(run)
    with pytest.raises(ValueError):
        keys.check_run(run)  # type: ignore[arg-type]
    builders = [lambda r: keys.obs(r, 0), lambda r: keys.message_all("obs", r),
                lambda r: keys.action(r, 0), keys.action_all, lambda r: keys.beacon(r, 0, 0, 0),
                lambda r: keys.beacon_cell(r, 0, 0), keys.world,
                keys.episode, keys.control, keys.config, lambda r: keys.agent_stats(r, 0),
                keys.agent_stats_all, lambda r: keys.alive(r, "env"), keys.alive_all]
    for build in builders:
        with pytest.raises(ValueError):
            build(run)


def test_valid_run_ids() -> None:
    for run in ("a", "A" * 64, "0", "-", "_", "2024-06-01_dacemad"):
        assert keys.check_run(run) == run


@pytest.mark.parametrize("uav", [-1, True, 1.0, "1", None])
def test_invalid_uav_ids_are_rejected(uav: object) -> None:
    with pytest.raises(ValueError):
        keys.obs(RUN, uav)  # type: ignore[arg-type]
    with pytest.raises(ValueError):
        keys.beacon(RUN, 0, 0, uav)  # type: ignore[arg-type]


def test_invalid_alive_roles() -> None:
    with pytest.raises(ValueError):
        keys.alive(RUN, "agent")
    with pytest.raises(ValueError):
        keys.alive(RUN, "env", 3)
    with pytest.raises(ValueError):
        keys.alive(RUN, "launcher")  # type: ignore[arg-type]
    with pytest.raises(ValueError):
        keys.beacon(RUN, 1.0, 0, 0)  # type: ignore[arg-type]


def test_parse_round_trips() -> None:
    for j in (0, 1, 9, 1234):
        assert keys.parse_key(keys.obs(RUN, j)).uav == j
        assert keys.parse_key(keys.action(RUN, j)).uav == j
        assert keys.parse_key(keys.agent_stats(RUN, j)).uav == j
        assert keys.parse_alive(keys.alive(RUN, "agent", j)) == ("agent", j)
        for cx, cy in [(0, 0), (-1, 2), (3, -1), (-1, -1), (17, 250)]:
            assert keys.parse_key(keys.beacon(RUN, cx, cy, j))[2:4] == (j, (cx, cy))
    for role in ("env", "supervisor", "router"):
        assert keys.parse_alive(keys.alive(RUN, role)) == (role, None)  # type: ignore[arg-type]
    assert keys.parse_key(keys.world(RUN)) == keys.ParsedKey(RUN, "world")
    assert keys.parse_key(keys.episode(RUN)).kind == "episode"
    assert keys.parse_key(keys.control(RUN)).kind == "control"
    assert keys.parse_key(keys.config(RUN)).kind == "config"
    assert keys.parse_key(keys.obs(RUN, 2)) == keys.ParsedKey(RUN, "obs", uav=2)
    assert keys.parse_key(keys.beacon(RUN, 1, 2, 3)).cell == (1, 2)
    assert keys.parse_key(keys.obs("xyz", 2)).run == "xyz"


@pytest.mark.parametrize("key", [
    "", "zuav", "zuav/r", "other/r/world", "zuav/r/world/x", "zuav/r/nope",
    "zuav/a*/world", "zuav//world", "zuav/r/uav/*/obs", "zuav/r/uav/01/obs",
    "zuav/r/uav/+1/obs", "zuav/r/uav/-1/obs", "zuav/r/uav/1/foo", "zuav/r/uav/1",
    "zuav/r/uav/ 1/obs", "zuav/r/uav/\u0663/obs", "zuav/r/beacon/0/0/*",
    "zuav/r/beacon/-0/0/1", "zuav/r/beacon/01/0/1", "zuav/r/beacon/0/0",
    "zuav/r/beacon/0/0/1/2", "zuav/r/alive/agent", "zuav/r/alive/env/3",
    "zuav/r/alive/**", "zuav/r/alive/launcher", "zuav/r/alive/agent/x",
])
def test_parse_rejects_non_keys(key: str) -> None:
    with pytest.raises(ValueError):
        keys.parse_key(key)


def test_specific_parsers_reject_other_kinds() -> None:
    with pytest.raises(ValueError):
        keys.parse_alive(keys.world(RUN))
    with pytest.raises(ValueError):
        keys.parse_key(42)  # type: ignore[arg-type]


def test_cell_of() -> None:
    assert keys.cell_of(0.0, 0.0, 1000.0) == (0, 0)
    assert keys.cell_of(999.999, 1000.0, 1000.0) == (0, 1)
    assert keys.cell_of(3000.0, 2999.0, 1000.0) == (3, 2)
    assert keys.cell_of(1500, 250, 500) == (3, 0)
    cx, cy = keys.cell_of(1234.5, 0.5, 250.0)
    assert (type(cx), type(cy)) == (int, int)
    for bad in [(-0.1, 0.0), (0.0, -1.0), (math.nan, 0.0), (0.0, math.inf)]:
        with pytest.raises(ValueError):
            keys.cell_of(bad[0], bad[1], 1000.0)
    for size in (0.0, -1.0, math.nan, math.inf):
        with pytest.raises(ValueError):
            keys.cell_of(1.0, 1.0, size)


def test_cells_around() -> None:
    cells = keys.cells_around(5, 7)
    assert len(cells) == 9 and len(set(cells)) == 9
    assert set(cells) == {(5 + dx, 7 + dy) for dx in (-1, 0, 1) for dy in (-1, 0, 1)}
    assert cells[4] == (5, 7)
    corner = keys.cells_around(0, 0)
    assert (-1, -1) in corner and (1, 1) in corner and len(corner) == 9
    # Every neighbour cell has a valid key, negatives included.
    for cx, cy in corner:
        key = keys.beacon(RUN, cx, cy, 0)
        assert keys.parse_key(key)[2:4] == (0, (cx, cy))
        assert str(zenoh.KeyExpr(keys.beacon_cell(RUN, cx, cy))) == keys.beacon_cell(RUN, cx, cy)


def test_neighbours_within_a_cell_size_are_in_the_3x3_block() -> None:
    rng = random.Random(1)
    size = 1000.0
    for _ in range(2000):
        x, y = rng.uniform(0, 3000), rng.uniform(0, 3000)
        r, a = rng.uniform(0, size), rng.uniform(0, 2 * math.pi)
        u, v = max(0.0, x + r * math.cos(a)), max(0.0, y + r * math.sin(a))
        assert keys.cell_of(u, v, size) in keys.cells_around(*keys.cell_of(x, y, size))


def test_mesh_does_not_import_the_model() -> None:
    code = ("import sys, zuav.mesh.keys, zuav.mesh.messages, zuav.mesh.codec, "
            "zuav.mesh.session\n"
            "bad = [m for m in sys.modules if m.startswith(('zuav.model', 'zuav.agents', "
            "'torch'))]\n"
            "assert not bad, bad\n")
    subprocess.run([sys.executable, "-c", code], check=True, timeout=60)


def test_a_queryable_is_one_entry_its_key_parsing_and_rights_follow(monkeypatch) -> None:
    from zuav.mesh import identity

    q = keys.Queryable("lineage", "by_episode", "env", ("supervisor", "any_uav"), "a test's")
    monkeypatch.setitem(keys.QUERYABLES, "lineage", q)
    k = keys.query_key("lineage", RUN, 4)
    assert k == f"zuav/{RUN}/lineage/4"
    assert keys.parse_key(k) == keys.ParsedKey(RUN, "lineage", episode=4)
    assert keys.query_all("lineage", RUN) == f"zuav/{RUN}/lineage/*"
    assert identity.query_answerer("lineage") == "env"
    assert identity.query_askers("lineage") == ("supervisor", "any_uav")
    with pytest.raises(ValueError, match="needs its episode"):
        keys.query_key("lineage", RUN)
    with pytest.raises(ValueError, match="taken"):
        keys.register_kind("lineage", "run")  # no message kind on a queryable's name
    # The shapes of zuav's own, as their keys have always been.
    assert keys.config(RUN) == f"zuav/{RUN}/config"
    assert keys.checkpoint(RUN, 3) == f"zuav/{RUN}/checkpoint/3"
    assert keys.parse_key(keys.checkpoint(RUN, 3)) == keys.ParsedKey(RUN, "checkpoint", uav=3)
    assert keys.stored(RUN, 2) == f"zuav/{RUN}/uav/2/stored"
    assert keys.parse_key(keys.stored(RUN, 2)) == keys.ParsedKey(RUN, "stored", uav=2)
    assert keys.query_all("stored", RUN) == f"zuav/{RUN}/uav/*/stored"
    assert identity.query_askers("obs") is None  # a message kind: nobody queries it
