"""Distance-only coverage and its fairness (MADDPG's reward inputs), by hand."""

from __future__ import annotations

import math

import numpy as np
import pytest
from conftest import make_settings

from zuav.model.coverage import CoverageLog, auto_radius, covered_by, jain_index
from zuav.model.world import World
from zuav.scenarios import build_user_source


def test_auto_radius_is_a_fair_share_of_the_area() -> None:
    # 3 km x 3 km over 10 UAVs: pi r^2 = 900,000 m^2.
    assert auto_radius(3000.0, 3000.0, 10) == pytest.approx(535.2, abs=0.05)
    assert math.pi * auto_radius(1000.0, 2000.0, 4) ** 2 == pytest.approx(500_000.0)


def test_covered_by_distance_alone() -> None:
    users = np.array([[0.0, 0.0], [300.0, 400.0], [301.0, 400.0], [1000.0, 0.0]])
    uavs = np.array([[0.0, 0.0, 120.0], [1000.0, 0.0, 120.0]])
    near = covered_by(users, uavs, 500.0)
    # Horizontal distance: 500 m exactly is in, 500.6 m is out; altitude is ignored.
    # near[j, k]: user k within 500 m of UAV j.
    assert near.tolist() == [[True, True, False, False], [False, False, False, True]]
    off = covered_by(users, uavs, 500.0, active=np.array([True, False]))
    assert off[1].tolist() == [False] * 4
    assert off[0].tolist() == near[0].tolist()


@pytest.mark.parametrize("counts, expected", [
    ([1, 1, 1], 1.0), ([3, 0, 0], 1 / 3), ([2, 1], 9 / 10), ([0, 0], 0.0), ([], 0.0)])
def test_jain_index(counts: list[int], expected: float) -> None:
    assert jain_index(np.array(counts, dtype=np.int64)) == pytest.approx(expected)


def test_coverage_log_counts_by_user_id() -> None:
    log = CoverageLog()
    ids = np.array([7, 3, 5])
    assert log.add(ids, np.array([True, False, False])) == pytest.approx(1 / 3)
    # Users arrive in another order; 3 is covered now: counts 7:1, 3:1, 5:0.
    assert log.add(np.array([5, 3, 7]), np.array([False, True, False])) == pytest.approx(
        4 / (3 * 2))
    # 5 leaves, 9 arrives (from 0), 7 covered again: counts 3:1, 7:2, 9:0 -> 9 / 15.
    assert log.add(np.array([3, 7, 9]), np.array([False, True, False])) == pytest.approx(
        9 / 15)
    # 5 comes back: it starts from 0 again.  counts 5:1, 7:2 -> 9 / 10.
    assert log.add(np.array([5, 7]), np.array([True, False])) == pytest.approx(9 / 10)
    log.reset()
    assert log.add(np.array([5, 7]), np.array([False, False])) == 0.0


def test_coverage_log_of_the_same_users_every_tick() -> None:
    """Static users come with the same ids every tick (the log's fast path)."""
    log = CoverageLog()
    ids = np.arange(4)
    for covered in ([1, 0, 0, 0], [1, 1, 0, 0], [1, 0, 0, 0]):
        fairness = log.add(ids, np.array(covered, dtype=bool))
    assert fairness == pytest.approx(4**2 / (4 * (9 + 1)))  # counts 3, 1, 0, 0
    # User 3 leaves: the others keep their counts (3, 1, 0).
    assert log.add(np.array([0, 1, 2]), np.zeros(3, dtype=bool)) == pytest.approx(
        4**2 / (3 * 10))
    assert log.add(np.array([0, 1, 2]), np.array([False, False, True])) == pytest.approx(
        5**2 / (3 * 11))


def test_the_world_reports_coverage_every_tick() -> None:
    s = make_settings(world__uavs=2, radio__coverage_radius=200.0,
                      world__takeoff=[[100.0, 100.0], [900.0, 900.0]])
    users = build_user_source(s)
    world = World(s, users)
    tick = world.reset(0)
    xy = tick.users.xy
    by_hand = [int((np.hypot(*(xy - p).T) <= 200.0).sum()) for p in ([100, 100], [900, 900])]
    assert tick.covered.tolist() == by_hand
    covered_once = (np.hypot(*(xy - [100, 100]).T) <= 200) | (np.hypot(*(xy - [900, 900]).T) <= 200)
    assert tick.fairness == pytest.approx(jain_index(covered_once.astype(np.int64)))
    tick = world.step(np.array([[20.0, 0.0], [0.0, 0.0]]))
    assert tick.covered[0] == int((np.hypot(*(xy - [120, 100]).T) <= 200.0).sum())
    users.close()
