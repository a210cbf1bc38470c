"""Every setting of a zuav run in one object, with the paper's defaults.

`Settings` is a tree of dataclasses, one section per concern. Each field carries its
help text in ``metadata["help"]`` and its own rule beside it (``ge``, ``gt``, ``le``,
``choices``: `_f`), which `Settings.validate` checks for every field in one pass before
the rules across fields; `zuav config` prints the whole tree as TOML with the help
text as comments, and a TOML file with the same sections overrides any of it. Loading
is strict: an unknown section or key, or a value of the wrong type, is a `ConfigError`
naming the key, so a typo never silently falls back to a default.

The resolved settings (every default filled in, UAV take-off positions included) are
written into every run directory as ``config.toml``; loading that file reruns the run.
"""

from __future__ import annotations

from zuav import registry
from zuav.config.sections import (  # noqa: F401 - the package's names
    AUTHORS_AREA,
    AUTHORS_TAKEOFF,
    PRESETS,
    TAKEOFF_LAYOUTS,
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
from zuav.config.settings import Settings, _sections  # noqa: F401


def __getattr__(name: str) -> tuple[str, ...]:
    """APPROACHES, SCENARIOS (what --scenario offers; "file" and "sumo" come with a
    file option) and STATIC_SCENARIOS, read from `zuav.registry` when asked for, so
    that they include the plugins' entries."""
    if name == "APPROACHES":
        return registry.approach_names()
    if name == "SCENARIOS":
        return registry.scenario_names(option=True)
    if name == "STATIC_SCENARIOS":
        return registry.scenario_names(option=True, static=True)
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
