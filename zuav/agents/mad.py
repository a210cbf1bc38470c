"""MAD-DDQN: no communication at all (Omoniwa et al.; MODEL.md baselines).

Each UAV learns from its own measurements only: it sends no beacon and reads none
(`communicates = False`: `Agent.beacon` returns None and `Agent.hear` does nothing), so
its neighbour table stays empty and its C_o is its own C_j. State, 5 numbers, scaled like
DACEMAD-DDQN's (`DQNAgent.own_inputs`):

    idx    value      scaled by
    0-2    x, y, h    area width, height, max(width, height)
    3      C_j        users present
    4      e_j        one step of hovering (dt x P(0))

Reward: r = sign(C_j^t - C_j^{t-1}) + omega (+1 / 0 / -1, plus the energy term).
"""

from __future__ import annotations

import numpy as np

from zuav.agents.base import LocalObs
from zuav.agents.cmad import connectivity_sign
from zuav.agents.dqn_agent import DQNAgent, Measures, energy_term


def mad_reward(prev: Measures, now: Measures) -> float:
    """sign(dC_j) + omega."""
    return connectivity_sign(prev, now) + energy_term(prev.energy, now.energy)


class MadAgent(DQNAgent):
    """MAD-DDQN: own x, y, h, C_j, e_j; no beacons."""

    communicates = False
    @staticmethod
    def input_size(k: int) -> int:
        return 5  # no neighbours

    def state(self, obs: LocalObs, m: Measures) -> np.ndarray:
        return np.asarray(self.own_inputs(obs, m), dtype=np.float32)

    def reward(self, prev: Measures, now: Measures) -> float:
        return mad_reward(prev, now)

    def state_high(self) -> list[float]:
        return self.own_high()
