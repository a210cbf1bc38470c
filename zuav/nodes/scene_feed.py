"""The supervisor's Foxglove feed: every `WorldState` it receives, as the 3-D scene.

The supervisor is the process of `zuav up` that sees every world state. This turns one
into a `SceneState` (who serves whom is the env's association, `WorldState.serving`)
and hands it to a `FoxgloveSink`: the run directory's ``scene.mcap``
(every `mesh.scene_every` ticks; a restarted supervisor starts ``scene-1.mcap``, ...) and,
with `zuav up --live`, the Foxglove WebSocket server. Nothing is built for a tick no sink
takes.
"""

from __future__ import annotations

import socket
from pathlib import Path

import numpy as np

from zuav.config import Settings
from zuav.errors import InputError
from zuav.foxglove.scene import SceneState
from zuav.foxglove.sink import FoxgloveSink, live_line, parse_address
from zuav.mesh.messages import WorldState
from zuav.model.coverage import auto_radius
from zuav.progress import say
from zuav.run.runlog import scene_path


class SceneFeed:
    def __init__(self, run_dir: Path, settings: Settings, live: str | None = None,
                 live_fd: int | None = None) -> None:
        """`live` ([HOST:]PORT) with `live_fd`: serve on that listening socket (`zuav up`
        opened it and said where); without: listen there (a supervisor started by hand),
        and if it cannot, say so in one line and go on unwatched."""
        self.every = settings.mesh.scene_every
        self.file = FoxgloveSink(mcap=scene_path(run_dir)) if self.every else None
        self.live = None
        if live and live_fd is not None:
            self.live = FoxgloveSink(live_socket=socket.socket(fileno=live_fd))
        elif live:
            host, port = parse_address(live)
            try:
                self.live = FoxgloveSink(live=(host, port))
                say(live_line(host, self.live.port))
            except InputError as e:  # the run goes on unwatched
                say(f"zuav supervisor: {e}; the run goes on without --live")
        w = settings.world
        self.coverage_radius = settings.radio.coverage_radius or auto_radius(
            w.width, w.height, w.uavs)
        self.comm_range = settings.neighbours.comm_range
        self.altitude, self.width, self.height = w.altitude, w.width, w.height
        self.users_xy = np.zeros((0, 2))

    def world(self, w: WorldState) -> None:
        if w.user_xy is not None:  # the env sends users only when they moved
            self.users_xy = np.asarray(w.user_xy, dtype=np.float64).reshape(-1, 2)
        record = self.file is not None and w.tick % self.every == 0
        watch = self.live is not None and self.live.wanted()
        if not (record or watch):
            return
        s = self.state(w)
        if record:
            self.file.publish(s)
        if watch:
            self.live.publish(s)

    def state(self, w: WorldState) -> SceneState:
        serving = w.serving if w.serving is not None and len(w.serving) == len(
            self.users_xy) else None
        return SceneState(
            episode=w.episode, tick=w.tick, uav_xy=w.uav_xy, altitude=self.altitude,
            connected=w.connected, energy=w.energy, bits=w.bits, battery=w.battery,
            users_xy=self.users_xy, serving=serving,
            comm_range=self.comm_range, coverage_radius=self.coverage_radius,
            width=self.width, height=self.height)

    def close(self) -> None:
        for sink in (self.file, self.live):
            if sink is not None:
                sink.close()
