"""`zuav sim`'s view of its world for Foxglove: a world `Tick` as a `SceneState`, to the
live server (`watcher`, `--live`) and to the run directory's scene.mcap (`SceneFile`)."""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path

from zuav.config import Settings
from zuav.foxglove.scene import SceneState
from zuav.foxglove.sink import FoxgloveSink
from zuav.model.world import Tick, World


def scene_state(tick: Tick, world: World, comm_range: float) -> SceneState:
    """The tick as the scene shows it (who serves whom: the tick's association)."""
    return SceneState(
        episode=tick.episode, tick=tick.tick, uav_xy=tick.uav_xy, altitude=tick.altitude,
        connected=tick.connected, energy=tick.energy, bits=tick.bits, battery=tick.battery,
        users_xy=tick.users.xy, serving=tick.serving, comm_range=comm_range,
        coverage_radius=world.coverage_radius, width=world.width, height=world.height)


def watcher(sink: FoxgloveSink, comm_range: float) -> Callable[[Tick, World], None]:
    """`zuav.sim.run`'s `watch`: each tick to the sink, built only when it is wanted."""

    def watch(tick: Tick, world: World) -> None:
        if sink.wanted():
            sink.publish(scene_state(tick, world, comm_range))

    return watch


class SceneFile:
    """`zuav sim`'s scene.mcap: every `mesh.scene_every`-th tick of every episode (tick 0
    included, as the supervisor's `SceneFeed` records `zuav up`'s), the same channels as
    `--live`; with scene_every = 0 no file. A `watch` for `zuav.sim.run`; `close` ends the
    file (an interrupted run's file is complete up to its last tick)."""

    def __init__(self, path: Path, settings: Settings) -> None:
        self.every = settings.mesh.scene_every
        self.comm_range = settings.neighbours.comm_range
        self.sink = FoxgloveSink(mcap=path) if self.every else None

    def __call__(self, tick: Tick, world: World) -> None:
        if self.sink is not None and tick.tick % self.every == 0:
            self.sink.publish(scene_state(tick, world, self.comm_range))

    def close(self) -> None:
        if self.sink is not None:
            self.sink.close()


def chain(*watches: Callable[[Tick, World], None] | None) -> Callable[[Tick, World], None]:
    """One `watch` calling each of `watches` (None ones left out) in turn."""
    todo = [w for w in watches if w is not None]

    def watch(tick: Tick, world: World) -> None:
        for w in todo:
            w(tick, world)

    return watch
