"""Scenarios: where a world's users come from (static layouts, a CSV file, SUMO, a
recorded trace of any of them: `zuav.scenarios.trace`).

Which builder serves which `scenario.name` is `zuav.registry.SCENARIOS`.
"""

from __future__ import annotations

from zuav import registry
from zuav.config import Settings
from zuav.model.users import StaticUsers, UserSource
from zuav.scenarios import static


def build_user_source(settings: Settings) -> UserSource:
    """The user source the settings name (a recorded trace of it when `scenario.trace`
    is set). Raises ZuavError for unusable input."""
    if settings.scenario.trace:
        from zuav.scenarios.trace import replay

        return replay(settings)
    entry = registry.SCENARIOS.get(settings.scenario.name)
    if entry is None:  # pragma: no cover - Settings.validate checks
        raise AssertionError(f"unvalidated scenario {settings.scenario.name!r}")
    return registry.resolve(entry.build)(settings)


def static_layout(settings: Settings) -> UserSource:
    """One of the paper's static layouts (`static.LAYOUTS`), seeded by the run."""
    sc, w = settings.scenario, settings.world
    xy = static.layout(sc.name, sc.users, w.width, w.height, settings.run.seed)
    return StaticUsers(xy, w.width, w.height)


def users_csv(settings: Settings) -> UserSource:
    """Static users read from `scenario.users_file`."""
    sc, w = settings.scenario, settings.world
    return StaticUsers(static.read_csv(sc.users_file, w.width, w.height), w.width, w.height)
