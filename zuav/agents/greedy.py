"""A Q-network that only acts greedily, in numpy: what a DQN agent with learning off
(`zuav up --greedy`, `zuav eval`) holds instead of a torch `DoubleDQN`, so that its
process never imports torch (about 220 MB resident per process, issue #15).

It is the same network to the bit: a fresh one starts from the weights torch's
`nn.Linear` draws under the learner's seed (`torch_linear_init` replays torch's CPU
generator, a Mersenne twister, and its uniform draw, checked against torch in
tests/test_torch_free.py), and a loaded one takes the online and target weights of a
`DoubleDQN` state (numpy arrays from a checkpoint or policy file, or tensors). The
forward pass is `DoubleDQN.greedy`'s numpy one, so the actions, and the episodes, are
the torch learner's.

The exploration schedule (`epsilon`) lives here too: it needs no torch.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from zuav.config import AgentSettings

Layers = list[tuple[np.ndarray, np.ndarray]]
"""(weight (out, in), bias (out,)) per Linear layer, float32, ReLU between them."""


def epsilon(episode: int, settings: AgentSettings, episodes: int) -> float:
    """Linear from eps_start at episode 0 to eps_end at the last decay episode (a decay
    over a single episode stays at eps_start: that episode explores)."""
    return linear_schedule(episode, settings.eps_start, settings.eps_end,
                           settings.eps_episodes or episodes)


def linear_schedule(episode: int, start: float, end: float, span: int) -> float:
    """`start` at episode 0, linearly to `end` at episode span - 1, then `end`."""
    last = span - 1
    frac = 0.0 if last <= 0 else min(1.0, episode / last)
    return start + frac * (end - start)


def learner_torch_seed(seed: int | list[int]) -> int:
    """The torch seed a `DoubleDQN` of generator seed `seed` builds its networks under."""
    return int(np.random.default_rng(seed).integers(0, 2**62))


def torch_linear_init(torch_seed: int, sizes: list[int]) -> Layers:
    """The weights of ``nn.Sequential(Linear(sizes[0], sizes[1]), ReLU, ...)`` built
    right after ``torch.manual_seed(torch_seed)``, without torch.

    torch's CPU generator is MT19937 seeded with the seed's low 32 bits; `nn.Linear`
    draws its weight, then its bias, each ``uniform_(-1/sqrt(fan_in), 1/sqrt(fan_in))``
    (kaiming_uniform with a = sqrt(5) gives the same bound), one 32-bit draw per value:
    its low 24 bits / 2^24, scaled in double between the float32 bounds.
    """
    gen = np.random.MT19937(0)
    gen._legacy_seeding(torch_seed & 0xFFFFFFFF)

    def uniform(n: int, bound: float) -> np.ndarray:
        lo, hi = np.float32(-bound), np.float32(bound)
        u = (gen.random_raw(n) & ((1 << 24) - 1)).astype(np.float64) / (1 << 24)
        return (u * np.float64(hi - lo) + np.float64(lo)).astype(np.float32)

    layers = []
    for fan_in, fan_out in zip(sizes[:-1], sizes[1:], strict=True):
        bound = 1.0 / math.sqrt(fan_in)
        w = uniform(fan_in * fan_out, bound).reshape(fan_out, fan_in)
        layers.append((w, uniform(fan_out, bound)))
    return layers


def forward_argmax(layers: Layers, obs: np.ndarray) -> int:
    """argmax_a Q(obs, a) (the first of equal maxima) through Linear/ReLU layers."""
    x = np.asarray(obs, dtype=np.float32)
    for w, b in layers[:-1]:
        x = w @ x
        x += b
        np.maximum(x, 0.0, out=x)
    w, b = layers[-1]
    return int((w @ x + b).argmax())


def layers_from_state_dict(sd: dict[str, Any], sizes: list[int]) -> Layers:
    """The Linear layers of a `q_network` state dict (``"0.weight"``, ``"0.bias"``,
    ``"2.weight"``, ...; arrays or CPU tensors), checked against `sizes`."""
    layers = []
    for i, (fan_in, fan_out) in enumerate(zip(sizes[:-1], sizes[1:], strict=True)):
        w, b = _array(sd[f"{2 * i}.weight"]), _array(sd[f"{2 * i}.bias"])
        if w.shape != (fan_out, fan_in) or b.shape != (fan_out,):
            raise ValueError(f"layer {i} is {w.shape} + {b.shape}, the settings make "
                             f"({fan_out}, {fan_in}) + ({fan_out},)")
        layers.append((w, b))
    if len(sd) != 2 * len(layers):
        raise ValueError(f"a network of {len(sd) // 2} layers, the settings make {len(layers)}")
    return layers


def _array(value: Any) -> np.ndarray:
    """A float32 copy of an array or a CPU tensor (torch not imported for an array)."""
    if hasattr(value, "detach"):
        value = value.detach().numpy()
    return np.array(value, dtype=np.float32)


def state_dict_of(layers: Layers) -> dict[str, np.ndarray]:
    """`layers` as a `q_network` state dict of arrays (what `DoubleDQN` loads)."""
    out = {}
    for i, (w, b) in enumerate(layers):
        out[f"{2 * i}.weight"], out[f"{2 * i}.bias"] = w.copy(), b.copy()
    return out


class GreedyQ:
    """The acting half of a `DoubleDQN` (same constructor, `act`, `greedy`, state keys)
    in numpy: it never stores a transition nor trains (`DQNAgent.learn` asks it only
    when a transition was stored, which a greedy agent never does)."""

    def __init__(self, obs_dim: int, n_actions: int, settings: AgentSettings,
                 seed: int | list[int]) -> None:
        self.settings = settings
        self.n_actions = n_actions
        self.sizes = [obs_dim, *settings.hidden, n_actions]
        self.rng = np.random.default_rng(seed)
        self.online = torch_linear_init(learner_torch_seed(seed), self.sizes)
        self.target = [(w.copy(), b.copy()) for w, b in self.online]
        self.steps = 0
        self.updates = 0
        self.q_mean = 0.0
        self.buffer: list[Any] = []  # never filled: nothing is stored
        self._rest: dict[str, Any] = {}  # a loaded learner's optimizer and replay, kept

    def act(self, obs: np.ndarray, eps: float) -> int:
        if eps > 0.0 and self.rng.random() < eps:
            return int(self.rng.integers(self.n_actions))
        return self.greedy(obs)

    def greedy(self, obs: np.ndarray) -> int:
        net = self.target if self.settings.greedy_net == "target" else self.online
        return forward_argmax(net, obs)

    def remember(self, *_: Any) -> None:
        raise RuntimeError("a greedy Q-network stores no transitions")

    def ready(self) -> bool:
        return False

    def update(self) -> float:
        raise RuntimeError("a greedy Q-network does not train")

    def get_state(self) -> dict[str, Any]:
        """The `DoubleDQN` state keys: the networks as arrays, the generator, the counters,
        and the optimizer and replay of a loaded learner state as they came."""
        return {**self._rest, "online": state_dict_of(self.online),
                "target": state_dict_of(self.target), "rng": self.rng.bit_generator.state,
                "steps": self.steps, "updates": self.updates}

    def set_state(self, state: dict[str, Any]) -> None:
        online = layers_from_state_dict(state["online"], self.sizes)
        target = layers_from_state_dict(state["target"], self.sizes)
        self.rng.bit_generator.state = state["rng"]
        self.online, self.target = online, target
        self.steps, self.updates = int(state["steps"]), int(state["updates"])
        self._rest = {k: v for k, v in state.items()
                      if k not in ("online", "target", "rng", "steps", "updates")}
