"""SUMO vehicles as users: a `UserSource` backed by an in-process SUMO (libsumo).

Two scenarios use it:

- ``city``: the embedded 3 km x 3 km city (`zuav.scenarios.city`), with seeded traffic
  drawn afresh for every episode;
- ``sumo``: the user's own network (``scenario.sumo_net``) with the user's routes
  (``scenario.sumo_routes``), or a SUMO configuration (``scenario.sumo_cfg``, read by
  `zuav.scenarios.sumocfg`) with its net, route and additional files, begin, end, step
  length and options.

Traffic comes from one of three places (`SumoUsers.mode`): the files' own vehicles
("routes"); seeded vehicles on the named routes of files that have routes and no
vehicles ("flows", ``scenario.sumo_route_rate`` per hour); or seeded trips like the
city's ("generated"), drawn between roads with a route from one to the other, on any
network (one-way carriageways, several parts: `city.Reach`).

The network's bounding box (its ``convBoundary``), or ``scenario.window``, is the area,
shifted so that it starts at (0, 0), in metres (``scenario.fit = "bbox"``) or scaled into
the world's width and height ("scale"): `resolve_area` copies its size into
``settings.world`` (call it before the settings are validated and resolved, since the
take-off layout depends on the area), and `from_settings` refuses settings whose world
does not match the network.

Episodes. Every episode is a fresh simulation: `SumoUsers.reset` (re)starts SUMO with a
seed drawn from (run seed, episode) and, for generated traffic, trips drawn from the same
pair; it simulates ``scenario.sumo_warmup`` seconds so the roads fill, and that moment is
the episode's tick 0. Each `step` is one SUMO step of ``world.dt`` seconds (or several,
when a configuration's step length divides dt). The same (seed, episode) therefore always
gives the same vehicles at the same places, whatever ran before; `get_state` is just
(episode, tick) and `set_state` replays to it. With the files' own vehicles, episodes are
consecutive windows of the scenario's timeline (`SumoUsers.window_begin`). With
``scenario.traffic = "replay"`` every episode runs episode 0's traffic.

Users. The users at a tick are the vehicles SUMO has in the network (vehicle.getIDList),
with positions inside the area (and, with ``scenario.sumo_vclasses``, of those
classes); vehicles still waiting to enter or already arrived are not users, nor are
persons and containers. SUMO's vehicle ids become ints in order of first sight within an episode
(0, 1, 2, ...): stable while the vehicle is there, never reused in the episode.

Speed. Every tick reads every vehicle's position. With libsumo (in process) one call per
vehicle is the fastest way measured (``scripts/bench_sumo.py``): a subscription costs
extra time inside each SUMO step and the same Python work to unpack. Over traci (a socket
to a SUMO process, used only when libsumo cannot be imported) one context subscription
on the whole simulation replaces thousands of round trips.

libsumo runs one simulation per process. A `SumoUsers` holds it from `reset` until
`close`, or until another `SumoUsers` in the process is built or reset, which stops this
one (its `step` then raises until it is reset again); so sources can be used one after
another in a process.

Nothing here imports SUMO at module import: a missing SUMO is an `InputError` when a SUMO
scenario is built. SUMO_HOME is set from the ``eclipse-sumo`` package when unset.
"""

from __future__ import annotations

import dataclasses
import math
from pathlib import Path

from zuav.config import ScenarioSettings, Settings
from zuav.errors import ConfigError, InputError
from zuav.scenarios import city
from zuav.scenarios.sumo_users import (  # noqa: F401 - re-exported: SumoUsers and its area
    AREA_MARGIN,
    MAX_DEPART_DELAY,
    TRAFFIC_MODES,
    VCLASSES,
    NetArea,
    SumoUsers,
    _bounded,
    demand_from,
    net_area,
    timeline,
    window_area,
)
from zuav.scenarios.sumocfg import (
    SumoConfig,
    read_sumocfg,
    scan_demand,
)

# -- from settings ------------------------------------------------------------------------

def net_path(settings: Settings) -> Path:
    """The network a SUMO scenario runs on: the city, scenario.sumo_net or the cfg's."""
    sc = settings.scenario
    if sc.name == "city":
        return city.city_net()
    if sc.name == "sumo":
        if sc.sumo_cfg:
            return read_sumocfg(sc.sumo_cfg).net
        if not sc.sumo_net:
            raise ConfigError("scenario.sumo_net (or scenario.sumo_cfg) is required when "
                              "scenario.name = 'sumo' (a SUMO .net.xml or .sumocfg file)")
        return Path(sc.sumo_net).expanduser()
    raise ValueError(f"scenario {sc.name!r} is not a SUMO scenario")


def _inputs_of(settings: Settings) -> tuple[Path, list[Path], list[Path], SumoConfig | None]:
    sc = settings.scenario
    if sc.name == "sumo" and sc.sumo_cfg:
        cfg = read_sumocfg(sc.sumo_cfg)
        return cfg.net, list(cfg.routes), list(cfg.additional), cfg
    routes = [Path(sc.sumo_routes).expanduser()] if sc.name == "sumo" and sc.sumo_routes else []
    return net_path(settings), routes, [], None


def _area_of(settings: Settings, net: Path) -> NetArea:
    return window_area(net_area(net), settings.scenario.window, net)


def resolve_area(settings: Settings) -> Settings:
    """Settings whose world area is the SUMO scenario's (`registry.Scenario.area` of the
    SUMO scenarios: `registry.resolve_area` calls it for them alone).

    With ``scenario.fit = "bbox"`` the network's bounding box, or ``scenario.window``,
    is the area: its size goes into world.width and world.height (with "scale" they
    stay, and the area is scaled into them). When a SUMO config's own vehicles run on a
    timeline (begin to end) shorter than the warm-up plus an episode, ``run.steps`` is
    cut to what the timeline holds (the episode ends where the scenario does).

    Call this before `Settings.validate` and `Settings.resolved`, since take-off
    positions are checked against (and drawn inside) the area. Raises InputError for an
    unusable network, config, routes file or window.
    """
    _check_vclasses(settings.scenario)
    net, routes, additional, cfg = _inputs_of(settings)
    area = _area_of(settings, net)
    world = settings.world
    if settings.scenario.fit != "scale":
        world = dataclasses.replace(world, width=area.width, height=area.height)
    run = settings.run
    if cfg is not None and cfg.end is not None:  # an explicit end: SUMO would stop there
        scan = scan_demand(routes, additional, full=not _bounded(cfg))
        begin, end = timeline(scan, cfg, cfg.step_length or world.dt)
        warmup = settings.scenario.sumo_warmup
        if scan.vehicles and end is not None and warmup + run.steps * world.dt > end - begin:
            room = math.floor((end - begin - warmup) / world.dt + 1e-9)
            if room < 1:
                raise InputError(
                    f"SUMO config {cfg.path} lasts {end - begin:g} s ({begin:g}-{end:g} s), "
                    f"no longer than the warm-up of {warmup:g} s: set a shorter "
                    "scenario.sumo_warmup, e.g. --set scenario.sumo_warmup=60")
            run = dataclasses.replace(run, steps=room)
    return dataclasses.replace(settings, world=world, run=run)


def _check_vclasses(sc: ScenarioSettings) -> None:
    unknown = [v for v in sc.sumo_vclasses if v not in VCLASSES]
    if unknown:
        raise ConfigError(f"scenario.sumo_vclasses has unknown SUMO vehicle classes "
                          f"{unknown} (SUMO's: {', '.join(sorted(VCLASSES))})")


def from_settings(settings: Settings) -> SumoUsers:
    """The SUMO user source of a 'city' or 'sumo' scenario.

    `settings` must already have the scenario's area (and steps) (see `resolve_area`).
    """
    sc, w = settings.scenario, settings.world
    demand = demand_from(sc)
    _check_vclasses(sc)
    net, routes, additional, cfg = _inputs_of(settings)
    area = _area_of(settings, net)
    scan_demand(routes, additional, full=not _bounded(cfg))  # bad files before the area
    fit = (w.width, w.height) if sc.fit == "scale" else None
    if fit is None and not (math.isclose(w.width, area.width, rel_tol=1e-9, abs_tol=1e-6)
                            and math.isclose(w.height, area.height, rel_tol=1e-9,
                                             abs_tol=1e-6)):
        raise ConfigError(
            f"world.width x world.height ({w.width:g} x {w.height:g} m) must be the SUMO "
            f"network's area ({area.width:g} x {area.height:g} m): apply "
            "zuav.scenarios.sumo.resolve_area to the settings first")
    common = dict(seed=settings.run.seed, steps=settings.run.steps, dt=w.dt,
                  warmup=sc.sumo_warmup, demand=demand, traffic=sc.traffic,
                  window=list(sc.window) or None, fit=fit,
                  vclasses=tuple(sc.sumo_vclasses), route_rate=sc.sumo_route_rate)
    if cfg is not None:
        return SumoUsers(cfg=cfg, speed_cap=None, **common)
    return SumoUsers(net, routes[0] if routes else None, **common)


def warmup_note(settings: Settings) -> str | None:
    """What the first tick of each episode waits for (`registry.Scenario.first_tick` of
    the SUMO scenarios): SUMO's warm-up of its traffic, if any."""
    w = settings.scenario.sumo_warmup
    return f"SUMO warms up {w:g} s of traffic before each episode's first tick" if w > 0 else None
