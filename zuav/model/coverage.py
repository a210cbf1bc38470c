"""Coverage by distance alone, and its fairness over the users (Liu et al., IEEE TMC 2020).

MADDPG's reward (MODEL.md, baselines) ignores interference: a user within a horizontal
`radius` of a UAV counts as covered by it, whatever the SINR. The fairness of the
coverage is Jain's index of how long each user present has been covered so far in the
episode:

    f = (sum_k c_k)^2 / (n * sum_k c_k^2)

with c_k the ticks user k was covered (by any UAV) since the episode began or the user
appeared. f is 1 when every user was covered equally often and 1/n when one user had it
all; f is 0 before anyone was covered. The world reports both numbers every tick to every
approach (`zuav.model.world.Tick`); only MADDPG's reward reads them. The SINR metrics
(CDR, EE) are never computed from this.

MODEL.md gives no radius: 0 means the radius of a fair share of the area per UAV,
sqrt(width x height / (pi x uavs)), 535 m for 10 UAVs over 3 km x 3 km.
"""

from __future__ import annotations

import math

import numpy as np


def auto_radius(width: float, height: float, uavs: int) -> float:
    """The radius of a disc of one UAV's equal share of the area."""
    return math.sqrt(width * height / (math.pi * max(uavs, 1)))


def covered_by(users_xy: np.ndarray, uav_xy: np.ndarray, radius: float,
               active: np.ndarray | None = None) -> np.ndarray:
    """(uavs, users) bool: user k is within `radius` (horizontal) of UAV j, and UAV j is
    active (its battery is not empty).

    UAV-major, so that both reductions the world makes (is a user covered by anyone:
    an OR down the columns; how many users does each UAV cover: row sums) run along
    long contiguous rows; numpy reduces a short last axis slowly. The squares are summed
    per axis, in place."""
    dx = uav_xy[:, 0:1] - users_xy[:, 0]
    dy = uav_xy[:, 1:2] - users_xy[:, 1]
    dx *= dx
    dy *= dy
    dx += dy
    near = dx <= radius * radius
    if active is not None:
        near &= np.asarray(active, dtype=bool)[:, None]
    return near


def jain_index(counts: np.ndarray) -> float:
    """Jain's fairness index of non-negative counts; 0 for none or all zeros."""
    total = float(counts.sum())
    if total <= 0.0:
        return 0.0
    f = total * total / (len(counts) * float(np.square(counts, dtype=np.float64).sum()))
    return min(f, 1.0)  # at most 1 in exact arithmetic; never above it in floating point


class CoverageLog:
    """Per-user covered-tick counts over one episode, keyed by user id.

    Users that leave are forgotten; a user that comes back starts from 0 again.
    """

    def __init__(self) -> None:
        self._ids = np.zeros(0, dtype=np.int64)  # sorted
        self._counts = np.zeros(0, dtype=np.int64)

    def reset(self) -> None:
        self._ids = np.zeros(0, dtype=np.int64)
        self._counts = np.zeros(0, dtype=np.int64)

    def add(self, ids: np.ndarray, covered: np.ndarray) -> float:
        """Count one tick: `covered` (users,) bool for the users `ids` present now;
        returns the fairness of the counts of the users present."""
        if len(ids) == len(self._ids) and np.array_equal(ids, self._ids):
            self._counts = self._counts + covered  # the same users (static ones): no sort
            return jain_index(self._counts)
        counts = np.zeros(len(ids), dtype=np.int64)
        if len(self._ids) and len(ids):
            at = np.minimum(np.searchsorted(self._ids, ids), len(self._ids) - 1)
            known = self._ids[at] == ids
            counts[known] = self._counts[at[known]]
        counts += covered
        order = np.argsort(ids, kind="stable")
        self._ids, self._counts = ids[order], counts[order]
        return jain_index(counts)
