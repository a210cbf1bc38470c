#!/usr/bin/env python3
"""Benchmark: what a flood of forged messages costs a `zuav up` run, and each refusal.

1. In process: the CPU time of one refusal, by how it is refused (`Identity.admit` and
   `Identity.open`): a payload with no tag that can be right (a sender without
   credentials), a forged signature under a good tag (within the signer's budget, and
   past it), and for comparison one good signature check.
2. Three `zuav up` runs of the same fleet (6 UAVs, 4 episodes of 200 steps, clusters),
   each compared with `zuav sim` of the same settings:
     quiet    no attack;
     rogue    a Zenoh session without credentials sends 20,000 `Control` "stop"
              messages in 10 s (2,000 a second) with random signature and tag bytes,
              once the first episode is done;
     holder   a session holding UAV 1's credentials file sends as many: forged `Control`
              "stop" messages "from the env" with a tag for every other node (made under
              the keys it holds), and stops signed by itself (not its kind to send).
   For each: whether the episode lines equal sim's (the drop counters aside), the
   refusals counted (run.json `bad_messages` and the episode lines'), and the CPU time
   of every process of the run (the launcher's waited-for descendants), against quiet's.

    nice -n 10 python scripts/bench_flood.py [--n 20000] [--seconds 10]

Prints Markdown (docs/performance.md, "Refusals and floods").
"""

from __future__ import annotations

import argparse
import json
import os
import resource
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

import zenoh  # noqa: E402
from bench_identity import per_call  # noqa: E402  (scripts/ is this script's own folder)

from zuav.mesh import identity, keys  # noqa: E402
from zuav.mesh.codec import encode  # noqa: E402
from zuav.mesh.identity import ENV, Refused  # noqa: E402
from zuav.mesh.messages import Control  # noqa: E402
from zuav.mesh.session import make_config  # noqa: E402
from zuav.nodes.launcher import free_port  # noqa: E402

RUN = ["--uavs", "6", "--episodes", "4", "--steps", "200", "--scenario", "clusters",
       "--seed", "3"]
BENCH_RUN = "20261223-120000-f100d0"


def refused(fn: Any) -> Any:
    def call() -> None:
        try:
            fn()
        except Refused:
            pass
    return call


def junk(body: bytes, to: list[int]) -> bytes:
    """A stop "from the env" by a sender without credentials: random bytes for its
    signature and tags."""
    entries = b"".join(c.to_bytes(4, "big") + os.urandom(16) for c in to)
    return (body + ENV.to_bytes(4, "big") + os.urandom(64) + entries
            + len(to).to_bytes(2, "big") + identity.SIGNED)


def held(holder: identity.Identity, key: str, body: bytes, to: list[int]) -> bytes:
    """A stop "from the env" by the holder of a UAV's credentials: tags under the keys
    it holds (its pair key with each receiver), a random signature."""
    d = identity._digest(key.encode(), ENV.to_bytes(4, "big"), body)
    entries = b"".join(
        c.to_bytes(4, "big") + identity._tag(identity.directed(
            holder.pair_with(c) or b"\0" * 32, ENV, c), d) for c in to)
    return (body + ENV.to_bytes(4, "big") + os.urandom(64) + entries
            + len(to).to_bytes(2, "big") + identity.SIGNED)


def micro(n: int) -> None:
    creds = identity.generate(BENCH_RUN, 10)
    agent, env = creds["uav/3"], creds["env"]
    key = keys.control(BENCH_RUN)
    body = encode(Control(run=BENCH_RUN, command="stop", reason="forged"))
    payloads = [junk(body, list(range(10))) for _ in range(64)]
    i = [0]

    def no_credentials() -> None:
        i[0] += 1
        agent.admit(key, payloads[i[0] % 64])

    k = identity.directed(agent.pair_with(ENV), ENV, 3)  # agent 3's own file, stolen
    d = identity._digest(key.encode(), ENV.to_bytes(4, "big"), body)
    # The worst a forger can do: a well-formed signature (one the env made of another
    # payload, seen on the mesh), which the check must compute in full to refuse.
    seen_sig = env._sk.sign(b"another payload")
    forged = body + ENV.to_bytes(4, "big") + seen_sig + (3).to_bytes(4, "big") + \
        identity._tag(k, d) + (1).to_bytes(2, "big") + identity.SIGNED
    victim = identity.Identity(BENCH_RUN, "uav/3", agent._sk, agent.roster, None,
                               agent._pairs)  # agent 3 again, with a budget of its own

    def within_budget() -> None:  # a budget that never runs out
        victim.budget = identity._Budget(rate=1e9)
        victim.open(key, forged)

    spent = identity.Identity(BENCH_RUN, "uav/3", agent._sk, agent.roster, None,
                              agent._pairs)
    spent.budget = identity._Budget(rate=1.0, clock=lambda: 1.0)
    spent.budget.charge(ENV)
    try:
        spent.open(key, forged)
        raise SystemExit("the spent budget let a forged signature through")
    except Refused as e:
        assert e.reason == "over_budget", e.reason
    try:
        victim.open(key, forged)
    except Refused as e:
        assert e.reason == "bad_signature", e.reason

    good = [env.seal(key, body + i.to_bytes(4, "big"), [3]) for i in range(n * 5 + 10)]
    j = [0]

    def good_check() -> None:
        j[0] += 1
        agent.open(key, good[j[0]])

    print("| refusal | CPU per message (us) |")
    print("| --- | ---: |")
    print(f"| no credentials: no right tag (`bad_tag`, before any signature check) | "
          f"{per_call(refused(no_credentials), n):.1f} |")
    print(f"| a good tag, a well-formed forged signature (`bad_signature`, within the budget) | "
          f"{per_call(refused(within_budget), max(n // 10, 50)):.1f} |")
    print(f"| the same past the signer's budget (`over_budget`) | "
          f"{per_call(refused(lambda: spent.open(key, forged)), n):.1f} |")
    print(f"| for comparison: a good Obs-sized payload, signature checked | "
          f"{per_call(good_check, n):.1f} |")


def child_cpu() -> float:
    r = resource.getrusage(resource.RUSAGE_CHILDREN)
    return r.ru_utime + r.ru_stime


def lines(path: Path) -> list[dict[str, Any]]:
    return [{k: v for k, v in json.loads(x).items() if k != "bad_messages"}
            for x in path.read_text().splitlines() if x.strip()]


def sim_lines(out: Path) -> list[dict[str, Any]]:
    subprocess.run([sys.executable, "-m", "zuav", "sim", "--out", str(out), "--quiet",
                    *RUN], check=True, stdin=subprocess.DEVNULL)
    return lines(out / "episodes.jsonl")


def flood(attack: str, out: Path, n: int, seconds: float) -> dict[str, Any]:
    port = free_port()
    cmd = [sys.executable, "-m", "zuav", "up", "--out", str(out), "--port", str(port),
           "--quiet", *RUN]
    before = child_cpu()
    t0 = time.monotonic()
    proc = subprocess.Popen(cmd, stdin=subprocess.DEVNULL, stdout=subprocess.DEVNULL,
                            stderr=subprocess.DEVNULL, start_new_session=True)
    sent = 0
    try:
        if attack != "quiet":
            ep = out / "episodes.jsonl"
            while not (ep.exists() and ep.read_text().strip()):
                if proc.poll() is not None:
                    raise SystemExit(f"zuav up ended before its first episode ({attack})")
                time.sleep(0.05)
            meta = json.loads((out / "run.json").read_text())
            run, uavs = meta["run"], 6
            key = keys.control(run)
            body = encode(Control(run=run, command="stop", reason="forged"))
            others = [identity.SUPERVISOR, *range(uavs)]
            holder = identity.load(out / "keys" / "uav-1.key") if attack == "holder" else None
            conf = make_config("peer", listen=["tcp/127.0.0.1:0"],
                               connect=[meta["endpoints"]["router"]], scouting_delay_ms=0)
            with zenoh.open(conf) as s:
                pub = s.declare_publisher(key, congestion_control=zenoh.CongestionControl.DROP)
                deadline = time.monotonic() + 5.0
                while not pub.matching_status.matching and time.monotonic() < deadline:
                    time.sleep(0.05)
                batch = max(1, n // int(seconds * 20))
                start = time.monotonic()
                while sent < n and proc.poll() is None:
                    for _ in range(batch):
                        if holder is None:
                            p = junk(body, others)
                        elif sent % 2:
                            p = held(holder, key, body, [c for c in others if c != 1])
                        else:
                            p = holder.seal(key, body)  # its own: not its kind to send
                        pub.put(p)
                        sent += 1
                    time.sleep(max(0.0, start + sent / n * seconds - time.monotonic()))
                pub.undeclare()
        rc = proc.wait(timeout=1800)
    finally:
        if proc.poll() is None:
            os.killpg(proc.pid, 9)
            proc.wait()
    meta = json.loads((out / "run.json").read_text())
    raw = [json.loads(x) for x in (out / "episodes.jsonl").read_text().splitlines()]
    return {"attack": attack, "rc": rc, "status": meta.get("status"), "sent": sent,
            "cpu_s": child_cpu() - before, "wall_s": time.monotonic() - t0,
            "bad": meta.get("bad_messages") or {},
            "env_bad": sum(x.get("bad_messages", 0) for x in raw),
            "missed": sum(x.get("missed_actions", 0) for x in raw),
            "lines": lines(out / "episodes.jsonl")}


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--n", type=int, default=20000, help="messages per flood")
    ap.add_argument("--seconds", type=float, default=10.0, help="how long a flood lasts")
    ap.add_argument("--micro", type=int, default=5000, help="calls per micro round")
    ap.add_argument("--micro-only", action="store_true", help="only part 1")
    a = ap.parse_args()
    micro(a.micro)
    if a.micro_only:
        return
    print()
    with tempfile.TemporaryDirectory(prefix="zuav-flood-") as tmp:
        ref = sim_lines(Path(tmp) / "sim")
        results = [flood(x, Path(tmp) / x, a.n, a.seconds) for x in ("quiet", "rogue", "holder")]
    quiet = results[0]["cpu_s"]
    print("| run | sent | status | equals sim | missed actions | refusals counted | "
          "CPU of the run (s) | over quiet (s) | wall (s) |")
    print("| --- | ---: | --- | --- | ---: | --- | ---: | ---: | ---: |")
    for r in results:
        counted = ", ".join(f"{k} {v}" for k, v in sorted(r["bad"].items())) or "none"
        print(f"| {r['attack']} | {r['sent']} | {r['status']} | "
              f"{'yes' if r['lines'] == ref else 'NO'} | {r['missed']} | {counted} | "
              f"{r['cpu_s']:.1f} | {r['cpu_s'] - quiet:+.1f} | {r['wall_s']:.0f} |")


if __name__ == "__main__":
    main()
