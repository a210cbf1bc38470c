"""MADDPG: one actor and one centralised critic per UAV (Lowe et al. 2017), with the
coverage-fairness-energy reward of Liu et al. (IEEE TMC 2020); MODEL.md, baselines.

Centralised training, decentralised execution. UAV j's actor sees only its own
observation o_j and outputs a continuous action a_j in [-1, 1]^2:

    heading = pi * a_j[0],   distance = s * (a_j[1] + 1) / 2   (0 to s = 20 m)

Its critic Q_j(o_1..o_N, a_1..a_N) sees every UAV's observation and action. Those reach
it through `share` / `gather` (in `zuav up`, over the mesh): at tick t every UAV shares
(o_i^t, a_i^{t-1}, abar_i^t), its observation, the action it took at the last tick, and
its *target* actor's action for o_i^t. At tick t agent j so has everything of the
transition of tick t-1 and stores it in its own replay buffer:

    (O^{t-1}, A^{t-1}, r_j^{t-1}, O^t, Abar^t, terminal)

The critic's target is y = r_j + gamma (1 - terminal) Q'_j(O^t, Abar^t with slot j
replaced by mu'_j(o_j^t)): the other UAVs' target actions are the ones they shared when
the transition was made (in a fleet with no shared memory an agent cannot evaluate the
others' current target actors; the staleness is bounded by the replay's age), its own
is recomputed. A UAV that shared nothing at a tick (dead, or not yet joined) reads as
zeros and as hovering, which is what its UAV did.

Observation o_j, 6 numbers: x / width, y / height, covered_j / users, e_j / (dt P(0)),
battery / full battery, fairness f_t.

Reward of UAV j for its move at t-1, read at t (Liu et al.'s, which ignores interference):

    r_j = f_t * (covered_j^t / users) / (e_j^t / (dt P(0))) - border_penalty * [hit]

f_t is Jain's index of per-user coverage (`zuav.model.coverage`), covered_j^t the users
within the coverage radius of UAV j at t: its step's gain in the coverage score (the
score counts covered users per tick), per unit of energy spent, in units of one step of
hovering. [hit] is 1 when the move asked for would have left the area (the world clips
it to the border). MADDPG is still scored with the SINR metrics, like every approach.

Exploration: Gaussian noise on the action, its std linear from noise_start to noise_end
over the decay episodes (agent.eps_episodes, or the run), actions clipped to [-1, 1].
Every random choice comes from the agent's own generators seeded from (run seed, UAV).
"""

from __future__ import annotations

import copy
import math
from typing import Any

import numpy as np
import torch
from torch import nn

from zuav.agents.base import Agent, LocalObs, Shared, energy_high
from zuav.agents.learner import as_tensors, linear_schedule, mlp
from zuav.agents.replay import Ring
from zuav.config import Settings
from zuav.model.energy import Energy
from zuav.model.world import Border

OBS_DIM = 6
"""Length of a UAV's own observation vector."""
ACT_DIM = 2
"""(heading, distance), each in [-1, 1]."""
HOVER = np.array([0.0, -1.0], dtype=np.float32)
"""The action of distance 0."""


def to_move(a: np.ndarray, step_size: float) -> np.ndarray:
    """(dx, dy) of an action in [-1, 1]^2: heading pi * a[0], distance s (a[1] + 1) / 2."""
    heading = math.pi * float(a[0])
    distance = step_size * (float(a[1]) + 1.0) / 2.0
    return np.array([distance * math.cos(heading), distance * math.sin(heading)])


def soft_update(target: nn.Module, source: nn.Module, tau: float) -> None:
    with torch.no_grad():
        for t, s in zip(target.parameters(), source.parameters(), strict=True):
            t.mul_(1.0 - tau).add_(s, alpha=tau)


class JointReplay(Ring):
    """A ring of joint transitions: every UAV's observation and action per row."""

    def __init__(self, capacity: int, uavs: int) -> None:
        obs, act = ((uavs, OBS_DIM), np.float32), ((uavs, ACT_DIM), np.float32)
        super().__init__(capacity, {"obs": obs, "actions": act, "rewards": ((), np.float32),
                                    "next_obs": obs, "next_target": act,
                                    "terminals": ((), np.float32)})


class MaddpgAgent(Agent):
    """One UAV's actor (own observation) and centralised critic (everyone's)."""

    communicates = False  # no neighbour beacons: it shares with the whole fleet instead
    shares = True

    def __init__(self, settings: Settings, uav: int) -> None:
        super().__init__(settings, uav)
        w, m, a = settings.world, settings.maddpg, settings.agent
        self.n = w.uavs
        self.width, self.height, self.step_size = w.width, w.height, w.step_size
        self.border = Border.from_settings(settings)
        self.scale_energy = Energy.from_settings(settings.energy).hover_step(w.dt)
        self.battery_full = Energy.from_settings(settings.energy).battery_j
        self.learning = settings.run.learn
        self.rng = np.random.default_rng([settings.run.seed, uav, 0xDD])
        torch_seed = int(np.random.default_rng([settings.run.seed, uav, 0xDE]).integers(2**62))
        with torch.random.fork_rng(devices=[]):
            torch.manual_seed(torch_seed)
            self.actor = mlp(OBS_DIM, list(m.actor_hidden), ACT_DIM, nn.Tanh())
            self.critic = mlp(self.n * (OBS_DIM + ACT_DIM), list(m.critic_hidden), 1)
            self.target_actor = copy.deepcopy(self.actor)
            self.target_critic = copy.deepcopy(self.critic)
        self.target_actor.requires_grad_(False)
        self.target_critic.requires_grad_(False)
        self.actor_opt = torch.optim.Adam(self.actor.parameters(), lr=m.actor_lr)
        self.critic_opt = torch.optim.Adam(self.critic.parameters(), lr=m.critic_lr)
        self.buffer = JointReplay(a.buffer_size, self.n)
        self.steps = 0
        """Transitions added."""
        self.updates = 0
        """Gradient steps made (each: one critic and one actor step)."""
        self.noise = 0.0
        self._peers: dict[int, Shared] = {}
        self._own: tuple[np.ndarray, np.ndarray] | None = None  # o_j^t, abar_j^t
        self._last_a = HOVER.copy()
        self._prev: tuple[np.ndarray, bool] | None = None  # O^{t-1}, hit the border
        self._added = False
        self._stats: dict[str, float] = {}

    # -- the observation and the reward -------------------------------------------------
    def observe(self, obs: LocalObs) -> np.ndarray:
        """o_j: x / width, y / height, covered / users, e / (dt P(0)), battery share, f."""
        users = max(obs.users, 1)
        return np.array([obs.x / self.width, obs.y / self.height, obs.covered / users,
                         obs.energy / self.scale_energy, obs.battery / self.battery_full,
                         obs.fairness], dtype=np.float32)

    def state_high(self) -> list[float]:
        """x, y, covered share, energy, battery, fairness (`observe`)."""
        return [1.0, 1.0, 1.0, energy_high(self.settings), 1.0, 1.0]

    def reward(self, obs: LocalObs, hit: bool) -> float:
        """f_t x (covered / users) / (e / (dt P(0))) - border_penalty x hit."""
        users = max(obs.users, 1)
        energy = obs.energy / self.scale_energy
        gain = obs.fairness * (obs.covered / users) / energy if energy > 0 else 0.0
        return gain - (self.settings.maddpg.border_penalty if hit else 0.0)

    def leaves_area(self, obs: LocalObs, move: np.ndarray) -> bool:
        xy = np.array([obs.x + move[0], obs.y + move[1]])
        return bool((self.border(xy) != xy).any())

    # -- the tick loop ------------------------------------------------------------------
    def begin_episode(self, episode: int) -> None:
        super().begin_episode(episode)
        m = self.settings.maddpg
        span = self.settings.agent.eps_episodes or self.settings.run.episodes
        self.noise = linear_schedule(episode, m.noise_start, m.noise_end, span) \
            if self.learning else 0.0
        self._prev = None
        self._peers = {}
        self._last_a = HOVER.copy()
        self._stats = {"reward_sum": 0.0, "critic_loss_sum": 0.0, "actor_loss_sum": 0.0,
                       "updates": 0, "transitions": 0, "border_hits": 0}

    def share(self, obs: LocalObs) -> Shared:
        self._tick = obs.tick
        self._peers = {}
        o = self.observe(obs)
        with torch.no_grad():
            target = self.target_actor(torch.from_numpy(o)).numpy()
        self._own = (o, target)
        return Shared(self.uav, obs.tick, o, self._last_a.copy(), target)

    def gather(self, shared: Shared) -> None:
        if shared.tick == self._tick and shared.uav != self.uav and 0 <= shared.uav < self.n:
            self._peers[shared.uav] = shared

    def joint(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(N, 6) observations, (N, 2) last actions and (N, 2) target actions of this tick,
        by UAV id; a UAV that shared nothing reads zeros and hovering."""
        obs = np.zeros((self.n, OBS_DIM), dtype=np.float32)
        last = np.tile(HOVER, (self.n, 1))
        target = np.tile(HOVER, (self.n, 1))
        for i, s in self._peers.items():
            obs[i], last[i], target[i] = s.obs, s.action, s.target
        assert self._own is not None, "share() comes before act()"
        obs[self.uav], target[self.uav] = self._own
        last[self.uav] = self._last_a
        return obs, last, target

    def act(self, obs: LocalObs) -> np.ndarray | None:
        if self._own is None or self._tick != obs.tick:
            self.share(obs)  # a runner that never asked (e.g. evaluation by hand)
        o_all, a_prev, target = self.joint()
        self._added = False
        if self._prev is not None:
            o_prev, hit = self._prev
            r = self.reward(obs, hit)
            self._stats["reward_sum"] += r
            self._stats["border_hits"] += hit
            if self.learning:
                self.buffer.add(o_prev, a_prev, r, o_all, target, obs.terminal)
                self.steps += 1
                self._added = True
                self._stats["transitions"] += 1
        self._own = None
        if obs.last or obs.terminal:
            self._prev = None
            self._last_a = HOVER.copy()
            return None if obs.last else np.zeros(2)
        a = self.policy(o_all[self.uav])
        move = to_move(a, self.step_size)
        self._prev = (o_all, self.leaves_area(obs, move))
        self._last_a = a
        return move

    def policy(self, o: np.ndarray) -> np.ndarray:
        """The actor's action, plus the episode's exploration noise, in [-1, 1]^2."""
        with torch.no_grad():
            a = self.actor(torch.from_numpy(o)).numpy().astype(np.float64)
        if self.noise > 0.0:
            a = a + self.rng.normal(0.0, self.noise, size=ACT_DIM)
        return np.clip(a, -1.0, 1.0).astype(np.float32)

    # -- learning ---------------------------------------------------------------------
    def learn(self) -> float | None:
        """One critic and one actor step per stored transition once the buffer holds a
        batch; returns the critic's loss."""
        a = self.settings.agent
        if not (self._added and len(self.buffer) >= a.batch_size
                and self.steps % a.train_every == 0):
            return None
        critic_loss, actor_loss = self.update()
        self._stats["critic_loss_sum"] += critic_loss
        self._stats["actor_loss_sum"] += actor_loss
        self._stats["updates"] += 1
        return critic_loss

    def critic_input(self, obs: torch.Tensor, actions: torch.Tensor) -> torch.Tensor:
        """(B, N x 6 + N x 2): every UAV's observation, then every UAV's action."""
        return torch.cat([obs.flatten(1), actions.flatten(1)], dim=1)

    def update(self) -> tuple[float, float]:
        a, m, j = self.settings.agent, self.settings.maddpg, self.uav
        obs, actions, rewards, next_obs, next_target, terminals = self.buffer.sample(
            a.batch_size, self.rng)
        with torch.no_grad():
            bootstrap = next_target.clone()
            bootstrap[:, j] = self.target_actor(next_obs[:, j])
            value = self.target_critic(self.critic_input(next_obs, bootstrap)).squeeze(1)
            y = rewards + a.gamma * (1.0 - terminals) * value
        q = self.critic(self.critic_input(obs, actions)).squeeze(1)
        critic_loss = nn.functional.mse_loss(q, y)
        self.critic_opt.zero_grad(set_to_none=True)
        critic_loss.backward()
        self.critic_opt.step()

        mine = actions.clone()
        mine[:, j] = self.actor(obs[:, j])
        self.critic.requires_grad_(False)
        actor_loss = -self.critic(self.critic_input(obs, mine)).mean()
        self.actor_opt.zero_grad(set_to_none=True)
        actor_loss.backward()
        self.actor_opt.step()
        self.critic.requires_grad_(True)

        soft_update(self.target_critic, self.critic, m.tau)
        soft_update(self.target_actor, self.actor, m.tau)
        self.updates += 1
        return float(critic_loss.detach()), float(actor_loss.detach())

    def end_episode(self) -> dict[str, float]:
        st = dict(self._stats)
        n = max(st["updates"], 1)
        st["critic_loss_mean"] = st.pop("critic_loss_sum") / n
        st["actor_loss_mean"] = st.pop("actor_loss_sum") / n
        st["noise"] = self.noise
        return st

    # -- checkpoints ------------------------------------------------------------------
    def get_state(self) -> dict[str, Any]:
        return {
            "actor": self.actor.state_dict(), "critic": self.critic.state_dict(),
            "target_actor": self.target_actor.state_dict(),
            "target_critic": self.target_critic.state_dict(),
            "actor_opt": self.actor_opt.state_dict(), "critic_opt": self.critic_opt.state_dict(),
            "buffer": self.buffer.get_state(), "rng": self.rng.bit_generator.state,
            "steps": self.steps, "updates": self.updates,
        }

    def set_state(self, state: dict[str, Any]) -> None:
        state = copy.deepcopy(state)  # see DQNAgent.set_state
        for name in ("actor", "critic", "target_actor", "target_critic", "actor_opt",
                     "critic_opt"):
            getattr(self, name).load_state_dict(as_tensors(state[name]))
        self.buffer.set_state(state["buffer"])
        self.rng.bit_generator.state = state["rng"]
        self.steps, self.updates = int(state["steps"]), int(state["updates"])
