#!/usr/bin/env python3
"""Benchmark: what a fault costs a `zuav up` run, and what a checkpoint costs.

1. SIGKILL one agent, and separately SIGSTOP one, in a 4-UAV run: time from the signal
   to the supervisor's detection ("died" in the recording's /fault channel), to the
   restart ("restarted"), and to the rejoin (the first world state in which the UAV's
   action was not missed again), and the ticks the UAV hovered.
2. A checkpoint at paper settings (replay buffer of 10,000 transitions, 27-128-64-5
   networks): its size, and the time to snapshot (encode), to load (decode) and to write
   it atomically.
   Also what a checkpoint after every episode costs a 10-UAV run per episode: ten
   snapshots, checks and writes, and ten checkpoint-sized replies over Zenoh on loopback
   (CPU time and wall time).
3. SIGKILL the supervisor in the same run: time from the signal to the new supervisor's
   process (the launcher noticed), to its first recorded world state, and to the end of
   its adoption; the ticks missing from the recording and the UAVs' missed actions.

4. Freeze the whole run twice past its lease (SIGSTOP to every process, 3 s, SIGCONT),
   beside two busy loops and an observer peer, in each of RUNS learning runs, two runs
   at a time: how many payloads Zenoh
   delivered to the supervisor under another key than the one they were put on
   (run.json `misrouted`, docs/reliability.md), the bad messages counted, and whether
   the run still ends as `zuav sim` (`episodes.jsonl` byte for byte).

    python scripts/bench_faults.py              # 1. to 3.
    python scripts/bench_faults.py supervisor   # only 3.
    python scripts/bench_faults.py checkpoint   # only 2.
    python scripts/bench_faults.py freeze [RUNS]   # only 4. (default 10 runs)
"""

from __future__ import annotations

import json
import os
import signal
import statistics
import subprocess
import sys
import tempfile
import time
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path
from typing import Any

from mcap.reader import make_reader

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from zuav.nodes.launcher import free_port  # noqa: E402
from zuav.nodes.procgroup import node_pids  # noqa: E402

RUN = ["--uavs", "4", "--episodes", "2", "--steps", "1500", "--scenario", "clusters",
       "--set", "world.width=1500.0", "--set", "world.height=1500.0",
       "--set", "scenario.users=300", "--set", "agent.batch_size=64",
       "--set", "mesh.checkpoint_every=1", "--set", "mesh.deadline_ms=600.0",
       "--set", "mesh.beacon_wait_ms=300.0"]


def start_run(out: Path) -> subprocess.Popen[bytes]:
    """`zuav up` of RUN into `out`, returned once it is a second into episode 1."""
    cmd = [sys.executable, "-m", "zuav", "up", "--out", str(out), "--port",
           str(free_port()), "--quiet", *RUN]
    proc = subprocess.Popen(cmd, stdin=subprocess.DEVNULL, stdout=subprocess.DEVNULL,
                            stderr=subprocess.DEVNULL, start_new_session=True)
    try:
        while not (out / "checkpoints" / "uav-1" / "latest").exists():
            if proc.poll() is not None:
                raise SystemExit("zuav up ended before the first checkpoint")
            time.sleep(0.05)
        time.sleep(1.0)  # into episode 1
    except BaseException:
        os.killpg(proc.pid, signal.SIGKILL)
        raise
    return proc


def one_fault(sig: signal.Signals, tmp: Path) -> dict:
    out = tmp / sig.name
    proc = start_run(out)
    try:
        [victim] = node_pids(proc.pid, "agent", 1)
        t_signal = time.time_ns()
        os.kill(victim, sig)
        if proc.wait(timeout=600) != 0:
            raise SystemExit(f"zuav up failed after {sig.name}")
    finally:
        try:
            os.killpg(proc.pid, signal.SIGKILL)
        except ProcessLookupError:
            pass
    faults, worlds = [], []
    with open(out / "recording.mcap", "rb") as f:
        for _, ch, m in make_reader(f).iter_messages(topics=["/fault", "/world"]):
            d = json.loads(m.data)
            if ch.topic == "/fault":
                faults.append(d)
            else:
                worlds.append((m.log_time, d["episode"], d["tick"], d["missed"]))
    died = next(f["time_ns"] for f in faults if f["kind"] == "died" and f["uav"] == 1)
    restarted = next(f["time_ns"] for f in faults if f["kind"] == "restarted")
    after = [w for w in worlds if w[0] > t_signal and w[2] > 0]
    lost = [w for w in after if 1 in w[3]]
    rejoined = next(w[0] for w in after if w[0] > restarted and 1 not in w[3])
    return {"signal": sig.name, "detect_ms": (died - t_signal) / 1e6,
            "restart_ms": (restarted - t_signal) / 1e6, "rejoin_ms": (rejoined - t_signal) / 1e6,
            "ticks_lost": len(lost)}


def checkpoint_cost() -> dict:
    import numpy as np
    import torch

    from zuav.agents import make_agent
    from zuav.config import Settings
    from zuav.run import checkpoint

    torch.set_num_threads(1)
    s = Settings()
    s.scenario.name = "clusters"
    a = make_agent(s, 0)
    rng = np.random.default_rng(0)
    for _ in range(s.agent.buffer_size):
        a.learner.remember(rng.random(27, dtype=np.float32), int(rng.integers(5)), 0.1,
                           rng.random(27, dtype=np.float32), False)
    enc, dec, wr, cpu = [], [], [], []
    with tempfile.TemporaryDirectory() as tmp:
        for _ in range(10):
            c0 = time.process_time()
            t0 = time.perf_counter()
            data = checkpoint.encode(a.get_state(), run="r", uav=0, episode=0,
                                     approach="dacemad")
            t1 = time.perf_counter()
            checkpoint.decode(data, source="bench", run="r", uav=0)
            t2 = time.perf_counter()
            checkpoint.write_atomic(Path(tmp) / "ep-0.pt", data)
            t3 = time.perf_counter()
            cpu.append(time.process_time() - c0)
            enc.append(t1 - t0)
            dec.append(t2 - t1)
            wr.append(t3 - t2)
    return {"bytes": len(data), "encode_ms": statistics.median(enc) * 1e3,
            "decode_ms": statistics.median(dec) * 1e3, "write_ms": statistics.median(wr) * 1e3,
            "cpu_ms": statistics.median(cpu) * 1e3, "transfer_ms": transfer_ms(data)}


def transfer_ms(data: bytes, reps: int = 10) -> float:
    """Median wall time of one query answered with `data` between two Zenoh peers on
    loopback (multicast off): a checkpoint collection's trip over the mesh."""
    import zenoh

    from zuav.mesh.session import make_config

    port = free_port()
    a = zenoh.open(make_config("peer", listen=[f"tcp/127.0.0.1:{port}"],
                               scouting_delay_ms=0))
    b = zenoh.open(make_config("peer", listen=["tcp/127.0.0.1:0"],
                               connect=[f"tcp/127.0.0.1:{port}"], scouting_delay_ms=0))
    try:
        q = a.declare_queryable("bench/state", lambda query: query.reply(query.key_expr, data))
        time.sleep(1.0)  # the declaration reaches the other peer
        times = []
        for _ in range(reps):
            t0 = time.perf_counter()
            got = [r.ok.payload.to_bytes() for r in b.get("bench/state", timeout=10.0) if r.ok]
            times.append(time.perf_counter() - t0)
            if not got or len(got[0]) != len(data):
                raise SystemExit("the checkpoint-sized reply did not come whole")
        q.undeclare()
    finally:
        b.close()
        a.close()
    return statistics.median(times) * 1e3


def print_checkpoint() -> None:
    c = checkpoint_cost()
    print("| checkpoint of one agent (paper settings) | value |\n|---|---|")
    print(f"| size | {c['bytes'] / 2**20:.2f} MiB |")
    print(f"| snapshot (encode) | {c['encode_ms']:.1f} ms |")
    print(f"| load (decode) | {c['decode_ms']:.1f} ms |")
    print(f"| atomic write (fsync) | {c['write_ms']:.1f} ms |")
    print(f"| CPU of encode, check and write | {c['cpu_ms']:.1f} ms |")
    print(f"| one reply of that size over Zenoh (loopback) | {c['transfer_ms']:.1f} ms |")
    per_episode = 10 * (c["encode_ms"] + c["decode_ms"] + c["write_ms"] + c["transfer_ms"])
    print(f"\na checkpoint of 10 UAVs after every episode: about {per_episode:.0f} ms of wall "
          f"time per episode ({10 * c['cpu_ms']:.0f} ms of CPU without the transfer), "
          f"{10 * c['bytes'] / 2**20:.0f} MiB written")


def supervisor_fault(tmp: Path) -> dict:
    from zuav.inspect import summarize

    out = tmp / "supervisor"
    proc = start_run(out)
    try:
        [victim] = node_pids(proc.pid, "supervisor")
        t_signal = time.time_ns()
        os.kill(victim, signal.SIGKILL)
        while not [p for p in node_pids(proc.pid, "supervisor") if p != victim]:
            time.sleep(0.005)
        t_new = time.time_ns()
        if proc.wait(timeout=600) != 0:
            raise SystemExit("zuav up failed after the supervisor was killed")
    finally:
        try:
            os.killpg(proc.pid, signal.SIGKILL)
        except ProcessLookupError:
            pass
    [adoption] = json.loads((out / "run.json").read_text())["adoptions"]
    with open(out / adoption["segment"], "rb") as f:
        first = next(m.log_time for _, _, m in make_reader(f).iter_messages(topics=["/world"]))
    s = summarize(out)
    return {"new_ms": (t_new - t_signal) / 1e6, "recording_ms": (first - t_signal) / 1e6,
            "adopted_ms": (adoption["time"] * 1e9 - t_signal) / 1e6,
            "ticks_missing": sum(len(t) for t in s["ticks_missing"].values()),
            "missed_actions": s["missed_actions"], "episodes": s["episodes_done"]}


FROZEN = ["--uavs", "4", "--episodes", "2", "--steps", "150", "--scenario", "clusters",
          "--set", "world.width=1500.0", "--set", "world.height=1500.0",
          "--set", "scenario.users=300", "--set", "agent.batch_size=16",
          "--set", "agent.train_every=2", "--set", "agent.target_update=10",
          "--set", "agent.hidden=[32, 16]"]
"""The freeze runs: the fault tests' small learning run (tests/meshrun.py `SMALL`), with
the steps of `test_the_whole_run_frozen_past_its_lease_costs_time_and_no_beacon`."""


def frozen_run(out: Path) -> dict:
    """One `zuav up` of FROZEN, every process stopped for 3 s once 20 and once 80 world
    states were out, as seen by an observer peer that is not stopped (a viewer, a
    monitor; the test's own session): run.json's counts, and its episodes.jsonl."""
    import zenoh

    from zuav.mesh import keys
    from zuav.mesh.session import make_config

    cmd = [sys.executable, "-m", "zuav", "up", "--out", str(out), "--port",
           str(free_port()), "--quiet", *FROZEN]
    proc = subprocess.Popen(cmd, stdin=subprocess.DEVNULL, stdout=subprocess.DEVNULL,
                            stderr=subprocess.PIPE, start_new_session=True)

    def until(what: str, done: Any) -> Any:
        deadline = time.monotonic() + 300
        while not (got := done()):
            if proc.poll() is not None or time.monotonic() > deadline:
                raise SystemExit(f"zuav up ended, or took too long, before {what}")
            time.sleep(0.05)
        return got

    def meta() -> dict:
        try:
            return json.loads((out / "run.json").read_text())
        except (OSError, ValueError):
            return {}
    try:
        ends = until("its endpoints", lambda: meta().get("endpoints"))
        conf = make_config("peer", connect=[ends["router"], ends["env"]],
                           listen=["tcp/127.0.0.1:0"], scouting_delay_ms=0)
        seen: list[int] = []
        with zenoh.open(conf) as session:
            sub = session.declare_subscriber(keys.world(meta()["run"]),
                                             lambda _: seen.append(1))
            for at in (20, 80):
                until(f"world state {at}", lambda at=at: len(seen) >= at)
                os.killpg(proc.pid, signal.SIGSTOP)
                time.sleep(3.0)
                os.killpg(proc.pid, signal.SIGCONT)
            sub.undeclare()
        _, err = proc.communicate(timeout=600)
    finally:
        try:
            os.killpg(proc.pid, signal.SIGKILL)
        except ProcessLookupError:
            pass
    meta = json.loads((out / "run.json").read_text())
    return {"rc": proc.returncode, "status": meta.get("status"),
            "misrouted": meta.get("misrouted") or {},
            "bad": sum((meta.get("bad_messages") or {}).values()),
            "warnings": err.decode(errors="replace").count(" WARNING "),
            "episodes": (out / "episodes.jsonl").read_bytes()}


def print_freeze(runs: int) -> None:
    busy = [subprocess.Popen([sys.executable, "-c", "while True: pass"]) for _ in range(2)]
    try:
        with tempfile.TemporaryDirectory() as tmp:
            subprocess.run([sys.executable, "-m", "zuav", "sim", "--out", f"{tmp}/sim",
                            "--quiet", *FROZEN], check=True, stdin=subprocess.DEVNULL,
                           stdout=subprocess.DEVNULL)
            want = (Path(tmp) / "sim" / "episodes.jsonl").read_bytes()

            def one(i: int) -> dict:
                r = frozen_run(Path(tmp) / f"up-{i}")
                print(f"run {i + 1}/{runs}: {r['status']}, misrouted {r['misrouted'] or 0}",
                      file=sys.stderr, flush=True)
                return r
            with ThreadPoolExecutor(2) as pool:
                rows = list(pool.map(one, range(runs)))
    finally:
        for b in busy:
            b.kill()
            b.wait()
    print("| run | status | misrouted at the supervisor | bad messages | warnings | "
          "episodes.jsonl as zuav sim's |\n|---|---|---|---|---|---|")
    for i, r in enumerate(rows, 1):
        mis = ", ".join(f"{k} {n}" for k, n in r["misrouted"].items()) or "0"
        print(f"| {i} | {r['status']} (exit {r['rc']}) | {mis} | {r['bad']} | {r['warnings']} "
              f"| {'yes' if r['episodes'] == want else 'NO'} |")
    n = sum(bool(r["misrouted"]) for r in rows)
    print(f"\n{n} of {runs} runs (two freezes each) had a payload misrouted to the "
          "supervisor")


def main() -> None:
    print(f"# faults and checkpoints ({os.cpu_count()} cores)\n")
    if sys.argv[1:] == ["supervisor"]:
        return print_supervisor()
    if sys.argv[1:] == ["checkpoint"]:
        return print_checkpoint()
    if sys.argv[1:2] == ["freeze"]:
        return print_freeze(int(sys.argv[2]) if len(sys.argv) > 2 else 10)
    with tempfile.TemporaryDirectory() as tmp:
        rows = [one_fault(sig, Path(tmp)) for sig in (signal.SIGKILL, signal.SIGSTOP)]
    print("| fault | detected after | restarted after | rejoined after | ticks its UAV hovered |")
    print("|---|---|---|---|---|")
    for r in rows:
        print(f"| {r['signal']} | {r['detect_ms']:.0f} ms | {r['restart_ms']:.0f} ms "
              f"| {r['rejoin_ms']:.0f} ms | {r['ticks_lost']} |")
    print()
    print_checkpoint()
    print()
    print_supervisor()


def print_supervisor() -> None:
    with tempfile.TemporaryDirectory() as tmp:
        r = supervisor_fault(Path(tmp))
    print("| SIGKILL of the supervisor | after the signal |\n|---|---|")
    print(f"| new supervisor started | {r['new_ms']:.0f} ms |")
    print(f"| recording again | {r['recording_ms']:.0f} ms |")
    print(f"| adopted (episode lines, checkpoints, agents) | {r['adopted_ms']:.0f} ms |")
    print(f"\nticks missing from the recording: {r['ticks_missing']}; missed actions: "
          f"{r['missed_actions']}; episodes written: {r['episodes']}")


if __name__ == "__main__":
    main()
