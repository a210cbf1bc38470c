"""Independent DQN on zuav's PettingZoo env, in plain torch (CleanRL style, one file).

Every UAV learns its own Q-network from its own replay buffer, knowing nothing of zuav
beyond `zuav.pettingzoo.parallel_env`: an example of bringing your own algorithm.

    python scripts/train_pettingzoo.py --uavs 4 --episodes 5 --steps 200

Prints one line per episode (mean return per agent, the fleet's CDR and EE from
`infos[...]["episode"]`) and, with --out, writes them as JSON lines.

At the defaults (4 UAVs, 5 episodes of 200 steps) it takes about 15-20 s on a 2-core
machine, most of it importing torch. It shows the API, not learning: five episodes do not
improve the CDR (return and CDR go up and down from one episode to the next); train with
--episodes in the hundreds.
"""

from __future__ import annotations

import argparse
import json
import random
import time
from pathlib import Path

import numpy as np
import torch
from torch import nn

from zuav.pettingzoo import parallel_env


def parse_args() -> argparse.Namespace:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--uavs", type=int, default=4)
    p.add_argument("--episodes", type=int, default=5)
    p.add_argument("--steps", type=int, default=200, help="steps per episode")
    p.add_argument("--scenario", default="clusters")
    p.add_argument("--approach", default="dacemad", help="whose state and reward: "
                   "dacemad, cmad or mad")
    p.add_argument("--seed", type=int, default=1)
    p.add_argument("--set", dest="overrides", action="append", default=[],
                   metavar="SECTION.KEY=VALUE", help="any zuav setting (repeatable)")
    p.add_argument("--lr", type=float, default=5e-4)
    p.add_argument("--gamma", type=float, default=0.95)
    p.add_argument("--buffer", type=int, default=20000)
    p.add_argument("--batch", type=int, default=64)
    p.add_argument("--learning-starts", type=int, default=200)
    p.add_argument("--train-every", type=int, default=4)
    p.add_argument("--target-every", type=int, default=250)
    p.add_argument("--eps-start", type=float, default=1.0)
    p.add_argument("--eps-end", type=float, default=0.05)
    p.add_argument("--hidden", type=int, default=64)
    p.add_argument("--out", type=Path, help="write the episode lines here (JSON lines)")
    return p.parse_args()


class QNet(nn.Module):
    def __init__(self, n_obs: int, n_act: int, hidden: int) -> None:
        super().__init__()
        self.net = nn.Sequential(nn.Linear(n_obs, hidden), nn.ReLU(),
                                 nn.Linear(hidden, hidden), nn.ReLU(), nn.Linear(hidden, n_act))

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return self.net(x)


class Replay:
    def __init__(self, size: int, n_obs: int) -> None:
        self.obs = np.zeros((size, n_obs), np.float32)
        self.next_obs = np.zeros((size, n_obs), np.float32)
        self.act = np.zeros(size, np.int64)
        self.rew = np.zeros(size, np.float32)
        self.done = np.zeros(size, np.float32)
        self.size, self.pos, self.cap = 0, 0, size

    def add(self, o, a, r, o2, d) -> None:
        i = self.pos
        self.obs[i], self.act[i], self.rew[i], self.next_obs[i], self.done[i] = o, a, r, o2, d
        self.pos, self.size = (i + 1) % self.cap, min(self.size + 1, self.cap)

    def sample(self, n: int, rng: np.random.Generator) -> list[torch.Tensor]:
        idx = rng.integers(0, self.size, n)
        return [torch.from_numpy(x[idx]) for x in (self.obs, self.act, self.rew,
                                                    self.next_obs, self.done)]


def main() -> None:
    args = parse_args()
    random.seed(args.seed)
    np.random.seed(args.seed)
    torch.manual_seed(args.seed)
    torch.set_num_threads(1)
    rng = np.random.default_rng(args.seed)
    env = parallel_env(uavs=args.uavs, steps=args.steps, scenario=args.scenario,
                       approach=args.approach, seed=args.seed, overrides=args.overrides)
    agents = env.possible_agents
    n_obs = env.observation_space(agents[0]).shape[0]
    n_act = env.action_space(agents[0]).n
    q = {a: QNet(n_obs, n_act, args.hidden) for a in agents}
    target = {a: QNet(n_obs, n_act, args.hidden) for a in agents}
    for a in agents:
        target[a].load_state_dict(q[a].state_dict())
    opt = {a: torch.optim.Adam(q[a].parameters(), lr=args.lr) for a in agents}
    replay = {a: Replay(args.buffer, n_obs) for a in agents}
    total = args.episodes * args.steps
    step, lines, start = 0, [], time.time()
    for episode in range(args.episodes):
        obs, _ = env.reset(seed=args.seed) if episode == 0 else env.reset()
        returns = dict.fromkeys(agents, 0.0)
        infos: dict = {}
        while env.agents:
            eps = max(args.eps_end, args.eps_start - (args.eps_start - args.eps_end)
                      * step / max(0.5 * total, 1))
            actions = {}
            with torch.no_grad():
                for a in env.agents:
                    if rng.random() < eps:
                        actions[a] = int(rng.integers(n_act))
                    else:
                        actions[a] = int(q[a](torch.from_numpy(obs[a])).argmax())
            next_obs, rewards, terms, truncs, infos = env.step(actions)
            for a in actions:
                # A truncated episode is not a terminal state: bootstrap through it.
                replay[a].add(obs[a], actions[a], rewards[a], next_obs[a], float(terms[a]))
                returns[a] += rewards[a]
            obs = next_obs
            step += 1
            if step > args.learning_starts and step % args.train_every == 0:
                for a in agents:
                    o, act, r, o2, d = replay[a].sample(args.batch, rng)
                    with torch.no_grad():
                        y = r + args.gamma * (1 - d) * target[a](o2).max(1).values
                    loss = nn.functional.mse_loss(q[a](o).gather(1, act[:, None])[:, 0], y)
                    opt[a].zero_grad()
                    loss.backward()
                    opt[a].step()
            if step % args.target_every == 0:
                for a in agents:
                    target[a].load_state_dict(q[a].state_dict())
        ep = next(iter(infos.values()))["episode"]
        line = {"episode": episode, "return_mean": float(np.mean(list(returns.values()))),
                "cdr": ep["cdr"], "ee_bits_per_joule": ep["ee_bits_per_joule"],
                "epsilon": eps, "seconds": round(time.time() - start, 2)}
        lines.append(line)
        print(json.dumps(line), flush=True)
    env.close()
    if args.out:
        args.out.write_text("".join(json.dumps(x) + "\n" for x in lines))


if __name__ == "__main__":
    main()
