"""CMAD-DDQN: communication-enabled, not density-aware (Omoniwa et al.; MODEL.md baselines).

The approach DACEMAD-DDQN extends: the same neighbour beacons and table, but no bests
in the state or the reward. State, 5 + 3K numbers (23 at K = 6), scaled like
DACEMAD-DDQN's (`DQNAgent.own_inputs`, `DQNAgent.neighbour_inputs`):

    idx              value                       scaled by
    0-2              x, y, h                     area width, height, max(width, height)
    3                C_j                         users present / UAVs
    4                e_j                         one step of hovering (dt x P(0))
    5 .. 4+K         N_d: K nearest distances    comm range (missing: 1, i.e. the range)
    5+K .. 4+2K      C_z of those neighbours     users present / UAVs (missing: 0)
    5+2K .. 4+3K     e_z of those neighbours     one step of hovering (missing: 0)

Reward: r = sign(C_j^t - C_j^{t-1}) + omega + n, with n = +1 if the neighbourhood's
total connectivity C_o (own C_j plus the neighbours' C_z, as DACEMAD-DDQN's C_o) grew
and -1 otherwise. MODEL.md gives the neighbour factor only as "+1 / -1 by the sign of
the change"; an unchanged C_o gives -1, as DACEMAD-DDQN's cooperative factor does (its
"if C_o^t > C_o^{t-1} ... else" form), so the two approaches differ only by the ratios;
``reward.coop_unchanged = "zero"`` gives 0 there, as it does DACEMAD-DDQN's, and
``reward.neighbourhood`` reads C_o alike.
"""

from __future__ import annotations

import numpy as np

from zuav.agents.base import LocalObs
from zuav.agents.dqn_agent import DQNAgent, Measures, energy_term
from zuav.agents.rewards import LITERAL, Readings


def connectivity_sign(prev: Measures, now: Measures) -> float:
    """+1 / 0 / -1 by the sign of the change of C_j."""
    return float(np.sign(now.connected - prev.connected))


def cmad_reward(prev: Measures, now: Measures, readings: Readings = LITERAL) -> float:
    """sign(dC_j) + omega + (+1 if C_o grew, -1 if it fell, -1 or 0 if it held)."""
    neighbour = readings.cooperative(prev.neighbourhood, now.neighbourhood, 1.0)
    return connectivity_sign(prev, now) + energy_term(prev.energy, now.energy) + neighbour


class CmadAgent(DQNAgent):
    """CMAD-DDQN: own measurements and the K nearest neighbours' beacons."""

    communicates = True

    @staticmethod
    def input_size(k: int) -> int:
        return 5 + 3 * k  # 23 with the paper's K = 6

    def state(self, obs: LocalObs, m: Measures) -> np.ndarray:
        k = self.k
        distance, connected, energy = self.neighbour_inputs(obs)
        s = np.empty(self.obs_dim, dtype=np.float32)
        s[0:5] = self.own_inputs(obs, m)
        s[5:5 + k] = distance
        s[5 + k:5 + 2 * k] = connected
        s[5 + 2 * k:] = energy
        return s

    def state_high(self) -> list[float]:
        return self.own_high() + self.neighbour_high()

    def reward(self, prev: Measures, now: Measures) -> float:
        return cmad_reward(prev, now, self.readings)
