"""`SumoUsers`: one SUMO simulation's life as a `UserSource` (start, warm-up, steps, vehicles
in and out, state for resume), the only code that touches libsumo, and the network's
area it serves (`NetArea`). What the scenarios are and how settings build one:
`zuav.scenarios.sumo`."""

from __future__ import annotations

import contextlib
import dataclasses
import io
import math
import shutil
import subprocess
import tempfile
import weakref
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from zuav.config import ScenarioSettings
from zuav.errors import ConfigError, InputError
from zuav.model.users import Users
from zuav.scenarios import city
from zuav.scenarios.sumo_api import (
    _close_quietly,
    _constants,
    _is_libsumo,
    _StderrCapture,
    _sumo_api,
    _sumo_binary,
    _sumo_message,
)
from zuav.scenarios.sumocfg import (
    DemandScan,
    SumoConfig,
    quiet_additional,
    read_sumocfg,
    readable,
    scan_demand,
    xml_events,
)

AREA_MARGIN = 20.0
"""Vehicles up to this many metres outside the area (lanes drawn beside the outermost
road centre lines) are clipped onto its border; vehicles farther out are not users."""
MAX_DEPART_DELAY = 120.0
"""Generated trips that cannot enter the network for this many seconds are dropped."""
_VEHICLE_TAGS = frozenset({"vehicle", "trip", "flow"})


# -- networks and routes files ------------------------------------------------------------

@dataclass(frozen=True)
class NetArea:
    """A network's bounding box (convBoundary), network coordinates."""

    xmin: float
    ymin: float
    xmax: float
    ymax: float

    @property
    def width(self) -> float:
        return max(self.xmax - self.xmin, 1.0)

    @property
    def height(self) -> float:
        return max(self.ymax - self.ymin, 1.0)

    @property
    def bounds(self) -> tuple[float, float, float, float]:
        return (self.xmin, self.ymin, self.xmax, self.ymax)


_readable = readable
_xml_events = xml_events


def net_area(path: str | Path) -> NetArea:
    """The bounding box of a SUMO network file, read from its head (no SUMO needed)."""
    p = Path(path)
    what = "SUMO network"
    with _xml_events(p, what, ("start",)) as events:
        for depth, (_, elem) in enumerate(events):
            if depth == 0 and elem.tag != "net":
                raise InputError(f"{what} {p} is not a SUMO network: its root element is "
                                 f"<{elem.tag}>, expected <net> (a .net.xml file)")
            if elem.tag == "location":
                box = elem.get("convBoundary", "")
                try:
                    xmin, ymin, xmax, ymax = (float(v) for v in box.split(","))
                except ValueError:
                    raise InputError(f"{what} {p} has a malformed convBoundary "
                                     f"{box!r}") from None
                if not all(map(math.isfinite, (xmin, ymin, xmax, ymax))) or (
                        xmax < xmin or ymax < ymin):
                    raise InputError(f"{what} {p} has an empty convBoundary {box!r}")
                return NetArea(xmin, ymin, xmax, ymax)
            if elem.tag in ("edge", "junction"):
                break
    raise InputError(f"{what} {p} has no <location convBoundary=...>: not a network "
                     "written by netconvert / netgenerate")


def window_area(area: NetArea, window: list[float] | tuple[float, ...] | None,
                net: Path) -> NetArea:
    """The part of a network's box that is the area: `window` (x0, y0, x1, y1, network
    coordinates) or, when empty, the whole box. InputError if it is not inside."""
    if not window:
        return area
    x0, y0, x1, y1 = (float(v) for v in window)
    tol = 1e-6
    if not (area.xmin - tol <= x0 < x1 <= area.xmax + tol
            and area.ymin - tol <= y0 < y1 <= area.ymax + tol):
        raise InputError(
            f"scenario.window ({x0:g}, {y0:g}, {x1:g}, {y1:g}) is not inside SUMO network "
            f"{net}, whose box is ({area.xmin:g}, {area.ymin:g}, {area.xmax:g}, "
            f"{area.ymax:g})")
    return NetArea(x0, y0, x1, y1)


# -- the source -----------------------------------------------------------------------

class _IdMap(dict):
    """SUMO vehicle id -> int, numbered in order of first sight."""

    def __missing__(self, key: str) -> int:
        value = self[key] = len(self)
        return value


class _FilteredIdMap(dict):
    """Like _IdMap, for the vehicles whose vClass is a user's; the others map to -1."""

    def __init__(self, vclass_of: Any, vclasses: frozenset[str]) -> None:
        super().__init__()
        self._vclass_of, self._vclasses, self._next = vclass_of, vclasses, 0

    def __missing__(self, key: str) -> int:
        if self._vclass_of(key) in self._vclasses:
            value, self._next = self._next, self._next + 1
        else:
            value = -1
        self[key] = value
        return value


_ACTIVE: SumoUsers | None = None
"""The source that holds this process's one SUMO simulation, if any."""

VCLASSES = frozenset((
    "private emergency authority army vip pedestrian passenger hov taxi bus coach delivery "
    "truck trailer motorcycle moped bicycle evehicle tram rail_urban rail rail_electric "
    "rail_fast ship subway aircraft wheelchair scooter drone container cable_car custom1 "
    "custom2").split())
"""SUMO's vehicle class names (its SUMOVehicleClass), for checking scenario.sumo_vclasses."""
TRAFFIC_MODES = ("fresh", "replay")


class SumoUsers:
    """Vehicles of a SUMO simulation as users; see the module docstring.

    Parameters: `net` a SUMO network; `routes` optional routes for it (None, or a file
    with no vehicles, means seeded traffic from `demand`); `seed` the run's seed; `steps`
    the ticks of an episode (the generated traffic lasts that long after the warm-up);
    `dt` seconds per step; `warmup` seconds simulated before tick 0; `demand` the knobs
    of generated traffic (None for both: the settings' defaults); `reader` how positions
    are read: "direct" (one call per vehicle), "context" (one context subscription) or
    "auto" (direct with libsumo, context over traci).

    A real scenario: `cfg` a .sumocfg file (or a read `SumoConfig`) instead of `net` and
    `routes`: its net, routes and additional files, begin, end, step length and other
    options. `traffic` "fresh" (every episode its own traffic: new trips, or the next
    window of a scenario's timeline) or "replay" (episode 0's every time); `window`
    (x0, y0, x1, y1) the part of the network that is the area; `fit` (width, height)
    to scale the area into, None to keep metres; `vclasses` the vClasses that are users
    (empty: every vehicle); `route_rate` vehicles per hour over the named routes of a
    routes file without vehicles; `speed_cap` the top speed of the routes' vehicles
    (None: as their types say).

    Construction checks the inputs by loading them once in SUMO (and reads the roads for
    the generated traffic); it raises InputError on anything SUMO cannot use.
    """

    dynamic = True

    def __init__(self, net: str | Path | None = None, routes: str | Path | None = None, *,
                 seed: int = 0, steps: int = 1500, dt: float = 1.0,
                 warmup: float | None = None, demand: city.Demand | None = None,
                 reader: str = "auto", cfg: str | Path | SumoConfig | None = None,
                 traffic: str = "fresh", window: list[float] | None = None,
                 fit: tuple[float, float] | None = None, vclasses: tuple[str, ...] = (),
                 route_rate: float = 1800.0, speed_cap: float | None | str = "demand"
                 ) -> None:
        defaults = ScenarioSettings()
        if cfg is not None and not isinstance(cfg, SumoConfig):
            cfg = read_sumocfg(cfg)
        self.cfg = cfg
        if cfg is not None:
            self.net = cfg.net
            self.route_files = list(cfg.routes)
            self.additional = list(cfg.additional)
        else:
            if net is None:
                raise ValueError("SumoUsers needs a network or a SUMO config")
            self.net = Path(net)
            self.route_files = [Path(routes)] if routes else []
            self.additional = []
        self.routes = self.route_files[0] if self.route_files else None
        if traffic not in TRAFFIC_MODES:
            raise ValueError(f"traffic must be one of {TRAFFIC_MODES}, got {traffic!r}")
        self.traffic = traffic
        self.box = net_area(self.net)
        self.area = window_area(self.box, window, self.net)
        self.width, self.height = fit if fit else (self.area.width, self.area.height)
        self.seed, self.steps, self.dt = int(seed), int(steps), float(dt)
        self.warmup = float(defaults.sumo_warmup if warmup is None else warmup)
        self.demand = demand or demand_from(defaults)
        self.route_rate = float(route_rate)
        self.sumo_step = self.dt
        if cfg is not None and cfg.step_length is not None:
            self.sumo_step = cfg.step_length
        self.substeps = _substeps(self.dt, self.sumo_step, cfg)
        scan = scan_demand(self.route_files, self.additional, full=not _bounded(cfg))
        self.mode = ("routes" if scan.vehicles else "flows" if scan.route_ids
                     else "generated")
        """Where the traffic comes from: the files' vehicles ("routes"), seeded vehicles
        on the files' named routes ("flows"), or seeded trips ("generated")."""
        self.uses_routes = self.mode == "routes"
        """True when the user's routes drive the traffic; False for generated trips."""
        self._route_ids = scan.route_ids
        self.begin, self.end = timeline(scan, cfg, self.sumo_step)
        span = self.steps * self.dt
        self.windows = 1
        if self.mode == "routes" and self.end is not None and span > 0:
            self.windows = max(1, math.floor((self.end - self.begin - self.warmup) / span))
        """Consecutive episode windows of the scenario's timeline ("fresh" traffic cycles
        through them; "replay" runs the first every episode)."""
        if speed_cap == "demand":
            speed_cap = self.demand.max_speed
        self.speed_cap = speed_cap if self.uses_routes else None
        self._api = _sumo_api()
        if reader == "auto":
            reader = "direct" if _is_libsumo(self._api) else "context"
        if reader not in ("direct", "context"):
            raise ValueError(f"reader must be 'auto', 'direct' or 'context', got {reader!r}")
        self.reader = reader
        self.vclasses = frozenset(vclasses)
        self._running = self._taken_over = False
        self._episode: int | None = None
        self._tick = 0
        self._ids: dict[str, int] = self._new_ids()
        self._origin = np.array([self.area.xmin, self.area.ymin])
        self._size = np.array([self.area.width, self.area.height])
        self._scale = (np.array([self.width, self.height]) / self._size if fit else None)
        self._tmp = Path(tempfile.mkdtemp(prefix="zuav-sumo-"))
        self._cleanup = weakref.finalize(self, shutil.rmtree, self._tmp, ignore_errors=True)
        self._table: city.EdgeTable | None = None
        try:
            self.additional = [quiet_additional(a, self._tmp) for a in self.additional]
            self._probe()
        except BaseException:
            self.close()
            raise

    # -- the UserSource protocol ---------------------------------------------------------
    def reset(self, episode: int) -> Users:
        """Start `episode` afresh (see the module docstring) and return its tick 0."""
        if not self._cleanup.alive:
            raise RuntimeError("SUMO user source is closed")
        episode = int(episode)
        trace = self.trace_of(episode)
        args = self._args(self._sumo_seed(trace))
        if self.mode == "routes":
            args += self._files(self.route_files, self.additional)
            args += ["--begin", f"{self.window_begin(episode):g}"]
        elif self.mode == "flows":
            args += self._files([self._write_flows(trace)],
                                self.additional + self.route_files)
            args += ["--begin", f"{self.begin:g}"]
        else:
            args += self._files([self._write_demand(trace)], self.additional)
            args += ["--begin", f"{self.begin:g}", "--ignore-route-errors", "true",
                     "--max-depart-delay", f"{MAX_DEPART_DELAY:g}"]
        self._start(args, f"episode {episode} of {self._inputs()}")
        self._episode, self._tick, self._ids = episode, 0, self._new_ids()
        if self.reader == "context":
            c = _constants(self._api)
            self._guard(self._api.simulation.subscribeContext, "", c.CMD_GET_VEHICLE_VARIABLE,
                        1e9, [c.VAR_POSITION])
        for _ in range(round(self.warmup / self.dt)):
            self._advance()
        return self._users()

    def trace_of(self, episode: int) -> int:
        """The traffic an episode runs: its own ("fresh") or episode 0's ("replay")."""
        return 0 if self.traffic == "replay" else int(episode)

    def window_begin(self, episode: int) -> float:
        """SUMO's begin time for `episode` with the files' vehicles: the start of its
        window of the scenario's timeline (the warm-up runs from there)."""
        k = self.trace_of(episode) % self.windows
        return self.begin + k * self.steps * self.dt

    def step(self) -> Users:
        """Advance SUMO by one step of dt and return the vehicles present then."""
        if not self._running:
            why = ("it is closed" if not self._cleanup.alive
                   else "another SUMO source took over the simulation; reset it again"
                   if self._taken_over else "call reset(episode) first")
            raise RuntimeError(f"SUMO user source is not running: {why}")
        self._advance()
        self._tick += 1
        return self._users()

    def get_state(self) -> dict[str, Any]:
        """(episode, tick): the simulation is a pure function of them and the settings."""
        return {"episode": self._episode, "tick": self._tick}

    def set_state(self, state: dict[str, Any]) -> None:
        """Replay to a `get_state` result: restart its episode and step to its tick."""
        episode = state.get("episode")
        if episode is None:
            self._stop()
            self._episode, self._tick = None, 0
            return
        self.reset(int(episode))
        for _ in range(int(state.get("tick", 0))):
            self.step()

    def close(self) -> None:
        """Stop the simulation and delete the generated trip files."""
        self._stop()
        self._cleanup()

    def __enter__(self) -> SumoUsers:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    @property
    def time(self) -> float:
        """SUMO's clock, seconds (NaN when not running)."""
        return float(self._api.simulation.getTime()) if self._running else math.nan

    # -- inside ------------------------------------------------------------------------
    def _new_ids(self) -> dict[str, int]:
        if not self.vclasses:
            return _IdMap()
        return _FilteredIdMap(self._api.vehicle.getVehicleClass, self.vclasses)

    def _inputs(self) -> str:
        if self.cfg is not None:
            return f"{self.cfg.path}"
        return f"{self.net}" + (f" with routes {self.routes}" if self.routes else "")

    def _sumo_seed(self, episode: int) -> int:
        return int(np.random.SeedSequence([self.seed, episode, 0x5D40]).generate_state(1)[0]
                   % (2**31 - 1))

    @staticmethod
    def _files(routes: list[Path], additional: list[Path]) -> list[str]:
        out = ["-r", ",".join(map(str, routes))] if routes else []
        if additional:
            out += ["-a", ",".join(map(str, additional))]
        return out

    def _args(self, seed: int) -> list[str]:
        args = ["-n", str(self.net), "--step-length", f"{self.sumo_step:g}", "--seed",
                str(seed), "--random", "false", "--no-step-log", "true", "--no-warnings",
                "true", "--duration-log.disable", "true"]
        if self.cfg is None:  # a config's types run as SUMO runs them (Krauss by default)
            args += ["--carfollow.model", "IDM"]
        return args

    def _command(self, args: list[str]) -> list[str]:
        """`args` after the config's other options, minus those `args` sets itself."""
        if self.cfg is None:
            return args
        ours = {a.lstrip("-") for a in args if a.startswith("--")}
        return self.cfg.command_line(without=ours) + args

    def _probe(self) -> None:
        """Load the inputs once: SUMO checks them; read the roads for generated traffic."""
        args = self._args(self._sumo_seed(0))
        if self.mode == "flows":
            args += self._files([], self.additional + self.route_files)
        else:
            # Load the whole routes file now, so that a route on an unknown road fails
            # here rather than minutes into a run.
            args += self._files(self.route_files, self.additional)
            if self.route_files:
                args += ["--route-steps", "0"]
        if self.begin:
            args += ["--begin", f"{self.begin:g}"]
        self._start(args, self._inputs())
        try:
            if self.mode == "generated":
                table, drivable = self._guard(city.read_edges, self._api)
                if drivable == 0:
                    raise InputError(f"SUMO network {self.net} has no roads that cars may use")
                if self.area is not self.box:  # trips start and end inside the window
                    lo, hi = self._origin, self._origin + self._size
                    inside = (((table.start >= lo) & (table.start <= hi)).all(axis=1)
                              & ((table.end >= lo) & (table.end <= hi)).all(axis=1))
                    table = table.subset(inside)
                if len(table) < 2 or not (table.can_leave().any()
                                          and table.can_arrive().any()):
                    where = " inside scenario.window" if self.area is not self.box else ""
                    raise InputError(f"SUMO network {self.net} has no two roads{where} with "
                                     "a route from one to the other: no trip can be "
                                     "generated on it")
                self._table = table
        finally:
            self._stop()

    def _write_demand(self, episode: int) -> Path:
        assert self._table is not None
        rng = np.random.default_rng([self.seed, episode, 0x7121])
        end = self.warmup + (self.steps + 1) * self.dt
        trips = city.make_trips(self._table, self.demand, 0.0, end, self.area.bounds, rng)
        if self.begin:
            trips = dataclasses.replace(trips, depart=trips.depart + self.begin)
        for old in self._tmp.glob("trips-*.rou.xml"):
            old.unlink()
        path = self._tmp / f"trips-{episode}.rou.xml"
        city.write_trips(path, self._table, trips, self.demand)
        return path

    def _write_flows(self, episode: int) -> Path:
        """Seeded vehicles on the named routes: Poisson departures at `route_rate` per
        hour over the warm-up and the episode, each on a route drawn uniformly."""
        rng = np.random.default_rng([self.seed, episode, 0x7122])
        length = self.warmup + (self.steps + 1) * self.dt
        n = int(rng.poisson(self.route_rate / 3600.0 * length))
        depart = self.begin + np.sort(rng.uniform(0.0, length, size=n))
        route = rng.integers(0, len(self._route_ids), size=n)
        for old in self._tmp.glob("flows-*.rou.xml"):
            old.unlink()
        path = self._tmp / f"flows-{episode}.rou.xml"
        city.write_route_vehicles(path, [self._route_ids[r] for r in route.tolist()],
                                  depart, self.demand)
        return path

    def _start(self, args: list[str], what: str) -> None:
        global _ACTIVE
        if _ACTIVE is not None:
            _ACTIVE._taken_over = _ACTIVE is not self
            _ACTIVE._stop()
        cmd = [_sumo_binary()] + self._command(args)
        capture = _StderrCapture()
        try:
            with capture:
                if _is_libsumo(self._api):
                    self._api.start(cmd)
                else:  # traci: SUMO in a child process; keep its chatter off stdout
                    with contextlib.redirect_stdout(io.StringIO()):
                        self._api.start(cmd, stdout=subprocess.DEVNULL)
        except Exception as e:  # SUMO's exceptions, or traci failing to reach its SUMO
            _close_quietly(self._api)
            raise InputError(f"SUMO cannot load {what}: {_sumo_message(capture.text, e)}"
                             ) from None
        self._running, self._taken_over = True, False
        _ACTIVE = self

    def _stop(self) -> None:
        global _ACTIVE
        if self._running:
            _close_quietly(self._api)
            self._running = False
        if _ACTIVE is self:
            _ACTIVE = None

    def _guard(self, fn: Any, *args: Any) -> Any:
        """Call into SUMO; its errors become InputError (and the simulation is stopped)."""
        try:
            return fn(*args)
        except (self._api.TraCIException, self._api.FatalTraCIError) as e:
            self._stop()
            raise InputError(f"SUMO failed on {self._inputs()} at t = {self._episode_time()}: "
                             f"{_sumo_message('', e)}") from None

    def _episode_time(self) -> str:
        return f"{self._tick * self.dt:g} s of episode {self._episode}"

    def _advance(self) -> None:
        api = self._api
        cap = self.speed_cap
        for _ in range(self.substeps):
            self._guard(api.simulationStep)
            if cap is not None:  # the user's vehicle types may be faster than allowed
                for v in api.simulation.getDepartedIDList():
                    if api.vehicle.getMaxSpeed(v) > cap:
                        api.vehicle.setMaxSpeed(v, cap)

    def _users(self) -> Users:
        api = self._api
        if self.reader == "direct":
            names = api.vehicle.getIDList()
            n = len(names)
            xy = np.fromiter(map(api.vehicle.getPosition, names), dtype=(np.float64, 2),
                             count=n)
        else:
            results = api.simulation.getContextSubscriptionResults("") or {}
            names = tuple(results)
            n = len(names)
            key = _constants(api).VAR_POSITION
            xy = np.fromiter((r[key] for r in results.values()), dtype=(np.float64, 2),
                             count=n)
        ids = np.fromiter(map(self._ids.__getitem__, names), dtype=np.int64, count=n)
        xy = xy.reshape(n, 2) - self._origin
        m = AREA_MARGIN
        inside = ((xy >= -m) & (xy <= self._size + m)).all(axis=1)
        if self.vclasses:
            inside &= ids >= 0
        if not inside.all():
            xy, ids = xy[inside], ids[inside]
        np.clip(xy, 0.0, self._size, out=xy)
        if self._scale is not None:
            xy *= self._scale
        return Users(ids=ids, xy=xy)


def _bounded(cfg: SumoConfig | None) -> bool:
    """Whether a config gives its timeline's begin and end (no need to scan for them)."""
    return cfg is not None and cfg.begin is not None and cfg.end is not None


def _substeps(dt: float, step: float, cfg: SumoConfig | None) -> int:
    """SUMO steps per tick: dt / step when that is a whole number, else InputError."""
    k = round(dt / step)
    if k < 1 or not math.isclose(k * step, dt, rel_tol=1e-9, abs_tol=1e-9):
        where = f"SUMO config {cfg.path}" if cfg is not None else "SUMO"
        raise InputError(f"{where} has a step-length of {step:g} s, which does not divide "
                         f"world.dt = {dt:g} s: zuav runs a whole number of SUMO steps per "
                         "tick")
    return k


def timeline(scan: DemandScan, cfg: SumoConfig | None, step: float
             ) -> tuple[float, float | None]:
    """(begin, end) of a scenario's own timeline, seconds of SUMO time.

    begin: the config's begin; else, with vehicles in the files, the first departure
    (rounded down to a step); else 0. end: the config's end; else the last departure
    (or flow end) in the files; None without vehicles (generated traffic has no end).
    """
    if cfg is not None and cfg.begin is not None:
        begin = cfg.begin
    elif scan.vehicles and scan.first is not None:
        begin = math.floor(scan.first / step) * step
    else:
        begin = 0.0
    if not scan.vehicles:
        return begin, None
    end = cfg.end if cfg is not None and cfg.end is not None and cfg.end > begin else scan.last
    return begin, end


def demand_from(sc: ScenarioSettings) -> city.Demand:
    """The generated-traffic knobs of a scenario, checked (ConfigError naming the key)."""
    checks = (
        (sc.sumo_warmup >= 0, "scenario.sumo_warmup", "must be >= 0"),
        (sc.sumo_demand > 0, "scenario.sumo_demand", "must be positive"),
        (0 <= sc.sumo_border_share <= 1, "scenario.sumo_border_share", "must be in [0, 1]"),
        (sc.sumo_centre_weight >= 0, "scenario.sumo_centre_weight", "must be >= 0"),
        (sc.sumo_max_speed > 0, "scenario.sumo_max_speed", "must be positive"),
    )
    for ok, key, msg in checks:
        if not ok:
            raise ConfigError(f"{key} {msg}, got {getattr(sc, key.split('.')[1])}")
    return city.Demand(vehicles_per_hour=sc.sumo_demand, border_share=sc.sumo_border_share,
                       centre_weight=sc.sumo_centre_weight, max_speed=sc.sumo_max_speed)
