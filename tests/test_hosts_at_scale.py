"""A fleet across three hosts with a router per host (deploy/README.md, "Many agents on
a host"): network namespaces ``a``, ``b`` and ``c`` in a star around ``a``
(tests/netns.py), 10 agents on each. Host A runs `zuav up` with its 10 agents (clients
of its env); B and C each run `zuav router` joined to A, and their 10 agents as clients
of that router: one link per agent, one per host to A. The run completes and writes
`zuav sim`'s episodes byte for byte.
"""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pytest
from meshrun import sim, wait_for
from netns import hosts, skip_reason

pytestmark = pytest.mark.slow

_why = skip_reason()
if _why is not None:
    pytest.skip(_why, allow_module_level=True)

ZUAV = [sys.executable, "-m", "zuav"]
PORT, ENV_PORT, HOST_ROUTER = 7447, 7448, "tcp/127.0.0.1:7447"
PER_HOST = 10
RUN = ["--uavs", str(3 * PER_HOST), "--episodes", "1", "--steps", "20",
       "--scenario", "clusters", "--set", "world.width=5000.0",
       "--set", "world.height=5000.0", "--set", "scenario.users=1500", "--greedy",
       # 30 processes starting at once on two shared cores: a lease that load cannot break.
       "--set", "mesh.lease_ms=5000", "--set", "mesh.deadline_ms=20000",
       "--set", "mesh.beacon_wait_ms=10000", "--set", "mesh.start_timeout_s=600"]
RUN_S = 600.0
"""The longest the run may take on a loaded machine."""


def start(net, host: str, cmd: list[str], err: Path) -> subprocess.Popen:
    with open(err, "wb") as f:  # a file, not a pipe nobody reads
        return net.start(host, cmd, stdout=subprocess.DEVNULL, stderr=f)


def test_three_hosts_with_a_router_each_equal_sim(tmp_path: Path) -> None:
    out = tmp_path / "up"
    with hosts("a", "b", "c") as net:
        up = start(net, "a", [*ZUAV, "up", "--out", str(out), "--quiet", "--listen-host",
                              "0.0.0.0", "--port", str(PORT), "--env-port", str(ENV_PORT),
                              "--local-agents", f"0-{PER_HOST - 1}", *RUN],
                   tmp_path / "up.err")
        run_id = wait_for(lambda: json.loads((out / "run.json").read_text()).get("run")
                          if (out / "run.json").exists() else None, 120, "run.json")
        agents = {}
        for k, host in enumerate(("b", "c"), start=1):
            a = net.hub_addr[host]
            start(net, host, [*ZUAV, "router", "--listen", HOST_ROUTER, "--connect",
                              f"tcp/{a}:{PORT}", "--connect", f"tcp/{a}:{ENV_PORT}",
                              "--lease-ms", "5000"], tmp_path / f"router-{host}.err")
            for j in range(k * PER_HOST, (k + 1) * PER_HOST):
                key = tmp_path / f"uav-{j}.key"
                subprocess.run([*ZUAV, "keys", "--run-dir", str(out), "--uav", str(j),
                                "--out", str(key)], check=True, capture_output=True,
                               timeout=120)
                agents[j] = start(net, host, [
                    *ZUAV, "agent", "--run", run_id, "--uav", str(j), "--key", str(key),
                    "--client", "--connect", HOST_ROUTER, "--lease-ms", "5000",
                    "--no-torch"], tmp_path / f"agent-{j}.err")
        try:
            up.wait(timeout=RUN_S)
        except subprocess.TimeoutExpired:
            raise AssertionError((tmp_path / "up.err").read_text()[-3000:]) from None
        assert up.returncode == 0, (tmp_path / "up.err").read_text()[-3000:]
        for j, p in agents.items():
            p.wait(timeout=60)
            assert p.returncode == 0, (tmp_path / f"agent-{j}.err").read_text()[-2000:]
    meta = json.loads((out / "run.json").read_text())
    assert meta["status"] == "complete" and meta["bad_messages"] == {}, meta
    lines = [json.loads(x) for x in (out / "episodes.jsonl").read_text().splitlines()]
    assert lines[0]["missed_actions"] == 0
    assert (out / "episodes.jsonl").read_bytes() == \
        (sim(tmp_path / "sim", *RUN) and (tmp_path / "sim" / "episodes.jsonl").read_bytes())
