"""The open sets of zuav, one registry each: approaches and scenarios.

(Message kinds are the third; they live with the messages, `zuav.mesh.messages.KINDS`,
because the mesh layer may not import this one's users.)

An entry names its implementation as ``"module:attribute"`` (imported when first used,
so `zuav.config` can validate a name without importing torch or SUMO) or as the object
itself. Everything that lists approaches or scenarios reads these registries: settings
validation, the CLI's choices, `zuav report`'s labels and order, the agent factory and
`zuav.scenarios.build_user_source`.

A plugin is a module that calls `register_approach` / `register_scenario` (or
`zuav.mesh.messages.message`) when imported. The setting ``run.plugins`` lists them;
`load_plugins` imports them when the settings are validated, which every process of a
run does (the CLI, the supervisor, the env and every agent: they all read the run's
config.toml), so a plugin reaches each of them.
"""

from __future__ import annotations

import importlib
from collections.abc import Callable, Iterable
from dataclasses import dataclass
from typing import Any

from zuav.errors import ConfigError


def resolve(ref: str | Any) -> Any:
    """The object a ``"module:attribute"`` reference names (or `ref` itself)."""
    if not isinstance(ref, str):
        return ref
    module, _, attr = ref.partition(":")
    return getattr(importlib.import_module(module), attr)


@dataclass(frozen=True)
class Approach:
    """One learning approach."""

    name: str
    """`run.approach` and `--approach` value."""
    label: str
    """Its name in figures and tables (`zuav report`)."""
    agent: str | Any
    """The `zuav.agents.base.Agent` subclass, or ``"module:Class"``."""
    goal: bool = False
    """It has the dense goal (`zuav.agents.goal`, `goal.*` settings) when it is enabled:
    a DQN agent then checks it and the runners may end an episode on it."""
    torch: str = "always"
    """When its agent imports torch: ``"always"``, ``"learning"`` (with learning off it
    flies a numpy network: the DQN agents) or ``"never"``. An agent process that needs
    no torch is started without it (`zuav agent --no-torch`: some 200 MB less each)."""
    shares: bool = False
    """Its agents share with the whole fleet each tick (`Agent.shares`: MADDPG's
    centralised critic): the env then names every live UAV in each Obs (`Obs.live`),
    which grows with the fleet, and only then (the env never imports an agent class)."""
    learns: bool = True
    """It learns when `run.learn` is on (hover and random never do): a run's progress
    estimates its time from the ticks after the replay buffers first fill."""

    def agent_class(self) -> Any:
        return resolve(self.agent)

    def needs_torch(self, learn: bool) -> bool:
        """Whether its agent imports torch, learning on (`learn`) or off."""
        return self.torch == "always" or (self.torch == "learning" and learn)


@dataclass(frozen=True)
class Scenario:
    """One source of users."""

    name: str
    """`scenario.name` value."""
    build: str | Callable[..., Any]
    """``(settings) -> UserSource``, or ``"module:function"``."""
    option: bool = True
    """Offered by `--scenario` (False: it comes with a file option instead)."""
    static: bool = True
    """Its users never move."""
    area: str | Callable[..., Any] | None = None
    """``(settings) -> settings`` whose world area (and steps) are the scenario's own,
    such as a SUMO network's box, or ``"module:function"``; None: the settings' size is
    the area. A scenario with one refuses a world size the user gave (unless its
    ``scenario.fit`` is "scale", see `zuav.resolve`)."""
    first_tick: str | Callable[..., Any] | None = None
    """``(settings) -> str | None``: what the first tick of each episode waits for (SUMO
    warming its traffic up), said at start-up; or ``"module:function"``."""


APPROACHES: dict[str, Approach] = {}
"""By name, in registration order: the report's order."""
SCENARIOS: dict[str, Scenario] = {}


TORCH_USES = ("always", "learning", "never")


def register_approach(name: str, label: str, agent: str | Any, *, goal: bool = False,
                      torch: str = "always", shares: bool = False,
                      learns: bool = True) -> Approach:
    """Add an approach (ValueError if the name is taken). `torch`: see `Approach.torch`
    (a plugin that says nothing is assumed to need torch); `shares`: `Approach.shares`
    (an agent class that disagrees is refused by `zuav.agents.make_agent`); `learns`:
    `Approach.learns`."""
    if name in APPROACHES:
        raise ValueError(f"approach {name!r} is already registered")
    if torch not in TORCH_USES:
        raise ValueError(f"torch must be one of {', '.join(TORCH_USES)}, not {torch!r}")
    APPROACHES[name] = entry = Approach(name, label, agent, goal, torch, shares, learns)
    return entry


def register_scenario(name: str, build: str | Callable[..., Any], *, option: bool = True,
                      static: bool = True, area: str | Callable[..., Any] | None = None,
                      first_tick: str | Callable[..., Any] | None = None) -> Scenario:
    """Add a scenario (ValueError if the name is taken); `area`: `Scenario.area`,
    `first_tick`: `Scenario.first_tick`."""
    if name in SCENARIOS:
        raise ValueError(f"scenario {name!r} is already registered")
    SCENARIOS[name] = entry = Scenario(name, build, option, static, area, first_tick)
    return entry


def first_tick_note(settings: Any) -> str | None:
    """What the first tick of each episode of the run's scenario waits for, or None."""
    entry = SCENARIOS.get(settings.scenario.name)
    if entry is None or entry.first_tick is None:
        return None
    return resolve(entry.first_tick)(settings)


def resolve_area(settings: Any) -> Any:
    """`settings` with the world area of its scenario (`Scenario.area`), or unchanged."""
    entry = SCENARIOS.get(settings.scenario.name)
    if entry is None or entry.area is None:
        return settings
    return resolve(entry.area)(settings)


def has_own_area(scenario: str) -> bool:
    """Whether the scenario brings its own world area (`Scenario.area`)."""
    entry = SCENARIOS.get(scenario)
    return entry is not None and entry.area is not None


def approach_names() -> tuple[str, ...]:
    return tuple(APPROACHES)


def scenario_names(*, option: bool | None = None, static: bool | None = None) -> tuple[str, ...]:
    """Scenario names, filtered by `option` and `static` when given."""
    return tuple(s.name for s in SCENARIOS.values()
                 if (option is None or s.option == option)
                 and (static is None or s.static == static))


def label(approach: str) -> str:
    """The approach's label (its name if it is not registered)."""
    a = APPROACHES.get(approach)
    return a.label if a else approach


def learns(approach: str) -> bool:
    """Whether the approach learns when `run.learn` is on (an unknown name: it does)."""
    a = APPROACHES.get(approach)
    return a.learns if a else True


def order_key(approach: str) -> tuple[int, str]:
    """Sort key: registration order, unknown names last, by name."""
    names = list(APPROACHES)
    return (names.index(approach) if approach in names else len(names), approach)


_LOADED: set[str] = set()


def load_plugins(modules: Iterable[str], key: str = "run.plugins") -> None:
    """Import every plugin module (once); ConfigError naming `key` if one fails."""
    for name in modules:
        if name in _LOADED:
            continue
        try:
            importlib.import_module(name)
        except Exception as e:  # noqa: BLE001 - any failure of a user's module is input
            raise ConfigError(f"{key} cannot import {name!r}: {type(e).__name__}: {e}") \
                from None
        _LOADED.add(name)


# -- zuav's own ------------------------------------------------------------------------
# A new approach: its module in zuav/agents/ and one line here (docs/architecture.md).
register_approach("dacemad", "DACEMAD-DDQN", "zuav.agents.dacemad:DacemadAgent", goal=True,
                  torch="learning")
register_approach("damad", "DAMAD-DDQN", "zuav.agents.damad:DamadAgent", goal=True,
                  torch="learning")
register_approach("cmad", "CMAD-DDQN", "zuav.agents.cmad:CmadAgent", torch="learning")
register_approach("mad", "MAD-DDQN", "zuav.agents.mad:MadAgent", torch="learning")
register_approach("maddpg", "MADDPG", "zuav.agents.maddpg:MaddpgAgent", shares=True)
register_approach("hover", "hover", "zuav.agents.hover:HoverAgent", torch="never",
                  learns=False)
register_approach("random", "random", "zuav.agents.hover:RandomAgent", torch="never",
                  learns=False)

# A new scenario: its builder in zuav/scenarios/ and one line here.
register_scenario("city", "zuav.scenarios.sumo:from_settings", static=False,
                  area="zuav.scenarios.sumo:resolve_area",
                  first_tick="zuav.scenarios.sumo:warmup_note")
register_scenario("clusters", "zuav.scenarios:static_layout")
register_scenario("cross", "zuav.scenarios:static_layout")
register_scenario("edge", "zuav.scenarios:static_layout")
register_scenario("file", "zuav.scenarios:users_csv", option=False)
register_scenario("sumo", "zuav.scenarios.sumo:from_settings", option=False, static=False,
                  area="zuav.scenarios.sumo:resolve_area",
                  first_tick="zuav.scenarios.sumo:warmup_note")
