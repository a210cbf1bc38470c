"""The one interface every approach implements, and what an agent sees each tick.

An agent is one UAV's brain. Per tick, in this order, for both `zuav sim` and a
`zuav agent` process:

1. ``beacon(obs)``: the agent takes its own measurements of tick t and returns the
   beacon it tells its neighbours (None for an approach without communication), and
   ``share(obs)``: what it shares with the whole fleet (None unless the approach trains a
   centralised critic, `Agent.shares`);
2. ``hear(beacon)`` for every beacon of tick t that reached it, and ``gather(shared)``
   for every other UAV's share of tick t;
3. ``act(obs)``: builds the state s_t, stores the transition (s_{t-1}, a_{t-1}, r, s_t),
   and returns the move (dx, dy) for tick t (None on the episode's last tick);
4. ``learn()``: at most one training update, after the move was sent.

Nothing else reaches an agent, so an approach added here runs unchanged in the world,
the mesh and both runners; both keep this order through one `AgentTick` per agent and
tick.
"""

from __future__ import annotations

from abc import ABC, abstractmethod
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

import numpy as np

from zuav.config import Settings
from zuav.model.neighbours import Beacon, NeighbourTable, link_drops
from zuav.model.world import Tick


@dataclass(frozen=True)
class LocalObs:
    """What UAV j can measure about itself at one tick (the env's per-UAV message)."""

    episode: int
    tick: int
    uav: int
    x: float
    y: float
    h: float
    connected: int
    """C_j: users it serves above the SINR threshold."""
    energy: float
    """e_j: joules it spent in the last step."""
    users: int
    """Users present in the world (used to scale scores)."""
    battery: float
    """Joules left."""
    last: bool = False
    """The episode's last tick: store the transition, no move wanted."""
    terminal: bool = False
    """The battery is empty: a terminal state."""
    covered: int = 0
    """Users within the coverage radius, by distance alone (`zuav.model.coverage`)."""
    fairness: float = 0.0
    """Jain's index of the users' coverage so far in the episode."""

    @classmethod
    def of_tick(cls, tick: Any, last: bool) -> list[LocalObs]:
        """Every UAV's view of a world `Tick`, in UAV order (the arrays read once, not
        element by element: the env makes these every tick)."""
        episode, t, h, users = tick.episode, tick.tick, float(tick.altitude), tick.n_users
        fairness = float(tick.fairness)
        return [cls(episode=episode, tick=t, uav=j, x=x, y=y, h=h, connected=c, energy=e,
                    users=users, battery=b, last=last, terminal=b <= 0.0, covered=cov,
                    fairness=fairness)
                for j, ((x, y), c, e, b, cov) in enumerate(zip(
                    tick.uav_xy.tolist(), tick.connected.tolist(), tick.energy.tolist(),
                    tick.battery.tolist(), tick.covered.tolist(), strict=True))]


@dataclass(frozen=True)
class Shared:
    """What a UAV of a centralised-critic approach tells the whole fleet each tick."""

    uav: int
    tick: int
    obs: np.ndarray
    """(d,) float32: the sender's own observation vector of this tick."""
    action: np.ndarray
    """(2,) float32 in [-1, 1]: the action it took at the previous tick."""
    target: np.ndarray
    """(2,) float32 in [-1, 1]: its target policy's action for `obs` (the critic's
    bootstrap at the previous tick's transition)."""


def energy_high(settings: Settings) -> float:
    """The most a step can cost, in steps of hovering (the scale of the agents'
    energies), and at least 1."""
    from zuav.model.energy import Energy

    w = settings.world
    energy = Energy.from_settings(settings.energy)
    flown = np.linspace(0.0, w.step_size, 401)
    return max(float(np.max(energy.step_energy(flown, w.dt))) / energy.hover_step(w.dt), 1.0)


class Agent(ABC):
    """One UAV's policy and learner."""

    communicates: bool = True
    """Whether the approach sends and reads beacons."""
    shares: bool = False
    """Whether the approach trains on every UAV's observation and action (a centralised
    critic): each tick it shares its own with the fleet and gathers everyone's."""
    learns: bool = True
    last_action: int = -1
    """Index of the last discrete action chosen, or -1 (hover default, continuous)."""
    goal_hit: bool = False
    """Whether the last `act` reached the UAV's goal (`zuav.agents.goal`)."""

    def __init__(self, settings: Settings, uav: int) -> None:
        self.settings = settings
        self.uav = uav
        self.neighbours = NeighbourTable(
            uav, settings.neighbours.comm_range, settings.neighbours.timeout_ticks)
        self.episode = 0
        self._own_xy = (0.0, 0.0)
        self._tick = 0

    def state_high(self) -> list[float] | None:
        """The largest value of every input of the state vector the approach builds (its
        docstring's layout; the smallest is 0), or None if unknown: the PettingZoo env's
        observation space."""
        return None

    def begin_episode(self, episode: int) -> None:
        """Called before the episode's tick 0."""
        self.episode = episode
        self.neighbours.clear()

    def beacon(self, obs: LocalObs) -> Beacon | None:
        """Take the tick's own measurements; return the beacon to send (or None)."""
        self._own_xy = (obs.x, obs.y)
        self._tick = obs.tick
        if not self.communicates:
            return None
        return Beacon(uav=self.uav, tick=obs.tick, x=obs.x, y=obs.y, connected=obs.connected,
                      energy=obs.energy, neighbourhood=self.neighbourhood_total(obs.connected))

    def hear(self, beacon: Beacon) -> None:
        """A neighbour's beacon of the current tick."""
        if self.communicates:
            self.neighbours.hear(beacon, self._own_xy, self._tick)

    def share(self, obs: LocalObs) -> Shared | None:
        """What this UAV shares with the whole fleet this tick (None: nothing). It may
        read the networks, so a runner finishes the last `learn` before calling it."""
        return None

    def gather(self, shared: Shared) -> None:  # noqa: B027 - nothing to gather by default
        """Another UAV's share of the current tick."""

    def neighbourhood_total(self, own_connected: int) -> int:
        """C_o: connected users of this UAV and its neighbours."""
        return own_connected + self.neighbours.total_connected()

    @abstractmethod
    def act(self, obs: LocalObs) -> np.ndarray | None:
        """Store the last transition and return the move (dx, dy) for this tick."""

    def learn(self) -> float | None:
        """At most one training update; the loss, or None if none was made."""
        return None

    def end_episode(self) -> dict[str, float]:
        """Per-episode statistics (epsilon, mean loss...) for the run's records."""
        return {}

    def get_state(self) -> dict[str, Any]:
        """Everything needed to continue exactly from here (checkpoints); an agent that
        keeps nothing across ticks has nothing to save."""
        return {}

    def set_state(self, state: dict[str, Any]) -> None:  # noqa: B027 - stateless default
        """Continue from a `get_state` result."""


class AgentTick:
    """One agent's tick, in the order above, for every runner: made with the tick's
    observation, it holds what the agent tells others (`beacon`, `share`: steps 1);
    `act` takes what reached it from the others, by UAV id, hears and gathers it in
    that order (step 2) and returns the move (step 3). `zuav sim` makes one per agent
    and passes each the others' beacons and shares; an agent process sends its own over
    the mesh and passes what it waited for."""

    __slots__ = ("agent", "beacon", "obs", "share")

    def __init__(self, agent: Agent, obs: LocalObs) -> None:
        self.agent, self.obs = agent, obs
        self.beacon = agent.beacon(obs)
        self.share = agent.share(obs)

    def act(self, heard: Mapping[int, Beacon], gathered: Mapping[int, Shared]
            ) -> np.ndarray | None:
        self.take(heard, gathered)
        return self.agent.act(self.obs)

    def take(self, heard: Mapping[int, Beacon], gathered: Mapping[int, Shared]) -> None:
        """Hear and gather what reached the agent, by UAV id (step 2). `act` does it; a
        caller that chooses the moves (PettingZoo) then asks the agent's `observe`."""
        for k in sorted(heard):
            self.agent.hear(heard[k])
        for k in sorted(gathered):
            self.agent.gather(gathered[k])


def lockstep_tick(agents: list[Agent], tick: Tick, last: bool,
                  drop: tuple[int, float] = (0, 0.0)) -> list[np.ndarray | None]:
    """One tick of every agent: beacons and shares out, beacons and shares in, act.
    Returns the moves.

    `drop` is (seed, share) of beacons the links lose (`link_drops`); shares, which go
    to the whole fleet, are not dropped.
    """
    return [t.act(heard, gathered) for t, heard, gathered in lockstep(agents, tick, last, drop)]


def lockstep(agents: list[Agent], tick: Tick, last: bool, drop: tuple[int, float] = (0, 0.0)
             ) -> list[tuple[AgentTick, dict[int, Any], dict[int, Any]]]:
    """Every agent's `AgentTick` of this tick (its beacon and share made) with the
    beacons and shares that reach it: what `lockstep_tick` acts on, and PettingZoo
    observes."""
    ticks = [AgentTick(a, o) for a, o in zip(agents, LocalObs.of_tick(tick, last), strict=True)]
    seed, lost = drop
    out = []
    for j, (a, t) in enumerate(zip(agents, ticks, strict=True)):
        heard = {k: u.beacon for k, u in enumerate(ticks) if a.communicates and k != j
                 and u.beacon is not None and not link_drops(seed, j, k, tick.episode,
                                                             tick.tick, lost)}
        gathered = {k: u.share for k, u in enumerate(ticks) if a.shares and k != j
                    and u.share is not None}
        out.append((t, heard, gathered))
    return out
