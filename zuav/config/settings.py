"""`Settings`: the sections as one tree; TOML in and out, strict loading, validation (each
field's own rule in one pass, then the rules across fields), the resolved settings."""

from __future__ import annotations

import copy
import dataclasses
import math
import tomllib
import types
import typing
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from zuav import registry
from zuav.config.sections import (
    AUTHORS_AREA,
    AUTHORS_TAKEOFF,
    AgentSettings,
    ChaosSettings,
    EnergySettings,
    GoalSettings,
    MaddpgSettings,
    MeshSettings,
    NeighbourSettings,
    RadioSettings,
    RewardSettings,
    RunSettings,
    ScenarioSettings,
    WorldSettings,
)
from zuav.errors import ConfigError, read_user_text


@dataclass
class Settings:
    """All settings of a run. Sections map one to one onto TOML tables."""

    run: RunSettings = field(default_factory=RunSettings)
    world: WorldSettings = field(default_factory=WorldSettings)
    radio: RadioSettings = field(default_factory=RadioSettings)
    energy: EnergySettings = field(default_factory=EnergySettings)
    scenario: ScenarioSettings = field(default_factory=ScenarioSettings)
    neighbours: NeighbourSettings = field(default_factory=NeighbourSettings)
    agent: AgentSettings = field(default_factory=AgentSettings)
    reward: RewardSettings = field(default_factory=RewardSettings)
    goal: GoalSettings = field(default_factory=GoalSettings)
    maddpg: MaddpgSettings = field(default_factory=MaddpgSettings)
    mesh: MeshSettings = field(default_factory=MeshSettings)
    chaos: ChaosSettings = field(default_factory=ChaosSettings)

    # -- derived -------------------------------------------------------------------
    def takeoff_positions(self) -> np.ndarray:
        """The (uavs, 2) take-off layout: the configured one, or a seeded draw."""
        w = self.world
        if w.takeoff:
            return np.asarray(w.takeoff, dtype=np.float64).reshape(-1, 2)
        rng = np.random.default_rng(w.takeoff_seed)
        if w.takeoff_layout == "authors":
            scale = np.array([w.width, w.height]) / AUTHORS_AREA
            fixed = np.asarray(AUTHORS_TAKEOFF, dtype=np.float64) * scale
            extra = rng.uniform(fixed.min(axis=0), fixed.max(axis=0),
                                size=(max(w.uavs - len(fixed), 0), 2))
            return np.round(np.concatenate([fixed, extra])[:w.uavs], 1)
        # Spread: uniform over the inner 80 % of the area so no UAV starts on the border;
        # centre: uniform over the central 20 % x 20 %.
        margin = 0.4 if w.takeoff_layout == "centre" else 0.1
        lo = np.array([margin * w.width, margin * w.height])
        hi = np.array([(1 - margin) * w.width, (1 - margin) * w.height])
        return np.round(rng.uniform(lo, hi, size=(w.uavs, 2)), 1)

    def uav_box(self) -> tuple[float, float, float, float]:
        """(x0, y0, x1, y1): where the UAVs are kept (`world.box`, or the area)."""
        w = self.world
        if w.box:
            x0, y0, x1, y1 = w.box
            return (x0 * w.width, y0 * w.height, x1 * w.width, y1 * w.height)
        return (0.0, 0.0, w.width, w.height)

    def is_checkpoint_episode(self, episode: int) -> bool:
        """Whether agents snapshot their state after `episode` (and the supervisor
        collects it): every mesh.checkpoint_every episodes, the first and the last one
        (so a run stopped after its first episode has a checkpoint to resume from)."""
        return ((episode + 1) % self.mesh.checkpoint_every == 0
                or episode in (0, self.run.episodes - 1))

    def resolved(self) -> Settings:
        """A copy with every derived value written out (take-off positions)."""
        out = dataclasses.replace(
            self, **{f.name: dataclasses.replace(getattr(self, f.name)) for f in _sections()}
        )
        out.world.takeoff = self.takeoff_positions().tolist()
        return out

    def validate(self) -> Settings:
        """Check every field's own rule (`_f`: its range or choices, finite floats), then
        the rules across fields and those of the registries; raise ConfigError naming
        the key."""
        r, w, a, n, s = self.run, self.world, self.agent, self.neighbours, self.scenario
        _check(all(isinstance(p, str) and p for p in r.plugins), "run.plugins",
               "must be a list of module names")
        registry.load_plugins(r.plugins)
        for sec in _sections():  # every field's own rule (`_f`); then those across fields
            for f in dataclasses.fields(getattr(self, sec.name)):
                _check_field(f"{sec.name}.{f.name}", getattr(getattr(self, sec.name), f.name),
                             f.metadata)
        approaches = registry.approach_names()
        _check(r.approach in approaches, "run.approach",
               f"unknown approach {r.approach!r} (choose from {', '.join(approaches)})")
        if w.takeoff:
            pos = _takeoff_array(w.takeoff)
            _check(len(pos) == w.uavs, "world.takeoff",
                   f"has {len(pos)} positions for {w.uavs} UAVs")
            for j, (x, y) in enumerate(pos):
                _check(0 <= x <= w.width and 0 <= y <= w.height, "world.takeoff",
                       f"UAV {j} at ({x:g}, {y:g}) is outside the "
                       f"{w.width:g} x {w.height:g} m area")
        scenarios = registry.scenario_names()
        _check(s.name in scenarios, "scenario.name",
               f"unknown scenario {s.name!r} (choose from {', '.join(scenarios)})")
        _check(not s.window or (len(s.window) == 4 and all(
            isinstance(v, int | float) and not isinstance(v, bool) for v in s.window)
            and s.window[0] < s.window[2] and s.window[1] < s.window[3]), "scenario.window",
            f"must be empty or [x0, y0, x1, y1] with x0 < x1 and y0 < y1, got {s.window}")
        _check(all(isinstance(v, str) for v in s.sumo_vclasses), "scenario.sumo_vclasses",
               "must be a list of SUMO vehicle class names")
        _check(not (s.sumo_cfg and (s.sumo_net or s.sumo_routes)), "scenario.sumo_cfg",
               "and scenario.sumo_net / sumo_routes exclude each other (the config names "
               "its own network and routes)")
        _check(s.name != "file" or bool(s.users_file), "scenario.users_file",
               "is required when scenario.name = 'file'")
        _check(bool(a.hidden) and all(isinstance(h, int) and h > 0 for h in a.hidden),
               "agent.hidden", "must be a non-empty list of positive integers")
        _check(a.buffer_size >= a.batch_size, "agent.buffer_size",
               f"must hold at least one batch ({a.batch_size})")
        _check(0 <= a.eps_end <= a.eps_start <= 1, "agent.eps_start",
               "need 0 <= eps_end <= eps_start <= 1")
        dd = self.maddpg
        for key in ("actor_hidden", "critic_hidden"):
            v = getattr(dd, key)
            _check(bool(v) and all(isinstance(h, int) and h > 0 for h in v), f"maddpg.{key}",
                   "must be a non-empty list of positive integers")
        _check(0 <= dd.noise_end <= dd.noise_start, "maddpg.noise_start",
               "need 0 <= noise_end <= noise_start")
        if w.box:
            b = w.box
            _check(len(b) == 4 and all(isinstance(v, int | float) and not isinstance(v, bool)
                                       for v in b) and b[0] < b[2] and b[1] < b[3],
                   "world.box", f"must be empty or [x0, y0, x1, y1] with x0 < x1 and y0 < y1, "
                   f"got {b}")
            _check(all(0 <= v <= 1 for v in b), "world.box",
                   f"{b} is not within the area: its bounds are shares of width and height, "
                   "in [0, 1]")
            x0, y0, x1, y1 = self.uav_box()
            key = "world.takeoff" if w.takeoff else "world.takeoff_layout"
            for j, (x, y) in enumerate(self.takeoff_positions()):
                _check(x0 <= x <= x1 and y0 <= y <= y1, key,
                       f"puts UAV {j} at ({x:g}, {y:g}), outside world.box ([{x0:g}, "
                       f"{x1:g}] x [{y0:g}, {y1:g}] m)")
        en = self.energy
        _check((en.move_j > 0) == (en.hover_j > 0), "energy.move_j",
               "and energy.hover_j are set together (both > 0) or not at all (both 0)")
        rw = self.reward
        diagonal = math.hypot(w.width, w.height)
        _check(rw.neighbourhood != "nearest" or n.comm_range >= diagonal,
               "reward.neighbourhood", f"= 'nearest' needs neighbours.comm_range >= the "
               f"area's diagonal ({diagonal:.0f} m), got {n.comm_range:g}")
        m = self.mesh
        c = self.chaos
        _check(c.kill_agent + c.stop_agent <= 1.0, "chaos.kill_agent",
               "plus chaos.stop_agent must be at most 1")
        _check(m.beacon_wait_ms < m.deadline_ms, "mesh.beacon_wait_ms",
               f"must be shorter than mesh.deadline_ms ({m.deadline_ms:g}): an agent "
               "still waiting for beacons would miss the tick")
        return self

    # -- TOML ----------------------------------------------------------------------
    def to_dict(self) -> dict[str, dict[str, Any]]:
        return dataclasses.asdict(self)

    def to_toml(self, comments: bool = True) -> str:
        """The settings as TOML; with comments, each key is preceded by its help text."""
        import tomlkit

        doc = tomlkit.document()
        if comments:
            doc.add(tomlkit.comment("zuav settings. Every key is optional in a --config file."))
        for sec in _sections():
            obj = getattr(self, sec.name)
            table = tomlkit.table()
            if comments:
                table.add(tomlkit.comment(_first_line(type(obj).__doc__)))
            for f in dataclasses.fields(obj):
                if comments:
                    table.add(tomlkit.comment(f.metadata["help"]))
                table.add(f.name, getattr(obj, f.name))
            doc.add(sec.name, table)
        return tomlkit.dumps(doc)

    @classmethod
    def from_dict(cls, data: dict[str, Any], base: Settings | None = None,
                  source: str = "settings") -> Settings:
        """Overlay a nested dict (as read from TOML) on `base` (defaults if None)."""
        out = copy.deepcopy(base) if base is not None else cls()
        known = {f.name: f for f in _sections()}
        if not isinstance(data, dict):
            raise ConfigError(f"{source}: expected tables of settings")
        for sec_name, values in data.items():
            if sec_name not in known:
                raise ConfigError(
                    f"{source}: unknown section [{sec_name}] "
                    f"(sections: {', '.join(known)})")
            if not isinstance(values, dict):
                raise ConfigError(f"{source}: [{sec_name}] must be a table")
            sec = dataclasses.replace(getattr(out, sec_name))
            fields = {f.name: f for f in dataclasses.fields(sec)}
            hints = typing.get_type_hints(type(sec))
            for key, value in values.items():
                if key not in fields:
                    raise ConfigError(
                        f"{source}: unknown key {sec_name}.{key} "
                        f"(keys of [{sec_name}]: {', '.join(fields)})")
                setattr(sec, key, _coerce(value, hints[key], f"{sec_name}.{key}", source))
            setattr(out, sec_name, sec)
        return out

    @classmethod
    def load(cls, path: str | Path, base: Settings | None = None) -> Settings:
        """Read a TOML file over `base`; ConfigError on a missing or malformed file."""
        p = Path(path)
        text = read_user_text(p, "config file", ConfigError)
        try:
            data = tomllib.loads(text)
        except tomllib.TOMLDecodeError as e:
            raise ConfigError(f"config file {p} is not valid TOML: {e}") from None
        return cls.from_dict(data, base=base, source=str(p))

    def with_chaos(self, spec: str) -> Settings:
        """Apply a --chaos spec: comma-separated kill:agent:P, stop:agent:P[:SECONDS],
        drop:beacon:P, drop:stats:P, seed:N."""
        out = copy.deepcopy(self)
        for part in filter(None, (p.strip() for p in spec.split(","))):
            bits = part.split(":")
            try:
                if bits[:2] == ["kill", "agent"] and len(bits) == 3:
                    out.chaos.kill_agent = float(bits[2])
                elif bits[:2] == ["stop", "agent"] and len(bits) in (3, 4):
                    out.chaos.stop_agent = float(bits[2])
                    if len(bits) == 4:
                        out.chaos.stop_seconds = float(bits[3])
                elif bits[:2] == ["drop", "beacon"] and len(bits) == 3:
                    out.chaos.drop_beacon = float(bits[2])
                elif bits[:2] == ["drop", "stats"] and len(bits) == 3:
                    out.chaos.drop_stats = float(bits[2])
                elif bits[0] == "seed" and len(bits) == 2:
                    out.chaos.seed = int(bits[1])
                else:
                    raise ValueError
            except ValueError:
                raise ConfigError(
                    f"--chaos {part!r}: expected kill:agent:P, stop:agent:P[:SECONDS], "
                    "drop:beacon:P, drop:stats:P or seed:N") from None
        return out

    def with_override(self, assignment: str) -> Settings:
        """Apply one ``section.key=value`` (value in TOML syntax, bare strings allowed)."""
        if "=" not in assignment or "." not in assignment.split("=", 1)[0]:
            raise ConfigError(f"--set {assignment!r}: expected section.key=value")
        dotted, raw = assignment.split("=", 1)
        sec_name, key = dotted.strip().split(".", 1)
        try:
            value = tomllib.loads(f"v = {raw}")["v"]
        except tomllib.TOMLDecodeError:
            value = raw  # a bare string such as approach=hover
        return Settings.from_dict({sec_name: {key: value}}, base=self, source="--set")


def _sections() -> tuple[dataclasses.Field, ...]:
    return dataclasses.fields(Settings)


def _first_line(doc: str | None) -> str:
    return (doc or "").strip().splitlines()[0] if doc else ""


def _range_text(meta: Any) -> str:
    """What a field's range rule asks for, in words."""
    ge, gt, le = meta.get("ge"), meta.get("gt"), meta.get("le")
    if le is not None:
        return f"must be in [{ge:g}, {le:g}]" if gt is None else f"must be in ({gt:g}, {le:g}]"
    if gt is not None:
        return "must be positive" if gt == 0 else f"must be more than {gt:g}"
    return "must be >= 0" if ge == 0 else f"must be at least {ge:g}"


def _check_field(key: str, value: Any, meta: Any) -> None:
    """A field's own rule (`_f`): finite if a float, one of its choices, in its range."""
    if isinstance(value, float) and not math.isfinite(value):
        raise ConfigError(f"{key} must be finite, got {value}")
    choices = meta.get("choices")
    if choices is not None:
        _choice(value, key, tuple(choices))
    ge, gt, le = meta.get("ge"), meta.get("gt"), meta.get("le")
    if (ge is not None and value < ge) or (gt is not None and value <= gt) \
            or (le is not None and value > le):
        note = f" ({meta['note']})" if meta.get("note") else ""
        raise ConfigError(f"{key} {_range_text(meta)}{note}, got {value!r}")


def _check(ok: bool, key: str, message: str) -> None:
    if not ok:
        raise ConfigError(f"{key} {message}")


def _choice(value: str, key: str, choices: tuple[str, ...]) -> None:
    _check(value in choices, key, f"must be one of {', '.join(choices)}, got {value!r}")


def _takeoff_array(value: Any) -> list[tuple[float, float]]:
    out = []
    for j, p in enumerate(value):
        if not (isinstance(p, list | tuple) and len(p) == 2
                and all(isinstance(c, int | float) and not isinstance(c, bool) for c in p)):
            raise ConfigError(f"world.takeoff entry {j} must be [x, y], got {p!r}")
        out.append((float(p[0]), float(p[1])))
    return out


def _coerce(value: Any, hint: Any, key: str, source: str) -> Any:
    """Check a TOML value against a field's type; ints are accepted for floats."""
    if isinstance(hint, str):  # postponed annotations
        hint = eval(hint, {"list": list})  # noqa: S307 - our own annotations only
    origin = typing.get_origin(hint) or hint
    if origin is bool:
        ok = isinstance(value, bool)
    elif origin is int:
        ok = isinstance(value, int) and not isinstance(value, bool)
    elif origin is float:
        ok = isinstance(value, int | float) and not isinstance(value, bool)
        value = float(value) if ok else value
    elif origin is str:
        ok = isinstance(value, str)
    elif origin is list or isinstance(hint, types.GenericAlias):
        ok = isinstance(value, list)
    else:  # pragma: no cover - every field has one of the types above
        ok = True
    if not ok:
        name = getattr(origin, "__name__", str(origin))
        raise ConfigError(
            f"{source}: {key} must be {name}, got {type(value).__name__} {value!r}")
    return value
