"""The neighbour relation table each UAV keeps, like 3GPP ANR (TS 36.300, 22.3.2a).

A UAV hears beacons; a beacon from within the communication range adds its sender to
the table or refreshes it, one from out of range removes it. An entry not refreshed for
`timeout_ticks` ticks is removed. The state reads the K nearest entries, padded.

Time is the tick counter, not the wall clock, so the table is the same in the
in-process runner and in the mesh, and the same on every rerun.
"""

from __future__ import annotations

import math
import struct
import zlib
from dataclasses import dataclass

import numpy as np


def beacon_reach(comm_range: float, step_size: float) -> float:
    """How far a UAV's beacon of this tick can matter to another UAV's table.

    A neighbour within the range now is added or refreshed; one that was within range
    at the previous tick (so within range + 2 steps now, both having moved a step) is
    removed by its out-of-range beacon. Beyond range + 2 steps a beacon changes nothing.
    The mesh sizes its grid cells and its lockstep barrier by this distance.
    """
    return comm_range + 2.0 * step_size


def link_drops(seed: int, receiver: int, sender: int, episode: int, tick: int,
               share: float) -> bool:
    """Whether the link from `sender` to `receiver` loses the beacon of (episode, tick).

    A seeded draw per (receiver, sender, episode, tick), the same in every runner and on
    every rerun, so that a study of lossy links is as reproducible as a clean run.
    """
    if share <= 0.0:
        return False
    key = struct.pack("<5q", seed, receiver, sender, episode, tick)
    return zlib.crc32(key) / 2**32 < share


@dataclass(frozen=True)
class Beacon:
    """What a UAV tells its neighbours each tick."""

    uav: int
    tick: int
    x: float
    y: float
    connected: int
    """C_z: the users the sender serves."""
    energy: float
    """e_z: joules the sender spent in its last step."""
    neighbourhood: int = 0
    """The sender's C_o (itself and its neighbours) of its previous tick; informational."""


@dataclass(frozen=True)
class NeighbourView:
    """The K nearest neighbours, padded, as the state reads them."""

    distance: np.ndarray
    """(K,) metres; a missing neighbour reads as the communication range."""
    connected: np.ndarray
    """(K,) C_z; 0 for a missing neighbour."""
    energy: np.ndarray
    """(K,) e_z joules; 0 for a missing neighbour."""
    count: int
    """How many of the K slots are real neighbours."""


class NeighbourTable:
    """Neighbours heard within range, keyed by UAV id."""

    def __init__(self, owner: int, comm_range: float, timeout_ticks: int) -> None:
        self.owner = owner
        self.comm_range = float(comm_range)
        self.timeout_ticks = int(timeout_ticks)
        self._entries: dict[int, tuple[Beacon, int]] = {}  # uav -> (beacon, tick heard)
        self.heard = 0
        """Beacons handed to `hear` (in range or not), for traffic accounting."""

    def __len__(self) -> int:
        return len(self._entries)

    def __contains__(self, uav: int) -> bool:
        return uav in self._entries

    def ids(self) -> list[int]:
        return sorted(self._entries)

    def clear(self) -> None:
        self._entries.clear()

    def _in_range(self, own_xy: tuple[float, float], b: Beacon) -> bool:
        return math.hypot(b.x - own_xy[0], b.y - own_xy[1]) <= self.comm_range

    def hear(self, b: Beacon, own_xy: tuple[float, float], now: int) -> bool:
        """Take a beacon heard at tick `now`; True if its sender is (now) a neighbour."""
        self.heard += 1
        if b.uav == self.owner:
            return False
        if self._in_range(own_xy, b):
            self._entries[b.uav] = (b, now)
            return True
        self._entries.pop(b.uav, None)
        return False

    def expire(self, own_xy: tuple[float, float], now: int) -> list[int]:
        """Drop entries not heard for the timeout or now out of range; return their ids."""
        gone = [
            u for u, (b, heard) in self._entries.items()
            if now - heard >= self.timeout_ticks or not self._in_range(own_xy, b)
        ]
        for u in gone:
            del self._entries[u]
        return gone

    def total_connected(self) -> int:
        """Sum of C_z over every neighbour in the table."""
        return sum(b.connected for b, _ in self._entries.values())

    def nearest(self, own_xy: tuple[float, float], k: int) -> NeighbourView:
        """The k nearest neighbours (ties by id), padded to k slots."""
        x, y = own_xy
        # A table holds a handful of entries: sorting them in Python is several times
        # faster than numpy's call overhead, and this runs every tick of every agent.
        ranked = sorted((math.hypot(b.x - x, b.y - y), u, b)
                        for u, (b, _) in self._entries.items())[:k]
        pad = k - len(ranked)
        f8 = np.float64
        dist = np.array([d for d, _, _ in ranked] + [self.comm_range] * pad, dtype=f8)
        conn = np.array([b.connected for _, _, b in ranked] + [0] * pad, dtype=f8)
        energy = np.array([b.energy for _, _, b in ranked] + [0.0] * pad, dtype=f8)
        return NeighbourView(dist, conn, energy, len(ranked))
