"""The interference-limited air-to-ground channel (paper eq. 1-3: SINR, rate, connectivity
score; MODEL.md "Radio").

Every UAV transmits on the same band, always in line of sight. The power user i receives
from UAV j is ``beta * P * d_ij ** -alpha`` with d_ij the 3-D distance; every other
active UAV is interference:

    SINR_ij = S_ij / (sum_{z != j} S_iz + sigma^2)

A user is served by the UAV that gives it the strongest SINR and is connected when that
SINR exceeds gamma_th. A connected user's rate is ``Bw * log2(1 + SINR)``.

``radio.coverage = "disc"`` is the authors' rule instead (`associate_disc`): a user is
served by the nearest UAV (horizontally) and connected when it is within the disc radius,
sqrt((1.8 h)^2 - h^2) by default; its rate is still ``Bw * log2(1 + SINR)`` of that link.

Everything here is vectorised over users x UAVs and has no state.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from zuav.config import RadioSettings


def db_to_linear(db: float) -> float:
    return float(10.0 ** (db / 10.0))


def dbm_to_watts(dbm: float) -> float:
    return float(10.0 ** ((dbm - 30.0) / 10.0))


@dataclass(frozen=True)
class Radio:
    """The channel's constants in linear units."""

    tx_power_w: float
    beta: float
    alpha: float
    noise_w: float
    sinr_threshold: float
    bandwidth_hz: float

    @classmethod
    def from_settings(cls, s: RadioSettings) -> Radio:
        return cls(
            tx_power_w=dbm_to_watts(s.tx_power_dbm),
            beta=s.beta,
            alpha=s.alpha,
            noise_w=dbm_to_watts(s.noise_dbm),
            sinr_threshold=db_to_linear(s.sinr_threshold_db),
            bandwidth_hz=s.bandwidth_hz,
        )

    # -- the pieces, one equation each ------------------------------------------------
    def received_power(self, users_xy: np.ndarray, uav_xyz: np.ndarray) -> np.ndarray:
        """S, (users, uavs) watts: beta * P * d^-alpha with d the 3-D distance (in eq. 1)."""
        d2 = squared_distances(users_xy, uav_xyz)
        if self.alpha == 2.0:
            return np.divide(self.beta * self.tx_power_w, d2, out=d2)
        return (self.beta * self.tx_power_w) * d2 ** (-self.alpha / 2.0)

    def sinr_matrix(self, power: np.ndarray, active: np.ndarray | None = None) -> np.ndarray:
        """SINR, (users, uavs): each UAV's signal over the others' plus noise (eq. 1).

        `active` (uavs,) masks UAVs that transmit; an inactive UAV neither serves nor
        interferes (its column is 0).
        """
        if active is not None:
            power = power * active
        interference = power.sum(axis=1, keepdims=True) - power
        return power / (interference + self.noise_w)

    def rate(self, sinr: np.ndarray) -> np.ndarray:
        """Shannon rate in bit/s of a link with this SINR (eq. 2)."""
        return self.bandwidth_hz * np.log2(1.0 + sinr)

    # -- the whole association, fast path -------------------------------------------
    def associate(
        self, users_xy: np.ndarray, uav_xyz: np.ndarray, active: np.ndarray | None = None
    ) -> Association:
        """Serve every user from its strongest-SINR UAV.

        The SINR of user i from UAV j is S_ij / (T_i - S_ij + sigma^2), with T_i the
        total received power: increasing in S_ij, so the strongest-SINR UAV is the
        strongest-signal one, and the full SINR matrix is never needed. This is the
        same result as ``sinr_matrix(...).argmax(1)`` (tested), in a third of the work.
        """
        n_uavs = len(uav_xyz)
        if len(users_xy) == 0 or n_uavs == 0:
            return Association.empty(len(users_xy), n_uavs)
        power = self.received_power(users_xy, uav_xyz)
        if active is not None:
            power *= active
        total = power.sum(axis=1)
        serving = power.argmax(axis=1)
        best = np.take_along_axis(power, serving[:, None], axis=1)[:, 0]
        sinr = best / (total - best + self.noise_w)
        connected = sinr > self.sinr_threshold
        rates = np.where(connected, self.rate(sinr), 0.0)
        counts = np.bincount(serving[connected], minlength=n_uavs)
        bits = np.bincount(serving, weights=rates, minlength=n_uavs)
        return Association(serving, sinr, connected, rates, counts.astype(np.int64), bits)


    def associate_disc(self, users_xy: np.ndarray, uav_xyz: np.ndarray, radius: float,
                       active: np.ndarray | None = None) -> Association:
        """Serve every user from its nearest active UAV (horizontal distance); connected
        within `radius`. The rate is the SINR rate of that link (interference from every
        other active UAV)."""
        n_uavs = len(uav_xyz)
        if len(users_xy) == 0 or n_uavs == 0:
            return Association.empty(len(users_xy), n_uavs)
        dx = users_xy[:, 0:1] - uav_xyz[:, 0]
        dy = users_xy[:, 1:2] - uav_xyz[:, 1]
        d2 = dx * dx + dy * dy
        if active is not None:
            d2 = np.where(np.asarray(active) > 0, d2, np.inf)
        serving = d2.argmin(axis=1)
        near = np.take_along_axis(d2, serving[:, None], axis=1)[:, 0]
        connected = near <= radius * radius
        power = self.received_power(users_xy, uav_xyz)
        if active is not None:
            power *= active
        own = np.take_along_axis(power, serving[:, None], axis=1)[:, 0]
        sinr = own / (power.sum(axis=1) - own + self.noise_w)
        rates = np.where(connected, self.rate(sinr), 0.0)
        counts = np.bincount(serving[connected], minlength=n_uavs)
        bits = np.bincount(serving, weights=rates, minlength=n_uavs)
        return Association(serving, sinr, connected, rates, counts.astype(np.int64), bits)


def disc_radius(altitude: float, radius: float = 0.0) -> float:
    """The disc rule's radius: `radius`, or sqrt((1.8 h)^2 - h^2) when it is 0."""
    return radius if radius > 0 else altitude * float(np.sqrt(1.8**2 - 1.0))


@dataclass(frozen=True)
class Association:
    """Who serves whom in one tick."""

    serving: np.ndarray
    """(users,) int, index of the strongest-SINR UAV of each user."""
    sinr: np.ndarray
    """(users,) float, the SINR from that UAV (linear)."""
    connected: np.ndarray
    """(users,) bool, SINR above the threshold."""
    rates: np.ndarray
    """(users,) float, bit/s of each user; 0 when not connected."""
    counts: np.ndarray
    """(uavs,) int64, connectivity score C_j: the connected users each UAV serves."""
    rate_per_uav: np.ndarray
    """(uavs,) float, sum of the rates of each UAV's connected users, bit/s."""

    @classmethod
    def empty(cls, n_users: int, n_uavs: int) -> Association:
        return cls(
            serving=np.zeros(n_users, dtype=np.int64),
            sinr=np.zeros(n_users),
            connected=np.zeros(n_users, dtype=bool),
            rates=np.zeros(n_users),
            counts=np.zeros(n_uavs, dtype=np.int64),
            rate_per_uav=np.zeros(n_uavs),
        )


def squared_distances(users_xy: np.ndarray, uav_xyz: np.ndarray) -> np.ndarray:
    """(users, uavs) squared 3-D distances; users are on the ground (z = 0)."""
    d2 = users_xy[:, 0:1] - uav_xyz[:, 0]
    d2 *= d2
    dy = users_xy[:, 1:2] - uav_xyz[:, 1]
    dy *= dy
    d2 += dy  # in place, in the order of dx * dx + dy * dy + z * z: the same values
    d2 += uav_xyz[:, 2] * uav_xyz[:, 2]
    return d2
