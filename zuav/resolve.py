"""The settings of a run from what a user gives: defaults, a preset, a config file, the
options, the overrides. One resolution for the command line, PettingZoo, scripts and
eval; bad settings raise `ConfigError` with one line."""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path
from typing import Any

from zuav.config import Settings
from zuav.errors import ConfigError

DEFAULTS = Settings()
"""The defaults, against which a given world size is told from none."""


def resolve_settings(config_file: str | None = None, uavs: int | None = None,
                     episodes: int | None = None, steps: int | None = None,
                     scenario: str | None = None, users_file: str | None = None,
                     sumo_net: str | None = None, sumo_routes: str | None = None,
                     sumo_cfg: str | None = None,
                     approach: str | None = None, seed: int | None = None,
                     greedy: bool | None = None, overrides: tuple[str, ...] = (),
                     chaos: str | None = None, preset: str | None = None,
                     threads: int | None = None, tensorboard: str | None = None,
                     note: Callable[[str], None] | None = None, **_: Any) -> Settings:
    """Defaults, then the preset, then the config file, then the options, then the
    overrides (``--set``); validated. Bad settings raise ConfigError (one line); what
    the resolution changed on its own goes to `note`."""
    from zuav.presets import load_preset

    s = load_preset(preset) if preset else Settings()
    if config_file:
        s = _beside(Settings.load(config_file, base=s), s, Path(config_file))
    if uavs is not None:
        s.world.uavs = uavs
        if s.world.takeoff and len(s.world.takeoff) != uavs:
            s.world.takeoff = []  # a new fleet size takes the seeded layout
    for section, key, value in (("run", "episodes", episodes), ("run", "steps", steps),
                                ("run", "approach", approach), ("run", "seed", seed),
                                ("run", "threads", threads), ("run", "tensorboard", tensorboard),
                                ("scenario", "name", scenario)):
        if value is not None:
            setattr(getattr(s, section), key, value)
    if users_file is not None:
        s.scenario.name, s.scenario.users_file = "file", users_file
    if sumo_net is not None:
        s.scenario.name, s.scenario.sumo_net = "sumo", sumo_net
    if sumo_routes is not None:
        s.scenario.sumo_routes = sumo_routes
    if sumo_cfg is not None:
        s.scenario.name, s.scenario.sumo_cfg = "sumo", sumo_cfg
    if greedy:
        s.run.learn = False
    if chaos:
        s = s.with_chaos(chaos)
    for assignment in overrides:
        s = s.with_override(assignment)
    s = _absolute(s)
    from zuav import registry

    sc = s.scenario
    if sc.sumo_routes and sc.name != "sumo":
        raise ConfigError(f"--sumo-routes (scenario.sumo_routes) needs a network: give "
                        f"--sumo-net too (the scenario is {sc.name!r})")
    area = registry.resolve_area(s)  # a SUMO network's box is the area
    if area.run.steps < s.run.steps:
        if note is not None:
            note(f"note: the SUMO scenario ends after {area.run.steps} steps of the "
                 "episode (its end time); run.steps cut to that")
    if registry.has_own_area(sc.name) and sc.fit != "scale":
        # the network's box is the area: a size the user gave would be silently replaced
        for key in ("width", "height"):
            given, net = getattr(s.world, key), getattr(area.world, key)
            if given not in (getattr(DEFAULTS.world, key), net):
                raise ConfigError(f"world.{key} is the scenario's own area ({net:g} m) with "
                                f"scenario {sc.name!r}; it cannot be set (got {given:g}) "
                                "unless scenario.fit = \"scale\"")
    if s.run.tensorboard:  # checked where the run starts (an agent elsewhere needs none)
        from zuav.run.tensorboard import check

        check(s.run.tensorboard)
    return area.validate()


PATHS = (("run", "tensorboard"), ("scenario", "users_file"), ("scenario", "sumo_net"),
         ("scenario", "sumo_routes"), ("scenario", "sumo_cfg"), ("scenario", "trace"))
"""The settings that name files or folders. A run records them absolute (its
config.toml), so that `zuav eval`, `zuav up --resume`, the processes `zuav up` starts
and a run started again from its config.toml find the same files from any folder."""


def _paths(s: Settings) -> list[tuple[Any, str, str]]:
    return [(getattr(s, sec), key, getattr(getattr(s, sec), key)) for sec, key in PATHS]


def _beside(loaded: Settings, base: Settings, config_file: Path) -> Settings:
    """The file paths a config file gave, relative ones taken from the file's own folder
    when they name something there (a config beside its users CSV, run from any
    folder); the others stay relative to the working folder, as on the command line."""
    for (section, key, value), (_, _, before) in zip(_paths(loaded), _paths(base),
                                                      strict=True):
        if value and value != before and not Path(value).expanduser().is_absolute():
            there = config_file.expanduser().resolve().parent / value
            if there.exists():
                setattr(section, key, str(there))
    return loaded


def _absolute(s: Settings) -> Settings:
    """`s` with every relative file path (`PATHS`) made absolute, from the working
    folder (``~`` expanded)."""
    for section, key, value in _paths(s):
        if value:
            setattr(section, key, str(Path(value).expanduser().resolve()))
    return s
