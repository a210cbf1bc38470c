"""What `--live` costs a run nobody watches (a measurement, not a test).

    python scripts/bench_live.py             # 10 UAVs, 1000 users, greedy, ~2 minutes
    python scripts/bench_live.py --quick     # 4 UAVs, a few seconds

A greedy `zuav.sim.run` (no learning: the cheapest tick there is, so any overhead shows
most) is timed with and without a Foxglove live server that no client watches,
alternating the two `--repeats` times; the medians of wall and process CPU time and their
ratios are printed. The
per-tick cost of the hook itself (`watch(tick, world)` with no subscriber) is timed
apart, since a few tenths of a microsecond drown in the runs' noise. With --watched, the
cost of building and sending a tick (`FoxgloveSink.publish`) to a subscriber is timed too.
"""

from __future__ import annotations

import argparse
import os
import statistics
import time
import timeit

from zuav import sim
from zuav.cli import resolve_settings
from zuav.foxglove.feed import scene_state, watcher
from zuav.foxglove.sink import FoxgloveSink
from zuav.pettingzoo import parallel_env


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--quick", action="store_true")
    p.add_argument("--repeats", type=int, default=5)
    args = p.parse_args()
    uavs, steps, users = (4, 100, 300) if args.quick else (10, 300, 1000)
    overrides = (f"scenario.users={users}",)
    settings = resolve_settings(uavs=uavs, episodes=1, steps=steps, scenario="clusters",
                                seed=0, greedy=True, overrides=overrides)
    print(f"{uavs} UAVs, {users} users, {steps} greedy steps per run, nproc "
          f"{os.cpu_count()}, load {os.getloadavg()[0]:.2f}")
    sink = FoxgloveSink(live=("127.0.0.1", 0))
    watch = watcher(sink, settings.neighbours.comm_range)
    plain, live = [], []
    try:
        sim.run(settings)  # warm-up: imports, caches
        for _ in range(args.repeats):
            for runs, w in ((plain, None), (live, watch)):
                t, c = time.perf_counter(), time.process_time()
                sim.run(settings, watch=w)
                runs.append((time.perf_counter() - t, time.process_time() - c))
        env = parallel_env(settings)
        env.reset(seed=0)
        n = 200_000
        hook = timeit.timeit(lambda: watch(env.tick, env.world), number=n) / n
        state = scene_state(env.tick, env.world, settings.neighbours.comm_range)
        sink._last_live = 0  # noqa: SLF001 - time the build as if a client watched
        sink.watchers.count = 1
        build = timeit.timeit(lambda: (setattr(sink, "_last_live", 0), sink.publish(state)),
                              number=200) / 200
        sink.watchers.count = 0
    finally:
        sink.close()
    a, b = (statistics.median(w for w, _ in x) for x in (plain, live))
    ca, cb = (statistics.median(c for _, c in x) for x in (plain, live))
    tick = ca / steps
    print(f"run without --live: median wall {a:.3f} s, CPU {ca:.3f} s "
          f"({tick * 1e3:.3f} ms CPU per tick)")
    print(f"run with --live, no client: median wall {b:.3f} s, CPU {cb:.3f} s; "
          f"ratio wall {b / a:.4f}, CPU {cb / ca:.4f} (CPU time counts the server's threads "
          "and not the other processes of a busy machine)")
    print(f"the hook with no client: {hook * 1e6:.3f} us per tick "
          f"({hook / tick * 100:.4f} % of a greedy tick)")
    print(f"one tick built and sent to a watching client: {build * 1e3:.3f} ms "
          f"(at most 30 a second)")


if __name__ == "__main__":
    main()
