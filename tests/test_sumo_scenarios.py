"""Real SUMO scenarios: .sumocfg files, one-way networks, routes without vehicles,
timelines, windows and scaling (issue 12).

The scenarios are small networks built with SUMO's tools by scripts/make_sumo_tests.py
and shipped in tests/data/sumo/. Every test runs real SUMO (libsumo, in process) with
short warm-ups and few steps.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
from click.testing import CliRunner

from zuav.cli import cli
from zuav.config import Settings
from zuav.errors import ConfigError, InputError
from zuav.scenarios import build_user_source, city, sumo, sumo_users
from zuav.scenarios.sumocfg import parse_time, read_sumocfg, scan_demand

pytest.importorskip("libsumo")

DATA = Path(__file__).parent / "data" / "sumo"
MOTORWAY_NET = DATA / "motorway.net.xml"
MOTORWAY_CFG = DATA / "motorway.sumocfg"
ONEWAY_NET = DATA / "oneway.net.xml"
ONEWAY_CFG = DATA / "oneway.sumocfg"
HALF_CFG = DATA / "oneway_half.sumocfg"
DEMAND = city.Demand(vehicles_per_hour=1800.0, border_share=0.3, centre_weight=0.0,
                     max_speed=30.0)


def run(src: sumo.SumoUsers, episode: int, ticks: int) -> list:
    return [src.reset(episode)] + [src.step() for _ in range(ticks)]


def same(a: list, b: list) -> bool:
    return all(np.array_equal(x.ids, y.ids) and np.array_equal(x.xy, y.xy)
               for x, y in zip(a, b, strict=True))


def cfg_settings(cfg: Path, **scenario: object) -> Settings:
    s = Settings()
    s.scenario.name = "sumo"
    s.scenario.sumo_cfg = str(cfg)
    s.scenario.sumo_warmup = 60.0
    s.run.steps = 20
    for k, v in scenario.items():
        setattr(s.scenario, k, v)
    return sumo.resolve_area(s).validate()


# -- generated demand on any network --------------------------------------------------------

def test_reach_on_a_one_way_chain_and_separate_parts():
    # 0 -> 1 -> 2 (a one-way chain), 3 <-> 4 (a part of its own), 5 alone.
    comp = city.strong_components([[1], [2], [], [4], [3], []])
    assert comp[3] == comp[4] and len({comp[0], comp[1], comp[2], comp[3], comp[5]}) == 5
    assert all(comp[w] < comp[v] for v, ws in enumerate([[1], [2], [], [], [], []]) for w in ws)


def test_generated_trips_on_a_motorway_only_go_where_a_route_exists():
    """Two one-way carriageways with ramps: no two roads are connected both ways, and
    every generated trip's destination is downstream of its origin."""
    with sumo.SumoUsers(MOTORWAY_NET, warmup=90.0, steps=10, demand=DEMAND) as src:
        assert src.mode == "generated"
        table = src._table
        assert table.reach is not None and len(table) == 12
        trips = city.make_trips(table, DEMAND, 0.0, 3600.0, src.area.bounds,
                                np.random.default_rng(1))
        assert len(trips) > 1500  # about 1800 asked, a few dropped
        assert table.reach.reachable(trips.origin, trips.destination).all()
        ids = [table.ids[i] for i in trips.origin]
        assert "CD" not in ids and "BwAw" not in ids  # nothing can be reached from them
        ticks = run(src, 0, 10)
        # Vehicles on both carriageways (y = 0 eastbound, y = 25 westbound).
        ys = np.concatenate([u.xy[:, 1] for u in ticks])
        assert (ys < 15).any() and ((ys > 20) & (ys < 40)).any()
        assert len(ticks[0]) > 5


def test_generated_traffic_on_one_way_streets():
    with sumo.SumoUsers(ONEWAY_NET, warmup=90.0, steps=10, demand=DEMAND) as src:
        ticks = run(src, 0, 10)
    assert len(ticks[0]) > 5
    assert len({len(u) for u in ticks}) > 1 or ticks[0].ids.tolist() != ticks[-1].ids.tolist()


def test_no_route_at_all_is_an_input_error(tmp_path):
    """Roads that lead nowhere: one one-way road only."""
    import subprocess

    import sumo as sumo_pkg

    (tmp_path / "n.nod.xml").write_text(
        '<nodes><node id="a" x="0" y="0"/><node id="b" x="300" y="0"/></nodes>\n')
    (tmp_path / "n.edg.xml").write_text(
        '<edges><edge id="ab" from="a" to="b" numLanes="1" speed="13.9"/></edges>\n')
    net = tmp_path / "one.net.xml"
    subprocess.run([str(Path(sumo_pkg.SUMO_HOME) / "bin" / "netconvert"), "--node-files",
                    str(tmp_path / "n.nod.xml"), "--edge-files", str(tmp_path / "n.edg.xml"),
                    "-o", str(net)], check=True, capture_output=True)
    with pytest.raises(InputError, match="no two roads with a route") as err:
        sumo.SumoUsers(net, warmup=5.0, steps=2)
    assert str(net) in str(err.value)


# -- .sumocfg ---------------------------------------------------------------------------------

def test_read_sumocfg_resolves_files_and_times():
    cfg = read_sumocfg(ONEWAY_CFG)
    assert cfg.net == ONEWAY_NET.resolve()
    assert cfg.routes == ((DATA / "oneway.rou.xml").resolve(),)
    assert cfg.additional == ((DATA / "vtypes.add.xml").resolve(),)
    assert (cfg.begin, cfg.end, cfg.step_length) == (100.0, 1300.0, None)
    assert read_sumocfg(HALF_CFG).step_length == 0.5
    assert parse_time("1:00:05") == 3605.0 and parse_time("triggered") is None


def test_sumocfg_is_read_as_sumo_reads_it(tmp_path):
    """SUMO takes an option's value from `value`, `v` or the element's text, at any depth,
    under its long name, its short one or a synonym (`net`, `routes`, `additional`), in a
    root with a namespace: so does zuav, and a one-letter option goes on as `-x`."""
    (tmp_path / "w.xml").write_text("<x/>")
    cfg = tmp_path / "s.sumocfg"
    cfg.write_text(
        '<configuration xmlns="http://sumo.dlr.de/xsd/sumoConfiguration.xsd">\n'
        f'  <input><net v="{ONEWAY_NET}"/>\n'
        f'    <routes>{DATA / "oneway.rou.xml"}</routes>\n'
        f'    <more><additional value="{DATA / "vtypes.add.xml"}"/></more></input>\n'
        '  <time><b value="100"/><end>1300</end></time>\n'
        '  <w value="w.xml"/><time-to-teleport value="120"/>\n'
        '</configuration>\n')
    c = read_sumocfg(cfg)
    assert (c.net, c.routes, c.additional) == (
        ONEWAY_NET.resolve(), ((DATA / "oneway.rou.xml").resolve(),),
        ((DATA / "vtypes.add.xml").resolve(),))
    assert (c.begin, c.end) == (100.0, 1300.0)
    assert c.command_line() == ["-w", str(tmp_path / "w.xml"), "--time-to-teleport", "120"]
    with build_user_source(cfg_settings(cfg, sumo_warmup=20.0)) as src:
        assert src.mode == "routes" and len(run(src, 0, 2)[-1]) > 0


def test_sumocfg_drops_outputs_and_keeps_other_options(tmp_path):
    (tmp_path / "w.xml").write_text("<x/>")
    cfg = tmp_path / "s.sumocfg"
    cfg.write_text(
        f'<configuration><input><net-file value="{ONEWAY_NET}"/>'
        '<weight-files value="w.xml"/></input>'
        '<output><fcd-output value="fcd.xml"/></output>'
        '<processing><time-to-teleport value="120"/><tripinfo-output value="t.xml"/>'
        '<remote-port value="8813"/></processing>'
        '<time><seed value="3"/></time></configuration>\n')
    c = read_sumocfg(cfg)
    assert c.options == {"weight-files": str(tmp_path / "w.xml"), "time-to-teleport": "120"}


def test_cfg_with_vtypes_in_an_additional_file_runs_its_own_vehicles():
    with build_user_source(cfg_settings(ONEWAY_CFG)) as src:
        assert src.mode == "routes"
        users = run(src, 0, 5)
        api = src._api
        types = {api.vehicle.getTypeID(v) for v in api.vehicle.getIDList()}
        assert src.time == 100.0 + 60.0 + 5.0  # its begin, then the warm-up
        speeds = [api.vehicle.getMaxSpeed(v) for v in api.vehicle.getIDList()]
        args = src._args(1)
    assert types == {"city_car", "city_bus"}
    assert max(speeds) > 11.0  # the types' own speeds (no cap on a config's vehicles)
    assert "--carfollow.model" not in args  # SUMO's default model for types naming none
    assert len(users[0]) > 5
    for u in users:
        assert (u.xy >= 0).all() and (u.xy <= 600).all()


def test_cfg_vclass_filter():
    with build_user_source(cfg_settings(ONEWAY_CFG, sumo_vclasses=["bus"])) as src:
        users = run(src, 0, 5)
        buses = [v for v in src._api.vehicle.getIDList()
                 if src._api.vehicle.getVehicleClass(v) == "bus"]
    assert 0 < len(users[-1]) == len(buses)
    assert users[-1].ids.tolist() == list(range(len(buses)))  # numbered among users only


def test_step_length_half_a_second_is_two_sumo_steps_per_tick():
    with build_user_source(cfg_settings(HALF_CFG)) as src:
        assert src.substeps == 2
        run(src, 0, 4)
        assert src.time == 100.0 + 60.0 + 4.0
        assert src._api.simulation.getDeltaT() == 0.5


def test_step_length_that_does_not_divide_dt_is_refused(tmp_path):
    cfg = tmp_path / "odd.sumocfg"
    cfg.write_text(f'<configuration><input><net-file value="{ONEWAY_NET}"/></input>'
                   '<time><step-length value="0.3"/></time></configuration>\n')
    with pytest.raises(InputError, match="does not divide world.dt") as err:
        build_user_source(cfg_settings(cfg))
    assert str(cfg) in str(err.value)


def test_routes_without_vehicles_get_seeded_vehicles_on_them():
    scan = scan_demand([DATA / "motorway_routes.rou.xml"])
    assert not scan.vehicles and len(scan.route_ids) == 5
    s = cfg_settings(MOTORWAY_CFG, sumo_route_rate=3600.0)
    with build_user_source(s) as src:
        assert src.mode == "flows"
        a = run(src, 0, 5)
        routes = {src._api.vehicle.getRouteID(v) for v in src._api.vehicle.getIDList()}
        b = run(src, 0, 5)
        c = run(src, 1, 5)
    assert routes <= set(scan.route_ids) and len(routes) >= 3
    assert 20 <= len(a[0]) <= 110  # about one a second over 60 s, most still driving
    assert same(a, b) and not same(a, c)


def test_timeline_windows_and_replay():
    s = cfg_settings(ONEWAY_CFG)
    with build_user_source(s) as src:
        # (1300 - 100 - 60) // 20 windows of 20 s; episode e begins at 100 + 20 e.
        assert src.windows == 57
        assert [src.window_begin(e) for e in (0, 1, 57)] == [100.0, 120.0, 100.0]
        src.reset(3)
        assert src.time == 100.0 + 60.0 + 60.0
    with build_user_source(cfg_settings(ONEWAY_CFG, traffic="replay")) as src:
        a, b = run(src, 0, 3), run(src, 4, 3)
        assert src.time == 100.0 + 60.0 + 3.0
    assert same(a, b)


def test_a_scenario_shorter_than_an_episode_cuts_the_steps():
    s = Settings()
    s.scenario.name = "sumo"
    s.scenario.sumo_cfg = str(ONEWAY_CFG)
    s.scenario.sumo_warmup = 200.0
    s.run.steps = 5000
    assert sumo.resolve_area(s).run.steps == 1300 - 100 - 200
    s.scenario.sumo_warmup = 1300.0
    with pytest.raises(InputError, match="no longer than the warm-up"):
        sumo.resolve_area(s)


def test_replay_of_generated_traffic():
    with sumo.SumoUsers(ONEWAY_NET, warmup=60.0, steps=3, demand=DEMAND,
                        traffic="replay") as src:
        assert same(run(src, 0, 3), run(src, 2, 3))


# -- the area: window and scale -----------------------------------------------------------

def test_window_and_scale():
    s = cfg_settings(ONEWAY_CFG, window=[150.0, 150.0, 450.0, 350.0])
    assert (s.world.width, s.world.height) == (300.0, 200.0)
    with build_user_source(s) as src:
        users = run(src, 0, 5)
    assert any(len(u) for u in users)
    for u in users:
        assert (u.xy >= 0).all() and (u.xy[:, 0] <= 300).all() and (u.xy[:, 1] <= 200).all()
    s = Settings()
    s.scenario.name, s.scenario.sumo_cfg, s.scenario.fit = "sumo", str(ONEWAY_CFG), "scale"
    s.scenario.sumo_warmup, s.run.steps = 60.0, 5
    s.world.width = s.world.height = 1000.0
    r = sumo.resolve_area(s).validate()
    assert (r.world.width, r.world.height) == (1000.0, 1000.0)
    with build_user_source(r) as src:
        scaled = run(src, 0, 5)
    with build_user_source(cfg_settings(ONEWAY_CFG)) as src:
        plain = run(src, 0, 5)
    for a, b in zip(scaled, plain, strict=True):
        assert np.allclose(a.xy, b.xy * 1000.0 / 600.0)


def test_city_scaled_into_a_smaller_area():
    s = Settings()
    s.scenario.name, s.scenario.fit = "city", "scale"
    s.scenario.sumo_warmup, s.run.steps = 30.0, 2
    s.world.width = s.world.height = 1000.0
    r = sumo.resolve_area(s).validate()
    with build_user_source(r) as src:
        assert (src.width, src.height) == (1000.0, 1000.0)
        u = src.reset(0)
    assert len(u) > 10 and u.xy.max() <= 1000.0 and u.xy.max() > 700.0


def test_settings_errors_name_the_key():
    for key, value in (("traffic", "sometimes"), ("fit", "stretch"),
                       ("window", [1.0, 2.0, 0.0, 5.0]), ("sumo_route_rate", 0.0)):
        s = Settings()
        setattr(s.scenario, key, value)
        with pytest.raises(ConfigError, match=f"scenario.{key}"):
            s.validate()
    s = Settings()
    s.scenario.sumo_cfg, s.scenario.sumo_net = "a.sumocfg", "b.net.xml"
    with pytest.raises(ConfigError, match="scenario.sumo_cfg"):
        s.validate()
    s = Settings()
    s.scenario.name, s.scenario.sumo_cfg = "sumo", str(ONEWAY_CFG)
    s.scenario.sumo_vclasses = ["passenger", "pasenger"]
    with pytest.raises(ConfigError, match="scenario.sumo_vclasses.*pasenger"):
        sumo.resolve_area(s)


# -- bad input at the command line --------------------------------------------------------

@pytest.fixture
def bad_cfgs(tmp_path: Path) -> dict[str, list[str]]:
    d = tmp_path / "in"
    d.mkdir()
    (d / "missing.sumocfg").write_text(
        '<configuration><input><net-file value="nowhere.net.xml"/></input></configuration>\n')
    (d / "garbage.sumocfg").write_text("this is not xml <<<\n")
    (d / "unknown.rou.xml").write_text(
        '<routes><vehicle id="v" type="lorry" depart="0">'
        '<route edges="A0B0 B0C0"/></vehicle></routes>\n')
    (d / "unknown_type.sumocfg").write_text(
        f'<configuration><input><net-file value="{ONEWAY_NET}"/>'
        '<route-files value="unknown.rou.xml"/></input></configuration>\n')
    return {
        "missing file": ["--sumo-cfg", str(d / "missing.sumocfg")],
        "not xml": ["--sumo-cfg", str(d / "garbage.sumocfg")],
        "unknown vtype": ["--sumo-cfg", str(d / "unknown_type.sumocfg")],
        "window outside": ["--sumo-cfg", str(ONEWAY_CFG),
                           "--set", "scenario.window=[0, 0, 5000, 5000]"],
        "missing cfg": ["--sumo-cfg", str(d / "nope.sumocfg")],
    }


@pytest.mark.parametrize("case", ["missing file", "not xml", "unknown vtype",
                                  "window outside", "missing cfg"])
def test_bad_scenarios_are_one_line_exit_2_and_write_nothing(bad_cfgs, tmp_path, case,
                                                             monkeypatch):
    cwd = tmp_path / "cwd"
    cwd.mkdir()
    monkeypatch.chdir(cwd)
    out = tmp_path / "out"
    r = CliRunner().invoke(cli, ["sim", "--out", str(out), "--quiet", "--uavs", "2",
                                 "--steps", "3", "--episodes", "1", *bad_cfgs[case]])
    assert r.exit_code == 2, r.output
    assert r.exception is None or isinstance(r.exception, SystemExit)
    lines = r.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("zuav: error: ") and "Traceback" not in r.stderr
    named = {"missing file": "missing.sumocfg", "not xml": "garbage.sumocfg",
             "unknown vtype": "unknown_type.sumocfg", "window outside": "oneway.net.xml",
             "missing cfg": "nope.sumocfg"}[case]
    assert named in lines[0]
    if case == "unknown vtype":
        assert "lorry" in lines[0]
    assert not out.exists() and list(cwd.iterdir()) == []


def test_sim_runs_a_sumocfg_and_records_its_absolute_path(tmp_path, monkeypatch):
    monkeypatch.chdir(DATA)
    out = tmp_path / "run"
    r = CliRunner().invoke(cli, ["sim", "--sumo-cfg", "motorway.sumocfg", "--uavs", "2",
                                 "--episodes", "1", "--steps", "5", "--quiet", "--out",
                                 str(out), "--set", "scenario.sumo_warmup=30",
                                 "--set", "agent.hidden=[8]", "--set", "agent.batch_size=4"])
    assert r.exit_code == 0, r.output
    saved = Settings.load(out / "config.toml")
    assert saved.scenario.sumo_cfg == str(MOTORWAY_CFG.resolve())
    assert (saved.world.width, saved.world.height) == (2000.0, 500.0)
    lines = [json.loads(x) for x in (out / "episodes.jsonl").read_text().splitlines()]
    assert len(lines) == 1


# -- zuav up runs the same scenario as zuav sim ------------------------------------------------

UP_ARGS = ["--uavs", "2", "--episodes", "2", "--steps", "8",
           "--set", "scenario.sumo_warmup=30", "--set", "scenario.sumo_route_rate=3600",
           "--set", "agent.batch_size=4", "--set", "agent.hidden=[8]",
           "--set", "agent.target_update=5"]


@pytest.mark.slow
@pytest.mark.parametrize("cfg", [MOTORWAY_CFG, ONEWAY_CFG], ids=["routes-only", "vtypes"])
def test_up_writes_the_same_episodes_as_sim_on_a_sumocfg(tmp_path: Path, up_runs,
                                                         cfg: Path) -> None:
    """Both runners, on a motorway whose routes file has no vehicles and on a grid whose
    vehicle types are in an additional file (two windows of its timeline)."""
    from meshrun import sim

    args = ["--sumo-cfg", str(cfg), *UP_ARGS]
    run = up_runs(tmp_path / "up", *args)
    rc, _, err = run.wait(timeout=240)
    assert rc == 0, err[-3000:]
    assert run.members() == [], "processes left behind"
    expected = sim(tmp_path / "sim", *args)
    assert len(expected) == 2
    assert (tmp_path / "up" / "episodes.jsonl").read_bytes() == \
        (tmp_path / "sim" / "episodes.jsonl").read_bytes()


def test_eval_flies_the_policies_over_another_sumocfg(tmp_path):
    train = tmp_path / "train"
    args = ["--uavs", "2", "--episodes", "1", "--steps", "4", "--quiet",
            "--set", "scenario.sumo_warmup=20", "--set", "agent.hidden=[8]",
            "--set", "agent.batch_size=4"]
    r = CliRunner().invoke(cli, ["sim", "--sumo-cfg", str(ONEWAY_CFG), "--out", str(train),
                                 *args])
    assert r.exit_code == 0, r.output
    out = tmp_path / "eval"
    r = CliRunner().invoke(cli, ["eval", str(train), "--episodes", "1", "--quiet", "--out",
                                 str(out), "--sumo-cfg", str(MOTORWAY_CFG)])
    assert r.exit_code == 0, r.output
    s = Settings.load(out / "config.toml")
    assert s.scenario.sumo_cfg == str(MOTORWAY_CFG.resolve())
    assert (s.world.width, s.world.height) == (2000.0, 500.0)
    assert all(0 <= x <= 2000 and 0 <= y <= 500 for x, y in s.world.takeoff)
    assert len((out / "episodes.jsonl").read_text().splitlines()) == 1


# -- published scenarios that come with SUMO -----------------------------------------------

def game_cfg(name: str) -> Path:
    import sumo as sumo_pkg

    path = Path(sumo_pkg.SUMO_HOME) / "tools" / "game" / f"{name}.sumocfg"
    if not path.exists():
        pytest.skip(f"this SUMO has no {path}")
    return path


@pytest.mark.parametrize("name", ["ramp", "fkk_in"])
def test_published_scenarios_run(name):
    """SUMO's own game scenarios: a motorway ramp and Ingolstadt (traffic lights in an
    additional file), step lengths of 0.2 s, outputs in an additional file."""
    cfg = game_cfg(name)
    before = sorted(p.name for p in cfg.parent.iterdir())
    with build_user_source(cfg_settings(cfg, sumo_warmup=30.0)) as src:
        assert src.substeps == 5
        users = run(src, 0, 5)
    assert len(users[-1]) > 0
    assert sorted(p.name for p in cfg.parent.iterdir()) == before  # no tlsstate/netstate


def test_additional_outputs_are_not_written(tmp_path):
    (tmp_path / "out.add.xml").write_text(
        '<additional><edgeData id="d" file="edges.xml"/>'
        '<vType id="city_car" vClass="passenger"/><vType id="city_bus" vClass="bus"/>'
        '</additional>\n')
    cfg = tmp_path / "c.sumocfg"
    cfg.write_text(f'<configuration><input><net-file value="{ONEWAY_NET}"/>'
                   f'<route-files value="{DATA / "oneway.rou.xml"}"/>'
                   '<additional-files value="out.add.xml"/></input>'
                   '<time><begin value="100"/></time></configuration>\n')
    with build_user_source(cfg_settings(cfg, sumo_warmup=10.0)) as src:
        run(src, 0, 3)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["c.sumocfg", "out.add.xml"]


def test_trips_stay_within_the_part_of_the_network_they_start_in():
    """Two separate two-way streets (parts 0 and 1): no trip crosses from one to the other."""
    k = np.arange(4.0)
    start = np.column_stack((100 + 200 * k, np.full(4, 500.0)))
    reach = city.Reach(comp=np.array([0, 0, 1, 1]), bits=[0b01, 0b10])
    table = city.EdgeTable(ids=["a", "b", "c", "d"], length=np.full(4, 100.0),
                           lanes=np.ones(4), speed=np.full(4, 13.89), start=start,
                           end=start + 50.0, reach=reach)
    trips = city.make_trips(table, DEMAND, 0.0, 3600.0, (0.0, 0.0, 1000.0, 1000.0),
                            np.random.default_rng(3))
    assert len(trips) > 1500
    assert np.array_equal(trips.origin // 2, trips.destination // 2)
    assert set(trips.origin.tolist()) == {0, 1, 2, 3}


def test_persons_are_not_users(tmp_path):
    (tmp_path / "p.rou.xml").write_text(
        '<routes><vType id="car" vClass="passenger"/>'
        '<vehicle id="v" type="car" depart="0"><route edges="A0B0 B0C0 C0D0"/></vehicle>'
        + "".join(f'<person id="p{k}" depart="{k}"><walk edges="B2B1 B1B0"/></person>'
                  for k in range(20))
        + '</routes>\n')
    cfg = tmp_path / "p.sumocfg"
    cfg.write_text(f'<configuration><input><net-file value="{ONEWAY_NET}"/>'
                   '<route-files value="p.rou.xml"/></input></configuration>\n')
    with build_user_source(cfg_settings(cfg, sumo_warmup=10.0)) as src:
        users = src.reset(0)
        assert len(src._api.person.getIDList()) > 5
    assert len(users) == 1


def test_config_options_zuav_also_sets_are_given_once(tmp_path):
    """A config's own ignore-route-errors and max-depart-delay stay (A10KW has one), and
    where zuav sets the same option for generated trips, zuav's replaces it."""
    cfg = tmp_path / "o.sumocfg"
    cfg.write_text(f'<configuration><input><net-file value="{ONEWAY_NET}"/></input>'
                   '<processing><ignore-route-errors value="true"/>'
                   '<max-depart-delay value="30"/></processing></configuration>\n')
    c = read_sumocfg(cfg)
    assert c.options == {"ignore-route-errors": "true", "max-depart-delay": "30"}
    assert c.command_line(without={"max-depart-delay"}) == ["--ignore-route-errors", "true"]
    with build_user_source(cfg_settings(cfg, sumo_warmup=20.0)) as src:
        assert src.mode == "generated" and len(run(src, 0, 2)[-1]) > 0


def test_sumo_routes_with_routes_only_on_a_motorway():
    """--sumo-net with --sumo-routes naming a routes-only file: seeded vehicles on them."""
    s = Settings()
    s.scenario.name, s.scenario.sumo_net = "sumo", str(MOTORWAY_NET)
    s.scenario.sumo_routes = str(DATA / "motorway_routes.rou.xml")
    s.scenario.sumo_warmup, s.run.steps = 60.0, 5
    s = sumo.resolve_area(s).validate()
    with build_user_source(s) as src:
        assert src.mode == "flows" and not src.uses_routes
        users = run(src, 0, 5)
        speeds = [src._api.vehicle.getMaxSpeed(v) for v in src._api.vehicle.getIDList()]
    assert len(users[0]) > 10
    assert max(speeds) <= s.scenario.sumo_max_speed + 1e-6  # zuav's car type


def test_quiet_copy_keeps_inputs_and_resolves_their_files(tmp_path):
    from zuav.scenarios.sumocfg import quiet_additional

    add = tmp_path / "a.add.xml"
    add.write_text('<additional><e1Detector id="d" lane="x_0" pos="1" file="d.xml"/>'
                   '<rerouter id="r" edges="x" file="reroute.xml"/>'
                   '<calibrator id="c" edge="x" pos="0" output="c.xml"/></additional>\n')
    out = tmp_path / "q"
    out.mkdir()
    copy = quiet_additional(add, out)
    text = copy.read_text()
    assert copy.parent == out and "e1Detector" not in text and "c.xml" not in text
    assert f'file="{tmp_path / "reroute.xml"}"' in text
    plain = tmp_path / "types.add.xml"
    plain.write_text('<additional><vType id="t"/></additional>\n')
    assert quiet_additional(plain, out) == plain


@pytest.mark.parametrize(("command", "case", "named"), [
    ("up", "unknown vtype", "unknown_type.sumocfg"),  # up builds the source first
    ("config", "not xml", "garbage.sumocfg"),         # config only reads the files' heads
])
def test_other_runners_refuse_a_bad_sumocfg_the_same_way(bad_cfgs, tmp_path, command, case,
                                                          named, monkeypatch):
    monkeypatch.chdir(tmp_path)
    out = ["--out", str(tmp_path / "out")] if command == "up" else []
    r = CliRunner().invoke(cli, [command, *out, *bad_cfgs[case]])
    assert r.exit_code == 2, r.output
    lines = r.stderr.strip().splitlines()
    assert len(lines) == 1 and named in lines[0] and "Traceback" not in r.stderr
    assert not (tmp_path / "out").exists() and not (tmp_path / "runs").exists()


def test_traci_fallback_runs_a_sumocfg_alike(monkeypatch):
    traci = pytest.importorskip("traci")
    positions = {}
    for backend in ("libsumo", "traci"):
        if backend == "traci":
            monkeypatch.setattr(sumo_users, "_sumo_api", lambda: traci)
        with sumo.SumoUsers(cfg=HALF_CFG, warmup=20.0, steps=3) as src:
            users = run(src, 0, 3)[-1]
            positions[backend] = users.xy[np.lexsort(users.xy.T)]
    assert len(positions["traci"]) > 0
    assert np.array_equal(positions["libsumo"], positions["traci"])


def test_a_bounded_scan_stops_at_the_first_vehicle(tmp_path):
    """With a config's begin and end known, a routes file is read only to its first
    vehicle (here a broken tail shows the rest was never read)."""
    f = tmp_path / "big.rou.xml"
    f.write_text('<routes><route id="r" edges="A0B0"/><vehicle id="v" depart="5" route="r"/>'
                 '<vehicle id="w" depart="9" route="r" <<< broken')
    scan = scan_demand([f], full=False)
    assert scan.vehicles and scan.first == 5.0 and scan.route_ids == ("r",)
    with pytest.raises(InputError, match="not XML"):
        scan_demand([f])
