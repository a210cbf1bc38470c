#!/usr/bin/env python3
"""Benchmark: the floor of a `zuav up` tick, its messages over Zenoh with nothing else.

A greedy tick of `zuav up` is one chain of messages: the env's Obs to every agent, each
agent's beacon to the agents near it, each agent's action back to the env, the world
state to the supervisor. This script runs that chain and only that: a hub (a router
session, as the env is with `mesh.hub`), one client process per UAV and a supervisor
client, with zuav's own Zenoh configuration (`zuav.mesh.session.make_config`,
`runtime_env`) and handlers on Zenoh's threads (`on_zenoh_thread`), payloads of the
real messages' sizes, but no world, no checks, no decoding and no policy. Each agent
hears the beacons of `--beacons` others (a ring). Its tick period and CPU per tick (every
thread of every process, from /proc) are what Zenoh and Python's hand-offs cost before
zuav does anything: the rest of a real tick's time is zuav's own work
(docs/performance.md section 7).

    python scripts/bench_floor.py                 # 10 UAVs, 4 beacons heard each
    python scripts/bench_floor.py --uavs 25 --beacons 8 --ticks 2000
"""

from __future__ import annotations

import argparse
import collections
import os
import queue
import subprocess
import sys
import threading
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

import zenoh  # noqa: E402
from bench_mesh import ZENOH_THREAD  # noqa: E402

from zuav.mesh.session import make_config, on_zenoh_thread  # noqa: E402
from zuav.nodes.launcher import free_port  # noqa: E402

OBS_BYTES, BEACON_BYTES, ACTION_BYTES, WORLD_BYTES = 330, 190, 125, 2900
"""About the sealed sizes of a 10-UAV greedy run's messages (the world state with 1000
users' serving UAVs)."""
WARM_TICKS = 100
"""Ticks before the measured ones (links made, caches warm)."""


def heard(i: int, n: int, k: int) -> list[int]:
    """The UAVs whose beacons UAV i hears: its k nearest on a ring."""
    return sorted({(i + d) % n for d in range(1, k // 2 + 1)}
                  | {(i - d) % n for d in range(1, k - k // 2 + 1)} - {i})


def tick_of(payload: bytes) -> int:
    return int.from_bytes(payload[:4], "big")


def agent(endpoint: str, i: int, n: int, k: int) -> None:
    """One UAV: on its Obs, a beacon; once the beacons it hears are in, its action."""
    with zenoh.open(make_config("client", connect=[endpoint])) as s:
        beacon = s.declare_publisher(f"floor/beacon/{i}")
        action = s.declare_publisher(f"floor/action/{i}")
        inbox: queue.SimpleQueue[tuple[bool, bytes]] = queue.SimpleQueue()
        subs = [s.declare_subscriber(f"floor/obs/{i}", on_zenoh_thread(
            lambda x: inbox.put((True, x.payload.to_bytes()))))]
        subs += [s.declare_subscriber(f"floor/beacon/{j}", on_zenoh_thread(
            lambda x: inbox.put((False, x.payload.to_bytes())))) for j in heard(i, n, k)]
        token = s.liveliness().declare_token(f"floor/alive/{i}")
        want = len(subs) - 1
        tick, got = -1, 0
        early: collections.Counter[int] = collections.Counter()
        while True:
            is_obs, b = inbox.get()
            if b == b"stop":
                break
            t = tick_of(b)
            if is_obs:
                tick, got = t, early.pop(t, 0)
                beacon.put(b[:4] + bytes(BEACON_BYTES - 4))
            elif t == tick:
                got += 1
            else:
                early[t] += 1
                continue
            if got == want:
                action.put(b[:4] + bytes(ACTION_BYTES - 4))
                got = -1
        token.undeclare()
        for sub in subs:
            sub.undeclare()


def supervisor(endpoint: str) -> None:
    """The world state's receiver, which only counts."""
    done = threading.Event()
    with zenoh.open(make_config("client", connect=[endpoint])) as s:
        sub = s.declare_subscriber("floor/world", on_zenoh_thread(
            lambda x: done.set() if x.payload.to_bytes() == b"stop" else None))
        token = s.liveliness().declare_token("floor/alive/supervisor")
        done.wait()
        token.undeclare()
        sub.undeclare()


def thread_cpu(pids: dict[int, str]) -> collections.Counter[tuple[str, str]]:
    """CPU seconds of every thread of `pids`, by (role, Zenoh runtime or main)."""
    hz = os.sysconf("SC_CLK_TCK")
    out: collections.Counter[tuple[str, str]] = collections.Counter()
    for pid, role in pids.items():
        try:
            tasks = os.listdir(f"/proc/{pid}/task")
        except OSError:
            continue
        for t in tasks:
            try:
                comm = Path(f"/proc/{pid}/task/{t}/comm").read_text().strip()
                st = Path(f"/proc/{pid}/task/{t}/stat").read_text().rsplit(")", 1)[1].split()
            except OSError:
                continue
            name = comm.split("-")[0] if ZENOH_THREAD.fullmatch(comm) else "python"
            out[(role, name)] += (int(st[11]) + int(st[12])) / hz
    return out


def hub(uavs: int, k: int, ticks: int) -> None:
    """The env: Obs out, actions in, the world state out, tick after tick."""
    port = free_port()
    endpoint = f"tcp/127.0.0.1:{port}"
    with zenoh.open(make_config("router", listen=[endpoint], gossip=False)) as s:
        obs = [s.declare_publisher(f"floor/obs/{i}") for i in range(uavs)]
        world = s.declare_publisher("floor/world")
        actions: queue.SimpleQueue[bytes] = queue.SimpleQueue()
        sub = s.declare_subscriber("floor/action/*", on_zenoh_thread(
            lambda x: actions.put(x.payload.to_bytes())))
        alive: set[str] = set()
        all_in = threading.Event()

        def token(x: zenoh.Sample) -> None:
            alive.add(str(x.key_expr))
            if len(alive) == uavs + 1:
                all_in.set()
        tokens = s.liveliness().declare_subscriber("floor/alive/*", on_zenoh_thread(token),
                                                   history=True)
        me = [sys.executable, __file__, "--endpoint", endpoint, "--uavs", str(uavs),
              "--beacons", str(k)]
        procs = {subprocess.Popen([*me, "--role", "supervisor"]): "supervisor"}
        procs.update({subprocess.Popen([*me, "--role", f"agent/{i}"]): "agents"
                      for i in range(uavs)})
        pids = {os.getpid(): "env", **{p.pid: role for p, role in procs.items()}}
        try:
            if not all_in.wait(120):
                raise SystemExit(f"only {len(alive)} of {uavs + 1} processes joined")
            periods = []
            for t in range(WARM_TICKS + ticks):
                if t == WARM_TICKS:
                    cpu0, wall0 = thread_cpu(pids), time.perf_counter()
                t0 = time.perf_counter()
                head = t.to_bytes(4, "big")
                for p in obs:
                    p.put(head + bytes(OBS_BYTES - 4))
                got = 0
                while got < uavs:
                    got += tick_of(actions.get(timeout=30)) == t
                world.put(head + bytes(WORLD_BYTES - 4))
                periods.append(time.perf_counter() - t0)
            cpu1, wall = thread_cpu(pids), time.perf_counter() - wall0
        finally:
            for p in obs:
                p.put(b"stop")
            world.put(b"stop")
            for p in procs:
                try:
                    p.wait(timeout=10)
                except subprocess.TimeoutExpired:
                    p.kill()
                    p.wait()
            tokens.undeclare()
            sub.undeclare()
    measured = sorted(periods[WARM_TICKS:])
    print(f"# the floor of a tick: {uavs} UAVs, {k} beacons heard each, {ticks} ticks "
          f"({os.cpu_count()} cores, load {os.getloadavg()[0]:.1f})\n")
    print(f"tick p50 {measured[len(measured) // 2] * 1e3:.2f} ms, "
          f"p99 {measured[int(len(measured) * 0.99)] * 1e3:.2f} ms, "
          f"{ticks / wall:.0f} ticks/s, CPU {sum((cpu1 - cpu0).values()) / ticks * 1e3:.2f} "
          "ms a tick\n")
    print("| process | thread | CPU ms / tick (all processes of the kind) |")
    print("|---|---|---:|")
    for (role, name), v in sorted((cpu1 - cpu0).items()):
        print(f"| {role} | {name} | {v / ticks * 1e3:.3f} |")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--uavs", type=int, default=10)
    ap.add_argument("--beacons", type=int, default=4, help="beacons each agent hears")
    ap.add_argument("--ticks", type=int, default=3000, help="measured ticks")
    ap.add_argument("--role", help=argparse.SUPPRESS)
    ap.add_argument("--endpoint", help=argparse.SUPPRESS)
    a = ap.parse_args()
    if not 1 <= a.beacons < a.uavs:
        ap.error("--beacons must be at least 1 and fewer than --uavs")
    if a.role == "supervisor":
        supervisor(a.endpoint)
    elif a.role:
        agent(a.endpoint, int(a.role.split("/")[1]), a.uavs, a.beacons)
    else:
        hub(a.uavs, a.beacons, a.ticks)


if __name__ == "__main__":
    main()
