"""What every Double-DQN approach shares: the tick loop around a `DoubleDQN` learner.

A subclass says only what is its own: the state vector (`state`) and the reward
(`reward`). This class keeps the previous state and action, stores each transition,
tracks the bests (C*, x*, y*, C_o*) across episodes, and explores with the episode's
epsilon. It also holds the input scaling every approach shares (`own_inputs`,
`neighbour_inputs`): positions by the area, h by the larger side, scores per UAV (by
the users present over the number of UAVs, so that a typical C_j is O(0.1-1)), energies
by one step of hovering (dt x P(0)), distances by the communication range.

Order within a tick (Algorithm 1), with ``reward.bests = "after"``: observe s_t (bests as
they stood before tick t), compute the reward of (s_{t-1}, a_{t-1}) with the same bests,
then update the bests with tick t's measurements, then choose a_t. With ``"before"`` the
bests are updated first. Then the goal (`zuav.agents.goal`, when ``goal.enabled``, of an
approach registered with ``goal=True``: DACEMAD-DDQN) is checked against the updated
(x*, y*). The bests start with
(x*, y*) at the UAV's take-off position.
"""

from __future__ import annotations

import copy
from dataclasses import dataclass, replace
from typing import Any

import numpy as np

from zuav.agents.base import Agent, LocalObs, energy_high
from zuav.agents.goal import Goal
from zuav.agents.greedy import GreedyQ, epsilon
from zuav.agents.rewards import Readings, ratio  # noqa: F401 - ratio: re-exported
from zuav.config import Settings
from zuav.model.energy import Energy
from zuav.model.world import ACTIONS, HOVER
from zuav.registry import APPROACHES


@dataclass(frozen=True)
class Measures:
    """The numbers of one tick a reward compares with the previous tick's."""

    connected: int
    """C_j"""
    neighbourhood: int
    """C_o: own C_j plus every neighbour's C_z (or, ``reward.neighbourhood = "nearest"``,
    the K nearest others' summed C_z)."""
    energy: float
    """e_j"""


@dataclass(frozen=True)
class Observed:
    """What a DQN agent makes of one tick's observation (`DQNAgent.observe`)."""

    state: np.ndarray
    """s_t, the approach's state vector."""
    reward: float | None
    """r of the transition to this tick; None before the episode's first choice."""
    terminal: bool
    """Whether that transition ends the episode for learning (a battery run out, or the
    goal reached with ``goal.terminal``)."""
    final: bool
    """No choice follows: the episode's last tick, or a terminal one."""
    measures: Measures
    """This tick's numbers, which the next reward compares with."""
    before: tuple[np.ndarray, int] | None
    """(s_{t-1}, a_{t-1}), or None."""


@dataclass
class Bests:
    """The best connectivity seen over the whole learning cycle (all episodes)."""

    connected: int = 0
    """C_j*"""
    x: float = 0.0
    """x* where C_j* was seen"""
    y: float = 0.0
    """y*"""
    neighbourhood: int = 0
    """C_o*"""

    def update(self, obs: LocalObs, m: Measures, ties: bool = False) -> None:
        """A better C_j moves C_j*, x*, y* (with `ties`, an equal one moves x*, y* too)."""
        if m.connected > self.connected or (ties and m.connected == self.connected):
            self.connected, self.x, self.y = m.connected, obs.x, obs.y
        if m.neighbourhood > self.neighbourhood:
            self.neighbourhood = m.neighbourhood


def energy_term(e_prev: float, e_now: float) -> float:
    """omega = (e^{t-1} - e^t) / (e^t + e^{t-1}), 0 when both are 0 (in paper eq. 8)."""
    total = e_now + e_prev
    return (e_prev - e_now) / total if total > 0 else 0.0


class DQNAgent(Agent):
    """A discrete-action Double-DQN UAV; subclasses define `state` and `reward`."""

    @staticmethod
    def input_size(k: int) -> int:
        """The length of the state vector with K neighbour slots."""
        raise NotImplementedError

    def __init__(self, settings: Settings, uav: int) -> None:
        super().__init__(settings, uav)
        self.obs_dim = self.input_size(settings.neighbours.k)
        w = settings.world
        self.scale_xy = np.array([w.width, w.height])
        self.scale_h = max(w.width, w.height)
        self.scale_energy = Energy.from_settings(settings.energy).hover_step(w.dt)
        self.scale_range = settings.neighbours.comm_range
        self.n_uavs = max(w.uavs, 1)
        self.k = settings.neighbours.k
        self.readings = Readings.from_settings(settings.reward)
        has_goal = APPROACHES[settings.run.approach].goal  # the registry entry says
        self.goal = Goal(settings.goal) if has_goal and settings.goal.enabled else None
        self.moves = ACTIONS * w.step_size
        self.learning = settings.run.learn
        # Learning off: the numpy network (`zuav.agents.greedy`), the same actions
        # without torch in the process.
        if self.learning:
            from zuav.agents.learner import DoubleDQN

            learner_class: type = DoubleDQN
        else:
            learner_class = GreedyQ
        self.learner = learner_class(self.obs_dim, len(ACTIONS), settings.agent,
                                     seed=[settings.run.seed, uav, 0xD0])
        self.takeoff = tuple(float(v) for v in settings.takeoff_positions()[uav])
        self.bests = Bests(x=self.takeoff[0], y=self.takeoff[1])
        self.eps = 0.0
        self.running_energy = settings.reward.energy_term == "running"
        self.start_c = settings.reward.start_c
        self._energy = [0, 0.0, 0.0]  # this episode's steps, first step's J, all steps' J
        self._first_reward = True
        self._prev: tuple[np.ndarray, int, Measures] | None = None
        self._added = False
        self._stats: dict[str, float] = {}

    # -- what a subclass defines ----------------------------------------------------------
    def state(self, obs: LocalObs, m: Measures) -> np.ndarray:
        raise NotImplementedError

    def reward(self, prev: Measures, now: Measures) -> float:
        raise NotImplementedError

    # -- the shared input scaling --------------------------------------------------------
    def score_scale(self, obs: LocalObs) -> float:
        """A UAV's fair share of the users present, users / UAVs (at least 1 user): scores
        scaled by it are O(0.1-1), where scaling by all users gave 0.000-0.013."""
        return max(obs.users, 1) / self.n_uavs

    def own_inputs(self, obs: LocalObs, m: Measures) -> list[float]:
        """x / width, y / height, h / max(width, height), C_j / (users / UAVs),
        e_j / (dt P(0))."""
        return [obs.x / self.scale_xy[0], obs.y / self.scale_xy[1], obs.h / self.scale_h,
                m.connected / self.score_scale(obs), m.energy / self.scale_energy]

    def own_high(self) -> list[float]:
        """The largest values of `own_inputs`: shares of the area and the users in [0, 1],
        h by the larger side, an energy up to `energy_high`."""
        w = self.settings.world
        return [1.0, 1.0, w.altitude / self.scale_h, 1.0, energy_high(self.settings)]

    def neighbour_high(self) -> list[float]:
        """The largest values of `neighbour_inputs`, flattened: K distances, K scores, K
        energies."""
        return [1.0] * self.k * 2 + [energy_high(self.settings)] * self.k

    def neighbour_inputs(self, obs: LocalObs) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """The K nearest neighbours' N_d / range, C_z / (users / UAVs), e_z / (dt P(0)),
        each (K,); a missing neighbour reads 1, 0, 0 (the padding of
        `NeighbourTable.nearest`)."""
        nb = self.neighbours.nearest(self._own_xy, self.k)
        return (nb.distance / self.scale_range, nb.connected / self.score_scale(obs),
                nb.energy / self.scale_energy)

    # -- the tick loop -------------------------------------------------------------------
    def begin_episode(self, episode: int) -> None:
        super().begin_episode(episode)
        self._prev = None
        self._energy = [0, 0.0, 0.0]
        self._first_reward = True
        self.eps = epsilon(episode, self.settings.agent, self.settings.run.episodes) \
            if self.learning else 0.0
        self._stats = {"reward_sum": 0.0, "loss_sum": 0.0, "q_sum": 0.0, "updates": 0,
                       "transitions": 0}
        if self.goal is not None:
            self.goal.begin_episode()
            self._stats["goal_hits"] = 0

    def measure(self, obs: LocalObs) -> Measures:
        if self.readings.nearest:
            nb = self.neighbours.nearest(self._own_xy, self.k)
            return Measures(obs.connected, int(nb.connected.sum()), obs.energy)
        return Measures(obs.connected, self.neighbourhood_total(obs.connected), obs.energy)

    def neighbourhood_total(self, own_connected: int) -> int:
        """C_o as the beacon carries it: the reading's neighbourhood total."""
        if self.readings.nearest:
            return int(self.neighbours.nearest(self._own_xy, self.k).connected.sum())
        return super().neighbourhood_total(own_connected)

    def reward_measures(self, prev: Measures, now: Measures) -> tuple[Measures, Measures]:
        """The pair the reward compares, in the `[reward]` readings: the measured one
        (``energy_term = "step"``, ``start_c = -1``), or with omega's energies from the
        episode's running figures (``"running"``: its first step's energy / (t - 1)
        against the mean of its t steps) and, at the episode's first reward, C_j^{t-1} =
        ``start_c``."""
        if self.running_energy:
            n, first, total = self._energy
            prev = replace(prev, energy=first / max(n - 1, 1))
            now = replace(now, energy=total / max(n, 1))
        if self._first_reward and self.start_c >= 0:
            prev = replace(prev, connected=self.start_c)
        return prev, now

    def observe(self, obs: LocalObs) -> Observed:
        """The tick's state s_t, and the reward and terminal flag of the transition
        (s_{t-1}, a_{t-1}) -> s_t (none before the episode's first choice), with the
        bests and the goal updated as Algorithm 1 orders them. Stores nothing and
        chooses nothing: `act` does both, a caller that chooses (PettingZoo) calls
        `took` with its action."""
        self.neighbours.expire(self._own_xy, obs.tick)
        if obs.tick > 0:  # a step was made to this tick: the running energy figures
            e = self._energy
            e[0] += 1
            e[1] = obs.energy if e[0] == 1 else e[1]
            e[2] += obs.energy
        m = self.measure(obs)
        ties = self.readings.bests_first
        if ties:
            self.bests.update(obs, m, ties=True)
        s = self.state(obs, m)
        self._added = False
        self.goal_hit = False
        prev, r, terminal = self._prev, None, obs.terminal
        if prev is not None:
            r = self.reward(*self.reward_measures(prev[2], m))
            self._first_reward = False
            if not ties:
                self.bests.update(obs, m)
            if self.goal is not None and self.goal.reached(
                    obs.x, obs.y, self.bests.x, self.bests.y, obs.battery):
                self.goal_hit = True
                self._stats["goal_hits"] += 1
                r = self.settings.goal.reward
                terminal = terminal or self.settings.goal.terminal
            self._stats["reward_sum"] += r
        elif not ties:
            self.bests.update(obs, m)
        final = obs.last or obs.terminal
        if final:
            self._prev = None
            self.last_action = HOVER
        return Observed(s, None if r is None else float(r), bool(terminal), final, m,
                        None if prev is None else prev[:2])

    def remember(self, seen: Observed) -> None:
        """Store the transition `observe` saw (while learning)."""
        if self.learning and seen.before is not None and seen.reward is not None:
            s0, a0 = seen.before
            self.learner.remember(s0, a0, seen.reward, seen.state, terminal=seen.terminal)
            self._added = True
            self._stats["transitions"] += 1

    def took(self, seen: Observed, a: int) -> None:
        """Action `a` was chosen in the state `observe` saw: the next reward is of it."""
        if not seen.final:
            self._prev = (seen.state, a, seen.measures)
            self.last_action = a

    def decide(self, seen: Observed) -> int:
        """a_t: the hover lock's, or the learner's with the episode's epsilon."""
        if self.goal is not None and self.goal.hover_locked:
            return HOVER
        return self.learner.act(seen.state, self.eps)

    def act(self, obs: LocalObs) -> np.ndarray | None:
        seen = self.observe(obs)
        self.remember(seen)
        if seen.final:
            return None if obs.last else self.moves[HOVER]
        a = self.decide(seen)
        self.took(seen, a)
        return self.moves[a]

    def learn(self) -> float | None:
        """One update per stored transition once the buffer holds a batch."""
        if not (self._added and self.learner.ready()
                and self.learner.steps % self.settings.agent.train_every == 0):
            return None
        loss = self.learner.update()
        self._stats["loss_sum"] += loss
        self._stats["q_sum"] += self.learner.q_mean
        self._stats["updates"] += 1
        return loss

    def end_episode(self) -> dict[str, float]:
        st = dict(self._stats)
        n, q = st.pop("loss_sum"), st.pop("q_sum")
        st["loss_mean"] = n / st["updates"] if st["updates"] else 0.0
        st["q_mean"] = q / st["updates"] if st["updates"] else 0.0
        st["epsilon"] = self.eps
        st["best_connected"] = self.bests.connected
        st["best_neighbourhood"] = self.bests.neighbourhood
        return st

    # -- checkpoints ---------------------------------------------------------------------
    def get_state(self) -> dict[str, Any]:
        b = self.bests
        return {"learner": self.learner.get_state(),
                "bests": [b.connected, b.x, b.y, b.neighbourhood]}

    def set_state(self, state: dict[str, Any]) -> None:
        # A copy: `get_state` hands out the live networks' tensors, and the optimizer
        # would keep references into whatever it is given.
        state = copy.deepcopy(state)
        self.learner.set_state(state["learner"])
        c, x, y, o = state["bests"]
        self.bests = Bests(int(c), float(x), float(y), int(o))
