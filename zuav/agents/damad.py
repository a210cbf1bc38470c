"""DAMAD-DDQN: DACEMAD-DDQN's density-aware agent without communication.

The authors' own control (AUTHORS-CODE.md): the same dense goal and hover lock as
DACEMAD-DDQN (`zuav.agents.goal`, registered with ``goal=True``), the same bests C_j*,
(x*, y*), but no beacons (`communicates = False`): no neighbour table, no cooperative
factor. Run beside DACEMAD-DDQN it says how much of DACEMAD's score communication
carries. State, 8 numbers, scaled like DACEMAD-DDQN's (`DQNAgent.own_inputs`):

    idx    value      scaled by
    0-2    x, y, h    area width, height, max(width, height)
    3      C_j        users present / UAVs
    4      e_j        one step of hovering
    5      C_j / C_j* - (reward.bests = before: (C_j+1)/(C_j*+1))
    6-7    x*, y*     area width, height

Reward: DACEMAD-DDQN's eq. 8 without the cooperative factor: omega plus the own term in
the `[reward]` reading (+-C_j/C_j* by the sign of the change, or +1 / 0 / -1); a step
that reaches the goal earns goal.reward instead.
"""

from __future__ import annotations

import numpy as np

from zuav.agents.base import LocalObs
from zuav.agents.dqn_agent import DQNAgent, Measures, energy_term


class DamadAgent(DQNAgent):
    """DAMAD-DDQN: own x, y, h, C_j, e_j, C_j/C_j*, x*, y*; no beacons."""

    communicates = False

    @staticmethod
    def input_size(k: int) -> int:
        return 8

    def state(self, obs: LocalObs, m: Measures) -> np.ndarray:
        b = self.bests
        return np.asarray(self.own_inputs(obs, m) + [
            self.readings.ratio(m.connected, b.connected),
            b.x / self.scale_xy[0], b.y / self.scale_xy[1]], dtype=np.float32)

    def state_high(self) -> list[float]:
        return self.own_high() + [np.inf, 1.0, 1.0]  # C/C* may pass 1 (bests after)

    def reward(self, prev: Measures, now: Measures) -> float:
        r_c = self.readings.ratio(now.connected, self.bests.connected)
        return energy_term(prev.energy, now.energy) + self.readings.own(
            prev.connected, now.connected, r_c)
