"""Every setting of a zuav run in one object, with the paper's defaults.

`Settings` is a tree of dataclasses, one section per concern. Each field carries its
help text in ``metadata["help"]`` and its own rule beside it (``ge``, ``gt``, ``le``,
``choices``: `_f`), which `Settings.validate` checks for every field in one pass before
the rules across fields; `zuav config` prints the whole tree as TOML with the help
text as comments, and a TOML file with the same sections overrides any of it. Loading
is strict: an unknown section or key, or a value of the wrong type, is a `ConfigError`
naming the key, so a typo never silently falls back to a default.

The resolved settings (every default filled in, UAV take-off positions included) are
written into every run directory as ``config.toml``; loading that file reruns the run.

Length: over 400 lines because every setting of every section, with its help text and
its check, lives here, so that `zuav config` and validation have one source.
"""

from __future__ import annotations

import copy
import dataclasses
import math
import tomllib
import types
import typing
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from zuav import registry
from zuav.errors import ConfigError, read_user_text


def __getattr__(name: str) -> tuple[str, ...]:
    """APPROACHES, SCENARIOS (what --scenario offers; "file" and "sumo" come with a
    file option) and STATIC_SCENARIOS, read from `zuav.registry` when asked for, so
    that they include the plugins' entries."""
    if name == "APPROACHES":
        return registry.approach_names()
    if name == "SCENARIOS":
        return registry.scenario_names(option=True)
    if name == "STATIC_SCENARIOS":
        return registry.scenario_names(option=True, static=True)
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


PRESETS = ("paper", "authors")
"""What --preset offers: TOML files shipped in zuav/presets/ (`zuav.presets`)."""

TAKEOFF_LAYOUTS = ("spread", "centre", "authors")
"""The named take-off layouts (`world.takeoff_layout`)."""
AUTHORS_TAKEOFF = ((436, 251), (398, 562), (407, 333), (332, 787), (252, 709), (614, 361),
                   (686, 345), (541, 402), (658, 705), (724, 758))
"""The ten take-off positions of the authors' runs, metres in their 1 km area, the same
every episode (AUTHORS-CODE.md)."""
AUTHORS_AREA = 1000.0


def _f(default: Any, help: str, **kw: Any) -> Any:
    """A dataclass field with its help text (shown by `zuav config`) and its own rule,
    checked by `Settings.validate` for every field alike (`_check_field`): ``ge``, ``gt``,
    ``le`` (a range), ``choices`` (a tuple of values), ``note`` (said with a breach)."""
    if isinstance(default, list):
        return field(default_factory=lambda: list(default), metadata={"help": help, **kw})
    return field(default=default, metadata={"help": help, **kw})


@dataclass
class RunSettings:
    """What to run: approach, length, seed."""

    approach: str = _f("dacemad", "learning approach: " + ", ".join(registry.approach_names())
                       + ", or one a plugin registers")
    episodes: int = _f(250, "training episodes", ge=1)
    steps: int = _f(1500, "steps (ticks of dt) per episode", ge=1)
    seed: int = _f(0, "seed of every random choice of the run (users, agents, exploration)", ge=0)
    learn: bool = _f(True, "train the agents; false runs the policies greedily (no learning)")
    plugins: list = _f([], "modules every process of the run imports when it checks the "
                       "settings, e.g. [\"mypkg.zuav_plugin\"]: they may register "
                       "approaches, scenarios and message kinds (zuav.registry); pick a "
                       "plugin's approach with --set run.approach=NAME")
    preset: str = _f("paper", "the preset the settings started from (--preset): "
                     + ", ".join(PRESETS) + "; a record only, setting it here changes nothing",
                     choices=PRESETS)
    threads: int = _f(1, "torch threads per process (zuav sim, and each agent of zuav up); "
                      "1 keeps a run's numbers the same in both runners", ge=1)
    tensorboard: str = _f("", "directory for TensorBoard scalars of every episode's figures "
                          "(needs the tensorboard extra); empty = none")


@dataclass
class WorldSettings:
    """The area and the fleet."""

    width: float = _f(3000.0, "area width in metres (x in [0, width])", gt=0)
    height: float = _f(3000.0, "area height in metres (y in [0, height])", gt=0)
    altitude: float = _f(120.0, "fixed flight altitude h of every UAV, metres", gt=0)
    dt: float = _f(1.0, "length of one step, seconds (one SUMO step)", gt=0)
    step_size: float = _f(20.0, "distance s of one move action, metres (0-20 m in the paper)", ge=0)
    uavs: int = _f(10, "number of UAVs (at most 32767: the world state names a user's UAV "
                   "in 16 bits)", ge=1, le=32767)
    takeoff: list = _f(
        [],
        "take-off positions [[x, y], ...], one per UAV, the same at every episode start; "
        "empty means a seeded layout drawn from takeoff_seed",
    )
    takeoff_seed: int = _f(7, "seed of the take-off layout when takeoff is empty")
    takeoff_layout: str = _f("spread", "take-off layout when takeoff is empty: spread "
                             "(seeded, uniform over the inner 80 % of the area), centre "
                             "(seeded, uniform over the central 20 % x 20 %) or authors (the "
                             "ten fixed positions of the authors' runs, scaled from their "
                             "1 km area to this one; UAVs past the tenth drawn within their "
                             "bounding box)", choices=TAKEOFF_LAYOUTS)
    box: list = _f([], "[x0, y0, x1, y1]: the box the UAVs are kept within, as shares of "
                   "width and height (the authors': [0.1, 0.1, 0.99, 0.9], i.e. [100, 990] "
                   "x [100, 900] m of their 1 km area); empty = the whole area")
    border: str = _f("clip", "a move that would leave the box: clip (it ends on the border) "
                     "or reflect (it bounces back off the border by the overshoot, the "
                     "authors')", choices=("clip", "reflect"))
    pre_move: bool = _f(False, "each episode starts with one random move of every UAV that "
                        "no agent chooses or stores (seeded by run.seed and the episode; "
                        "it counts as the episode's first step), as the authors' code does")


@dataclass
class RadioSettings:
    """The interference-limited air-to-ground channel (paper eq. 1-3)."""

    tx_power_dbm: float = _f(20.0, "transmit power P of every UAV, dBm")
    beta: float = _f(1.4248e-4, "channel gain at 1 m (free space, 2 GHz): (c / (4 pi f))^2")
    alpha: float = _f(2.0, "path-loss exponent")
    noise_dbm: float = _f(-130.0, "noise power sigma^2, dBm")
    sinr_threshold_db: float = _f(5.0, "a user is connected when its best SINR exceeds this, dB")
    bandwidth_hz: float = _f(1e6, "bandwidth Bw of a user's link, Hz")
    coverage_radius: float = _f(0.0, "distance-only coverage (MADDPG's reward, Liu et al.): a "
                                "user this close to a UAV, horizontally, counts as covered; "
                                "0 = sqrt(width x height / (pi x uavs)), a fair share of the "
                                "area per UAV. Never used by the SINR metrics",
                                ge=0, note="0: a fair share of the area per UAV")
    coverage: str = _f("sinr", "who is connected: sinr (the best SINR exceeds "
                       "sinr_threshold_db; paper eq. 1-3) or disc (horizontal distance to "
                       "the nearest UAV within disc_radius, served by it; the authors' "
                       "rule). Rates are Bw log2(1 + SINR) in both", choices=("sinr", "disc"))
    disc_radius: float = _f(0.0, "radius of the disc rule, metres; 0 = sqrt((1.8 h)^2 - h^2), "
                            "180 m at h = 120 m", ge=0, note="0: sqrt((1.8 h)^2 - h^2)")


@dataclass
class EnergySettings:
    """The rotary-wing propulsion power model (Zeng, Xu, Zhang 2019; paper eq. 4-6)."""

    k0: float = _f(79.85, "blade profile power in hover, W")
    k1: float = _f(88.63, "induced power in hover, W")
    k2: float = _f(0.018, "parasite term 0.5 d0 rho s A, kg/m")
    u_tip: float = _f(120.0, "rotor blade tip speed, m/s")
    v0: float = _f(4.03, "mean rotor induced velocity in hover, m/s")
    battery_mah: float = _f(16000.0, "battery capacity, mAh")
    battery_volts: float = _f(22.2, "battery voltage (6S pack), V")
    induced_sign: str = _f("minus", "sign before V^2 / (2 v0^2) in the induced-power term: "
                           "minus (Zeng et al., the physical model) or plus (as the paper "
                           "prints eq. 5)", choices=("minus", "plus"))
    move_j: float = _f(0.0, "fixed energy of a step with a move, J, instead of the power "
                       "model (the authors' runs: 2603.948); 0 = the power model. Set with "
                       "hover_j", ge=0)
    hover_j: float = _f(0.0, "fixed energy of a step of hovering, J (the authors' runs: "
                        "1.75); 0 = the power model. Set with move_j", ge=0)


@dataclass
class ScenarioSettings:
    """Where the users come from."""

    name: str = _f("city", "user scenario: "
                   + ", ".join(registry.scenario_names(option=True, static=True))
                   + ", file (a CSV), city (SUMO vehicles in the embedded 3 km city), "
                   "sumo (SUMO vehicles on sumo_net, or of sumo_cfg)")
    users: int = _f(1000, "number of static users in a generated layout", ge=1)
    users_file: str = _f("", "CSV of static users (x,y per line); used when name = 'file'")
    sumo_net: str = _f("", "SUMO network (.net.xml or .net.xml.gz) of scenario 'sumo'; its "
                       "bounding box becomes the area (world.width, world.height)")
    sumo_routes: str = _f("", "SUMO routes / trips / flows for sumo_net; empty, or a file "
                          "with no vehicles, means seeded traffic drawn like the city's")
    sumo_warmup: float = _f(600.0, "seconds of traffic simulated before each episode's "
                            "tick 0, so that the roads are full")
    sumo_demand: float = _f(10000.0, "generated traffic (city, or sumo without routes): "
                            "trips started per hour (10000 keeps about 900 cars in the city)")
    sumo_border_share: float = _f(0.3, "generated traffic: share of trip ends on roads at "
                                  "the area's border (traffic entering or leaving)")
    sumo_centre_weight: float = _f(4.0, "generated traffic: extra weight of trip ends near "
                                   "the area's centre (0 spreads them by lane length)")
    sumo_max_speed: float = _f(13.89, "top speed of every SUMO vehicle, m/s (50 km/h); "
                               "a sumo_cfg scenario's own vehicles keep their types' speeds")
    sumo_cfg: str = _f("", "SUMO configuration (.sumocfg) of scenario 'sumo', instead of "
                       "sumo_net and sumo_routes: its net, route and additional files, "
                       "begin, end and step length (an absolute path; docs/sumo.md)")
    sumo_vclasses: list = _f([], "SUMO vehicle classes that are users, e.g. "
                             "[\"passenger\", \"bus\"]; empty = every vehicle (persons "
                             "and containers are never users)")
    sumo_route_rate: float = _f(1800.0, "a routes file with named routes and no vehicles: "
                                "seeded vehicles per hour, spread evenly over its routes", gt=0)
    traffic: str = _f("fresh", "SUMO traffic per episode: fresh (new seeded traffic, or the "
                      "next window of a scenario's timeline) or replay (episode 0's trace "
                      "from the same start every episode, the authors' way)",
                      choices=("fresh", "replay"))
    fit: str = _f("bbox", "SUMO area: bbox (the network's bounding box or window, in metres, "
                  "becomes world.width x world.height) or scale (it is scaled into "
                  "world.width x world.height)", choices=("bbox", "scale"))
    window: list = _f([], "SUMO area: [x0, y0, x1, y1] in network coordinates, a part of a "
                      "large network; empty = the whole bounding box")
    trace: str = _f("", "a recorded trace of this scenario (a directory `zuav trace record` "
                    "wrote) to replay instead of running it: the same users at every tick, "
                    "bit for bit, without SUMO; it must have been recorded with the same "
                    "scenario settings, seed, steps, dt and area. Empty = run the scenario")


@dataclass
class NeighbourSettings:
    """The ANR-like neighbour table each agent keeps from beacons."""

    comm_range: float = _f(1000.0, "UAV-to-UAV communication range, metres", gt=0)
    k: int = _f(6, "number K of nearest neighbours in the state", ge=0)
    timeout_ticks: int = _f(3, "a neighbour not heard for this many ticks is dropped", ge=1)


@dataclass
class AgentSettings:
    """The Double-DQN learner of every UAV (paper section III, Algorithm 1)."""

    hidden: list = _f([128, 64], "hidden layer widths of the Q-network (ReLU)")
    lr: float = _f(1e-4, "RMSprop learning rate", gt=0)
    gamma: float = _f(0.95, "discount factor", ge=0, le=1)
    buffer_size: int = _f(10000, "replay buffer capacity, transitions")
    batch_size: int = _f(1024, "minibatch size; learning starts once the buffer holds a batch",
                         ge=1)
    target_update: int = _f(1000, "replace the target network every this many updates", ge=1)
    eps_start: float = _f(1.0, "epsilon at the first episode")
    eps_end: float = _f(0.01, "epsilon at the last training episode")
    eps_episodes: int = _f(0, "episodes over which epsilon decays linearly; 0 = run.episodes", ge=0)
    train_every: int = _f(1, "one update every this many steps", ge=1)
    rmsprop_eps: float = _f(1e-8, "RMSprop's eps (torch's default 1e-8; the authors' 0.01)", gt=0)
    greedy_net: str = _f("online", "network the greedy action comes from: online (Double "
                         "DQN) or target (the authors' code)", choices=("online", "target"))


@dataclass
class RewardSettings:
    """The readings of DACEMAD-DDQN's reward (paper eq. 8-9) and of its bests (docs/model.md)."""

    coop_unchanged: str = _f("negative", "cooperative factor when the neighbourhood total C_o is "
                             "unchanged: negative (-C_o/C_o*, the paper's literal 'otherwise') "
                             "or zero (the authors'); CMAD-DDQN's neighbour factor alike",
                             choices=("negative", "zero"))
    own_term: str = _f("ratio", "DACEMAD-DDQN's own term: ratio (+-C_j/C_j* by the sign of "
                       "the change, eq. 8) or sign (+1 / 0 / -1, the authors')",
                       choices=("ratio", "sign"))
    bests: str = _f("after", "when C_j*, x*, y*, C_o* are updated: after (the reward and "
                    "state of tick t use the bests before tick t; ratios C/C* may exceed 1) "
                    "or before (updated first, ties move x*, y*, ratios (C+1)/(C*+1) <= 1)",
                    choices=("after", "before"))
    neighbourhood: str = _f("range", "C_o: range (own C_j plus every neighbour heard within "
                            "comm_range; C_o* its best) or nearest (the summed C_z of the K "
                            "nearest others, no C_o*: the cooperative factor is +-the own "
                            "ratio; needs comm_range covering the whole area)",
                            choices=("range", "nearest"))
    energy_term: str = _f("step", "omega's energies (the DQN approaches): step (the last "
                          "step's e^{t-1} against this step's e^t, eq. 8) or running (the "
                          "authors': the episode's first step's energy / (t - 1) against "
                          "the mean energy of its t steps so far)", choices=("step", "running"))
    start_c: int = _f(-1, "C_j^{t-1} of an episode's first reward (the DQN approaches): -1 = "
                      "the measured one; the authors' code starts from 50",
                      ge=-1, note="-1: measured")


@dataclass
class GoalSettings:
    """DACEMAD-DDQN's dense goal (Algorithm 1's 'goal', defined only by the authors' code)."""

    enabled: bool = _f(False, "a DACEMAD-DDQN UAV reaches its goal when it is within radius "
                       "of (x*, y*) on each axis, with energy left, after a step")
    radius: float = _f(40.0, "half side of the goal square around (x*, y*), metres", gt=0)
    strict: bool = _f(False, "the square is open: |x - x*| < radius (the authors': 3 x 3 "
                      "cells of the 20 m lattice at 40 m); false: <= radius (5 x 5)")
    reward: float = _f(150.0, "the reward of a step that reaches the goal")
    terminal: bool = _f(True, "store a goal step as a terminal transition")
    hover_after: int = _f(7, "after this many goal hits in an episode the UAV hovers for the "
                          "rest of it; 0 = never", ge=0, note="0: never")
    end_episode: bool = _f(True, "end the episode once every UAV has reached its goal (in "
                           "zuav sim and zuav up alike)")
    end_at: str = _f("next", "where that end falls: hit (the tick at which the last UAV "
                     "first reaches its goal is the episode's last, its moves are not "
                     "made: the authors') or next (the world makes one more step with that "
                     "tick's moves, and the tick after it is the last)", choices=("hit", "next"))


@dataclass
class MaddpgSettings:
    """The MADDPG baseline (Lowe et al. 2017, as Liu et al. 2020 fly it); replay size,
    batch, gamma, train_every and the decay span are the agent section's."""

    actor_hidden: list = _f([64, 64], "hidden layer widths of each actor (ReLU; tanh out)")
    critic_hidden: list = _f([128, 64], "hidden layer widths of each centralised critic")
    actor_lr: float = _f(1e-4, "Adam learning rate of the actor", gt=0)
    critic_lr: float = _f(1e-3, "Adam learning rate of the critic", gt=0)
    tau: float = _f(0.01, "soft update of the target networks after every update", gt=0, le=1)
    noise_start: float = _f(0.5, "std of the Gaussian exploration noise at the first episode "
                            "(actions live in [-1, 1]^2)")
    noise_end: float = _f(0.05, "noise std at the last decay episode")
    border_penalty: float = _f(10.0, "reward lost for a move that would leave the area", ge=0)


@dataclass
class MeshSettings:
    """The distributed runtime (`zuav up`): lockstep deadlines and failure detection."""

    deadline_ms: float = _f(2000.0, "the env waits this long for a tick's actions; a late or "
                            "missing action hovers and is counted", gt=0)
    beacon_wait_ms: float = _f(1500.0, "an agent waits this long for its neighbours' beacons "
                               "(while its env is reachable: longer than the lease, so "
                               "that a frozen env is noticed first)", gt=0)
    start_timeout_s: float = _f(120.0, "the env waits this long for every agent to join; "
                                "one still starting (its process uses CPU) is waited for "
                                "as long as it does, one stopped or idle this long fails "
                                "the run", gt=0)
    lease_ms: int = _f(1000, "Zenoh lease: a frozen process is declared dead after about this",
                       ge=100, le=60000)
    hub: bool = _f(True, "zuav up's env is a Zenoh router and its agents its clients, one "
                   "link each (docs/architecture.md, \"Topology\"); false: every agent a "
                   "peer of every process, a link to each (103 at 100 UAVs)")
    fork_agents: bool = _f(True, "the supervisor forks its agents from one process that has "
                           "imported torch (zuav.nodes.zygote): a start costs a fork, not "
                           "2 s of CPU; false: a new interpreter per agent")
    checkpoint_every: int = _f(1, "the supervisor collects every agent's state every this many "
                               "episodes, and after the first and the last (1: after every "
                               "episode, so --resume reruns no finished episode; N > 1: "
                               "--resume reruns the episodes since the last one)", ge=1)
    keep_checkpoints: int = _f(2, "checkpoints kept per UAV (the newest), plus the newest "
                               "episode every UAV has one of (where --resume continues); "
                               "older ones are deleted", ge=1)
    max_restarts: int = _f(3, "the supervisor restarts an agent it started at most this many "
                           "times; after that its UAV hovers for the rest of the run", ge=0)
    record_every: int = _f(1, "zuav up's supervisor records the world state and the actions "
                           "of every this many ticks in recording.mcap (1: every tick; 0: "
                           "none, only episode lines, statistics, faults); the CSV files "
                           "keep every tick", ge=0)
    scene_every: int = _f(10, "zuav up's supervisor and zuav sim record the Foxglove 3-D "
                          "scene (scene.mcap, docs/foxglove.md) every this many ticks; 0: no "
                          "scene.mcap", ge=0)


@dataclass
class ChaosSettings:
    """Fault injection for experiments (`zuav up --chaos`); all off by default."""

    kill_agent: float = _f(0.0, "probability per agent per tick that the supervisor SIGKILLs "
                           "it (it is then restarted from its checkpoint)", ge=0, le=1)
    stop_agent: float = _f(0.0, "probability per agent per tick that the supervisor freezes "
                           "it (SIGSTOP) for stop_seconds, then lets it go on (SIGCONT)",
                           ge=0, le=1)
    stop_seconds: float = _f(0.5, "how long a frozen agent stays frozen, seconds", gt=0)
    drop_beacon: float = _f(0.0, "share of beacons lost on the link, drawn per (receiver, "
                            "sender, tick); applied alike by zuav sim and zuav up", ge=0, le=1)
    seed: int = _f(0, "seed of every chaos draw")


@dataclass
class Settings:
    """All settings of a run. Sections map one to one onto TOML tables."""

    run: RunSettings = field(default_factory=RunSettings)
    world: WorldSettings = field(default_factory=WorldSettings)
    radio: RadioSettings = field(default_factory=RadioSettings)
    energy: EnergySettings = field(default_factory=EnergySettings)
    scenario: ScenarioSettings = field(default_factory=ScenarioSettings)
    neighbours: NeighbourSettings = field(default_factory=NeighbourSettings)
    agent: AgentSettings = field(default_factory=AgentSettings)
    reward: RewardSettings = field(default_factory=RewardSettings)
    goal: GoalSettings = field(default_factory=GoalSettings)
    maddpg: MaddpgSettings = field(default_factory=MaddpgSettings)
    mesh: MeshSettings = field(default_factory=MeshSettings)
    chaos: ChaosSettings = field(default_factory=ChaosSettings)

    # -- derived -------------------------------------------------------------------
    def takeoff_positions(self) -> np.ndarray:
        """The (uavs, 2) take-off layout: the configured one, or a seeded draw."""
        w = self.world
        if w.takeoff:
            return np.asarray(w.takeoff, dtype=np.float64).reshape(-1, 2)
        rng = np.random.default_rng(w.takeoff_seed)
        if w.takeoff_layout == "authors":
            scale = np.array([w.width, w.height]) / AUTHORS_AREA
            fixed = np.asarray(AUTHORS_TAKEOFF, dtype=np.float64) * scale
            extra = rng.uniform(fixed.min(axis=0), fixed.max(axis=0),
                                size=(max(w.uavs - len(fixed), 0), 2))
            return np.round(np.concatenate([fixed, extra])[:w.uavs], 1)
        # Spread: uniform over the inner 80 % of the area so no UAV starts on the border;
        # centre: uniform over the central 20 % x 20 %.
        margin = 0.4 if w.takeoff_layout == "centre" else 0.1
        lo = np.array([margin * w.width, margin * w.height])
        hi = np.array([(1 - margin) * w.width, (1 - margin) * w.height])
        return np.round(rng.uniform(lo, hi, size=(w.uavs, 2)), 1)

    def uav_box(self) -> tuple[float, float, float, float]:
        """(x0, y0, x1, y1): where the UAVs are kept (`world.box`, or the area)."""
        w = self.world
        if w.box:
            x0, y0, x1, y1 = w.box
            return (x0 * w.width, y0 * w.height, x1 * w.width, y1 * w.height)
        return (0.0, 0.0, w.width, w.height)

    def is_checkpoint_episode(self, episode: int) -> bool:
        """Whether agents snapshot their state after `episode` (and the supervisor
        collects it): every mesh.checkpoint_every episodes, the first and the last one
        (so a run stopped after its first episode has a checkpoint to resume from)."""
        return ((episode + 1) % self.mesh.checkpoint_every == 0
                or episode in (0, self.run.episodes - 1))

    def resolved(self) -> Settings:
        """A copy with every derived value written out (take-off positions)."""
        out = dataclasses.replace(
            self, **{f.name: dataclasses.replace(getattr(self, f.name)) for f in _sections()}
        )
        out.world.takeoff = self.takeoff_positions().tolist()
        return out

    def validate(self) -> Settings:
        """Check every field's own rule (`_f`: its range or choices, finite floats), then
        the rules across fields and those of the registries; raise ConfigError naming
        the key."""
        r, w, a, n, s = self.run, self.world, self.agent, self.neighbours, self.scenario
        _check(all(isinstance(p, str) and p for p in r.plugins), "run.plugins",
               "must be a list of module names")
        registry.load_plugins(r.plugins)
        for sec in _sections():  # every field's own rule (`_f`); then those across fields
            for f in dataclasses.fields(getattr(self, sec.name)):
                _check_field(f"{sec.name}.{f.name}", getattr(getattr(self, sec.name), f.name),
                             f.metadata)
        approaches = registry.approach_names()
        _check(r.approach in approaches, "run.approach",
               f"unknown approach {r.approach!r} (choose from {', '.join(approaches)})")
        if w.takeoff:
            pos = _takeoff_array(w.takeoff)
            _check(len(pos) == w.uavs, "world.takeoff",
                   f"has {len(pos)} positions for {w.uavs} UAVs")
            for j, (x, y) in enumerate(pos):
                _check(0 <= x <= w.width and 0 <= y <= w.height, "world.takeoff",
                       f"UAV {j} at ({x:g}, {y:g}) is outside the "
                       f"{w.width:g} x {w.height:g} m area")
        scenarios = registry.scenario_names()
        _check(s.name in scenarios, "scenario.name",
               f"unknown scenario {s.name!r} (choose from {', '.join(scenarios)})")
        _check(not s.window or (len(s.window) == 4 and all(
            isinstance(v, int | float) and not isinstance(v, bool) for v in s.window)
            and s.window[0] < s.window[2] and s.window[1] < s.window[3]), "scenario.window",
            f"must be empty or [x0, y0, x1, y1] with x0 < x1 and y0 < y1, got {s.window}")
        _check(all(isinstance(v, str) for v in s.sumo_vclasses), "scenario.sumo_vclasses",
               "must be a list of SUMO vehicle class names")
        _check(not (s.sumo_cfg and (s.sumo_net or s.sumo_routes)), "scenario.sumo_cfg",
               "and scenario.sumo_net / sumo_routes exclude each other (the config names "
               "its own network and routes)")
        _check(s.name != "file" or bool(s.users_file), "scenario.users_file",
               "is required when scenario.name = 'file'")
        _check(bool(a.hidden) and all(isinstance(h, int) and h > 0 for h in a.hidden),
               "agent.hidden", "must be a non-empty list of positive integers")
        _check(a.buffer_size >= a.batch_size, "agent.buffer_size",
               f"must hold at least one batch ({a.batch_size})")
        _check(0 <= a.eps_end <= a.eps_start <= 1, "agent.eps_start",
               "need 0 <= eps_end <= eps_start <= 1")
        dd = self.maddpg
        for key in ("actor_hidden", "critic_hidden"):
            v = getattr(dd, key)
            _check(bool(v) and all(isinstance(h, int) and h > 0 for h in v), f"maddpg.{key}",
                   "must be a non-empty list of positive integers")
        _check(0 <= dd.noise_end <= dd.noise_start, "maddpg.noise_start",
               "need 0 <= noise_end <= noise_start")
        if w.box:
            b = w.box
            _check(len(b) == 4 and all(isinstance(v, int | float) and not isinstance(v, bool)
                                       for v in b) and b[0] < b[2] and b[1] < b[3],
                   "world.box", f"must be empty or [x0, y0, x1, y1] with x0 < x1 and y0 < y1, "
                   f"got {b}")
            _check(all(0 <= v <= 1 for v in b), "world.box",
                   f"{b} is not within the area: its bounds are shares of width and height, "
                   "in [0, 1]")
            x0, y0, x1, y1 = self.uav_box()
            key = "world.takeoff" if w.takeoff else "world.takeoff_layout"
            for j, (x, y) in enumerate(self.takeoff_positions()):
                _check(x0 <= x <= x1 and y0 <= y <= y1, key,
                       f"puts UAV {j} at ({x:g}, {y:g}), outside world.box ([{x0:g}, "
                       f"{x1:g}] x [{y0:g}, {y1:g}] m)")
        en = self.energy
        _check((en.move_j > 0) == (en.hover_j > 0), "energy.move_j",
               "and energy.hover_j are set together (both > 0) or not at all (both 0)")
        rw = self.reward
        diagonal = math.hypot(w.width, w.height)
        _check(rw.neighbourhood != "nearest" or n.comm_range >= diagonal,
               "reward.neighbourhood", f"= 'nearest' needs neighbours.comm_range >= the "
               f"area's diagonal ({diagonal:.0f} m), got {n.comm_range:g}")
        m = self.mesh
        c = self.chaos
        _check(c.kill_agent + c.stop_agent <= 1.0, "chaos.kill_agent",
               "plus chaos.stop_agent must be at most 1")
        _check(m.beacon_wait_ms < m.deadline_ms, "mesh.beacon_wait_ms",
               f"must be shorter than mesh.deadline_ms ({m.deadline_ms:g}): an agent "
               "still waiting for beacons would miss the tick")
        return self

    # -- TOML ----------------------------------------------------------------------
    def to_dict(self) -> dict[str, dict[str, Any]]:
        return dataclasses.asdict(self)

    def to_toml(self, comments: bool = True) -> str:
        """The settings as TOML; with comments, each key is preceded by its help text."""
        import tomlkit

        doc = tomlkit.document()
        if comments:
            doc.add(tomlkit.comment("zuav settings. Every key is optional in a --config file."))
        for sec in _sections():
            obj = getattr(self, sec.name)
            table = tomlkit.table()
            if comments:
                table.add(tomlkit.comment(_first_line(type(obj).__doc__)))
            for f in dataclasses.fields(obj):
                if comments:
                    table.add(tomlkit.comment(f.metadata["help"]))
                table.add(f.name, getattr(obj, f.name))
            doc.add(sec.name, table)
        return tomlkit.dumps(doc)

    @classmethod
    def from_dict(cls, data: dict[str, Any], base: Settings | None = None,
                  source: str = "settings") -> Settings:
        """Overlay a nested dict (as read from TOML) on `base` (defaults if None)."""
        out = copy.deepcopy(base) if base is not None else cls()
        known = {f.name: f for f in _sections()}
        if not isinstance(data, dict):
            raise ConfigError(f"{source}: expected tables of settings")
        for sec_name, values in data.items():
            if sec_name not in known:
                raise ConfigError(
                    f"{source}: unknown section [{sec_name}] "
                    f"(sections: {', '.join(known)})")
            if not isinstance(values, dict):
                raise ConfigError(f"{source}: [{sec_name}] must be a table")
            sec = dataclasses.replace(getattr(out, sec_name))
            fields = {f.name: f for f in dataclasses.fields(sec)}
            hints = typing.get_type_hints(type(sec))
            for key, value in values.items():
                if key not in fields:
                    raise ConfigError(
                        f"{source}: unknown key {sec_name}.{key} "
                        f"(keys of [{sec_name}]: {', '.join(fields)})")
                setattr(sec, key, _coerce(value, hints[key], f"{sec_name}.{key}", source))
            setattr(out, sec_name, sec)
        return out

    @classmethod
    def load(cls, path: str | Path, base: Settings | None = None) -> Settings:
        """Read a TOML file over `base`; ConfigError on a missing or malformed file."""
        p = Path(path)
        text = read_user_text(p, "config file", ConfigError)
        try:
            data = tomllib.loads(text)
        except tomllib.TOMLDecodeError as e:
            raise ConfigError(f"config file {p} is not valid TOML: {e}") from None
        return cls.from_dict(data, base=base, source=str(p))

    def with_chaos(self, spec: str) -> Settings:
        """Apply a --chaos spec: comma-separated kill:agent:P, stop:agent:P[:SECONDS],
        drop:beacon:P, seed:N."""
        out = copy.deepcopy(self)
        for part in filter(None, (p.strip() for p in spec.split(","))):
            bits = part.split(":")
            try:
                if bits[:2] == ["kill", "agent"] and len(bits) == 3:
                    out.chaos.kill_agent = float(bits[2])
                elif bits[:2] == ["stop", "agent"] and len(bits) in (3, 4):
                    out.chaos.stop_agent = float(bits[2])
                    if len(bits) == 4:
                        out.chaos.stop_seconds = float(bits[3])
                elif bits[:2] == ["drop", "beacon"] and len(bits) == 3:
                    out.chaos.drop_beacon = float(bits[2])
                elif bits[0] == "seed" and len(bits) == 2:
                    out.chaos.seed = int(bits[1])
                else:
                    raise ValueError
            except ValueError:
                raise ConfigError(
                    f"--chaos {part!r}: expected kill:agent:P, stop:agent:P[:SECONDS], "
                    "drop:beacon:P or seed:N") from None
        return out

    def with_override(self, assignment: str) -> Settings:
        """Apply one ``section.key=value`` (value in TOML syntax, bare strings allowed)."""
        if "=" not in assignment or "." not in assignment.split("=", 1)[0]:
            raise ConfigError(f"--set {assignment!r}: expected section.key=value")
        dotted, raw = assignment.split("=", 1)
        sec_name, key = dotted.strip().split(".", 1)
        try:
            value = tomllib.loads(f"v = {raw}")["v"]
        except tomllib.TOMLDecodeError:
            value = raw  # a bare string such as approach=hover
        return Settings.from_dict({sec_name: {key: value}}, base=self, source="--set")


def _sections() -> tuple[dataclasses.Field, ...]:
    return dataclasses.fields(Settings)


def _first_line(doc: str | None) -> str:
    return (doc or "").strip().splitlines()[0] if doc else ""


def _range_text(meta: Any) -> str:
    """What a field's range rule asks for, in words."""
    ge, gt, le = meta.get("ge"), meta.get("gt"), meta.get("le")
    if le is not None:
        return f"must be in [{ge:g}, {le:g}]" if gt is None else f"must be in ({gt:g}, {le:g}]"
    if gt is not None:
        return "must be positive" if gt == 0 else f"must be more than {gt:g}"
    return "must be >= 0" if ge == 0 else f"must be at least {ge:g}"


def _check_field(key: str, value: Any, meta: Any) -> None:
    """A field's own rule (`_f`): finite if a float, one of its choices, in its range."""
    if isinstance(value, float) and not math.isfinite(value):
        raise ConfigError(f"{key} must be finite, got {value}")
    choices = meta.get("choices")
    if choices is not None:
        _choice(value, key, tuple(choices))
    ge, gt, le = meta.get("ge"), meta.get("gt"), meta.get("le")
    if (ge is not None and value < ge) or (gt is not None and value <= gt) \
            or (le is not None and value > le):
        note = f" ({meta['note']})" if meta.get("note") else ""
        raise ConfigError(f"{key} {_range_text(meta)}{note}, got {value!r}")


def _check(ok: bool, key: str, message: str) -> None:
    if not ok:
        raise ConfigError(f"{key} {message}")


def _choice(value: str, key: str, choices: tuple[str, ...]) -> None:
    _check(value in choices, key, f"must be one of {', '.join(choices)}, got {value!r}")


def _takeoff_array(value: Any) -> list[tuple[float, float]]:
    out = []
    for j, p in enumerate(value):
        if not (isinstance(p, list | tuple) and len(p) == 2
                and all(isinstance(c, int | float) and not isinstance(c, bool) for c in p)):
            raise ConfigError(f"world.takeoff entry {j} must be [x, y], got {p!r}")
        out.append((float(p[0]), float(p[1])))
    return out


def _coerce(value: Any, hint: Any, key: str, source: str) -> Any:
    """Check a TOML value against a field's type; ints are accepted for floats."""
    if isinstance(hint, str):  # postponed annotations
        hint = eval(hint, {"list": list})  # noqa: S307 - our own annotations only
    origin = typing.get_origin(hint) or hint
    if origin is bool:
        ok = isinstance(value, bool)
    elif origin is int:
        ok = isinstance(value, int) and not isinstance(value, bool)
    elif origin is float:
        ok = isinstance(value, int | float) and not isinstance(value, bool)
        value = float(value) if ok else value
    elif origin is str:
        ok = isinstance(value, str)
    elif origin is list or isinstance(hint, types.GenericAlias):
        ok = isinstance(value, list)
    else:  # pragma: no cover - every field has one of the types above
        ok = True
    if not ok:
        name = getattr(origin, "__name__", str(origin))
        raise ConfigError(
            f"{source}: {key} must be {name}, got {type(value).__name__} {value!r}")
    return value
