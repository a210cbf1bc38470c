"""Rotary-wing propulsion energy (Zeng, Xu, Zhang 2019; paper eq. 4-6).

    P(V) = k0 (1 + 3 V^2 / U_tip^2)
         + k1 (sqrt(1 + V^4 / (4 v0^4)) - V^2 / (2 v0^2))^(1/2)
         + (k2 / 2) V^3

The paper prints "+ V^2/(2 v0^2)" in the induced term; Zeng's model, which it cites,
has "-" (MODEL.md): we use "-" by default; ``energy.induced_sign = "plus"`` flies the
printed "+" (the authors' code). The last term is Zeng's 0.5 d0 rho s A V^3 with
k2 = d0 rho s A.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from zuav.config import EnergySettings


@dataclass(frozen=True)
class Energy:
    k0: float
    k1: float
    k2: float
    u_tip: float
    v0: float
    battery_j: float
    """Usable battery energy in joules (capacity x voltage)."""
    induced_sign: float = -1.0
    """-1: Zeng's "- V^2 / (2 v0^2)"; +1: the paper's printed "+"."""
    fixed: tuple[float, float] | None = None
    """(J of a step with a move, J of a step of hovering) instead of the power model
    (`energy.move_j`, `hover_j`: the authors' runs), or None."""

    @classmethod
    def from_settings(cls, s: EnergySettings) -> Energy:
        return cls(s.k0, s.k1, s.k2, s.u_tip, s.v0,
                   battery_j=s.battery_mah / 1000.0 * 3600.0 * s.battery_volts,
                   induced_sign=1.0 if s.induced_sign == "plus" else -1.0,
                   fixed=(s.move_j, s.hover_j) if s.move_j > 0 else None)

    def power(self, speed: np.ndarray | float) -> np.ndarray:
        """Propulsion power in watts at horizontal speed `speed` m/s (vectorised)."""
        v2 = np.square(np.asarray(speed, dtype=np.float64))
        blade = self.k0 * (1.0 + 3.0 * v2 / self.u_tip**2)
        induced = self.k1 * np.sqrt(
            np.sqrt(1.0 + v2 * v2 / (4.0 * self.v0**4))
            + self.induced_sign * v2 / (2.0 * self.v0**2))
        parasite = 0.5 * self.k2 * v2 * np.sqrt(v2)
        return blade + induced + parasite

    @property
    def hover_power(self) -> float:
        return float(self.power(0.0))

    def step_energy(self, distance: np.ndarray, dt: float) -> np.ndarray:
        """Energy in joules of flying `distance` metres in one step of dt (V = s / dt);
        with `fixed` constants, the move's or the hover's."""
        d = np.asarray(distance, dtype=np.float64)
        if self.fixed is not None:
            return np.where(d > 0.0, self.fixed[0], self.fixed[1])
        return dt * self.power(d / dt)

    def hover_step(self, dt: float) -> float:
        """J of one step of hovering (the scale of the agents' energies)."""
        return self.fixed[1] if self.fixed is not None else dt * self.hover_power
