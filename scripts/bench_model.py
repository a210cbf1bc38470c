"""Benchmark of zuav's model layer and learner (a measurement, not a test).

Run from the repository root, in the project's environment::

    python scripts/bench_model.py            # full run, 2-4 minutes on 2 cores
    python scripts/bench_model.py --quick    # every code path, small sizes, about 15 s
    python scripts/bench_model.py --json results.json

What it times, each with ``time.perf_counter`` and reported as median and p90:

(a) one ``World.step`` (move, energy, users, association) with static users of the
    ``clusters`` layout: 10 UAVs at 2,000 / 10,000 / 100,000 users, and 50 and 1,000 UAVs
    at 10,000 users; and ``Radio.associate`` alone at the same sizes. The per-pair column
    divides the median by users x UAVs: the association is one (users, UAVs) matrix.
(b) one ``DoubleDQN.update`` at the default batch of 1024 on the 27-128-64-5 network
    (``torch.set_num_threads(1)``, as ``zuav sim`` and every agent process run it; a
    2-thread row for comparison), and one greedy action (``DoubleDQN.greedy``).
(c) whole ``zuav.sim.run`` episodes of 1500 steps with 10 learning DACEMAD agents at
    the default settings (clusters, 1000 users). Learning starts only once an agent's
    own buffer holds a batch (1024 transitions, its step 1024 of episode 0), so each
    agent's buffer is **pre-filled with 1024 random transitions** before timing: every
    timed step then makes one update per agent, as every episode after the first does.
    Two episodes are timed on the same agents: the first of the 250-episode schedule
    (epsilon 1.0, random actions) and the last (epsilon 0.01, a forward pass per action).
    The time is split by wrapping methods of the live objects (``World.step``,
    ``Agent.beacon``, ``Agent.hear``, ``Agent.act`` and inside it the state, the policy
    and the replay store, ``Agent.learn``); ``zuav/sim.py`` itself is not changed.
    "runner" is the rest: building each tick's observations, the episode meter, the
    loop itself and the wrappers' own cost.

The environment (BLAS variables such as OPENBLAS_CORETYPE included) is left as it is
and recorded in the output, with the numpy and torch versions and ``nproc``.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import os
import platform
import statistics
import sys
import time
from collections import defaultdict
from collections.abc import Callable
from typing import Any

import numpy as np
import torch

from zuav import sim
from zuav.agents import make_agent
from zuav.agents.learner import DoubleDQN
from zuav.config import AgentSettings, Settings
from zuav.model.radio import Radio
from zuav.model.users import StaticUsers
from zuav.model.world import World
from zuav.scenarios import static

perf = time.perf_counter


# -- timing helpers ----------------------------------------------------------------------
def repeat(fn: Callable[[], Any], *, min_reps: int, min_time: float, max_reps: int,
           warmup: int = 3) -> tuple[list[float], list[float]]:
    """Wall and process-CPU seconds of each call of `fn`: at least min_reps calls and
    min_time seconds, at most max_reps calls, after `warmup` untimed calls."""
    for _ in range(warmup):
        fn()
    times: list[float] = []
    cpu: list[float] = []
    start = perf()
    while len(times) < max_reps and (len(times) < min_reps or perf() - start < min_time):
        c0 = time.process_time()
        t0 = perf()
        fn()
        times.append(perf() - t0)
        cpu.append(time.process_time() - c0)
    return times, cpu


def summary(measured: tuple[list[float], list[float]]) -> dict[str, float]:
    """Median and p90 of the wall times, and the median CPU time (the wall time less
    what the scheduler took away: on a busy machine the CPU median is the steadier)."""
    times, cpu = measured
    return {"n": len(times), "median_s": statistics.median(times),
            "p90_s": float(np.percentile(times, 90)), "mean_s": statistics.fmean(times),
            "cpu_median_s": statistics.median(cpu)}


def fmt_time(s: float) -> str:
    if s >= 1.0:
        return f"{s:.2f} s"
    if s >= 1e-3:
        return f"{s * 1e3:.2f} ms"
    return f"{s * 1e6:.1f} µs"


def environment() -> dict[str, Any]:
    blas = {k: v for k, v in os.environ.items()
            if k.startswith(("OPENBLAS", "OMP_", "MKL_", "GOTO", "BLIS"))}
    cpu = "?"
    try:
        with open("/proc/cpuinfo", encoding="utf-8") as f:
            cpu = next((ln.split(":", 1)[1].strip() for ln in f if ln.startswith("model name")),
                       "?")
    except OSError:
        pass
    return {
        "python": platform.python_version(),
        "numpy": np.__version__,
        "torch": torch.__version__,
        "nproc": os.cpu_count(),
        "affinity": len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else None,
        "cpu": cpu,
        "blas_env": blas or "none set",
        "OPENBLAS_CORETYPE": os.environ.get("OPENBLAS_CORETYPE", "(unset)"),
        "torch_threads_default": torch.get_num_threads(),
        "loadavg_start": os.getloadavg(),
    }


# -- (a) the world ---------------------------------------------------------------------
def world_settings(n_uavs: int, n_users: int) -> Settings:
    s = Settings()
    s.world.uavs = n_uavs
    s.scenario.users = n_users
    return s.validate()


def bench_world(sizes: list[tuple[int, int]], min_time: float, max_reps: int) -> list[dict]:
    rows = []
    for n_uavs, n_users in sizes:
        rows += bench_world_size(n_uavs, n_users, min_time, max_reps)
    return rows


def bench_world_size(n_uavs: int, n_users: int, min_time: float, max_reps: int) -> list[dict]:
    s = world_settings(n_uavs, n_users)
    xy = static.layout("clusters", n_users, s.world.width, s.world.height, seed=0)
    world = World(s, StaticUsers(xy, s.world.width, s.world.height))
    world.reset(0)
    rng = np.random.default_rng(1)
    steps = [0]

    def step() -> None:
        # A random walk; reset long before any battery could empty (about 7,000 steps).
        if steps[0] >= 2000:
            world.reset(0)
            steps[0] = 0
        world.step(world.action_moves(rng.integers(0, 5, size=world.n)))
        steps[0] += 1

    t_step = repeat(step, min_reps=15, min_time=min_time, max_reps=max_reps)

    radio = Radio.from_settings(s.radio)
    xyz = np.column_stack((world.positions, np.full(world.n, s.world.altitude)))
    active = np.ones(world.n)
    users_xy = np.ascontiguousarray(xy)
    t_assoc = repeat(lambda: radio.associate(users_xy, xyz, active=active),
                     min_reps=15, min_time=min_time, max_reps=max_reps)
    rows = []
    for what, times in (("World.step", t_step), ("Radio.associate", t_assoc)):
        r = {"what": what, "uavs": n_uavs, "users": n_users, **summary(times)}
        r["ns_per_pair"] = r["median_s"] / (n_uavs * n_users) * 1e9
        rows.append(r)
    return rows


# -- (b) the learner -------------------------------------------------------------------
def filled_learner(seed: int = 0) -> DoubleDQN:
    learner = DoubleDQN(27, 5, AgentSettings(), seed=[seed, 0, 0xD0])
    fill_buffer(learner, learner.settings.buffer_size, np.random.default_rng(seed))
    return learner


def fill_buffer(learner: DoubleDQN, n: int, rng: np.random.Generator) -> None:
    """`n` random transitions (states in [0, 1), rewards ~ N(0, 1), never terminal)."""
    dim = learner.buffer.obs.shape[1]
    obs = rng.random((n + 1, dim), dtype=np.float32)
    actions = rng.integers(0, learner.n_actions, size=n)
    rewards = rng.normal(size=n)
    for i in range(n):
        learner.remember(obs[i], int(actions[i]), float(rewards[i]), obs[i + 1], False)


def bench_learner(min_time: float, max_reps: int) -> list[dict]:
    rows = []
    learner = filled_learner()
    for threads in (1, 2):
        torch.set_num_threads(threads)
        t = repeat(learner.update, min_reps=20, min_time=min_time, max_reps=max_reps, warmup=5)
        rows.append({"what": f"DoubleDQN.update (batch 1024, {threads} thread"
                             f"{'s' if threads > 1 else ''})", **summary(t)})
    torch.set_num_threads(1)
    obs = np.random.default_rng(2).random(27, dtype=np.float32)
    t = repeat(lambda: learner.greedy(obs), min_reps=200, min_time=min_time / 2,
               max_reps=20 * max_reps, warmup=20)
    rows.append({"what": "DoubleDQN.greedy (one action, 1 thread)", **summary(t)})
    return rows


# -- (c) a whole sim episode -----------------------------------------------------------
class Clock:
    """Accumulates wall and process-CPU time per label around wrapped callables."""

    def __init__(self) -> None:
        self.total: dict[str, float] = defaultdict(float)
        self.cpu: dict[str, float] = defaultdict(float)
        self.calls: dict[str, int] = defaultdict(int)

    def wrap(self, label: str, fn: Callable[..., Any]) -> Callable[..., Any]:
        total, cpu, calls = self.total, self.cpu, self.calls
        clock = time.process_time

        def timed(*args: Any, **kw: Any) -> Any:
            c0 = clock()
            t0 = perf()
            try:
                return fn(*args, **kw)
            finally:
                total[label] += perf() - t0
                cpu[label] += clock() - c0
                calls[label] += 1

        return timed

    def reset(self) -> None:
        self.total.clear()
        self.cpu.clear()
        self.calls.clear()


def instrument(agents: list, clock: Clock) -> None:
    for a in agents:
        a.beacon = clock.wrap("agent.beacon", a.beacon)
        a.hear = clock.wrap("agent.hear", a.hear)
        a.act = clock.wrap("agent.act", a.act)
        a.state = clock.wrap("agent.act: state", a.state)
        a.learner.act = clock.wrap("agent.act: policy", a.learner.act)
        a.learner.remember = clock.wrap("agent.act: store", a.learner.remember)
        a.learn = clock.wrap("agent.learn", a.learn)
        a.learner.update = clock.wrap("agent.learn: update", a.learner.update)


def bench_episodes(steps: int, late_episode: bool) -> list[dict]:
    base = Settings()
    # Static users, as the doc's section 1 says: the default scenario is the SUMO city,
    # whose step (about 9 ms) section 2 measures on its own (scripts/bench_sumo.py).
    base.scenario.name = "clusters"
    base.run.steps = steps
    base.agent.eps_episodes = base.run.episodes  # explicit: the default 250-episode schedule
    base.validate()
    agents = [make_agent(base, j) for j in range(base.world.uavs)]
    for a in agents:
        fill_buffer(a.learner, a.learner.settings.batch_size,
                    np.random.default_rng([7, a.uav]))
    clock = Clock()
    instrument(agents, clock)
    orig_step, orig_reset = World.step, World.reset
    World.step = clock.wrap("world.step", orig_step)
    World.reset = clock.wrap("world.reset", orig_reset)
    runs = [("first (eps 1.0)", 0)]
    if late_episode:
        runs.append((f"last (eps {base.agent.eps_end})", base.run.episodes - 1))
    out = []
    try:
        for label, episode in runs:
            s = dataclasses.replace(base, run=dataclasses.replace(base.run, episodes=episode + 1))
            clock.reset()
            updates0 = sum(a.learner.updates for a in agents)
            load = os.getloadavg()[0]
            t0, c0 = perf(), time.process_time()
            lines = sim.run(s, agents=agents, first_episode=episode)
            wall, cpu = perf() - t0, time.process_time() - c0
            updates = sum(a.learner.updates for a in agents) - updates0
            out.append({"episode": label, "steps": steps, "uavs": len(agents), "wall_s": wall,
                        "cpu_s": cpu, "load_before": load, "updates": updates,
                        "eps": agents[0].eps, "cdr": lines[-1]["cdr"],
                        "parts_s": dict(clock.total), "parts_cpu_s": dict(clock.cpu),
                        "calls": dict(clock.calls)})
    finally:
        World.step, World.reset = orig_step, orig_reset
    return out


def episode_rows(ep: dict) -> list[tuple[str, float, float, int]]:
    """(part, wall s, CPU s, calls) rows; the top-level parts and "runner" sum to the
    episode's wall (and CPU) time."""
    p, q, c = ep["parts_s"], ep["parts_cpu_s"], ep["calls"]
    top = ["world.step", "world.reset", "agent.beacon", "agent.hear", "agent.act",
           "agent.learn"]
    subs = {"agent.act": ["agent.act: state", "agent.act: policy", "agent.act: store"],
            "agent.learn": ["agent.learn: update"]}
    rows = []
    for k in top:
        rows.append((k, p.get(k, 0.0), q.get(k, 0.0), c.get(k, 0)))
        for sub in subs.get(k, []):
            rows.append(("  " + sub.split(": ")[1], p.get(sub, 0.0), q.get(sub, 0.0),
                         c.get(sub, 0)))
        if k == "agent.act":
            rows.append(("  rest (reward, bests, expire)",
                         p.get(k, 0.0) - sum(p.get(s, 0.0) for s in subs[k]),
                         q.get(k, 0.0) - sum(q.get(s, 0.0) for s in subs[k]), c.get(k, 0)))
    rows.append(("runner (obs, meter, loop, timers)",
                 ep["wall_s"] - sum(p.get(k, 0.0) for k in top),
                 ep["cpu_s"] - sum(q.get(k, 0.0) for k in top), ep["steps"]))
    return rows


# -- output ----------------------------------------------------------------------------
def report(env: dict, world: list[dict], learner: list[dict], episodes: list[dict],
           quick: bool) -> str:
    L: list[str] = []
    L.append(f"## zuav model benchmark{' (--quick)' if quick else ''}\n")
    L.append(f"python {env['python']}, numpy {env['numpy']}, torch {env['torch']}, "
             f"nproc {env['nproc']} (affinity {env['affinity']}), CPU: {env['cpu']}; "
             f"OPENBLAS_CORETYPE {env['OPENBLAS_CORETYPE']}; BLAS/OpenMP env: "
             f"{env['blas_env']}; 1/5/15-min load at start "
             f"{'/'.join(f'{x:.2f}' for x in env['loadavg_start'])} (other work on the "
             f"machine inflates the numbers, the 2-thread row most)\n")
    L.append("### (a) one world step (static `clusters` users, random moves)\n")
    L.append("| call | UAVs | users | reps | median | p90 | CPU median | ns per user x UAV |")
    L.append("| --- | ---: | ---: | ---: | ---: | ---: | ---: | ---: |")
    for r in world:
        L.append(f"| `{r['what']}` | {r['uavs']:,} | {r['users']:,} | {r['n']} | "
                 f"{fmt_time(r['median_s'])} | {fmt_time(r['p90_s'])} | "
                 f"{fmt_time(r['cpu_median_s'])} | {r['ns_per_pair']:.1f} |")
    L.append("\n### (b) the Double-DQN learner (27-128-64-5)\n")
    L.append("| call | reps | median | p90 | CPU median |")
    L.append("| --- | ---: | ---: | ---: | ---: |")
    for r in learner:
        L.append(f"| `{r['what']}` | {r['n']} | {fmt_time(r['median_s'])} | "
                 f"{fmt_time(r['p90_s'])} | {fmt_time(r['cpu_median_s'])} |")
    for ep in episodes:
        L.append(f"\n### (c) one `zuav.sim.run` episode: {ep['episode']}, {ep['steps']} steps, "
                 f"{ep['uavs']} DACEMAD agents, buffers pre-filled\n")
        L.append(f"wall {ep['wall_s']:.1f} s (process CPU {ep['cpu_s']:.1f} s; 1-min load "
                 f"{ep['load_before']:.2f} before), {ep['wall_s'] / ep['steps'] * 1e3:.1f} ms "
                 f"per step, {ep['updates']:,} updates, episode CDR {ep['cdr']:.3f}\n")
        L.append("| part | wall | CPU | CPU share | calls | CPU per call |")
        L.append("| --- | ---: | ---: | ---: | ---: | ---: |")
        for name, sec, cpu, calls in episode_rows(ep):
            per = fmt_time(cpu / calls) if calls else "-"
            L.append(f"| {name} | {sec:.2f} s | {cpu:.2f} s | "
                     f"{100 * cpu / ep['cpu_s']:.1f} % | {calls:,} | {per} |")
    return "\n".join(L) + "\n"


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--quick", action="store_true", help="small sizes and few repetitions")
    ap.add_argument("--json", metavar="PATH", help="also write the raw numbers as JSON")
    args = ap.parse_args(argv)

    env = environment()
    torch.set_num_threads(1)
    if args.quick:
        sizes = [(10, 2000), (10, 10000), (50, 10000)]
        min_time, max_reps, steps, late = 0.2, 200, 100, False
    else:
        sizes = [(10, 2000), (10, 10000), (10, 100000), (50, 10000), (100, 10000), (1000, 10000)]
        min_time, max_reps, steps, late = 2.0, 2000, 1500, True
    t0 = perf()
    print("(a) world ...", file=sys.stderr, flush=True)
    world = bench_world(sizes, min_time, max_reps)
    print("(b) learner ...", file=sys.stderr, flush=True)
    learner = bench_learner(min_time, max_reps)
    print("(c) sim episodes ...", file=sys.stderr, flush=True)
    episodes = bench_episodes(steps, late)
    text = report(env, world, learner, episodes, args.quick)
    print(text)
    print(f"(benchmark took {perf() - t0:.0f} s)", file=sys.stderr)
    if args.json:
        with open(args.json, "w", encoding="utf-8") as f:
            json.dump({"env": env, "world": world, "learner": learner, "episodes": episodes},
                      f, indent=2)
    return 0


if __name__ == "__main__":
    sys.exit(main())
