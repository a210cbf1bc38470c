"""The SUMO user source: the embedded city, a user's own network, bad input.

Every test runs real SUMO (libsumo, in process) on short warm-ups and episodes; libsumo
holds one simulation per process, so sources are opened and closed one after another.
"""

from __future__ import annotations

import os
import subprocess
import sys
import textwrap
from pathlib import Path

import numpy as np
import pytest

from zuav import registry
from zuav.config import Settings
from zuav.errors import ConfigError, InputError
from zuav.scenarios import build_user_source, city, sumo, sumo_users

pytest.importorskip("libsumo")

WARMUP = 120.0
STEPS = 60


def city_settings(**scenario: object) -> Settings:
    s = Settings()
    s.scenario.name = "city"
    s.scenario.sumo_warmup = WARMUP
    s.run.steps = STEPS
    for k, v in scenario.items():
        setattr(s.scenario, k, v)
    return s


def run(src: sumo.SumoUsers, episode: int, ticks: int) -> list:
    """(ids, xy) of tick 0 .. ticks of `episode`."""
    out = [src.reset(episode)]
    out += [src.step() for _ in range(ticks)]
    return out


def check_inside(users, width: float, height: float) -> None:
    assert users.xy.dtype == np.float64 and users.ids.dtype == np.int64
    assert users.xy.shape == (len(users.ids), 2)
    assert np.all(users.xy >= 0) and np.all(users.xy[:, 0] <= width)
    assert np.all(users.xy[:, 1] <= height)
    assert len(np.unique(users.ids)) == len(users.ids)


@pytest.fixture(scope="module")
def city_run():
    """One city episode, shared by the tests that only read it."""
    with build_user_source(city_settings()) as src:
        ticks = run(src, 0, STEPS)
        assert (src.width, src.height) == (3000.0, 3000.0)
        return ticks


def netgenerate(tmp: Path, name: str, *args: str) -> Path:
    import sumo as sumo_pkg

    out = tmp / name
    env = dict(os.environ, SUMO_HOME=sumo_pkg.SUMO_HOME)
    subprocess.run([str(Path(sumo_pkg.SUMO_HOME) / "bin" / "netgenerate"), *args,
                    "-o", str(out)], check=True, env=env, capture_output=True)
    return out


@pytest.fixture(scope="module")
def tiny_net(tmp_path_factory) -> Path:
    """A 5 x 5 grid, 100 m blocks (a 400 m x 400 m area), 108 km/h roads."""
    return netgenerate(tmp_path_factory.mktemp("net"), "tiny.net.xml", "--grid",
                       "--grid.number", "5", "--grid.length", "100", "--default.speed", "30")


# -- the embedded city ------------------------------------------------------------------

def test_city_needs_no_sumo_home_and_no_sumo_at_import():
    """A fresh interpreter without SUMO_HOME imports zuav without SUMO and runs the city."""
    code = textwrap.dedent("""
        import sys
        import zuav, zuav.scenarios, zuav.scenarios.sumo
        assert "libsumo" not in sys.modules and "traci" not in sys.modules
        from zuav.config import Settings
        from zuav.scenarios import build_user_source
        s = Settings()
        s.scenario.name = "city"
        s.scenario.sumo_warmup = 30.0
        s.run.steps = 5
        src = build_user_source(s)
        n = [len(src.reset(0))] + [len(src.step()) for _ in range(5)]
        src.close()
        print(min(n))
    """)
    env = {k: v for k, v in os.environ.items() if k != "SUMO_HOME"}
    out = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True,
                         text=True, timeout=120, cwd=Path(__file__).resolve().parents[1])
    assert out.returncode == 0, out.stderr
    assert int(out.stdout.split()[-1]) > 0


def test_city_sumo_home_unset_in_process(monkeypatch):
    monkeypatch.delenv("SUMO_HOME", raising=False)
    with sumo.SumoUsers(city.city_net(), warmup=20.0, steps=3) as src:
        assert len(src.reset(0)) > 0
        assert os.environ.get("SUMO_HOME")  # set from the eclipse-sumo wheel


def test_city_users_inside_the_area(city_run):
    assert len(city_run[0]) > 100  # the roads are full after the warm-up
    for users in city_run:
        check_inside(users, 3000.0, 3000.0)


def test_vehicles_enter_and_leave(city_run):
    first, last = set(city_run[0].ids.tolist()), set(city_run[-1].ids.tolist())
    assert last - first, "no vehicle entered"
    assert first - last, "no vehicle left"
    counts = [len(u) for u in city_run]
    assert len(set(counts)) > 1, "the number of users never changed"


def test_vehicles_move(city_run):
    a, b = city_run[0], city_run[10]
    common, ia, ib = np.intersect1d(a.ids, b.ids, return_indices=True)
    assert len(common) > 50
    moved = np.linalg.norm(a.xy[ia] - b.xy[ib], axis=1)
    assert moved.max() > 50.0  # someone drove >= 5 m/s for 10 s
    assert moved.max() <= 10 * 13.89 + 5.0  # nobody above 50 km/h (5 m: lane changes)


def test_city_traffic_is_uneven(city_run):
    """Arterials and the centre carry far more cars than the quiet side streets."""
    xy = np.vstack([u.xy for u in city_run])
    hist, _, _ = np.histogram2d(xy[:, 0], xy[:, 1], bins=6, range=[[0, 3000], [0, 3000]])
    assert hist.max() > 4 * max(hist.min(), 1)
    centre = np.linalg.norm(xy - 1500.0, axis=1) < 750
    assert centre.mean() > 1.5 * np.pi * 750**2 / 3000**2  # the centre is crowded


def test_seeded_runs_repeat_and_differ():
    def trace(seed: int, episode: int) -> list:
        with sumo.SumoUsers(city.city_net(), seed=seed, warmup=60.0, steps=20) as src:
            return run(src, episode, 20)

    def same(a: list, b: list) -> bool:
        return all(np.array_equal(x.ids, y.ids) and np.array_equal(x.xy, y.xy)
                   for x, y in zip(a, b, strict=True))

    base = trace(3, 0)
    assert same(base, trace(3, 0))
    assert not same(base, trace(4, 0))
    assert not same(base, trace(3, 1))


def test_reset_restarts_the_episode_and_state_replays():
    with sumo.SumoUsers(city.city_net(), seed=5, warmup=60.0, steps=30) as src:
        a = run(src, 2, 12)
        src.reset(2)
        for _ in range(7):
            src.step()
        state = src.get_state()
        assert state == {"episode": 2, "tick": 7}
        src.reset(0)  # somewhere else entirely
        src.set_state(state)
        after = [src.step() for _ in range(5)]
    for x, y in zip(a[8:], after, strict=True):
        assert np.array_equal(x.ids, y.ids) and np.array_equal(x.xy, y.xy)


def test_context_reader_sees_the_same_vehicles():
    positions = {}
    for reader in ("direct", "context"):
        with sumo.SumoUsers(city.city_net(), seed=1, warmup=60.0, steps=5,
                            reader=reader) as src:
            users = run(src, 0, 5)[-1]
            positions[reader] = users.xy[np.lexsort(users.xy.T)]
    assert np.array_equal(positions["direct"], positions["context"])


def test_traci_fallback_gives_the_same_users(monkeypatch):
    """Without libsumo, traci runs SUMO in a child process: same traffic, same users."""
    traci = pytest.importorskip("traci")
    positions = {}
    for backend in ("libsumo", "traci"):
        if backend == "traci":
            monkeypatch.setattr(sumo_users, "_sumo_api", lambda: traci)
        with sumo.SumoUsers(city.city_net(), seed=2, warmup=30.0, steps=3) as src:
            assert src.reader == ("direct" if backend == "libsumo" else "context")
            users = run(src, 0, 3)[-1]
            positions[backend] = users.xy[np.lexsort(users.xy.T)]
    assert len(positions["traci"]) > 0
    assert np.array_equal(positions["libsumo"], positions["traci"])


def test_a_new_source_takes_over_the_simulation():
    a = sumo.SumoUsers(city.city_net(), warmup=10.0, steps=5)
    b = sumo.SumoUsers(city.city_net(), seed=1, warmup=10.0, steps=5)
    try:
        a.reset(0)
        b.reset(0)
        with pytest.raises(RuntimeError, match="another SUMO source"):
            a.step()
        b.step()
        a.reset(0)  # a takes it back
        a.step()
        with pytest.raises(RuntimeError, match="another SUMO source"):
            b.step()
    finally:
        a.close()
        b.close()
    with pytest.raises(RuntimeError, match="closed"):
        a.step()
    with pytest.raises(RuntimeError, match="closed"):
        a.reset(0)


# -- the traffic generator (no SUMO) ---------------------------------------------------------

def test_largest_scc():
    # 0 <-> 1 -> 2 <-> 3 <-> 4, 5 alone: {2, 3, 4} is the largest strongly connected part.
    succ = [[1], [0, 2], [3], [2, 4], [3], []]
    assert city.largest_scc(succ) == [2, 3, 4]
    assert city.largest_scc([[1], [2], [0]]) == [0, 1, 2]
    assert city.largest_scc([]) == []


def synthetic_roads() -> city.EdgeTable:
    """40 roads of a 1000 m square: 20 starting at the west border, 20 inside."""
    k = np.arange(40.0)
    start = np.column_stack((np.where(k < 20, 0.0, 300 + 10 * k), 300 + 10 * k))
    return city.EdgeTable(ids=[f"e{i}" for i in range(40)], length=np.full(40, 100.0),
                          lanes=np.ones(40), speed=np.full(40, 13.89), start=start,
                          end=start + 50.0)


def test_make_trips_is_seeded_and_follows_the_knobs():
    roads, box = synthetic_roads(), (0.0, 0.0, 1000.0, 1000.0)

    def trips(seed: int, **knobs: float) -> city.Trips:
        d = dict(vehicles_per_hour=3600.0, border_share=0.5, centre_weight=0.0,
                 max_speed=13.89) | knobs
        return city.make_trips(roads, city.Demand(**d), 0.0, 3600.0, box,
                               np.random.default_rng(seed))

    a, b = trips(1), trips(1)
    assert all(np.array_equal(getattr(a, f), getattr(b, f))
               for f in ("depart", "origin", "destination"))
    assert not np.array_equal(a.origin, trips(2).origin)
    assert 3300 < len(a) < 3900 and np.all(np.diff(a.depart) >= 0)
    assert np.all(a.origin != a.destination)
    assert np.all(a.origin[a.from_border] < 20)  # border trips start at the border
    assert 0.4 < a.from_border.mean() < 0.6
    assert not trips(1, border_share=0.0).from_border.any()


# -- settings -----------------------------------------------------------------------------

def test_settings_accept_the_sumo_scenarios(tiny_net):
    assert city_settings().validate().scenario.name == "city"
    s = Settings()
    s.scenario.name = "sumo"
    s.scenario.sumo_net = str(tiny_net)
    r = sumo.resolve_area(s)
    assert (r.world.width, r.world.height) == (400.0, 400.0)
    assert (s.world.width, s.world.height) == (3000.0, 3000.0)  # not changed in place
    r.validate()
    with pytest.raises(ConfigError, match="resolve_area"):
        build_user_source(s)  # a 3000 m world over a 400 m network
    static = Settings()
    static.scenario.name = "clusters"
    assert registry.resolve_area(static) is static  # a scenario with no area of its own
    assert registry.resolve_area(s).world.width == 400.0  # the SUMO scenarios' own


def test_settings_errors_name_the_key():
    s = Settings()
    s.scenario.name = "sumo"
    with pytest.raises(ConfigError, match="scenario.sumo_net"):
        sumo.resolve_area(s)
    with pytest.raises(ConfigError, match="scenario.sumo_border_share"):
        build_user_source(city_settings(sumo_border_share=1.5))
    with pytest.raises(ConfigError, match="scenario.sumo_demand"):
        build_user_source(city_settings(sumo_demand=0.0))


# -- a user's own network -----------------------------------------------------------------

def sumo_settings(net: Path, routes: Path | str = "") -> Settings:
    s = Settings()
    s.scenario.name = "sumo"
    s.scenario.sumo_net = str(net)
    s.scenario.sumo_routes = str(routes)
    s.scenario.sumo_warmup = 60.0
    s.scenario.sumo_demand = 1800.0
    s.run.steps = 30
    return sumo.resolve_area(s).validate()


def test_own_network_with_generated_traffic(tiny_net):
    with build_user_source(sumo_settings(tiny_net)) as src:
        assert not src.uses_routes
        assert (src.width, src.height) == (400.0, 400.0)
        ticks = run(src, 0, 30)
    assert len(ticks[0]) > 0
    for users in ticks:
        check_inside(users, 400.0, 400.0)
    assert len({len(u) for u in ticks}) > 1


def test_own_network_offset_to_the_origin(tiny_net, tmp_path):
    """A network placed at (1000, 500) keeps its 400 m area, with users in [0, 400]^2."""
    moved = tmp_path / "moved.net.xml"
    netconvert(tiny_net, moved, "--offset.x", "1000", "--offset.y", "500",
               "--offset.disable-normalization")
    area = sumo.net_area(moved)
    assert (area.xmin, area.ymin, area.width, area.height) == (1000.0, 500.0, 400.0, 400.0)
    with sumo.SumoUsers(moved, warmup=60.0, steps=10,
                        demand=city.Demand(1800.0, 0.3, 0.0, 13.89)) as src:
        ticks = run(src, 0, 10)
    assert len(ticks[0]) > 0
    for users in ticks:
        check_inside(users, 400.0, 400.0)


def netconvert(src: Path, out: Path, *args: str) -> None:
    import sumo as sumo_pkg

    env = dict(os.environ, SUMO_HOME=sumo_pkg.SUMO_HOME)
    subprocess.run([str(Path(sumo_pkg.SUMO_HOME) / "bin" / "netconvert"), "-s", str(src),
                    *args, "-o", str(out)], check=True, env=env, capture_output=True)


def test_own_routes_drive_the_traffic(tiny_net, tmp_path):
    routes = tmp_path / "r.rou.xml"
    routes.write_text(
        '<routes>\n'
        '  <vType id="fast" maxSpeed="40"/>\n'
        '  <flow id="f" type="fast" begin="1000" end="1400" period="10" from="A0A1" to="E3E4"/>\n'
        '</routes>\n')
    with build_user_source(sumo_settings(tiny_net, routes)) as src:
        assert src.uses_routes
        ticks = run(src, 0, 30)
        assert 1060.0 <= src.time <= 1091.0  # SUMO began at the first departure
        speeds = [src._api.vehicle.getSpeed(v) for v in src._api.vehicle.getIDList()]
    assert 4 <= len(ticks[0]) <= 8  # one car every 10 s for the 60 s warm-up
    assert max(speeds) <= 13.89 + 1e-6  # the 40 m/s type is capped at 50 km/h


def test_routes_without_vehicles_mean_generated_traffic(tiny_net, tmp_path):
    routes = tmp_path / "types.rou.xml"
    routes.write_text('<routes><vType id="t"/></routes>\n')
    with build_user_source(sumo_settings(tiny_net, routes)) as src:
        assert not src.uses_routes
        assert len(src.reset(0)) > 0


# -- bad input ------------------------------------------------------------------------------

@pytest.fixture(scope="module")
def bad_files(tmp_path_factory, tiny_net) -> dict[str, tuple[Path, Path | None]]:
    d = tmp_path_factory.mktemp("bad")
    garbage = d / "garbage.net.xml"
    garbage.write_bytes(b"\x00\x01 this is not a network \xff")
    csv = d / "users.csv"
    csv.write_text("x,y\n1,2\n")
    routes_as_net = d / "routes.net.xml"
    routes_as_net.write_text("<routes/>\n")
    walkers = netgenerate(d, "walk.net.xml", "--grid", "--grid.number", "3",
                          "--default.allow", "pedestrian")
    unknown = d / "unknown.rou.xml"
    unknown.write_text('<routes><trip id="a" depart="0" from="A0A1" to="Z9Z8"/></routes>\n')
    late_unknown = d / "late.rou.xml"
    late_unknown.write_text(
        '<routes><trip id="a" depart="0" from="A0A1" to="A1A2"/>'
        '<trip id="b" depart="5000" from="nowhere" to="A1A2"/></routes>\n')
    garbage_routes = d / "garbage.rou.xml"
    garbage_routes.write_text("not, xml\n")
    return {
        "missing net": (d / "missing.net.xml", None),
        "directory": (d, None),
        "garbage net": (garbage, None),
        "csv as net": (csv, None),
        "routes as net": (routes_as_net, None),
        "no drivable roads": (walkers, None),
        "missing routes": (tiny_net, d / "missing.rou.xml"),
        "garbage routes": (tiny_net, garbage_routes),
        "net as routes": (tiny_net, tiny_net),
        "unknown edge": (tiny_net, unknown),
        "unknown edge later on": (tiny_net, late_unknown),
    }


@pytest.mark.parametrize("case", [
    "missing net", "directory", "garbage net", "csv as net", "routes as net",
    "no drivable roads", "missing routes", "garbage routes", "net as routes",
    "unknown edge", "unknown edge later on",
])
def test_bad_input_is_one_clear_input_error(bad_files, tiny_net, case):
    net, routes = bad_files[case]
    with pytest.raises(InputError) as err:
        src = build_user_source(sumo_settings_unresolved(net, routes))
        src.close()
    message = str(err.value)
    assert "\n" not in message
    assert str(routes if case.endswith("routes") or "edge" in case else net) in message
    # A failed start leaves the process able to run the next simulation.
    with sumo.SumoUsers(tiny_net, warmup=30.0, steps=2) as src:
        assert len(src.reset(0)) > 0 and len(src.step()) > 0


def sumo_settings_unresolved(net: Path, routes: Path | None) -> Settings:
    s = Settings()
    s.scenario.name = "sumo"
    s.scenario.sumo_net = str(net)
    s.scenario.sumo_routes = str(routes or "")
    try:
        return sumo.resolve_area(s)
    except InputError:
        return s  # build_user_source must reject it the same way


def test_bad_input_messages(bad_files):
    def message(case: str) -> str:
        net, routes = bad_files[case]
        with pytest.raises(InputError) as err:
            sumo.SumoUsers(net, routes, warmup=5.0, steps=2).close()
        return str(err.value)

    assert "does not exist" in message("missing net")
    assert "not XML" in message("garbage net")
    assert "expected <net>" in message("routes as net")
    assert "no roads that cars may use" in message("no drivable roads")
    assert "expected <routes>" in message("net as routes")
    assert "'Z9Z8'" in message("unknown edge") and "not known" in message("unknown edge")
    assert "'nowhere'" in message("unknown edge later on")


def test_no_sumo_is_an_input_error(monkeypatch):
    import builtins

    real_import = builtins.__import__

    def no_sumo(name, *args, **kwargs):
        if name.split(".")[0] in ("libsumo", "traci"):
            raise ImportError(name)
        return real_import(name, *args, **kwargs)

    monkeypatch.setattr(builtins, "__import__", no_sumo)
    with pytest.raises(InputError, match="need SUMO"):
        sumo.SumoUsers(city.city_net())
