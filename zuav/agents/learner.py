"""Double DQN, readable top to bottom (van Hasselt et al. 2016; paper Algorithm 1).

One learner per UAV: a Q-network and its target copy, a uniform replay buffer, an
epsilon-greedy policy with a linear schedule over episodes, RMSprop on the MSE of the
Double-DQN target

    y = r + gamma * (1 - terminal) * Q_target(s', argmax_a' Q_online(s', a'))

The last step of an episode is a time limit, not a terminal state, so its target still
bootstraps from s' (MODEL.md); only an empty battery is terminal.

Every random choice (network init, exploration, replay sampling) comes from the
learner's own generators seeded from (run seed, UAV), and torch runs on one thread, so a
learner gives the same numbers in `zuav sim` and in its own `zuav agent` process.
"""

from __future__ import annotations

from typing import Any

import numpy as np
import torch
from torch import nn

from zuav.agents.greedy import (  # noqa: F401 - epsilon, linear_schedule: re-exported
    epsilon,
    forward_argmax,
    learner_torch_seed,
    linear_schedule,
)
from zuav.agents.replay import Ring
from zuav.config import AgentSettings


def mlp(inputs: int, hidden: list[int], outputs: int,
        out: nn.Module | None = None) -> nn.Sequential:
    """inputs -> hidden (ReLU) ... -> outputs, then `out` if given (tanh for an actor)."""
    layers: list[nn.Module] = []
    width = inputs
    for h in hidden:
        layers += [nn.Linear(width, h), nn.ReLU()]
        width = h
    layers.append(nn.Linear(width, outputs))
    if out is not None:
        layers.append(out)
    return nn.Sequential(*layers)


def warm_up() -> None:
    """Run once what a learner's first update runs, so that a process forked after it
    starts warm (`zuav.nodes.zygote`): torch's first optimiser imports its compiler
    (`torch._dynamo`: 1.4 s of CPU here, in every agent process that had not), and the
    first forward, backward and step set up their dispatch. On one torch thread, with
    the random generators left as they were."""
    torch.set_num_threads(1)  # no OpenMP pool before a fork; an agent sets its own count
    with torch.random.fork_rng(devices=[]):
        net = mlp(2, [2], 1)
        for opt in (torch.optim.RMSprop(net.parameters(), lr=1e-3),
                    torch.optim.Adam(net.parameters(), lr=1e-3)):  # DQN's, MADDPG's
            opt.zero_grad(set_to_none=True)
            net(torch.zeros(1, 2)).pow(2).mean().backward()
            opt.step()
            opt.load_state_dict(opt.state_dict())


def q_network(obs_dim: int, hidden: list[int], n_actions: int) -> nn.Sequential:
    """obs -> hidden (ReLU) ... -> one Q-value per action (27 -> 128 -> 64 -> 5)."""
    return mlp(obs_dim, hidden, n_actions)


class ReplayBuffer(Ring):
    """A ring of the last `capacity` transitions, sampled uniformly: (obs, action,
    reward, next obs, terminal) per row."""

    def __init__(self, capacity: int, obs_dim: int) -> None:
        super().__init__(capacity, {
            "obs": ((obs_dim,), np.float32), "actions": ((), np.int64),
            "rewards": ((), np.float32), "next_obs": ((obs_dim,), np.float32),
            "terminals": ((), np.float32)})

    def add(self, obs: np.ndarray, action: int, reward: float,  # type: ignore[override]
            next_obs: np.ndarray, terminal: bool) -> None:
        super().add(obs, action, reward, next_obs, float(terminal))


def double_dqn_targets(rewards: torch.Tensor, next_obs: torch.Tensor, terminals: torch.Tensor,
                       online: nn.Module, target: nn.Module, gamma: float) -> torch.Tensor:
    """y = r + gamma (1 - done) Q_target(s', argmax_a' Q_online(s', a'))."""
    with torch.no_grad():
        best = online(next_obs).argmax(dim=1, keepdim=True)
        value = target(next_obs).gather(1, best).squeeze(1)
        return rewards + gamma * (1.0 - terminals) * value


def as_tensors(value: Any) -> Any:
    """`value` with every numpy array a tensor (a copy), for `load_state_dict`: a state
    read from a checkpoint or policy file holds arrays (`zuav.run.statefile`), one made by
    `get_state` in this process tensors, which pass unchanged."""
    if isinstance(value, np.ndarray):
        return torch.from_numpy(np.array(value, copy=True))
    if isinstance(value, dict):
        return {k: as_tensors(v) for k, v in value.items()}
    if isinstance(value, list | tuple):
        return type(value)(as_tensors(v) for v in value)
    return value


class DoubleDQN:
    """A Double-DQN learner with MODEL.md's defaults."""

    def __init__(self, obs_dim: int, n_actions: int, settings: AgentSettings,
                 seed: int | list[int]) -> None:
        self.settings = settings
        self.n_actions = n_actions
        self.rng = np.random.default_rng(seed)
        torch_seed = learner_torch_seed(seed)
        with torch.random.fork_rng(devices=[]):
            torch.manual_seed(torch_seed)
            self.online = q_network(obs_dim, list(settings.hidden), n_actions)
            # Built inside the fork too, so that making a learner leaves the global torch
            # generator untouched (its random init is overwritten just below anyway).
            self.target = q_network(obs_dim, list(settings.hidden), n_actions)
        self.target.load_state_dict(self.online.state_dict())
        self.target.requires_grad_(False)
        self.optimizer = torch.optim.RMSprop(self.online.parameters(), lr=settings.lr,
                                             eps=settings.rmsprop_eps)
        self.buffer = ReplayBuffer(settings.buffer_size, obs_dim)
        self.steps = 0
        """Transitions added."""
        self.updates = 0
        """Gradient steps made."""
        self.q_mean = 0.0
        """Mean Q of the minibatch's actions at the last update (a learning figure)."""
        self._layers_of: nn.Module | None = None
        self._layer_views: list[tuple[np.ndarray, np.ndarray]] | None = None

    def act(self, obs: np.ndarray, eps: float) -> int:
        """Epsilon-greedy: a uniform random action with probability eps, else argmax Q."""
        if eps > 0.0 and self.rng.random() < eps:
            return int(self.rng.integers(self.n_actions))
        return self.greedy(obs)

    def greedy(self, obs: np.ndarray) -> int:
        """argmax_a Q(obs, a) of the online network (the first of equal maxima), or of
        the target network with ``agent.greedy_net = "target"`` (the authors' code).

        Every tick of every agent calls this for one state, so it runs the network's
        layers in numpy, on views of the very parameters torch trains (float32, as the
        network): about 6 us against 35 us through torch's module call, the difference
        being torch's per-call overhead. A network that is not Linear and ReLU layers
        (a test's) goes through torch."""
        x = np.asarray(obs, dtype=np.float32)
        net = self.target if self.settings.greedy_net == "target" else self.online
        layers = self._layers(net)
        if layers is None or x.ndim != 1:
            with torch.no_grad():
                return int(net(torch.from_numpy(x)).argmax())
        return forward_argmax(layers, x)

    def _layers(self, net: nn.Module) -> list[tuple[np.ndarray, np.ndarray]] | None:
        """(weight, bias) numpy views of `net`'s Linear layers, if it is Linear layers
        with a ReLU between each two; built once per network object (the optimiser and
        `load_state_dict` write into the same storage)."""
        if self._layers_of is not net:
            self._layers_of, self._layer_views = net, None
            mods = list(net) if isinstance(net, nn.Sequential) else []
            linear = mods[0::2]
            if (mods and len(mods) % 2 == 1
                    and all(type(m) is nn.Linear and m.bias is not None for m in linear)
                    and all(type(m) is nn.ReLU for m in mods[1::2])):
                self._layer_views = [(m.weight.detach().numpy(), m.bias.detach().numpy())
                                     for m in linear]
        return self._layer_views

    def remember(self, obs: np.ndarray, action: int, reward: float, next_obs: np.ndarray,
                 terminal: bool) -> None:
        self.buffer.add(obs, action, reward, next_obs, terminal)
        self.steps += 1

    def ready(self) -> bool:
        return len(self.buffer) >= self.settings.batch_size

    def update(self) -> float:
        """One gradient step on a uniform minibatch; returns the loss."""
        s = self.settings
        obs, actions, rewards, next_obs, terminals = self.buffer.sample(s.batch_size, self.rng)
        y = double_dqn_targets(rewards, next_obs, terminals, self.online, self.target, s.gamma)
        q = self.online(obs).gather(1, actions.unsqueeze(1)).squeeze(1)
        loss = nn.functional.mse_loss(q, y)
        self.optimizer.zero_grad(set_to_none=True)
        loss.backward()
        self.optimizer.step()
        self.updates += 1
        self.q_mean = float(q.detach().mean())
        if self.updates % s.target_update == 0:
            self.target.load_state_dict(self.online.state_dict())
        return float(loss.detach())

    def get_state(self) -> dict[str, Any]:
        return {
            "online": self.online.state_dict(), "target": self.target.state_dict(),
            "optimizer": self.optimizer.state_dict(), "buffer": self.buffer.get_state(),
            "rng": self.rng.bit_generator.state, "steps": self.steps, "updates": self.updates,
        }

    def set_state(self, state: dict[str, Any]) -> None:
        self.online.load_state_dict(as_tensors(state["online"]))
        self.target.load_state_dict(as_tensors(state["target"]))
        self.optimizer.load_state_dict(as_tensors(state["optimizer"]))
        self.buffer.set_state(state["buffer"])
        self.rng.bit_generator.state = state["rng"]
        self.steps, self.updates = int(state["steps"]), int(state["updates"])
