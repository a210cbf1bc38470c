"""Shared fixtures: small, fast, seeded settings for every test."""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import numpy as np
import pytest

from zuav.config import Settings
from zuav.model.users import StaticUsers
from zuav.model.world import World

# The files of the longest process tests, longest first: with one file per xdist worker
# at a time (`--dist loadfile`, and `--no-loadscope-reorder` so that xdist keeps this
# order), the suite ends soonest when they start first rather than last (measured with
# --durations on 2 cores: each takes minutes).
FIRST = ("test_lose_nothing.py", "test_faults.py", "test_two_hosts.py", "test_identity.py",
         "test_study.py", "test_ablation.py", "test_up.py", "test_slow_not_dead.py",
         "test_prepare.py", "test_supervisor_restart.py", "test_presets.py",
         "test_reproduce.py")


def pytest_collection_modifyitems(items: list[pytest.Item]) -> None:
    order = {name: i for i, name in enumerate(FIRST)}
    items.sort(key=lambda it: order.get(it.path.name, len(FIRST)))  # stable within a file


# MODEL.md's reference propulsion powers (W) at 0, 5, 10, 15 and 20 m/s.
P_REF = {0: 168.48, 5: 143.57, 10: 125.78, 15: 137.72, 20: 176.35}


def make_settings(**overrides: Any) -> Settings:
    """Small settings (a few UAVs and users, short episodes, tiny batches), validated.

    Keyword arguments are ``section__key=value`` overrides, e.g. ``world__uavs=2``.
    """
    s = Settings()
    s.scenario.name = "clusters"
    s.run.episodes = 2
    s.run.steps = 5
    s.run.seed = 0
    s.world.width = 1000.0
    s.world.height = 1000.0
    s.world.uavs = 3
    s.scenario.users = 40
    s.agent.hidden = [32, 16]
    s.agent.batch_size = 8
    s.agent.buffer_size = 64
    s.agent.target_update = 10
    for name, value in overrides.items():
        section, key = name.split("__", 1)
        sec = getattr(s, section)
        if not hasattr(sec, key):
            raise AttributeError(f"no setting {section}.{key}")
        setattr(sec, key, value)
    return s.validate()


@pytest.fixture
def small_settings() -> Callable[..., Settings]:
    """A factory of small settings: ``small_settings(world__uavs=2, run__steps=10)``."""
    return make_settings


def make_world(settings: Settings, users_xy: Any) -> World:
    """A world over static users at the given positions."""
    xy = np.asarray(users_xy, dtype=np.float64).reshape(-1, 2)
    return World(settings, StaticUsers(xy, settings.world.width, settings.world.height))


@pytest.fixture
def world_factory() -> Callable[..., World]:
    """``world_factory(settings, [[x, y], ...])``: a world over those static users."""
    return make_world


@pytest.fixture
def up_runs():
    """Start `zuav up` runs (meshrun.ZuavUp); every process of each is killed at the end."""
    from meshrun import ZuavUp

    started: list[ZuavUp] = []

    def start(out, *args: str, **kw) -> ZuavUp:
        run = ZuavUp(out, *args, **kw)
        started.append(run)
        return run

    yield start
    for run in started:
        run.stop()
        # Shown by pytest only when the test failed: what the run's processes said.
        print(f"--- zuav up {run.out} (exit {run.proc.returncode}), stderr's tail:\n"
              f"{run.output()[1][-4000:]}")
        run.remove_output()
