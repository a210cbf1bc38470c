"""The world: moves, clipping, the energy of what was flown, batteries, and ticks."""

from __future__ import annotations

import math

import numpy as np
import pytest
from conftest import P_REF

from zuav.model.world import ACTIONS, HOVER, Border

# 16 Ah * 3600 * 22.2 V
FULL = 16 * 3600 * 22.2


def test_actions_are_the_papers_five() -> None:
    assert ACTIONS.tolist() == [[1, 0], [-1, 0], [0, 1], [0, -1], [0, 0]]
    assert HOVER == 4


def test_reset_tick(small_settings, world_factory) -> None:
    s = small_settings(world__uavs=2, world__takeoff=[[100.0, 200.0], [300.0, 400.0]])
    w = world_factory(s, [[100.0, 200.0], [900.0, 900.0], [300.0, 400.0]])
    t = w.reset(3)
    assert t.episode == 3 and t.tick == 0
    assert t.uav_xy.tolist() == [[100.0, 200.0], [300.0, 400.0]]
    assert t.altitude == 120.0
    # Tick 0 reports one step of hovering: dt * P(0) = 168.48 J, nothing flown.
    assert t.energy == pytest.approx([P_REF[0]] * 2, abs=0.01)
    assert t.distance.tolist() == [0.0, 0.0]
    assert t.battery == pytest.approx([FULL, FULL])
    assert t.n_users == 3
    assert t.alive.tolist() == [True, True]


def test_tick_field_shapes(small_settings, world_factory) -> None:
    s = small_settings(world__uavs=3)
    w = world_factory(s, np.random.default_rng(0).uniform(0, 1000, size=(25, 2)))
    for t in (w.reset(0), w.step(w.action_moves([0, 1, 4]))):
        assert t.uav_xy.shape == (3, 2)
        assert t.connected.shape == (3,) and t.connected.dtype == np.int64
        for name in ("energy", "bits", "distance", "battery"):
            assert getattr(t, name).shape == (3,), name
        assert t.users.xy.shape == (25, 2) and t.users.ids.shape == (25,)
        assert t.n_users == 25
        assert t.connected_total == int(t.connected.sum())
        assert 0 <= t.connected_total <= 25
        assert t.alive.shape == (3,) and t.alive.dtype == bool


def test_actions_move_by_step_size(small_settings, world_factory) -> None:
    s = small_settings(world__uavs=5, world__takeoff=[[500.0, 500.0]] * 5)
    w = world_factory(s, [[0.0, 0.0]])
    w.reset(0)
    assert w.action_moves([0, 1, 2, 3, 4]).tolist() == [
        [20, 0], [-20, 0], [0, 20], [0, -20], [0, 0]]
    t = w.step(w.action_moves([0, 1, 2, 3, 4]))
    assert t.tick == 1
    assert t.uav_xy.tolist() == [[520, 500], [480, 500], [500, 520], [500, 480], [500, 500]]
    assert t.distance.tolist() == [20, 20, 20, 20, 0]
    # 20 m in 1 s: P(20) = 176.35 J; hovering: P(0) = 168.48 J.
    assert t.energy == pytest.approx([P_REF[20]] * 4 + [P_REF[0]], abs=0.01)
    assert t.battery == pytest.approx(FULL - t.energy, rel=1e-12)
    assert w.positions.tolist() == t.uav_xy.tolist()


def test_border_clips_and_prices_the_distance_flown(small_settings, world_factory) -> None:
    s = small_settings(world__uavs=4,
                       world__takeoff=[[990.0, 500.0], [1000.0, 0.0], [0.0, 1000.0],
                                       [5.0, 5.0]])
    w = world_factory(s, [[0.0, 0.0]])
    w.reset(0)
    # UAV 0: +20 in x from 990 -> 1000 (10 m flown); UAV 1: -20 in y at y = 0 (stays);
    # UAV 2: -20 in x at x = 0 (stays); UAV 3: -20 in y from 5 -> 0 (5 m flown).
    t = w.step(w.action_moves([0, 3, 1, 3]))
    assert t.uav_xy.tolist() == [[1000, 500], [1000, 0], [0, 1000], [5, 0]]
    assert t.distance.tolist() == [10, 0, 0, 5]
    # P(10) = 125.78, hovering P(0) = 168.48 (not P(20)), P(5) = 143.57.
    assert t.energy == pytest.approx([P_REF[10], P_REF[0], P_REF[0], P_REF[5]], abs=0.01)
    # Pushing outward again from the border: still hovering.
    t = w.step(w.action_moves([0, 3, 1, 3]))
    assert t.uav_xy.tolist() == [[1000, 500], [1000, 0], [0, 1000], [5, 0]]
    assert t.energy == pytest.approx([P_REF[0]] * 4, abs=0.01)


def test_long_displacements_are_scaled_to_the_step_size(small_settings, world_factory) -> None:
    s = small_settings(world__uavs=3, world__takeoff=[[500.0, 500.0]] * 3)
    w = world_factory(s, [[0.0, 0.0]])
    w.reset(0)
    # (30, 40) has length 50 > 20: scaled by 20/50 to (12, 16). (3, 4) has length 5: kept.
    # (-100, 0) -> (-20, 0).
    t = w.step(np.array([[30.0, 40.0], [3.0, 4.0], [-100.0, 0.0]]))
    assert t.uav_xy == pytest.approx(np.array([[512.0, 516.0], [503.0, 504.0], [480.0, 500.0]]))
    assert t.distance == pytest.approx([20.0, 5.0, 20.0])
    assert t.energy == pytest.approx([P_REF[20], P_REF[5], P_REF[20]], abs=0.01)


def test_dt_sets_the_speed(small_settings, world_factory) -> None:
    s = small_settings(world__uavs=1, world__dt=2.0, world__takeoff=[[500.0, 500.0]])
    w = world_factory(s, [[500.0, 500.0]])
    t0 = w.reset(0)
    assert t0.energy == pytest.approx([2 * P_REF[0]], abs=0.02)  # 2 s of hovering: 336.96 J
    t = w.step(w.action_moves([0]))
    # 20 m in 2 s = 10 m/s for 2 s: 2 * 125.78 = 251.56 J.
    assert t.energy == pytest.approx([2 * P_REF[10]], abs=0.02)
    # One user directly below (d = 120 m), no interference:
    # SINR = (1.4248e-5 / 14400) / 1e-16 = 9.8944e6 at the reset tick; after the move
    # d^2 = 20^2 + 14400 = 14800. bits = dt * Bw * log2(1 + SINR).
    sinr0 = 1.4248e-5 / 14400 / 1e-16
    assert t0.bits == pytest.approx([2 * 1e6 * math.log2(1 + sinr0)], rel=1e-9)
    sinr1 = 1.4248e-5 / 14800 / 1e-16
    assert t.bits == pytest.approx([2 * 1e6 * math.log2(1 + sinr1)], rel=1e-9)
    assert t.connected.tolist() == [1]


def test_reset_restores_takeoff_and_battery(small_settings, world_factory) -> None:
    s = small_settings(world__uavs=2, world__takeoff=[[100.0, 100.0], [900.0, 900.0]])
    w = world_factory(s, [[0.0, 0.0]])
    w.reset(0)
    for _ in range(5):
        t = w.step(w.action_moves([0, 2]))
    assert t.uav_xy.tolist() == [[200, 100], [900, 1000]]
    assert (t.battery < FULL).all()
    t = w.reset(1)
    assert t.episode == 1 and t.tick == 0
    assert t.uav_xy.tolist() == [[100, 100], [900, 900]]
    assert t.battery == pytest.approx([FULL, FULL])
    t = w.step(w.action_moves([4, 4]))
    assert t.tick == 1
    assert t.battery == pytest.approx([FULL - P_REF[0]] * 2, abs=0.01)


def test_empty_battery_stops_moving_serving_and_spending(small_settings, world_factory) -> None:
    # 5 mAh at 22.2 V: 0.005 Ah * 3600 * 22.2 = 399.6 J.
    s = small_settings(world__uavs=2, world__takeoff=[[200.0, 500.0], [700.0, 500.0]],
                       energy__battery_mah=5.0)
    battery = 0.005 * 3600 * 22.2
    w = world_factory(s, [[200.0, 500.0], [700.0, 500.0]])
    t = w.reset(0)
    assert t.battery == pytest.approx([battery] * 2)
    assert t.connected.tolist() == [1, 1]
    hover_and_ten = np.array([[0.0, 0.0], [10.0, 0.0]])  # UAV 0 hovers, UAV 1 flies 10 m/s
    # Step 1: 399.6 - 168.48 = 231.12 and 399.6 - 125.78 = 273.82.
    t = w.step(hover_and_ten)
    assert t.battery == pytest.approx([231.12, 273.82], abs=0.02)
    # Step 2: 62.64 and 148.04.
    t = w.step(hover_and_ten)
    assert t.battery == pytest.approx([62.64, 148.04], abs=0.03)
    assert t.connected.tolist() == [1, 1]
    # Step 3: UAV 0 needs 168.48 J but has 62.64 J: it spends what is left and is empty.
    # Its user goes to UAV 1 (at x = 730, d^2 = 530^2 + 120^2, SINR = S / sigma^2 = 4.8e5).
    t = w.step(hover_and_ten)
    assert t.energy == pytest.approx([62.64, P_REF[10]], abs=0.03)
    assert t.battery[0] == 0.0
    assert t.battery[1] == pytest.approx(22.26, abs=0.04)
    assert t.alive.tolist() == [False, True]
    assert t.connected.tolist() == [0, 2]
    assert t.bits[0] == 0.0
    # Step 4: the empty UAV 0 is asked to move but does not, and spends nothing;
    # UAV 1 spends its last 22.26 J and is empty too.
    t = w.step(np.array([[20.0, 0.0], [10.0, 0.0]]))
    assert t.uav_xy.tolist() == [[200, 500], [740, 500]]
    assert t.energy[0] == 0.0
    assert t.energy[1] == pytest.approx(22.26, abs=0.04)
    assert t.distance[0] == 0.0
    assert t.battery.tolist() == [0.0, 0.0]
    assert t.connected.tolist() == [0, 0]
    assert t.bits.tolist() == [0.0, 0.0]
    # Step 5: nobody moves, serves or spends.
    t = w.step(np.array([[20.0, 0.0], [-20.0, 0.0]]))
    assert t.uav_xy.tolist() == [[200, 500], [740, 500]]
    assert t.energy.tolist() == [0.0, 0.0]
    assert t.distance.tolist() == [0.0, 0.0]
    assert t.connected_total == 0
    assert t.alive.tolist() == [False, False]
    # A new episode refills the batteries.
    t = w.reset(1)
    assert t.battery == pytest.approx([battery] * 2)
    assert t.connected.tolist() == [1, 1]


def test_seeded_takeoff_layout_is_inside_and_stable(small_settings, world_factory) -> None:
    s = small_settings(world__uavs=6)
    a = world_factory(s, [[0.0, 0.0]]).reset(0).uav_xy
    b = world_factory(s, [[0.0, 0.0]]).reset(0).uav_xy
    assert a.tolist() == b.tolist()
    # Uniform over the inner 80 %: no UAV starts within 100 m of the 1000 m border.
    assert ((a >= 100.0) & (a <= 900.0)).all()
    s2 = small_settings(world__uavs=6, world__takeoff_seed=8)
    c = world_factory(s2, [[0.0, 0.0]]).reset(0).uav_xy
    assert c.tolist() != a.tolist()


@pytest.mark.parametrize("reflect", [False, True])
def test_a_point_moves_into_the_box_as_an_array_of_points_does(reflect: bool) -> None:
    border = Border((10.0, 20.0, 990.0, 1980.0), reflect)
    rng = np.random.default_rng(3)
    xy = np.vstack([rng.uniform(-200.0, 2200.0, (500, 2)),
                    [[10.0, 20.0], [990.0, 1980.0], [-5.0, 2000.0], [1000.0, 0.0]]])
    whole = border(xy)
    assert [border.point(float(x), float(y)) for x, y in xy] == [tuple(p) for p in whole.tolist()]
    assert border.point(-5.0, 2000.0) == ((25.0, 1960.0) if reflect else (10.0, 1980.0))
