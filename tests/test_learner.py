"""The Double-DQN learner: targets by hand, epsilon, replay, target net, determinism."""

from __future__ import annotations

import copy

import numpy as np
import pytest
import torch
from torch import nn

from zuav.agents.learner import DoubleDQN, ReplayBuffer, double_dqn_targets, epsilon, q_network
from zuav.config import AgentSettings


def linear(weights: list[list[float]]) -> nn.Linear:
    """Q(s) = W s, one row of W per action."""
    w = torch.tensor(weights, dtype=torch.float32)
    layer = nn.Linear(w.shape[1], w.shape[0], bias=False)
    with torch.no_grad():
        layer.weight.copy_(w)
    return layer


# Online: Q(s) for the actions a0, a1, a2 is (s_0, 2 s_1, 0.5 s_0 + 0.5 s_1).
ONLINE = [[1.0, 0.0], [0.0, 2.0], [0.5, 0.5]]
# Target: (10 s_0, 20 s_1, 30 s_0 + 30 s_1): its own argmax is always a2, so a plain DQN
# target (max over the target net) would differ from the Double-DQN one everywhere.
TARGET = [[10.0, 0.0], [0.0, 20.0], [30.0, 30.0]]


def test_double_dqn_targets_by_hand() -> None:
    online, target = linear(ONLINE), linear(TARGET)
    next_obs = torch.tensor([[1.0, 0.0], [0.0, 1.0], [1.0, 1.0]])
    rewards = torch.tensor([1.0, 2.0, 3.0])
    terminals = torch.tensor([0.0, 0.0, 1.0])
    y = double_dqn_targets(rewards, next_obs, terminals, online, target, gamma=0.5)
    # s'=(1,0): online Q = (1, 0, 0.5) -> a0; target values a0 at 10: y = 1 + 0.5 * 10 = 6.
    # s'=(0,1): online Q = (0, 2, 0.5) -> a1; target values a1 at 20: y = 2 + 0.5 * 20 = 12.
    # s'=(1,1): terminal: y = r = 3 (a bootstrap would have given 3 + 0.5 * 20 = 13).
    assert y.tolist() == pytest.approx([6.0, 12.0, 3.0])


def hand_learner(terminal: bool, gamma: float = 0.5) -> DoubleDQN:
    """A learner whose networks are the hand-set ONLINE and TARGET, buffer of 4 copies of
    one transition: s = (1, 1), a = 2, r = 1, s' = (1, 0)."""
    settings = AgentSettings(hidden=[4], lr=0.01, gamma=gamma, buffer_size=8, batch_size=4,
                             target_update=1000)
    learner = DoubleDQN(2, 3, settings, seed=0)
    learner.online, learner.target = linear(ONLINE), linear(TARGET)
    learner.optimizer = torch.optim.SGD(learner.online.parameters(), lr=0.0)
    for _ in range(4):
        learner.remember(np.array([1.0, 1.0]), 2, 1.0, np.array([1.0, 0.0]), terminal)
    return learner


def test_update_loss_by_hand() -> None:
    # Q_online(s, a2) = 0.5 + 0.5 = 1. Non-terminal: y = 1 + 0.5 * Q_target((1,0), a0) = 6,
    # loss = (1 - 6)^2 = 25. Terminal: y = 1, loss = 0.
    assert hand_learner(terminal=False).update() == pytest.approx(25.0)
    assert hand_learner(terminal=True).update() == pytest.approx(0.0)
    # gamma = 0.9: y = 1 + 0.9 * 10 = 10, loss = 81.
    assert hand_learner(terminal=False, gamma=0.9).update() == pytest.approx(81.0)


def test_update_moves_q_towards_the_target() -> None:
    settings = AgentSettings(hidden=[8], lr=0.01, gamma=0.0, buffer_size=16, batch_size=4,
                             target_update=1000)
    learner = DoubleDQN(2, 3, settings, seed=0)
    for _ in range(4):
        learner.remember(np.array([1.0, -1.0]), 1, 5.0, np.array([0.0, 0.0]), False)
    losses = [learner.update() for _ in range(800)]
    assert losses[-1] < 1e-4 * losses[0]
    with torch.no_grad():
        q = learner.online(torch.tensor([[1.0, -1.0]]))[0, 1].item()
    assert q == pytest.approx(5.0, abs=0.01)  # gamma = 0: y = r = 5


def test_q_network_shape() -> None:
    net = q_network(27, [128, 64], 5)
    linears = [m for m in net if isinstance(m, nn.Linear)]
    assert [(m.in_features, m.out_features) for m in linears] == [(27, 128), (128, 64), (64, 5)]
    assert sum(isinstance(m, nn.ReLU) for m in net) == 2
    assert net(torch.zeros(3, 27)).shape == (3, 5)


def test_epsilon_schedule() -> None:
    s = AgentSettings()  # 1.0 -> 0.01
    # Over 10 episodes: episode e gets 1 - e * 0.99 / 9.
    assert epsilon(0, s, 10) == pytest.approx(1.0)
    assert epsilon(9, s, 10) == pytest.approx(0.01)
    for e in range(10):
        assert epsilon(e, s, 10) == pytest.approx(1.0 - e * 0.99 / 9)
    # Linear: equal steps.
    steps = np.diff([epsilon(e, s, 10) for e in range(10)])
    assert steps == pytest.approx([-0.11] * 9)
    # eps_episodes = 5 decays over episodes 0..4 and stays at eps_end afterwards.
    s5 = AgentSettings(eps_episodes=5)
    assert epsilon(2, s5, 100) == pytest.approx(1.0 - 2 * 0.99 / 4)  # 0.505
    assert epsilon(4, s5, 100) == pytest.approx(0.01)
    assert epsilon(50, s5, 100) == pytest.approx(0.01)
    s_custom = AgentSettings(eps_start=0.5, eps_end=0.1)
    assert epsilon(0, s_custom, 3) == pytest.approx(0.5)
    assert epsilon(1, s_custom, 3) == pytest.approx(0.3)
    assert epsilon(2, s_custom, 3) == pytest.approx(0.1)


def test_replay_ring_buffer_wraps_around() -> None:
    b = ReplayBuffer(3, 2)
    for i in range(5):
        b.add(np.array([i, i]), i % 5, float(i), np.array([i + 1, i + 1]), i == 4)
    # Transitions 0, 1, 2 went to slots 0, 1, 2; 3 overwrote slot 0 and 4 slot 1.
    assert len(b) == 3
    assert b.pos == 2
    assert b.obs[:, 0].tolist() == [3.0, 4.0, 2.0]
    assert b.next_obs[:, 0].tolist() == [4.0, 5.0, 3.0]
    assert b.actions.tolist() == [3, 4, 2]
    assert b.rewards.tolist() == [3.0, 4.0, 2.0]
    assert b.terminals.tolist() == [0.0, 1.0, 0.0]
    # Sampling only ever returns stored transitions.
    obs, actions, rewards, next_obs, terminals = b.sample(64, np.random.default_rng(0))
    assert set(rewards.tolist()) <= {2.0, 3.0, 4.0}
    assert (next_obs[:, 0] == obs[:, 0] + 1).all()
    assert (actions.float() == rewards).all()


def test_replay_partial_fill_samples_only_filled_slots() -> None:
    b = ReplayBuffer(100, 1)
    for i in range(3):
        b.add(np.array([i + 1.0]), 0, float(i + 1), np.array([0.0]), False)
    _, _, rewards, _, _ = b.sample(200, np.random.default_rng(1))
    assert set(rewards.tolist()) == {1.0, 2.0, 3.0}  # never an empty (zero) slot


def fill(learner: DoubleDQN, n: int, seed: int = 5) -> None:
    rng = np.random.default_rng(seed)
    for _ in range(n):
        learner.remember(rng.normal(size=4), int(rng.integers(3)), float(rng.normal()),
                         rng.normal(size=4), bool(rng.uniform() < 0.1))


def weights(net: nn.Module) -> list[torch.Tensor]:
    return [p.detach().clone() for p in net.state_dict().values()]


def same(a: list[torch.Tensor], b: list[torch.Tensor]) -> bool:
    return all(torch.equal(x, y) for x, y in zip(a, b, strict=True))


SMALL = AgentSettings(hidden=[16, 8], lr=1e-3, buffer_size=64, batch_size=8, target_update=3)


def test_target_network_replaced_every_target_update() -> None:
    learner = DoubleDQN(4, 3, SMALL, seed=1)
    assert same(weights(learner.target), weights(learner.online))  # a copy at the start
    initial = weights(learner.target)
    fill(learner, 20)
    learner.update()
    learner.update()
    assert same(weights(learner.target), initial)  # 2 updates: not yet replaced
    assert not same(weights(learner.online), initial)
    learner.update()  # the 3rd update replaces the target
    third = weights(learner.online)
    assert same(weights(learner.target), third)
    learner.update()
    learner.update()
    assert same(weights(learner.target), third)  # unchanged until the 6th
    assert not same(weights(learner.online), third)
    learner.update()
    assert same(weights(learner.target), weights(learner.online))
    assert learner.updates == 6


def test_ready_once_the_buffer_holds_a_batch() -> None:
    learner = DoubleDQN(4, 3, SMALL, seed=1)
    fill(learner, 7)
    assert not learner.ready()
    fill(learner, 1)
    assert learner.ready()
    assert learner.steps == 8


def test_same_seed_same_weights_after_updates() -> None:
    a, b = DoubleDQN(4, 3, SMALL, seed=[3, 1]), DoubleDQN(4, 3, SMALL, seed=[3, 1])
    fill(a, 30)
    fill(b, 30)
    losses_a = [a.update() for _ in range(10)]
    losses_b = [b.update() for _ in range(10)]
    assert losses_a == losses_b
    assert same(weights(a.online), weights(b.online))
    assert same(weights(a.target), weights(b.target))
    obs = np.random.default_rng(0).normal(size=(20, 4))
    assert [a.act(o, 0.5) for o in obs] == [b.act(o, 0.5) for o in obs]
    c = DoubleDQN(4, 3, SMALL, seed=[3, 2])  # another UAV: other initial weights
    assert not same(weights(c.online), weights(DoubleDQN(4, 3, SMALL, seed=[3, 1]).online))


def test_seeding_does_not_touch_the_global_torch_rng() -> None:
    torch.manual_seed(123)
    expected = torch.rand(3)
    torch.manual_seed(123)
    DoubleDQN(4, 3, SMALL, seed=0)
    assert torch.equal(torch.rand(3), expected)


def test_epsilon_greedy() -> None:
    learner = DoubleDQN(4, 3, SMALL, seed=2)
    obs = np.ones(4, dtype=np.float32)
    greedy = learner.greedy(obs)
    with torch.no_grad():
        assert greedy == int(learner.online(torch.ones(4)).argmax())
    assert all(learner.act(obs, 0.0) == greedy for _ in range(20))
    assert {learner.act(obs, 1.0) for _ in range(100)} == {0, 1, 2}


def torch_argmax(learner: DoubleDQN, obs: np.ndarray) -> int:
    with torch.no_grad():
        return int(learner.online(torch.from_numpy(obs.astype(np.float32))).argmax())


def test_greedy_in_numpy_is_the_networks_argmax_and_follows_its_training() -> None:
    """`greedy` runs the layers in numpy on views of the parameters: it must pick the
    torch network's action, before and after updates and a state load (which write the
    parameters in place), and after the network object is replaced."""
    learner = DoubleDQN(4, 3, SMALL, seed=5)
    states = np.random.default_rng(8).normal(size=(300, 4)) * 3.0
    picks = [learner.greedy(s) for s in states]
    assert picks == [torch_argmax(learner, s) for s in states]
    assert len(set(picks)) > 1  # the states do reach different actions
    fill(learner, 40)
    for _ in range(30):
        learner.update()
    after = [learner.greedy(s) for s in states]
    assert after == [torch_argmax(learner, s) for s in states]
    assert after != picks  # training moved the argmax: a stale copy would not see it
    other = DoubleDQN(4, 3, SMALL, seed=6)
    other.set_state(copy.deepcopy(learner.get_state()))
    assert [other.greedy(s) for s in states] == after
    learner.online = q_network(4, list(SMALL.hidden), 3)
    assert [learner.greedy(s) for s in states] == [torch_argmax(learner, s) for s in states]


def test_state_round_trip_continues_identically() -> None:
    a = DoubleDQN(4, 3, SMALL, seed=7)
    fill(a, 30)
    for _ in range(4):
        a.update()
    state = copy.deepcopy(a.get_state())
    b = DoubleDQN(4, 3, SMALL, seed=99)  # other seed: everything must come from the state
    b.set_state(state)
    assert (b.steps, b.updates) == (a.steps, a.updates)
    fill(a, 5, seed=6)
    fill(b, 5, seed=6)
    obs = np.random.default_rng(3).normal(size=(10, 4))
    for o in obs:
        assert a.act(o, 0.3) == b.act(o, 0.3)
        assert a.update() == b.update()
    assert same(weights(a.online), weights(b.online))
    assert same(weights(a.target), weights(b.target))
