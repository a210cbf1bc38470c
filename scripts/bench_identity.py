"""CPU cost of sealing and checking zuav's mesh messages (zuav.mesh.identity).

    nice -n 10 python scripts/bench_identity.py [--n 2000]

For each message, CPU time (time.process_time) per seal as its publisher makes it
(`Identity.sealer`; a beacon `seal_to` 3 receivers) and per `Identity.open` at one
receiver (the rule lookup, its tag, the Ed25519 check where the kind is signed), the
median of 5 rounds of `--n` calls; and what that adds per tick for a 10-UAV fleet in
which each agent hears 3 neighbours' beacons. Prints a Markdown table
(docs/performance.md).
"""

from __future__ import annotations

import argparse
import statistics
import time

import numpy as np

from zuav.mesh import identity, keys
from zuav.mesh.codec import decode, encode
from zuav.mesh.messages import Action, Beacon, Obs, WorldState

RUN = "20261216-091539-2d4823"


def per_call(fn, n: int) -> float:
    rounds = []
    for _ in range(5):
        t = time.process_time()
        for _ in range(n):
            fn()
        rounds.append((time.process_time() - t) / n)
    return statistics.median(rounds) * 1e6


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--n", type=int, default=2000)
    n = ap.parse_args().n
    creds = identity.generate(RUN, 10)
    env, uav = creds["env"], creds["uav/3"]
    rng = np.random.default_rng(0)
    world = lambda m: WorldState(  # noqa: E731
        run=RUN, episode=0, tick=5, uav_xy=rng.random((10, 2)) * 1000,
        connected=np.arange(10), energy=rng.random(10), bits=rng.random(10),
        battery=rng.random(10), users=m, connected_total=50, missed=[],
        user_ids=np.arange(m) if m else None,
        user_xy=(rng.random((m, 2)) * 1000).astype(np.float32) if m else None)
    obs = Obs(run=RUN, episode=0, tick=5, uav=3, x=100.0, y=200.0, h=100.0, connected=12,
              energy=3.5, users=300, battery=1e5, last=False, terminal=False,
              deadline_ms=2000.0, expect=[1, 2, 4], covered=20, fairness=0.5,
              live=[0, 1, 2, 4, 5, 6, 7, 8, 9])
    action = Action(run=RUN, episode=0, tick=5, uav=3, dx=20.0, dy=0.0, action=1)
    beacon = Beacon(run=RUN, episode=0, tick=5, uav=3, x=10.0, y=10.0, connected=12,
                    energy=3.5, neighbourhood=40)
    cases = [
        ("Obs", keys.obs(RUN, 3), encode(obs), env, uav, Obs),
        ("Action", keys.action(RUN, 3), encode(action), uav, env, Action),
        ("Beacon", keys.beacon(RUN, 0, 0, 3), encode(beacon), uav, creds["uav/4"], Beacon),
        ("WorldState, static users", keys.world(RUN), encode(world(0)), env, creds["supervisor"],
         WorldState),
        ("WorldState, 1000 moving users", keys.world(RUN), encode(world(1000)), env,
         creds["supervisor"], WorldState),
    ]
    print("| message | bytes | seal (us) | check (us) | decode alone (us) |")
    print("|---|---:|---:|---:|---:|")
    cost = {}
    def fresh_open(receiver: identity.Identity, key: str, payload: bytes) -> None:
        receiver._taken.clear()  # a node takes a payload once: forget it, to time it again
        receiver.open(key, payload)

    for name, key, body, sender, receiver, cls in cases:
        seal = (sender.sealer(key) if cls is not Beacon else
                lambda b, k=key, s=sender: s.seal_to(k, b, [2, 4, 5]))
        payload = seal(body)
        assert receiver.open(key, payload) == body
        s = per_call(lambda: seal(body), n)  # noqa: B023 - called at once, in this iteration
        c = per_call(lambda: fresh_open(receiver, key, payload), n)  # noqa: B023 - called at once, in this iteration
        d = per_call(lambda: decode(body, cls, key, run=RUN), n)  # noqa: B023 - called at once, in this iteration
        cost[name] = (s, c)
        print(f"| {name} | {len(payload)} | {s:.0f} | {c:.0f} | {d:.0f} |")
    obs, act, bcn, wld = (cost["Obs"], cost["Action"], cost["Beacon"],
                          cost["WorldState, static users"])
    env_tick = 10 * obs[0] + wld[0] + 10 * act[1]
    agent_tick = obs[1] + bcn[0] + 3 * bcn[1] + act[0]
    sup_tick = wld[1] + 10 * act[1]
    print(f"\nPer tick, 10 UAVs, 3 beacons heard each: env {env_tick / 1000:.2f} ms, "
          f"each agent {agent_tick / 1000:.2f} ms, supervisor {sup_tick / 1000:.2f} ms, "
          f"all {(env_tick + 10 * agent_tick + sup_tick) / 1000:.2f} ms of CPU")


if __name__ == "__main__":
    main()
