#!/usr/bin/env python3
"""Benchmark: `zuav up` (one process per UAV over Zenoh) against `zuav sim` (one process).

On the same machine, in one run, at 10 UAVs:
- ticks per second with learning on (Double-DQN updates every step, batch 1024) and with
  learning off (`--greedy`);
- tick period p50 / p99 in `zuav up`, from the supervisor's receive times of the world
  states in the MCAP recording (one tick = Obs out, beacons, actions back, world step);
- bytes each agent sends and receives per tick (the agents' own counters);
- resident memory of every process of `zuav up`, sampled from /proc while it runs;
- the CPU time every kind of process of `zuav up` spends per tick (agents, env,
  supervisor, router, launcher), from /proc over the same ticks as the rates;
- one Double-DQN update (the learning-on tick's main cost) timed alone, in as many
  processes at once as there are cores, and in one process per UAV at once, with no
  mesh at all: what sharing the cores and their caches costs by itself;
- one message between two processes over Zenoh (a round trip of two peers on
  loopback): its latency and the CPU it costs, the unit every tick is made of.

Startup (imports, joining the mesh) is excluded from the tick rates and the CPU times:
`zuav up` rates come from the recording's timestamps, `zuav sim` rates from timing the
loop in-process.

    python scripts/bench_mesh.py            # the full measurement (a few minutes)
    python scripts/bench_mesh.py --quick    # a short smoke run
    python scripts/bench_mesh.py --uavs 2   # another fleet size
    python scripts/bench_mesh.py --ping-only  # only the two-process round trip
    python scripts/bench_mesh.py --scale    # fleets of 10 to 100 UAVs at constant density

`--scale` (issue #15) runs `zuav up` alone at constant density: the area grows with the
fleet (side 3000 m x sqrt(n / 10)) and so do the users (100 per UAV), so that a UAV has
the same neighbours in range whatever the fleet. 10, 25, 50 and 100 UAVs greedy, 10 and
25 learning (batch 64, learning from tick 65). Each row: ticks per second and the tick
period p50 / p99 (the recording's world states, from tick 1 on; learning rows from the
first tick with updates; a 5 s lease and long deadlines, `LOADED`), messages and bytes
each agent sends and receives per tick (its
own counters: beacons and an action out, beacons and an Obs in), CPU per tick per UAV
(every process of the run, /proc, over the same ticks), PSS per process kind
(/proc/PID/smaps_rollup, each process's peak; agents: mean and max), and the fleet's
start-up time (launch to the first world state). The load average is printed with
each row: on a busy machine compare CPU times, which load disturbs less than rates.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import platform
import re
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from mcap.reader import make_reader

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from zuav.nodes.launcher import free_port  # noqa: E402
from zuav.nodes.procgroup import group_members  # noqa: E402

CLK_TCK = os.sysconf("SC_CLK_TCK")

UPDATE_LOOP = """
import sys, time, numpy as np, torch
torch.set_num_threads(1)
from zuav.agents.learner import DoubleDQN
from zuav.config import AgentSettings
n, seed = int(sys.argv[1]), int(sys.argv[2])
learner = DoubleDQN(27, 5, AgentSettings(), seed=seed)
rng = np.random.default_rng(seed)
for _ in range(5000):
    learner.remember(rng.normal(size=27), int(rng.integers(5)), 0.1, rng.normal(size=27), False)
for _ in range(20):
    learner.update()
cpu = 0.0
for _ in range(n):
    t = time.thread_time()
    learner.update()
    cpu += time.thread_time() - t
    time.sleep(0.002)  # as in a tick: the process sleeps between updates
print(cpu / n * 1000)
"""


PING_PONG = """
import json, resource, sys, threading, zenoh
from time import time_ns
from zuav.mesh.session import make_config
role, endpoint, n = sys.argv[1], sys.argv[2], int(sys.argv[3])
def cpu():
    r = resource.getrusage(resource.RUSAGE_SELF)
    return r.ru_utime + r.ru_stime
if role == "echo":  # sends every ping straight back, from its Python callback
    with zenoh.open(make_config(listen=[endpoint])) as s:
        pong = s.declare_publisher("bench/pong")
        seen, done = [0], threading.Event()
        def on_ping(sample):
            pong.put(sample.payload)
            seen[0] += 1
            if seen[0] == n:
                done.set()
        sub = s.declare_subscriber("bench/ping", on_ping)
        print("ready", flush=True)
        c0 = cpu()
        done.wait(300)
        print(json.dumps({"echo_cpu_s": cpu() - c0}), flush=True)
        sub.undeclare()
else:
    with zenoh.open(make_config(connect=[endpoint], listen=["tcp/127.0.0.1:0"])) as s:
        ping = s.declare_publisher("bench/ping")
        got = threading.Semaphore(0)
        sub = s.declare_subscriber("bench/pong", lambda _: got.release())
        warm = 0
        while warm < 100:  # until the route is up, then a few more
            ping.put(b"x" * 150)
            warm += got.acquire(timeout=0.05)
        while got.acquire(timeout=0.2):
            pass
        rtts = []
        c0 = cpu()
        for _ in range(n - warm):
            t = time_ns()
            ping.put(b"x" * 150)
            got.acquire(timeout=5)
            rtts.append(time_ns() - t)
        print(json.dumps({"ping_cpu_s": cpu() - c0, "rtts": rtts}), flush=True)
        sub.undeclare()
"""


def ping_pong(quick: bool) -> dict[str, float]:
    """A 150-byte message back and forth between two peer processes over loopback TCP,
    each side's Python callback answering (the echo) or counting (the pinger): the
    round trip, and the CPU both processes spend per message (one way: a put, Zenoh's
    threads on both sides and the receiving callback)."""
    n = 2000 if quick else 20000
    endpoint = f"tcp/127.0.0.1:{free_port()}"
    echo = subprocess.Popen([sys.executable, "-c", PING_PONG, "echo", endpoint, str(n)],
                            stdout=subprocess.PIPE, text=True)
    try:
        assert echo.stdout is not None
        if echo.stdout.readline().strip() != "ready":
            raise SystemExit("ping-pong echo did not start")
        pinger = subprocess.run([sys.executable, "-c", PING_PONG, "ping", endpoint, str(n)],
                                capture_output=True, text=True, timeout=600, check=True)
        p = json.loads(pinger.stdout.strip().splitlines()[-1])
        echo.wait(timeout=60)
        e = json.loads(echo.stdout.read().strip().splitlines()[-1])
    finally:
        if echo.poll() is None:
            echo.kill()
            echo.wait()
    rtts = sorted(p["rtts"])
    timed = len(rtts)
    # The echo's CPU covers the warm-up pings too (n in all); the pinger's only the timed.
    cpu_per_rtt = p["ping_cpu_s"] / timed + e["echo_cpu_s"] / n
    return {"round_trips": timed, "rtt_p50_us": rtts[timed // 2] / 1e3,
            "rtt_p99_us": rtts[int(0.99 * timed)] / 1e3,
            "cpu_per_message_us": cpu_per_rtt / 2 * 1e6}


ZENOH_THREAD = re.compile(r"(rx|tx|net|acc|app)-[0-9]+")
"""The name of a thread of one of Zenoh's runtimes."""


def cpu_s(pid: int) -> tuple[float, float] | None:
    """(all threads, Zenoh's threads) utime + stime of a process, seconds; None once it
    is gone. Zenoh's runtime threads are named after their runtime (``rx-0``, ``tx-0``,
    ``net-0``, ``acc-0``, ``app-0``); Python threads keep the process's name (its
    executable's path, cut to 15 characters, or the title a zygote's fork sets), so the
    rest is Python, numpy and torch."""
    total = zenoh_s = 0.0
    try:
        tids = os.listdir(f"/proc/{pid}/task")
    except OSError:
        return None
    for tid in tids:
        try:
            with open(f"/proc/{pid}/task/{tid}/stat") as f:
                stat = f.read()
        except OSError:
            continue
        name = stat[stat.index("(") + 1:stat.rindex(")")]
        rest = stat[stat.rindex(")") + 1:].split()
        c = (int(rest[11]) + int(rest[12])) / CLK_TCK
        total += c
        if ZENOH_THREAD.fullmatch(name):
            zenoh_s += c
    return total, zenoh_s


def rss_kib(pid: int) -> int:
    try:
        with open(f"/proc/{pid}/status") as f:
            for line in f:
                if line.startswith("VmRSS:"):
                    return int(line.split()[1])
    except OSError:
        pass
    return 0


def cmdline(pid: int) -> str:
    """The zuav role of a process (``agent N`` for an agent), from its command line."""
    from zuav.nodes.procgroup import command_line

    args = command_line(pid)
    if args is None:
        return "?"
    if "zuav" in args:
        rest = args[args.index("zuav") + 1:]
        role = rest[0] if rest else "up"
        if role == "agent" and "--uav" in rest:
            return f"agent {rest[rest.index('--uav') + 1]}"
        return role
    return " ".join(args[:2])


def pss_kib(pid: int) -> int:
    """Proportional set size (shared pages divided among their users), KiB."""
    try:
        with open(f"/proc/{pid}/smaps_rollup") as f:
            for line in f:
                if line.startswith("Pss:"):
                    return int(line.split()[1])
    except OSError:
        pass
    return 0


def run_up(out: Path, args: list[str], pss_every_s: float = 0.0) -> dict:
    """One `zuav up`, sampled from /proc every half second (PSS every `pss_every_s`
    seconds if given: reading smaps_rollup of a hundred processes is not free)."""
    port = free_port()
    cmd = [sys.executable, "-m", "zuav", "up", "--out", str(out.resolve()), "--port", str(port),
           "--quiet", *args]
    launched_ns = time.time_ns()
    next_pss = 0.0
    pss: dict[str, int] = {}
    t0 = time.monotonic()
    # Not in the checkout: `python -m` puts the working directory first on sys.path, and
    # the run's processes are to import the tree PYTHONPATH names (two trees compared).
    proc = subprocess.Popen(cmd, stdin=subprocess.DEVNULL, stdout=subprocess.DEVNULL,
                            start_new_session=True, cwd=tempfile.gettempdir())
    peak: dict[str, int] = {}
    cpu: list[tuple[int, dict[int, tuple[str, tuple[float, float]]]]] = []  # t ns, pid -> cpu
    names: dict[int, str] = {}
    threads: dict[str, int] = {}
    while proc.poll() is None:
        now = time.time_ns()
        sample = {}
        for pid in [proc.pid, *group_members(proc.pid)]:
            name = names.get(pid) or ("up (launcher)" if pid == proc.pid else cmdline(pid))
            if name not in ("zygote", "?"):  # (a fork of the zygote: its own name next)
                names[pid] = name
            peak[name] = max(peak.get(name, 0), rss_kib(pid))
            threads[name] = max(threads.get(name, 0), thread_count(pid))
            c = cpu_s(pid)
            if c is not None:
                sample[pid] = (name, c)
        if pss_every_s and time.monotonic() >= next_pss:
            next_pss = time.monotonic() + pss_every_s
            for pid, (name, _) in sample.items():
                pss[name] = max(pss.get(name, 0), pss_kib(pid))
        cpu.append((now, sample))
        time.sleep(0.5)
    wall = time.monotonic() - t0
    if proc.returncode != 0:
        raise SystemExit(f"zuav up failed with {proc.returncode} after {wall:.0f} s")
    worlds: dict[int, list[int]] = {}
    stats = []
    with open(out / "recording.mcap", "rb") as f:
        for _, channel, msg in make_reader(f).iter_messages(topics=["/world", "/stats"]):
            d = json.loads(msg.data)
            if channel.topic == "/world":
                worlds.setdefault(d["episode"], []).append(msg.log_time)
            else:
                stats.append(d)
    return {"wall_s": wall, "worlds": worlds, "stats": stats, "rss_kib": peak, "cpu": cpu,
            "pss_kib": pss, "launched_ns": launched_ns, "threads": threads}


def thread_count(pid: int) -> int:
    """The threads of process `pid` now (0 if it is gone)."""
    try:
        return len(os.listdir(f"/proc/{pid}/task"))
    except OSError:
        return 0


def role(name: str) -> str:
    return "agents" if name.startswith("agent") else name


def cpu_per_tick(cpu: list[tuple[int, dict[int, tuple[str, tuple[float, float]]]]],
                 t0: int, t1: int, ticks: int) -> dict[str, float]:
    """CPU ms per tick of each kind of process, and of Zenoh's threads in all of them
    (key "zenoh threads"), between the /proc samples nearest the window [t0, t1] (ns)
    on its inside, scaled from the samples' span to the window's."""
    inside = [(t, s) for t, s in cpu if t0 <= t <= t1]
    if len(inside) < 2:
        return {}
    (ta, a), (tb, b) = inside[0], inside[-1]
    out: dict[str, float] = {}
    for pid, (name, (c, z)) in b.items():
        if pid in a:
            out[role(name)] = out.get(role(name), 0.0) + c - a[pid][1][0]
            out["zenoh threads"] = out.get("zenoh threads", 0.0) + z - a[pid][1][1]
    per_tick = ticks * (tb - ta) / (t1 - t0)
    return {k: v * 1000 / per_tick for k, v in out.items()}


def update_contention(quick: bool, fleet: int) -> list[tuple[int, float, float]]:
    """CPU ms of one update, median and max over processes, with k processes at once."""
    n = 60 if quick else 300
    rows = []
    for k in sorted({1, os.cpu_count() or 1, fleet}):
        procs = [subprocess.Popen([sys.executable, "-c", UPDATE_LOOP, str(n), str(i)],
                                  stdout=subprocess.PIPE, text=True) for i in range(k)]
        ms = [float(p.communicate()[0]) for p in procs]
        rows.append((k, statistics.median(ms), max(ms)))
    return rows


def tick_periods(times_ns: list[int]) -> list[float]:
    return [(b - a) / 1e6 for a, b in zip(times_ns, times_ns[1:], strict=False)]


def pct(xs: list[float], q: float) -> float:
    xs = sorted(xs)
    return xs[min(len(xs) - 1, int(q * len(xs)))]


def run_sim(args: list[str]) -> dict:
    """zuav sim in this process, timing each episode's loop."""
    from zuav import sim
    from zuav.cli import resolve_settings
    from zuav.progress import Progress

    opts = parse_opts(args)
    settings = resolve_settings(**opts)
    stamps: list[tuple[int, float]] = []

    def progress(p: Progress) -> None:
        stamps.append((p.episode, time.perf_counter()))

    t0 = time.perf_counter()
    lines = sim.run(settings, progress=progress, every=1)
    return {"wall_s": time.perf_counter() - t0, "stamps": stamps, "lines": lines}


def parse_opts(args: list[str]) -> dict:
    """The subset of `zuav up` options this script passes, for resolve_settings."""
    opts: dict = {"overrides": []}
    it = iter(args)
    for a in it:
        if a == "--greedy":
            opts["greedy"] = True
        elif a == "--scenario":
            opts["scenario"] = next(it)
        elif a == "--set":
            opts["overrides"].append(next(it))
        else:
            opts[a.lstrip("-")] = int(next(it)) if a in ("--uavs", "--episodes", "--steps") \
                else next(it)
    opts["overrides"] = tuple(opts["overrides"])
    return opts


def sim_rate(stamps: list[tuple[int, float]], episode: int) -> float:
    ts = [t for e, t in stamps if e == episode]
    return (len(ts) - 1) / (ts[-1] - ts[0])


def print_ping(quick: bool) -> None:
    r = ping_pong(quick)
    print("\nZenoh between two processes, loopback TCP, 150-byte payload, Python callbacks "
          "on both sides:\n")
    print("| round trips | round trip p50 | round trip p99 | CPU per message, both "
          "processes |\n|---|---|---|---|")
    print(f"| {r['round_trips']} | {r['rtt_p50_us']:.0f} us | {r['rtt_p99_us']:.0f} us "
          f"| {r['cpu_per_message_us']:.0f} us |")


def print_greedy_cpu(quick: bool, uavs: int, runs: int) -> None:
    """The greedy `zuav up` run alone, `runs` times: CPU ms per tick per process kind and
    messages each agent receives per tick. The code measured is whatever `python -m zuav`
    imports in a fresh process (PYTHONPATH first), so one script compares two trees."""
    import zuav

    steps = 300 if quick else 1500
    args = ["--uavs", str(uavs), "--episodes", "1", "--steps", str(steps),
            "--scenario", "clusters", "--greedy"]
    code = subprocess.run([sys.executable, "-c", "import zuav; print(zuav.__file__)"],
                          capture_output=True, text=True, cwd=tempfile.gettempdir()).stdout
    print(f"# greedy zuav up, {uavs} UAVs, {steps} steps; code: {code.strip() or zuav.__file__}"
          f"; load {os.getloadavg()[0]:.1f}\n")
    kinds = ["agents", "env", "supervisor", "router", "up (launcher)"]
    print("| run | ticks/s | tick p50 ms | " + " | ".join(kinds)
          + " | all | Zenoh's threads | msgs received / agent / tick |")
    print("|---" * (len(kinds) + 6) + "|")
    with tempfile.TemporaryDirectory() as tmp:
        for i in range(runs):
            up = run_up(Path(tmp) / f"greedy-{i}", args)
            times = up["worlds"][0]
            periods = tick_periods(times)[1:]
            c = cpu_per_tick(up["cpu"], times[1], times[-1], len(times) - 2)
            stats = [x["stats"] for x in up["stats"]]
            recv = traffic_per_tick(stats, steps + 1, steps)["msgs_received"]
            rate, p50 = 1000.0 / statistics.mean(periods), pct(periods, 0.5)
            total, zenoh = sum(c.get(k, 0.0) for k in kinds), c.get("zenoh threads", 0.0)
            print(f"| {i + 1} | {rate:.1f} | {p50:.2f} | "
                  + " | ".join(f"{c.get(k, 0.0):.2f}" for k in kinds)
                  + f" | {total:.2f} | {zenoh:.2f} | {recv:.2f} |", flush=True)


SCALE_ROWS = ((10, "greedy"), (25, "greedy"), (50, "greedy"), (100, "greedy"),
              (10, "learning"), (25, "learning"))
BASE_UAVS, BASE_SIDE_M, USERS_PER_UAV, SCALE_BATCH = 10, 3000.0, 100, 64
LOADED = ["--set", "mesh.lease_ms=5000", "--set", "mesh.deadline_ms=10000",
          "--set", "mesh.beacon_wait_ms=5000", "--set", "mesh.start_timeout_s=900"]
"""Failure detection and deadlines for a fleet far larger than the cores: with the default
1 s lease, a hundred processes starting on two busy cores starve one another's lease
keep-alives, are judged frozen and killed, and restart into the same crush."""


def scale_args(n: int, mode: str, steps: int, batch: int = SCALE_BATCH) -> list[str]:
    """`zuav up` options of an n-UAV fleet at the density of 10 UAVs over 3 km x 3 km."""
    side = BASE_SIDE_M * math.sqrt(n / BASE_UAVS)
    args = ["--uavs", str(n), "--episodes", "1", "--steps", str(steps),
            "--scenario", "clusters", "--set", f"world.width={side:.1f}",
            "--set", f"world.height={side:.1f}", "--set", f"scenario.users={USERS_PER_UAV * n}",
            *LOADED]
    if mode == "greedy":
        return [*args, "--greedy"]
    return [*args, "--set", f"agent.batch_size={batch}"]


def traffic_per_tick(stats: list[dict], ticks: int, steps: int) -> dict[str, float]:
    """Mean over the agents of messages and bytes sent and received per tick: beacons
    (or shares) and one action per step out; beacons (heard, fetched) and one Obs per
    tick in."""
    def mean(f) -> float:
        return statistics.mean(f(x) for x in stats) / ticks

    return {"msgs_sent": mean(lambda x: x["beacons_sent"] + x["shares_sent"] + steps),
            "msgs_received": mean(lambda x: x["beacons_received"] + x["beacons_fetched"]
                                  + x.get("beacons_unaddressed", 0)
                                  + x["shares_received"] + ticks),
            "bytes_sent": mean(lambda x: x["bytes_sent"]),
            "bytes_received": mean(lambda x: x["bytes_received"])}


def scale_row(tmp: Path, n: int, mode: str, steps: int, batch: int) -> dict:
    load0 = os.getloadavg()[0]
    up = run_up(tmp / f"{mode}-{n}", scale_args(n, mode, steps, batch), pss_every_s=2.0)
    times = up["worlds"][0]
    first = 1 if mode == "greedy" else batch + 1  # learning rows: the ticks with updates
    window = times[first:]
    periods = tick_periods(window)
    stats = [x["stats"] for x in up["stats"]]
    cpu = cpu_per_tick(up["cpu"], window[0], window[-1], len(window) - 1)
    total = sum(v for k, v in cpu.items() if k != "zenoh threads")
    agents = [v for k, v in up["pss_kib"].items() if k.startswith("agent")]
    pss = {k: v / 1024 for k, v in up["pss_kib"].items() if not k.startswith("agent")}
    return {"uavs": n, "mode": mode, "steps": steps,
            "ticks_per_s": 1000.0 / statistics.mean(periods),
            "tick_p50_ms": pct(periods, 0.5), "tick_p99_ms": pct(periods, 0.99),
            **traffic_per_tick(stats, steps + 1, steps),
            "cpu_ms_per_tick_per_uav": total / n, "cpu_ms_per_tick": total,
            "agent_pss_mib_mean": statistics.mean(agents) / 1024 if agents else 0.0,
            "agent_pss_mib_max": max(agents) / 1024 if agents else 0.0,
            "pss_mib": pss, "startup_s": (times[0] - up["launched_ns"]) / 1e9,
            "wall_s": up["wall_s"], "load_before": load0, "load_after": os.getloadavg()[0],
            "torch_loaded": sum(x.get("torch_loaded", 0) for x in stats),
            "threads_agent_max": max((v for k, v in up["threads"].items()
                                      if k.startswith("agent")), default=0),
            "threads": {k: v for k, v in up["threads"].items() if not k.startswith("agent")}}


def print_scale(quick: bool, only: list[int] | None, json_out: str | None,
                modes: list[str] | None = None, greedy_steps: int | None = None) -> None:
    steps = {"greedy": greedy_steps or (20 if quick else 150),
             "learning": 60 if quick else 130}
    batch = 16 if quick else SCALE_BATCH
    print(f"# zuav up at constant density ({platform.python_version()}, {os.cpu_count()} "
          f"cores, {platform.machine()}; greedy {steps['greedy']} steps, learning "
          f"{steps['learning']} steps with batch {batch})\n")
    print("| UAVs | mode | ticks/s | tick p50 ms | tick p99 ms | msgs sent / agent / tick "
          "| msgs received | bytes sent | bytes received | CPU ms / tick / UAV "
          "| PSS agent MiB (mean / max) | PSS env / supervisor / router / launcher MiB "
          "| start-up s | load avg | agents with torch | threads agent (max) / env |")
    print("|---" * 16 + "|")
    rows = []
    with tempfile.TemporaryDirectory() as tmp:
        for n, mode in SCALE_ROWS:
            if (only and n not in only) or (modes and mode not in modes):
                continue
            try:
                r = scale_row(Path(tmp), n, mode, steps[mode], batch)
            except SystemExit as e:  # one fleet failing does not lose the other rows
                print(f"| {n} | {mode} | failed: {e} |", flush=True)
                rows.append({"uavs": n, "mode": mode, "failed": str(e)})
                continue
            rows.append(r)
            p = r["pss_mib"]
            others = " / ".join(f"{p.get(k, 0.0):.0f}"
                                for k in ("env", "supervisor", "router", "up (launcher)"))
            print(f"| {n} | {mode} | {r['ticks_per_s']:.1f} | {r['tick_p50_ms']:.0f} "
                  f"| {r['tick_p99_ms']:.0f} | {r['msgs_sent']:.2f} | {r['msgs_received']:.2f} "
                  f"| {r['bytes_sent']:.0f} | {r['bytes_received']:.0f} "
                  f"| {r['cpu_ms_per_tick_per_uav']:.2f} "
                  f"| {r['agent_pss_mib_mean']:.0f} / {r['agent_pss_mib_max']:.0f} | {others} "
                  f"| {r['startup_s']:.1f} | {r['load_before']:.1f}-{r['load_after']:.1f} "
                  f"| {r['torch_loaded']} "
                  f"| {r['threads_agent_max']} / {r['threads'].get('env', 0)} |", flush=True)
    if json_out:
        Path(json_out).write_text(json.dumps(rows, indent=1) + "\n")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true")
    ap.add_argument("--scale", action="store_true",
                    help="fleets of 10 to 100 UAVs at constant density (zuav up only)")
    ap.add_argument("--only", type=int, action="append", metavar="UAVS",
                    help="with --scale: only the rows of this fleet size (repeatable)")
    ap.add_argument("--mode", choices=("greedy", "learning"), action="append",
                    help="with --scale: only the rows of this mode (repeatable)")
    ap.add_argument("--greedy-steps", type=int, metavar="N",
                    help="with --scale: steps of the greedy rows (default 150)")
    ap.add_argument("--json", metavar="FILE", help="with --scale: the rows as JSON too")
    ap.add_argument("--uavs", type=int, default=10)
    ap.add_argument("--ping-only", action="store_true",
                    help="only the two-process Zenoh round trip (a few seconds)")
    ap.add_argument("--greedy-only", type=int, metavar="RUNS",
                    help="only the greedy `zuav up` row's CPU per tick, RUNS times (for an "
                         "A/B of two trees: PYTHONPATH=TREE picks the code the run uses)")
    a = ap.parse_args()
    if a.greedy_only:
        print_greedy_cpu(a.quick, a.uavs, a.greedy_only)
        return
    if a.scale:
        print_scale(a.quick, a.only, a.json, a.mode, a.greedy_steps)
        return
    if a.ping_only:
        print_ping(a.quick)
        return
    uavs = str(a.uavs)
    steps_learn = 300 if a.quick else 1100
    batch = 128 if a.quick else 1024
    # Static users: what is measured is the mesh against the in-process runner; the cost
    # of SUMO (the default city) is the same in both and is measured by bench_sumo.py.
    learn = ["--uavs", uavs, "--episodes", "2", "--steps", str(steps_learn),
             "--scenario", "clusters", "--set", f"agent.batch_size={batch}"]
    greedy = ["--uavs", uavs, "--episodes", "1", "--steps", "300" if a.quick else "1500",
              "--scenario", "clusters", "--greedy"]
    print(f"# zuav up vs zuav sim, {uavs} UAVs ({platform.python_version()}, "
          f"{os.cpu_count()} cores, {platform.machine()})\n")
    rows = []
    cpus: list[tuple[str, dict[str, float]]] = []
    with tempfile.TemporaryDirectory() as tmp:
        for name, args, episode in (("learning on", learn, 1), ("learning off", greedy, 0)):
            up = run_up(Path(tmp) / name.replace(" ", "-"), args)
            s = run_sim(args)
            periods = tick_periods(up["worlds"][episode])[1:]  # from tick 1 on
            up_rate = 1000.0 / statistics.mean(periods)
            rate = sim_rate(s["stamps"], episode)
            stats = [x["stats"] for x in up["stats"] if x["episode"] == episode]
            ticks = steps_learn if episode == 1 else len(periods) + 1
            sent = statistics.mean(x["bytes_sent"] for x in stats) / ticks
            recv = statistics.mean(x["bytes_received"] for x in stats) / ticks
            rows.append((name, up_rate, rate, pct(periods, 0.5), pct(periods, 0.99), sent, recv,
                         up["wall_s"], s["wall_s"]))
            times = up["worlds"][episode]
            cpus.append((name, cpu_per_tick(up["cpu"], times[1], times[-1], len(times) - 2)))
            if name == "learning on":
                rss = up["rss_kib"]
    print("| mode | up ticks/s | sim ticks/s | up / sim | up tick p50 ms | up tick p99 ms "
          "| bytes sent / agent / tick | bytes received / agent / tick | up wall s | sim wall s |")
    print("|---|---|---|---|---|---|---|---|---|---|")
    for name, ur, sr, p50, p99, sent, recv, uw, sw in rows:
        print(f"| {name} | {ur:.1f} | {sr:.1f} | {ur / sr:.2f} | {p50:.2f} | {p99:.2f} "
              f"| {sent:.0f} | {recv:.0f} | {uw:.1f} | {sw:.1f} |")
    kinds = ["agents", "env", "supervisor", "router", "up (launcher)"]
    print("\nCPU time per tick of `zuav up`'s processes, ms (all agents together):\n")
    print("| mode | " + " | ".join(kinds) + " | all | of which Zenoh's threads | cores busy |")
    print("|---" * (len(kinds) + 4) + "|")
    for (name, c), row in zip(cpus, rows, strict=True):
        total = sum(c.get(k, 0.0) for k in kinds)
        busy = total / (1000.0 / row[1])  # CPU ms per tick / tick period in ms
        print(f"| {name} | " + " | ".join(f"{c.get(k, 0.0):.1f}" for k in kinds)
              + f" | {total:.1f} | {c.get('zenoh threads', 0.0):.1f} | {busy:.2f} |")
    print("\nOne Double-DQN update (27-128-64-5, batch 1024), k processes at once, "
          "no mesh; CPU ms per update:\n")
    print("| processes at once | median | slowest process |\n|---|---|---|")
    for k, med, worst in update_contention(a.quick, a.uavs):
        print(f"| {k} | {med:.2f} | {worst:.2f} |")
    print_ping(a.quick)
    print("\nPeak resident memory per process of `zuav up` (learning on), MiB:\n")
    print("| process | RSS MiB |\n|---|---|")
    for name in sorted(rss, key=lambda n: (n.startswith("agent"), n)):
        print(f"| {name} | {rss[name] / 1024:.0f} |")


if __name__ == "__main__":
    main()
