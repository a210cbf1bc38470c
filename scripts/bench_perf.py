#!/usr/bin/env python3
"""Benchmark: where a greedy `zuav up` fleet's CPU goes, by library and by thread.

`scripts/bench_mesh.py --greedy-only` gives a tick's CPU per kind of process (from
/proc); this script says what that CPU is made of. It starts a greedy 10-UAV `zuav up`
(the `clusters` scenario), waits until it has flown `--warm` ticks, then for `--seconds`
samples every process of the run with perf(1) (`perf record -F 997`, user and kernel
code) and counts their context switches (`perf stat`), and stops the run. It prints:
- the share of the samples in each library: the Python interpreter (libpython), the
  kernel, Zenoh's Rust, numpy, libc, libsodium (Ed25519), the hashes, msgpack, the rest;
- the share of each kind of thread (the agents' Python threads, their Zenoh receiving
  threads, the env's, ...) and, in it, the interpreter's, the kernel's and Zenoh's;
- CPU ms per tick (user and system, /proc, every thread of the run) and context
  switches per tick over the same window, the ticks counted from the world states.

Needs perf(1) allowed to sample the user's own processes (`perf_event_paranoid` 2 or
lower). It measures the tree `python -m zuav` imports (PYTHONPATH first).

    python scripts/bench_perf.py                  # 10 UAVs, 5 s sampled
    python scripts/bench_perf.py --uavs 25 --seconds 10
"""

from __future__ import annotations

import argparse
import collections
import json
import os
import re
import shutil
import signal
import subprocess
import sys
import tempfile
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

import zenoh  # noqa: E402
from bench_mesh import CLK_TCK, ZENOH_THREAD, cmdline, role  # noqa: E402

from zuav.mesh import keys  # noqa: E402
from zuav.mesh.session import make_config  # noqa: E402
from zuav.nodes.launcher import free_port  # noqa: E402
from zuav.nodes.procgroup import group_members  # noqa: E402

LIBRARIES = (("Python interpreter", r"libpython"), ("kernel", r"\[kernel"),
             ("Zenoh", r"zenoh"), ("numpy", r"_multiarray|openblas|numpy"),
             ("libc", r"libc\.so|libm\.so|ld-linux"), ("libsodium (Ed25519)", r"_sodium"),
             ("hashes", r"_blake2|_hashlib|libcrypto"), ("msgpack", r"msgpack"))
"""How a sample's shared object is named in the tables: the first pattern it matches."""
REPORT_LINE = re.compile(r"\s*([\d.]+)%\s+(\d+):.*?\s{2,}(\S.*?)\s*$")
"""A row of `perf report --sort pid,dso`: share, thread id (and name), shared object."""


def library(dso: str) -> str:
    return next((name for name, pattern in LIBRARIES if re.search(pattern, dso)), "other")


def threads_of(pids: dict[int, str]) -> dict[int, tuple[str, str]]:
    """Thread id -> (kind of process, kind of thread: a Zenoh runtime's name, or
    "Python" for the process's own threads) of every thread of `pids` now."""
    out = {}
    for pid, name in pids.items():
        try:
            tids = os.listdir(f"/proc/{pid}/task")
        except OSError:
            continue
        for tid in tids:
            try:
                with open(f"/proc/{pid}/task/{tid}/comm") as f:
                    comm = f.read().strip()
            except OSError:
                continue
            zenoh_rt = ZENOH_THREAD.fullmatch(comm)
            out[int(tid)] = (role(name), f"Zenoh {zenoh_rt.group(1)}" if zenoh_rt else "Python")
    return out


def cpu_of(tids: dict[int, tuple[str, str]], pids: list[int]) -> tuple[float, float]:
    """(user, system) seconds of every thread of `pids`."""
    user = system = 0.0
    for pid in pids:
        try:
            tasks = os.listdir(f"/proc/{pid}/task")
        except OSError:
            continue
        for tid in tasks:
            try:
                with open(f"/proc/{pid}/task/{tid}/stat") as f:
                    rest = f.read().rsplit(")", 1)[1].split()
            except OSError:
                continue
            user, system = user + int(rest[11]) / CLK_TCK, system + int(rest[12]) / CLK_TCK
    return user, system


def profile(uavs: int, seconds: float, warm: int) -> None:
    if shutil.which("perf") is None:
        raise SystemExit("bench_perf: perf(1) is not installed")
    with tempfile.TemporaryDirectory() as tmp:
        out = Path(tmp) / "run"
        cmd = [sys.executable, "-m", "zuav", "up", "--uavs", str(uavs), "--episodes", "1",
               "--steps", "100000", "--scenario", "clusters", "--greedy", "--quiet",
               "--out", str(out), "--port", str(free_port())]
        up = subprocess.Popen(cmd, stdin=subprocess.DEVNULL, stdout=subprocess.DEVNULL,
                              stderr=subprocess.DEVNULL, start_new_session=True, cwd=tmp)
        try:
            measured = sample(up, out, seconds, warm, Path(tmp) / "perf.data")
        finally:
            os.killpg(up.pid, signal.SIGINT)
            try:
                up.wait(timeout=60)
            except subprocess.TimeoutExpired:
                os.killpg(up.pid, signal.SIGKILL)
                up.wait()
        report(*measured, Path(tmp) / "perf.data")


def sample(up: subprocess.Popen, out: Path, seconds: float, warm: int,
           data: Path) -> tuple[dict[int, tuple[str, str]], int, float, float, int]:
    """Sample the run's processes once it has flown `warm` ticks: (threads, ticks in the
    window, user s, system s, context switches)."""
    deadline = time.monotonic() + 300
    meta: dict = {}
    while not meta.get("endpoints"):
        if up.poll() is not None or time.monotonic() > deadline:
            raise SystemExit("bench_perf: zuav up did not start")
        time.sleep(0.2)
        try:
            meta = json.loads((out / "run.json").read_text())
        except (OSError, ValueError):
            pass
    ticks = [0]
    conf = make_config("peer", connect=[meta["endpoints"]["router"], meta["endpoints"]["env"]],
                       listen=["tcp/127.0.0.1:0"], scouting_delay_ms=0)
    with zenoh.open(conf) as s:
        sub = s.declare_subscriber(keys.world(meta["run"]),
                                   lambda _: ticks.__setitem__(0, ticks[0] + 1))
        while ticks[0] < warm:
            if up.poll() is not None or time.monotonic() > deadline:
                raise SystemExit("bench_perf: the run did not fly")
            time.sleep(0.1)
        pids = {p: cmdline(p) for p in [up.pid, *group_members(up.pid)]}
        pids = {p: "up (launcher)" if p == up.pid else n for p, n in pids.items()}
        tids = threads_of(pids)
        which = ",".join(map(str, pids))
        stat = subprocess.Popen(["perf", "stat", "-x,", "-e", "context-switches", "-p", which,
                                 "--", "sleep", str(seconds)],
                                stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
        u0, s0, t0 = *cpu_of(tids, list(pids)), ticks[0]
        subprocess.run(["perf", "record", "-q", "-F", "997", "-o", str(data), "-p", which,
                        "--", "sleep", str(seconds)], stdout=subprocess.DEVNULL,
                       stderr=subprocess.DEVNULL, check=True)
        u1, s1, t1 = *cpu_of(tids, list(pids)), ticks[0]
        switches = sum(int(line.split(",")[0]) for line in stat.communicate()[1].splitlines()
                       if line.split(",")[0].isdigit())
        sub.undeclare()
    return tids, t1 - t0, u1 - u0, s1 - s0, switches


def report(tids: dict[int, tuple[str, str]], ticks: int, user: float, system: float,
           switches: int, data: Path) -> None:
    text = subprocess.run(["perf", "report", "-i", str(data), "--no-children", "--stdio",
                           "-g", "none", "--sort", "pid,dso"],
                          capture_output=True, text=True, check=True).stdout
    by_lib: collections.Counter[str] = collections.Counter()
    by_thread: dict[tuple[str, str], collections.Counter[str]] = collections.defaultdict(
        collections.Counter)
    for line in text.splitlines():
        m = REPORT_LINE.match(line)
        if m is None:
            continue
        share, tid, lib = float(m.group(1)), int(m.group(2)), library(m.group(3))
        by_lib[lib] += share
        by_thread[tids.get(tid, ("other", "?"))][lib] += share
    if ticks == 0:
        raise SystemExit("bench_perf: no tick in the window")
    print(f"# {ticks} ticks sampled; load {os.getloadavg()[0]:.1f}\n")
    print(f"CPU {1000 * (user + system) / ticks:.2f} ms a tick (user {1000 * user / ticks:.2f}, "
          f"system {1000 * system / ticks:.2f}); {switches / ticks:.0f} context switches a "
          "tick\n")
    print("| library | share of the samples |\n|---|---:|")
    for lib, share in by_lib.most_common():
        print(f"| {lib} | {share:.1f} % |")
    print("\n| process | thread | share | of which interpreter | kernel | Zenoh |\n"
          "|---|---|---:|---:|---:|---:|")
    rows = sorted(by_thread.items(), key=lambda kv: -sum(kv[1].values()))
    for (proc, kind), libs in rows:
        total = sum(libs.values())
        if total >= 0.5:
            print(f"| {proc} | {kind} | {total:.1f} % | {libs['Python interpreter']:.1f} % "
                  f"| {libs['kernel']:.1f} % | {libs['Zenoh']:.1f} % |")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--uavs", type=int, default=10)
    ap.add_argument("--seconds", type=float, default=5.0, help="how long perf samples")
    ap.add_argument("--warm", type=int, default=300, help="ticks flown before it samples")
    a = ap.parse_args()
    profile(a.uavs, a.seconds, a.warm)


if __name__ == "__main__":
    main()
