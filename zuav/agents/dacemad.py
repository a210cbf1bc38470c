"""DACEMAD-DDQN: density-aware, communication-enabled (paper section III).

State, 27 numbers (MODEL.md order), each scaled to a comparable range (the scaling is
`DQNAgent.own_inputs` and `DQNAgent.neighbour_inputs`, shared with CMAD-DDQN and MAD-DDQN):

    idx    value                       scaled by
    0-2    x, y, h                     area width, height, max(width, height)
    3      C_j                         users present / UAVs
    4      e_j                         one step of hovering (dt x P(0))
    5      C_j / C_j*                  - (reward.bests = before: (C_j+1)/(C_j*+1))
    6-7    x*, y*                      area width, height
    8-13   N_d: K nearest distances    comm range (missing: 1, i.e. the range)
    14-19  C_z of those neighbours     users present / UAVs (missing: 0)
    20     C_o / C_o*                  - (nearest: C_o / (K x users / UAVs))
    21-26  e_z of those neighbours     one step of hovering (missing: 0)

Reward (paper eq. 8, the reward, and eq. 9, the cooperative factor; the paper's eq. 7 is
the problem statement, which MODEL.md does not count, so it calls them 7-8), in the
`[reward]` readings (`zuav.agents.rewards`): with coop = +C_o/C_o* if C_o grew, -C_o/C_o*
if it fell, and -C_o/C_o* (literal) or 0 if it held (eq. 9), and omega the energy term,
r = coop + omega + C_j/C_j* if C_j grew, coop + omega if it held, and
coop + omega - C_j/C_j* if it fell (eq. 8; own_term = sign: +1 / 0 / -1 instead). With
the goal enabled (`zuav.agents.goal`), a step that reaches it earns goal.reward instead.
"""

from __future__ import annotations

import numpy as np

from zuav.agents.base import LocalObs
from zuav.agents.dqn_agent import DQNAgent, Measures, energy_term
from zuav.agents.rewards import LITERAL, Readings


def dacemad_reward(prev: Measures, now: Measures, best_connected: int,
                   best_neighbourhood: int, readings: Readings = LITERAL) -> float:
    """The paper's eq. 8 with eq. 9's cooperative factor (MODEL.md's 7-8) in the given
    readings; ratios of a zero best read as 0."""
    r_c = readings.ratio(now.connected, best_connected)
    size = r_c if readings.nearest else readings.ratio(now.neighbourhood, best_neighbourhood)
    coop = readings.cooperative(prev.neighbourhood, now.neighbourhood, size)
    return (coop + energy_term(prev.energy, now.energy)
            + readings.own(prev.connected, now.connected, r_c))


class DacemadAgent(DQNAgent):
    @staticmethod
    def input_size(k: int) -> int:
        return 9 + 3 * k  # 27 with the paper's K = 6

    def state(self, obs: LocalObs, m: Measures) -> np.ndarray:
        k = self.k
        distance, connected, energy = self.neighbour_inputs(obs)
        b = self.bests
        s = np.empty(self.obs_dim, dtype=np.float32)
        s[0:5] = self.own_inputs(obs, m)
        rd = self.readings
        s[5] = rd.ratio(m.connected, b.connected)
        s[6] = b.x / self.scale_xy[0]
        s[7] = b.y / self.scale_xy[1]
        s[8:8 + k] = distance
        s[8 + k:8 + 2 * k] = connected
        s[8 + 2 * k] = (m.neighbourhood / (max(k, 1) * self.score_scale(obs)) if rd.nearest
                        else rd.ratio(m.neighbourhood, b.neighbourhood))
        s[9 + 2 * k:] = energy
        return s

    def state_high(self) -> list[float]:
        k, inf = self.k, np.inf  # ratios to a best may pass 1 before the best moves
        nb = self.neighbour_high()
        return self.own_high() + [inf, 1.0, 1.0] + nb[:2 * k] + [inf] + nb[2 * k:]

    def reward(self, prev: Measures, now: Measures) -> float:
        return dacemad_reward(prev, now, self.bests.connected, self.bests.neighbourhood,
                              self.readings)
