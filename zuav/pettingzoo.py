"""zuav's world as a PettingZoo `ParallelEnv`: train your own multi-agent algorithm on it.

    from zuav.pettingzoo import parallel_env
    env = parallel_env(uavs=4, steps=200, scenario="clusters", seed=0)
    obs, infos = env.reset(seed=0)
    while env.agents:
        actions = {a: env.action_space(a).sample() for a in env.agents}
        obs, rewards, terminations, truncations, infos = env.step(actions)

Agents are ``uav_0 ... uav_{N-1}``. What an agent observes and the reward it gets are
the chosen approach's own (`run.approach`): DACEMAD-DDQN's 27-number state by default,
CMAD-DDQN's or MAD-DDQN's, each with `Discrete(5)` actions (the paper's four moves and
hover), or MADDPG's 6-number observation with its continuous action `Box(-1, 1, (2,))`
(heading, distance). The numbers come from the approach's agent class
(`zuav.agents`), with the neighbour beacons exchanged inside the env as `zuav sim`
exchanges them (`zuav.agents.base.lockstep`): a DQN approach's agent observes
(`DQNAgent.observe`: the state, the reward and the terminal flag of the transition to
it, the bests and the goal updated) and is told the action you took (`took`); only the
choice of the action is yours. The env uses the same `World` and user sources as `zuav sim`, so with
the same seed and the actions zuav's own agents choose, it flies the same episodes
(`infos[agent]["episode"]` at the end of an episode is `zuav sim`'s episodes.jsonl line).

An episode is `run.steps` steps: every agent is truncated after the last one. An agent
whose battery is empty is terminated (its UAV stays where it is, serving nobody).
With DACEMAD-DDQN's dense goal on (`[goal]`, on in the `authors` preset), a step that
reaches a UAV's goal earns it ``goal.reward`` and, with ``goal.terminal``, is a terminal
transition (``infos[agent]["terminal"]``; the agent flies on, as in `zuav sim`); with
``goal.end_episode``, once every UAV has reached its goal the episode ends at that step
(``goal.end_at = "hit"``) or the next (``"next"``) and terminates every agent, as `zuav
sim` ends it early (the episode is the same `zuav.model.episode.EpisodeRun`). With
``world.pre_move`` `reset` makes the episode's random first move itself, so the first
observation is of tick 1.
``goal.hover_after`` is the agent's own policy (zuav's agent hovers), not the env's.
`reset(seed=S)` starts over at episode 0 with run seed S (the users' layout or traffic,
the take-off and everything random depend on it); `reset()` starts the next episode (a
SUMO scenario's traffic differs per episode); `options={"episode": k}` picks one.

`infos[agent]` carries the UAV's C_j (``connected``), ``energy_j``, ``bits`` and
``battery_j`` of the step, whether the step reached its goal (``goal``), after a step
whether zuav's agent stores it as terminal (``terminal``), and the fleet's ``cdr`` and
``ee_bits_per_joule``; `state()`
is every agent's observation, concatenated (for a centralised critic).
`render_mode="rgb_array"` draws a top view: users coloured by the UAV serving them
(grey: not connected), UAVs as squares, their coverage discs as circles.

libsumo runs one simulation per process: two SUMO envs in one process take turns, and the
one that resumes replays its episode up to where it was (correct, slow). Give each SUMO
env its own process (a vector env of subprocesses).
"""

from __future__ import annotations

import copy
from typing import Any

import numpy as np
from gymnasium import spaces
from pettingzoo import ParallelEnv

from zuav.agents import make_agent
from zuav.agents.base import LocalObs, lockstep
from zuav.agents.dqn_agent import DQNAgent
from zuav.agents.maddpg import ACT_DIM, OBS_DIM, MaddpgAgent, to_move
from zuav.config import Settings
from zuav.errors import ConfigError
from zuav.foxglove.scene import GREY, PALETTE
from zuav.model.episode import EpisodeEnd, EpisodeRun
from zuav.model.users import Users, UserSource
from zuav.model.world import ACTIONS, HOVER, Tick, World


def parallel_env(settings: Settings | None = None, render_mode: str | None = None,
                 **options: Any) -> ZuavParallelEnv:
    """The env for `settings`, or for `zuav sim`'s options as keyword arguments:
    ``config`` (a TOML file, ``config_file`` works too), ``uavs``, ``steps``, ``scenario``,
    ``users_file``, ``sumo_net``, ``approach``, ``seed``, ``overrides`` (a list of
    ``"section.key=value"``) and whatever else `zuav.resolve.resolve_settings` takes.
    Raises ConfigError for bad settings."""
    if settings is None:
        from zuav.resolve import resolve_settings  # the same resolution as the command line

        if "config" in options:
            options["config_file"] = options.pop("config")
        if isinstance(options.get("overrides"), str):
            options["overrides"] = (options["overrides"],)
        options["overrides"] = tuple(options.get("overrides", ()))
        settings = resolve_settings(**options)
    elif options:
        raise TypeError("give settings or options, not both")
    else:
        from zuav.registry import resolve_area  # a SUMO network's box is the area

        settings = resolve_area(settings)
    return ZuavParallelEnv(settings, render_mode=render_mode)


class _Resuming:
    """A user source that continues its episode after another source of the process took
    over the simulation (libsumo: one per process), by replaying to where it was."""

    dynamic = True

    def __init__(self, source: UserSource) -> None:
        self.source = source

    def reset(self, episode: int) -> Users:
        return self.source.reset(episode)

    def step(self) -> Users:
        state = self.source.get_state() if hasattr(self.source, "get_state") else None
        try:
            return self.source.step()
        except RuntimeError:
            if not state or state.get("episode") is None:
                raise
            self.source.set_state(state)
            return self.source.step()

    def close(self) -> None:
        self.source.close()


class ZuavParallelEnv(ParallelEnv):
    """See the module docstring."""

    metadata = {"name": "zuav_v0", "render_modes": ["rgb_array"], "render_fps": 10,
                "is_parallelizable": True}

    def __init__(self, settings: Settings, render_mode: str | None = None) -> None:
        settings = copy.deepcopy(settings).resolved().validate()
        approach = settings.run.approach
        probe = make_agent(settings, 0)
        if not isinstance(probe, DQNAgent | MaddpgAgent):
            raise ConfigError(f"run.approach: {approach!r} has no state vector; the env "
                              "takes an approach whose agent builds one (the DQN "
                              "approaches, maddpg)")
        if render_mode not in (None, "rgb_array"):
            raise ConfigError(f"render_mode: {render_mode!r} is not one of None, 'rgb_array'")
        self.settings = settings
        self.render_mode = render_mode
        self.continuous = isinstance(probe, MaddpgAgent)
        n = settings.world.uavs
        self.possible_agents = [f"uav_{j}" for j in range(n)]
        self.agents: list[str] = []
        self._obs_space = spaces.Box(*self._bounds(probe), dtype=np.float32)
        self._act_space = (spaces.Box(-1.0, 1.0, (ACT_DIM,), dtype=np.float32)
                           if self.continuous else spaces.Discrete(len(ACTIONS)))
        self._spaces = {a: (copy.deepcopy(self._obs_space), copy.deepcopy(self._act_space))
                        for a in self.possible_agents}
        self._users: UserSource | None = None
        self._seed: int | None = None
        self.world: World | None = None
        self.tick: Tick | None = None
        """The world's state now (what `zuav sim` hands its agents)."""
        self.episode = -1
        self._observers: list[Any] = []
        self._obs: dict[str, np.ndarray] = {}
        self._run: EpisodeRun | None = None
        self._end = EpisodeEnd(settings)
        """Which tick ends the episode (the step cap, the goals), as `zuav sim` has it."""
        self._goal: dict[str, bool] = {}

    # -- spaces -------------------------------------------------------------------------
    def observation_space(self, agent: str) -> spaces.Box:
        return self._spaces[agent][0]  # the same object every time (PettingZoo's rule)

    def action_space(self, agent: str) -> spaces.Space:
        return self._spaces[agent][1]

    def _bounds(self, probe: Any) -> tuple[np.ndarray, np.ndarray]:
        """The true range of every input of the approach's state: [0, the agent's
        `state_high`] (an approach that does not know its own: unbounded)."""
        dim = probe.obs_dim if isinstance(probe, DQNAgent) else OBS_DIM
        high = probe.state_high()
        if high is None or len(high) != dim:
            return np.full(dim, -np.inf, np.float32), np.full(dim, np.inf, np.float32)
        return np.zeros(dim, np.float32), np.asarray(high, np.float32)

    # -- the episode --------------------------------------------------------------------
    def reset(self, seed: int | None = None,
              options: dict[str, Any] | None = None) -> tuple[dict, dict]:
        if seed is not None or self._users is None:
            self._build(self.settings.run.seed if seed is None else int(seed))
            self.episode = -1
        self.episode = int((options or {}).get("episode", self.episode + 1))
        assert self.world is not None
        for o in self._observers:
            o.begin_episode(self.episode)
        self.agents = list(self.possible_agents)
        self._run = EpisodeRun(self.world, self._end, self.episode,
                               self.settings.world.pre_move)
        self.tick = self._run.tick
        obs, rewards, terminal = self._observe(last=self._run.last)
        return obs, self._infos(obs)

    def step(self, actions: dict[str, Any]) -> tuple[dict, dict, dict, dict, dict]:
        assert self.world is not None and self.tick is not None and self._run is not None, \
            "call reset() first"
        moves = np.zeros((self.world.n, 2))
        for name, a in actions.items():
            j = self.possible_agents.index(name)
            if name not in self.agents:
                continue  # a finished agent's action is ignored (PettingZoo's rule)
            moves[j] = self._move(a)
        for j, seen in enumerate(self._seen):  # the action each took: the next reward's
            a = actions.get(self.possible_agents[j]) if self.possible_agents[j] in \
                self.agents else None
            self._observers[j].took(seen, HOVER if a is None else int(a))
        before = self.tick
        ended = self._end.pending  # every UAV reached its goal at the last tick ("next")
        self.tick = self._run.move(moves)
        timeout = self.tick.tick >= self.settings.run.steps
        last = self._run.last  # timeout or ended
        obs, rewards, terminal = self._observe(last, before, moves)
        # The caller's actions at this tick come in the next call; the goals its
        # observation reached decide now whether it is the last (`zuav sim`'s order).
        if not last and self._run.ended_by(
                j for j, name in enumerate(self.possible_agents) if self._goal[name]):
            ended = last = True  # the last UAV reached its goal at this step ("hit")
        live = list(self.agents)
        empty = {a: bool(self.tick.battery[self.possible_agents.index(a)] <= 0.0)
                 for a in live}
        terminations = {a: ended or empty[a] for a in live}
        truncations = {a: timeout and not terminations[a] for a in live}
        infos = self._infos(obs)
        for a in live:
            infos[a]["terminal"] = bool(terminal[a])
        if last:
            line = self._run.line()
            for a in live:
                infos[a]["episode"] = line
        self.agents = [a for a in live if not (terminations[a] or truncations[a])]
        out = [{a: d[a] for a in live} for d in (obs, rewards)]
        return out[0], out[1], terminations, truncations, {a: infos[a] for a in live}

    def _move(self, a: Any) -> np.ndarray:
        step = self.settings.world.step_size
        if self.continuous:
            return to_move(np.clip(np.asarray(a, dtype=np.float64).reshape(ACT_DIM), -1, 1),
                           step)
        return ACTIONS[int(a)] * step

    def _observe(self, last: bool, before: Tick | None = None,
                 moves: np.ndarray | None = None) -> tuple[dict, dict, dict]:
        """Every agent's observation, reward and terminal flag at the current tick (the
        transition's, as the approach's agent stores it), and which UAVs reached their goal
        (`self._goal`, which `step` hands the episode's `EpisodeEnd`, as `zuav sim` does)."""
        tick = self.tick
        assert tick is not None
        obs: dict[str, np.ndarray] = {}
        rewards: dict[str, float] = {}
        terminal: dict[str, bool] = {}
        if self.continuous:
            views = LocalObs.of_tick(tick, last)
            earlier = LocalObs.of_tick(before, False) if before is not None else None
            for j, (name, o) in enumerate(zip(self.possible_agents, self._observers,
                                              strict=True)):
                now = views[j]
                obs[name] = o.observe(now)
                r = 0.0
                if earlier is not None and moves is not None:
                    hit = o.leaves_area(earlier[j], moves[j])
                    r = o.reward(now, hit)
                rewards[name], terminal[name] = float(r), now.terminal
        else:  # the approach's own tick: beacons out and in, then what it observes
            drop = (self.settings.chaos.seed, self.settings.chaos.drop_beacon)
            self._seen = []
            for t, heard, gathered in lockstep(self._observers, tick, last, drop):
                t.take(heard, gathered)
                self._seen.append(t.agent.observe(t.obs))
            for j, (name, seen) in enumerate(zip(self.possible_agents, self._seen,
                                                 strict=True)):
                obs[name] = seen.state
                rewards[name] = seen.reward if before is not None and seen.reward is not None \
                    else 0.0
                terminal[name] = seen.terminal or bool(tick.battery[j] <= 0.0)
        for name, o in zip(self.possible_agents, self._observers, strict=True):
            self._goal[name] = bool(o.goal_hit)
        self._obs = {k: np.asarray(v, dtype=np.float32) for k, v in obs.items()}
        return dict(self._obs), rewards, terminal

    def _infos(self, obs: dict[str, np.ndarray]) -> dict[str, dict[str, Any]]:
        t = self.tick
        assert t is not None
        energy = float(t.energy.sum())
        fleet = {"cdr": t.connected_total / t.n_users if t.n_users else 0.0,
                 "ee_bits_per_joule": float(t.bits.sum()) / energy if energy > 0 else 0.0,
                 "users": t.n_users, "tick": t.tick, "episode_index": t.episode}
        return {name: {"connected": int(t.connected[j]), "energy_j": float(t.energy[j]),
                       "bits": float(t.bits[j]), "battery_j": float(t.battery[j]),
                       "goal": self._goal.get(name, False), **fleet}
                for j, name in enumerate(self.possible_agents)}

    def state(self) -> np.ndarray:
        """Every agent's current observation, in agent order, concatenated."""
        return np.concatenate([self._obs[a] for a in self.possible_agents])

    def _build(self, seed: int) -> None:
        """The world and its users for run seed `seed` (built once per seed), and fresh
        agents: a reset with a seed starts the learning cycle over."""
        if self._users is None or seed != self._seed:
            from zuav.scenarios import build_user_source

            self.close()
            self.settings.run.seed = seed
            source = build_user_source(self.settings)
            self._users = _Resuming(source) if getattr(source, "dynamic", False) else source
            self.world = World(self.settings, self._users)
            self._seed = seed
        assert self.world is not None
        # The approach's own agents, kept across episodes like `zuav sim`'s (the bests
        # C*, C_o* of DACEMAD-DDQN's state span the whole learning cycle).
        self._observers = [make_agent(self.settings, j) for j in range(self.world.n)]
        self._seen = []

    def render(self) -> np.ndarray | None:
        if self.render_mode != "rgb_array" or self.tick is None or self.world is None:
            return None
        return top_view(self.tick, self.world)

    def close(self) -> None:
        if self._users is not None:
            self._users.close()
            self._users = None
            self.world = None


def top_view(tick: Tick, world: World, size: int = 480) -> np.ndarray:
    """An (size, size, 3) uint8 top view of a tick: white ground, users as dots in their
    serving UAV's colour (grey when not connected), each UAV as a black-edged square in its
    colour, its coverage radius as a circle."""
    img = np.full((size, size, 3), 255, np.uint8)
    sx, sy = (size - 1) / world.width, (size - 1) / world.height

    def px(xy: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        c = np.clip(np.round(xy[:, 0] * sx), 0, size - 1).astype(int)
        r = np.clip(np.round((world.height - xy[:, 1]) * sy), 0, size - 1).astype(int)
        return r, c

    n = len(tick.uav_xy)
    colours = PALETTE[np.arange(n) % len(PALETTE)]
    if tick.n_users:
        r, c = px(np.asarray(tick.users.xy))
        col = np.tile(np.array(GREY, np.uint8), (len(r), 1))
        ok = tick.serving >= 0  # the tick's association
        col[ok] = colours[tick.serving[ok] % n]
        img[r, c] = col
    angle = np.linspace(0, 2 * np.pi, 720)
    for j in range(n):
        ring = tick.uav_xy[j] + world.coverage_radius * np.stack([np.cos(angle),
                                                                  np.sin(angle)], 1)
        inside = ((ring[:, 0] >= 0) & (ring[:, 0] <= world.width) & (ring[:, 1] >= 0)
                  & (ring[:, 1] <= world.height))
        r, c = px(ring[inside])
        img[r, c] = colours[j]
    r, c = px(tick.uav_xy)
    for j in range(n):
        img[max(r[j] - 5, 0):r[j] + 6, max(c[j] - 5, 0):c[j] + 6] = 0
        img[max(r[j] - 3, 0):r[j] + 4, max(c[j] - 3, 0):c[j] + 4] = colours[j]
    return img
