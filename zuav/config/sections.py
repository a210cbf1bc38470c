"""The sections of the settings, one dataclass each: every field with its default, its
help text and its own rule (`_f`)."""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

from zuav import registry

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
    checkpoint_every: int = _f(1, "every agent's state is stored (by zuav up's supervisor, or "
                               "by zuav sim) every this many "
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
    drop_stats: float = _f(0.0, "share of the agents' per-episode statistics lost on the "
                           "way to the supervisor, drawn per (UAV, episode); zuav up only "
                           "(the supervisor asks for them again)", ge=0, le=1)
    seed: int = _f(0, "seed of every chaos draw")
