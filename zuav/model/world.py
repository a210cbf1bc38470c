"""The world: the fleet, its users, and one step of both.

`World.reset(episode)` puts every UAV at its take-off position with a full battery and
starts the user source's episode; `World.step(moves)` applies one displacement per UAV,
advances the users by dt, and serves them. Both return a `Tick`: what every UAV can
measure about itself, and the step's metrics.

A move is a displacement (dx, dy) of at most the step size: the five discrete actions
and a continuous (heading, distance) action are the same thing here. The UAVs are kept
within a box (`world.box`, by default the area): a move that would leave it is clipped to
its border or reflected off it (`world.border`, `Border`), and the energy model prices
the distance the UAV actually flew. A UAV whose battery is empty stops: it neither moves,
nor transmits, nor spends energy. `World.pre_move_actions` draws the random move with
which an episode may start (`world.pre_move`; `zuav.model.episode`).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from zuav.config import Settings
from zuav.model.coverage import CoverageLog, auto_radius, covered_by
from zuav.model.energy import Energy
from zuav.model.radio import Radio, disc_radius
from zuav.model.users import Users, UserSource

# The five discrete actions of MODEL.md as unit displacements, in the paper's order:
# (+s, 0), (-s, 0), (0, +s), (0, -s), (0, 0).
ACTIONS = np.array([(1.0, 0.0), (-1.0, 0.0), (0.0, 1.0), (0.0, -1.0), (0.0, 0.0)])
HOVER = 4


@dataclass(frozen=True)
class Tick:
    """The world after a reset or a step: per-UAV measurements and the step's metrics."""

    episode: int
    tick: int
    """0 after reset; t after the t-th step."""
    uav_xy: np.ndarray
    """(uavs, 2) positions, metres."""
    altitude: float
    connected: np.ndarray
    """(uavs,) int64, C_j: users each UAV serves above the SINR threshold (or, with
    ``radio.coverage = "disc"``, within the disc of their nearest UAV)."""
    energy: np.ndarray
    """(uavs,) J each UAV spent in this step (tick 0: one step of hovering)."""
    bits: np.ndarray
    """(uavs,) bits each UAV delivered in this step (sum of its users' rates x dt)."""
    distance: np.ndarray
    """(uavs,) metres each UAV flew in this step."""
    battery: np.ndarray
    """(uavs,) J left in each battery."""
    users: Users
    """The users present at this tick."""
    covered: np.ndarray
    """(uavs,) int64: users within the coverage radius of each UAV, by distance alone
    (`zuav.model.coverage`; MADDPG's reward, not the SINR metrics)."""
    fairness: float
    """Jain's index of the users' covered-tick counts in this episode so far."""
    serving: np.ndarray
    """(users,) int64: the UAV serving each user present (the association: the strongest
    SINR above the threshold, or with ``radio.coverage = "disc"`` its nearest UAV's disc),
    -1 for a user no UAV serves."""

    @property
    def n_users(self) -> int:
        return len(self.users)

    @property
    def connected_total(self) -> int:
        return int(self.connected.sum())

    @property
    def alive(self) -> np.ndarray:
        """(uavs,) bool, battery not empty."""
        return self.battery > 0.0


class Border:
    """Where a move that would leave the UAVs' box ends (the world's step, the agent
    node's look-ahead, MADDPG's border test): on its border (clip), or bounced back off
    it by the overshoot (reflect; a bounce past the far side too is clipped)."""

    def __init__(self, box: tuple[float, float, float, float], reflect: bool = False) -> None:
        self.lo = np.array(box[:2], dtype=np.float64)
        self.hi = np.array(box[2:], dtype=np.float64)
        self.reflect = reflect
        self._box = (*self.lo.tolist(), *self.hi.tolist())  # `point`'s, in floats

    @classmethod
    def from_settings(cls, settings: Settings) -> Border:
        return cls(settings.uav_box(), settings.world.border == "reflect")

    def __call__(self, xy: np.ndarray | tuple[float, float]) -> np.ndarray:
        """Positions (..., 2) moved into the box."""
        xy = np.asarray(xy, dtype=np.float64)
        if self.reflect:
            xy = np.where(xy < self.lo, 2.0 * self.lo - xy, xy)
            xy = np.where(xy > self.hi, 2.0 * self.hi - xy, xy)
        return np.clip(xy, self.lo, self.hi)

    def point(self, x: float, y: float) -> tuple[float, float]:
        """One position moved into the box, as `__call__` moves it, in plain floats (the
        agent node's look-ahead, every tick: no arrays for two numbers)."""
        lx, ly, hx, hy = self._box
        if self.reflect:
            x, y = (2.0 * lx - x if x < lx else x), (2.0 * ly - y if y < ly else y)
            x, y = (2.0 * hx - x if x > hx else x), (2.0 * hy - y if y > hy else y)
        return min(max(x, lx), hx), min(max(y, ly), hy)


class World:
    """UAVs, users, radio and energy; no I/O, no learning."""

    def __init__(self, settings: Settings, users: UserSource) -> None:
        w = settings.world
        self.width, self.height = w.width, w.height
        self.altitude, self.dt, self.step_size = w.altitude, w.dt, w.step_size
        self.takeoff = settings.takeoff_positions()
        self.n = len(self.takeoff)
        self.border = Border.from_settings(settings)
        self.seed = settings.run.seed
        self.radio = Radio.from_settings(settings.radio)
        self.disc = (disc_radius(w.altitude, settings.radio.disc_radius)
                     if settings.radio.coverage == "disc" else None)
        self.energy = Energy.from_settings(settings.energy)
        self.users = users
        self.coverage_radius = settings.radio.coverage_radius or auto_radius(
            self.width, self.height, self.n)
        self._coverage = CoverageLog()
        self._xyz = np.empty((self.n, 3))
        self._xyz[:, 2] = self.altitude
        self._battery = np.full(self.n, self.energy.battery_j)
        self.episode = -1
        self.tick = 0

    @property
    def positions(self) -> np.ndarray:
        return self._xyz[:, :2].copy()

    def reset(self, episode: int) -> Tick:
        """Start `episode`: every UAV at take-off, full batteries, the source's users."""
        self.episode, self.tick = episode, 0
        self._xyz[:, :2] = self.takeoff
        self._battery[:] = self.energy.battery_j
        self._coverage.reset()
        users = self.users.reset(episode)
        hover = np.full(self.n, self.energy.hover_step(self.dt))
        return self._serve(users, hover, np.zeros(self.n))

    def step(self, moves: np.ndarray) -> Tick:
        """Apply one (dx, dy) per UAV (clipped to the step size and the area), serve users."""
        moves = np.asarray(moves, dtype=np.float64).reshape(self.n, 2)
        alive = self._battery > 0.0
        length = np.hypot(moves[:, 0], moves[:, 1])
        scale = np.where(length > self.step_size, self.step_size / np.maximum(length, 1e-300), 1.0)
        moves = moves * scale[:, None] * alive[:, None]
        old = self._xyz[:, :2].copy()
        self._xyz[:, :2] = self.border(old + moves)
        flown = np.hypot(*(self._xyz[:, :2] - old).T)
        # Fixed constants price the action (a move bounced back to where it began is
        # still a move); the power model, the distance flown.
        priced = flown if self.energy.fixed is None else np.hypot(*moves.T)
        spent = np.where(alive, np.minimum(self.energy.step_energy(priced, self.dt),
                                           self._battery), 0.0)
        self._battery -= spent
        self.tick += 1
        return self._serve(self.users.step(), spent, flown)

    def _serve(self, users: Users, spent: np.ndarray, flown: np.ndarray) -> Tick:
        alive = self._battery > 0.0
        if self.disc is None:
            assoc = self.radio.associate(users.xy, self._xyz, active=alive.astype(np.float64))
        else:
            assoc = self.radio.associate_disc(users.xy, self._xyz, self.disc,
                                              active=alive.astype(np.float64))
        near = covered_by(users.xy, self._xyz, self.coverage_radius, alive)
        fairness = self._coverage.add(users.ids, near.any(axis=0))
        return Tick(
            episode=self.episode,
            tick=self.tick,
            uav_xy=self._xyz[:, :2].copy(),
            altitude=self.altitude,
            connected=assoc.counts,
            energy=spent,
            bits=assoc.rate_per_uav * self.dt,
            distance=flown,
            battery=self._battery.copy(),
            users=users,
            covered=near.sum(axis=1, dtype=np.int64),
            fairness=fairness,
            serving=np.where(assoc.connected, assoc.serving, -1).astype(np.int64),
        )

    def pre_move_actions(self) -> np.ndarray:
        """(uavs,) int64: the actions of the current episode's random first move
        (`world.pre_move`), seeded by the run's seed and the episode, so that every runner
        draws the same."""
        rng = np.random.default_rng([self.seed, self.episode, 0x9E])
        return rng.integers(len(ACTIONS), size=self.n)

    def action_moves(self, actions: np.ndarray) -> np.ndarray:
        """Displacements (uavs, 2) of discrete action indices (0-4)."""
        return ACTIONS[np.asarray(actions, dtype=np.int64)] * self.step_size
