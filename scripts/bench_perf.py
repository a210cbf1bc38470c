#!/usr/bin/env python3
"""Benchmark: where a greedy `zuav up` fleet's CPU goes, by library and by thread.

`scripts/bench_mesh.py --greedy-only` gives a tick's CPU per kind of process (from
/proc); this script says what that CPU is made of. It starts a greedy 10-UAV `zuav up`
(the `clusters` scenario), lets it fly `--warm` seconds, then for `--seconds` samples
every process of the run with perf(1) (`perf record -F 997`, user and kernel code) and
counts their context switches (`perf stat`), and stops the run. The ticks of that window
are counted afterwards from the run's recording, not by a session of the script's own:
one more session in the run (a subscriber of the world states) changes what is measured
(docs/performance.md section 7). It prints:
- the share of the samples in each library: the Python interpreter (libpython), the
  kernel, Zenoh's Rust, numpy, libc, libsodium (Ed25519), the hashes, msgpack, the rest;
- the share of each kind of thread (the agents' Python threads, their Zenoh receiving
  threads, the env's, ...) and, in it, the interpreter's, the kernel's and Zenoh's;
- CPU ms per tick (user and system, /proc, every thread of the run) and context
  switches per tick over the same window.

Needs perf(1) allowed to sample the user's own processes (`perf_event_paranoid` 2 or
lower). It measures the tree `python -m zuav` imports (PYTHONPATH first).

    python scripts/bench_perf.py                  # 10 UAVs, 5 s sampled
    python scripts/bench_perf.py --uavs 25 --seconds 10
    python scripts/bench_perf.py --no-profile --runs 4   # only CPU and switches a tick

With `--no-profile` nothing samples the run (perf's sampling costs CPU of its own): each
of `--runs` runs prints one line, its ticks/s, CPU and context switches a tick, for an
A/B of two trees (PYTHONPATH=TREE picks the code the run uses).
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
from collections.abc import Iterable, Iterator
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

from bench_mesh import CLK_TCK, ZENOH_THREAD, cmdline, role  # noqa: E402
from mcap.reader import make_reader  # noqa: E402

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


def tasks(pids: Iterable[int]) -> Iterator[tuple[int, str]]:
    """(process, thread id) of every thread of `pids` now."""
    for pid in pids:
        try:
            tids = os.listdir(f"/proc/{pid}/task")
        except OSError:
            continue
        for tid in tids:
            yield pid, tid


def threads_of(pids: dict[int, str]) -> dict[int, tuple[str, str]]:
    """Thread id -> (kind of process, kind of thread: a Zenoh runtime's name, or
    "Python" for the process's own threads) of every thread of `pids` now."""
    out = {}
    for pid, tid in tasks(pids):
        try:
            with open(f"/proc/{pid}/task/{tid}/comm") as f:
                comm = f.read().strip()
        except OSError:
            continue
        zenoh_rt = ZENOH_THREAD.fullmatch(comm)
        out[int(tid)] = (role(pids[pid]), f"Zenoh {zenoh_rt.group(1)}" if zenoh_rt else "Python")
    return out


def cpu_of(pids: Iterable[int]) -> tuple[float, float]:
    """(user, system) seconds of every thread of `pids`."""
    user = system = 0.0
    for pid, tid in tasks(pids):
        try:
            with open(f"/proc/{pid}/task/{tid}/stat") as f:
                rest = f.read().rsplit(")", 1)[1].split()
        except OSError:
            continue
        user, system = user + int(rest[11]) / CLK_TCK, system + int(rest[12]) / CLK_TCK
    return user, system


def profile(uavs: int, seconds: float, warm_s: float, sampled: bool = True) -> None:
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
            tids, window, user, system, switches = sample(
                up, out, seconds, warm_s, Path(tmp) / "perf.data", sampled)
        finally:
            os.killpg(up.pid, signal.SIGINT)
            try:
                up.wait(timeout=60)
            except subprocess.TimeoutExpired:
                os.killpg(up.pid, signal.SIGKILL)
                up.wait()
        with open(out / "recording.mcap", "rb") as f:
            ticks = sum(1 for _, _, m in make_reader(f).iter_messages(topics=["/world"])
                        if window[0] <= m.log_time <= window[1])
        if ticks == 0:
            raise SystemExit("bench_perf: no tick in the window (raise --warm)")
        if sampled:
            report(tids, ticks, user, system, switches, Path(tmp) / "perf.data")
        else:
            print(f"| {ticks / seconds:.1f} | {1000 * (user + system) / ticks:.2f} | "
                  f"{1000 * system / ticks:.2f} | {switches / ticks:.0f} | "
                  f"{os.getloadavg()[0]:.1f} |", flush=True)


def sample(up: subprocess.Popen, out: Path, seconds: float, warm_s: float, data: Path,
           sampled: bool = True
           ) -> tuple[dict[int, tuple[str, str]], tuple[int, int], float, float, int]:
    """Sample the run's processes `warm_s` after the env has joined (with perf record
    unless not `sampled`): (threads, the window in Unix ns, user s, system s, context
    switches)."""
    deadline = time.monotonic() + 300
    while True:
        if up.poll() is not None or time.monotonic() > deadline:
            raise SystemExit("bench_perf: zuav up did not start")
        try:
            if json.loads((out / "run.json").read_text()).get("endpoints"):
                break
        except (OSError, ValueError):
            pass
        time.sleep(0.2)
    time.sleep(warm_s)
    if up.poll() is not None:
        raise SystemExit("bench_perf: the run ended before the window")
    pids = {p: cmdline(p) for p in [up.pid, *group_members(up.pid)]}
    pids = {p: "up (launcher)" if p == up.pid else n for p, n in pids.items()}
    tids = threads_of(pids)
    which = ",".join(map(str, pids))
    stat = subprocess.Popen(["perf", "stat", "-x,", "-e", "context-switches", "-p", which,
                             "--", "sleep", str(seconds)],
                            stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
    (u0, s0), t0 = cpu_of(pids), time.time_ns()
    if sampled:
        subprocess.run(["perf", "record", "-q", "-F", "997", "-o", str(data), "-p", which,
                        "--", "sleep", str(seconds)], stdout=subprocess.DEVNULL,
                       stderr=subprocess.DEVNULL, check=True)
    _, err = stat.communicate()
    (u1, s1), t1 = cpu_of(pids), time.time_ns()
    switches = sum(int(line.split(",")[0]) for line in err.splitlines()
                   if line.split(",")[0].isdigit())
    return tids, (t0, t1), u1 - u0, s1 - s0, switches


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
    ap.add_argument("--warm", type=float, default=5.0,
                    help="seconds the run flies, once the env is up, before the window")
    ap.add_argument("--no-profile", action="store_true",
                    help="only ticks/s, CPU and context switches a tick (no perf record)")
    ap.add_argument("--runs", type=int, default=1, help="with --no-profile: how many runs")
    a = ap.parse_args()
    if a.no_profile:
        print(f"# greedy zuav up, {a.uavs} UAVs, {a.seconds:g} s after {a.warm:g} s; code: "
              + subprocess.run([sys.executable, "-c", "import zuav; print(zuav.__file__)"],
                               capture_output=True, text=True,
                               cwd=tempfile.gettempdir()).stdout.strip() + "\n")
        print("| ticks/s | CPU ms / tick | of which system | context switches / tick | load |\n"
              "|---:|---:|---:|---:|---:|")
        for _ in range(a.runs):
            profile(a.uavs, a.seconds, a.warm, sampled=False)
        return
    profile(a.uavs, a.seconds, a.warm)


if __name__ == "__main__":
    main()
