"""A plugin from the tests alone (`run.plugins = ["zuav_toy_plugin"]`): toy approaches, a
toy scenario with an area of its own and a toy message kind, registered on import, with
no edit anywhere in zuav/."""

from __future__ import annotations

import os
import time
from dataclasses import dataclass
from typing import ClassVar

import numpy as np

from zuav import registry
from zuav.agents.base import Agent, LocalObs
from zuav.config import Settings
from zuav.mesh.messages import message, nat, nonneg, run_id, text
from zuav.model.users import StaticUsers, UserSource


class EastAgent(Agent):
    """Flies east one step a tick, and knows nothing else."""

    communicates = False
    learns = False

    def act(self, obs: LocalObs) -> np.ndarray | None:
        return None if obs.last else np.array([self.settings.world.step_size, 0.0])


registry.register_approach("toy_east", "Toy east", EastAgent)


class SlowStartAgent(EastAgent):
    """Flies east; but on the UAV that ``ZUAV_TOY_SLOW_START="<uav>:<seconds>"`` names,
    making the agent takes that long, all of it on the CPU: an agent importing torch on
    a busy machine."""

    def __init__(self, settings: Settings, uav: int) -> None:
        super().__init__(settings, uav)
        who, _, seconds = os.environ.get("ZUAV_TOY_SLOW_START", "").partition(":")
        if who == str(uav):
            end = time.process_time() + float(seconds)
            while time.process_time() < end:
                pass


registry.register_approach("toy_slow_start", "Toy slow start", SlowStartAgent)


class GossipAgent(EastAgent):
    """Shares with the whole fleet (`Agent.shares`), but is registered as if it did not:
    a mistake `make_agent` refuses (the env would name no UAV to wait for)."""

    shares = True


registry.register_approach("toy_gossip", "Toy gossip", GossipAgent)


@message("uav", sender="uav", record=True)
@dataclass(frozen=True, slots=True)
class Ping:
    """A toy message: UAV `uav` says hello (test -> supervisor, recorded)."""

    KIND: ClassVar[str] = "ping"

    run: str = run_id()
    uav: int = nat()
    loudness: float = nonneg(hi=10.0)
    """In [0, 10]."""
    note: str = text("")


class MuteAgent(EastAgent):
    """Never moves, and so sends no action: from the env's side, every UAV of the
    fleet silent every tick (as when the fleet lost the lockstep)."""

    def act(self, obs: LocalObs) -> np.ndarray | None:
        return None


registry.register_approach("toy_mute", "Toy mute", MuteAgent)


STRIP = (2000.0, 500.0)
"""The toy scenario's own area, metres: a strip of road."""


def strip_area(settings: Settings) -> Settings:
    """The toy scenario's area: `STRIP`, whatever the settings' size."""
    import dataclasses

    w = dataclasses.replace(settings.world, width=STRIP[0], height=STRIP[1])
    return dataclasses.replace(settings, world=w)


def strip_users(settings: Settings) -> UserSource:
    """`scenario.users` users in a row along the strip's middle, never moving."""
    w, n = settings.world, settings.scenario.users
    xy = np.column_stack([np.linspace(0.0, w.width, n), np.full(n, w.height / 2)])
    return StaticUsers(xy, w.width, w.height)


def strip_first_tick(settings: Settings) -> str:
    """What the strip's first tick waits for: said at start-up."""
    return f"the strip lines up its {settings.scenario.users} users"


registry.register_scenario("toy_strip", strip_users, area=strip_area,
                           first_tick=strip_first_tick)
