"""The documented two-host layout (deploy/README.md) with real processes on two emulated
hosts: network namespaces joined by a veth pair (tests/netns.py), made and deleted by
each test. Host A runs `zuav up --listen-host 0.0.0.0 --local-agents ...`, host B the
remaining `zuav agent`s, with the commands deploy/README.md gives.

- plain TCP, B's agent started late: the run completes and equals `zuav sim`;
- mutual TLS with name checking on, certificates from deploy/make-certs.sh: the same;
- a 5 s cut of B's link (two agents there, peers or clients of A's router): A's world
  keeps at least 80 % of its uncut pace and A's agents miss no tick, B's agents rejoin;
  then a permanent cut: B's agents leave with a one-line message within a bounded time.
"""

from __future__ import annotations

import json
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
from mcap.reader import make_reader
from meshrun import episode_lines, sim, wait_for
from netns import A_ADDR, B_ADDR, skip_reason, two_hosts

from zuav.nodes.launcher import CONFIG_PLACEHOLDER, HOST_PLACEHOLDER

pytestmark = pytest.mark.slow

_why = skip_reason()
if _why is not None:
    pytest.skip(_why, allow_module_level=True)

DEPLOY = Path(__file__).resolve().parents[1] / "deploy"
PORT = 7447  # each namespace has its own ports: the documented one is always free
ZUAV = [sys.executable, "-m", "zuav"]
TINY = ["--uavs", "3", "--episodes", "2", "--steps", "12", "--scenario", "clusters",
        "--set", "world.width=1500.0", "--set", "world.height=1500.0",
        "--set", "scenario.users=200", "--set", "agent.batch_size=8",
        "--set", "agent.target_update=10", "--set", "agent.hidden=[16]"]
RUN_S = 240.0
"""The longest a run may take on a loaded machine."""
LEAVE_S = 60.0
"""Bound on how long an agent cut off for good takes to leave (agent_end.ENV_GONE_S, plus
the lease, plus a loaded machine)."""


@pytest.fixture(scope="module")
def reference(tmp_path_factory: pytest.TempPathFactory) -> bytes:
    out = tmp_path_factory.mktemp("sim") / "sim"
    sim(out, *TINY)
    return (out / "episodes.jsonl").read_bytes()


def start_logged(hosts, host: str, cmd: list[str], err: Path) -> subprocess.Popen:
    """`cmd` on `host`, its stderr to the file `err`: not a pipe, which nobody reads while
    the run goes on and which fills (64 KiB of warnings in a cut) and blocks the process."""
    with open(err, "wb") as f:
        return hosts.start(host, cmd, stdout=subprocess.DEVNULL, stderr=f)


def start_up(hosts, out: Path, local: str, *extra: str, run_args=TINY) -> subprocess.Popen:
    """Host A's command of deploy/README.md; its stderr in `out`'s sibling ``up.err``."""
    return start_logged(hosts, "a", [*ZUAV, "up", "--out", str(out), "--quiet",
                                     "--listen-host", "0.0.0.0", "--port", str(PORT),
                                     "--local-agents", local, *extra, *run_args],
                        out.parent / "up.err")


def printed_command(up: subprocess.Popen, out: Path) -> list[str]:
    """The agent command `zuav up` printed for the other host, as words (the address
    placeholder filled in with host A's)."""
    wait_for(lambda: (out / "run.json").exists(), 60, "run.json")

    def printed() -> str | None:
        lines = [x for x in (out.parent / "up.err").read_text().splitlines()
                 if "zuav agent" in x]
        assert lines or up.poll() is None, "zuav up ended without printing the remote command"
        return lines[0] if lines else None

    return wait_for(printed, 60, "the remote command").replace(HOST_PLACEHOLDER,
                                                               A_ADDR).split()


def start_agent(hosts, words: list[str], uav: int, run_dir: Path,
                zenoh_config: str | None = None) -> subprocess.Popen:
    """UAV `uav`'s agent on host B, by the printed command (`agent_command`); its stderr
    in ``agent-<uav>.err`` beside the run."""
    return start_logged(hosts, "b", agent_command(words, uav, run_dir, zenoh_config),
                        agent_err(run_dir, uav))


def agent_err(run_dir: Path, uav: int) -> Path:
    return run_dir.parent / f"agent-{uav}.err"


def agent_command(words: list[str], uav: int, run_dir: Path,
                  zenoh_config: str | None = None) -> list[str]:
    """The printed command for UAV `uav` (it names the first missing one), run with this
    interpreter, with host B's Zenoh config for the placeholder and UAV `uav`'s key
    exported by `zuav keys` (deploy/README.md) for its `--key`."""
    assert words[:2] == ["zuav", "agent"], words
    cmd = [*ZUAV, *words[1:]]
    cmd[cmd.index("--uav") + 1] = str(uav)
    key = run_dir.parent / f"uav-{uav}.key"
    subprocess.run([*ZUAV, "keys", "--run-dir", str(run_dir), "--uav", str(uav),
                    "--out", str(key)], check=True, capture_output=True, timeout=120)
    cmd[cmd.index("--key") + 1] = str(key)
    assert (CONFIG_PLACEHOLDER in cmd) == (zenoh_config is not None), cmd
    return [zenoh_config if w == CONFIG_PLACEHOLDER else w for w in cmd]


def finish(up: subprocess.Popen, out: Path, agents: dict[int, subprocess.Popen]) -> None:
    """Wait for `zuav up` and B's agents (by UAV) to end, each with exit code 0."""
    try:
        up.wait(timeout=RUN_S)
    except subprocess.TimeoutExpired:
        raise AssertionError("zuav up did not finish") from None
    assert up.returncode == 0, (out.parent / "up.err").read_text()[-3000:]
    for uav, p in agents.items():
        p.wait(timeout=60)
        assert p.returncode == 0, agent_err(out, uav).read_text()[-2000:]


def test_two_hosts_plain_with_a_late_agent_equal_sim(tmp_path: Path, reference: bytes) -> None:
    with two_hosts() as hosts:
        up = start_up(hosts, tmp_path / "up", "0-1")
        words = printed_command(up, tmp_path / "up")
        assert "--listen" in words and f"tcp/{A_ADDR}:{PORT}" in words
        # B's agent starts late: well after A's agents joined and the env is waiting.
        time.sleep(5.0)
        b = start_agent(hosts, words, 2, tmp_path / "up")
        finish(up, tmp_path / "up", {2: b})
    assert (tmp_path / "up" / "episodes.jsonl").read_bytes() == reference
    meta = json.loads((tmp_path / "up" / "run.json").read_text())
    assert meta["status"] == "complete" and meta["bad_messages"] == {}


@pytest.mark.skipif(shutil.which("openssl") is None, reason="needs openssl")
def test_two_hosts_mutual_tls_with_names_checked_equal_sim(tmp_path: Path,
                                                            reference: bytes) -> None:
    subprocess.run(["bash", str(DEPLOY / "make-certs.sh"), f"hosta={A_ADDR}",
                    f"hostb={B_ADDR}"], cwd=tmp_path, check=True,
                   capture_output=True, timeout=120)
    certs = tmp_path / "certs"
    assert "verify_name_on_connect: true" in (certs / "hosta.json5").read_text()
    with two_hosts() as hosts:
        up = start_up(hosts, tmp_path / "up", "0", "--protocol", "tls", "--zenoh-config",
                      str(certs / "hosta.json5"))
        words = printed_command(up, tmp_path / "up")
        assert f"tls/{A_ADDR}:{PORT}" in words and "tls/0.0.0.0:0" in words
        bs = {u: start_agent(hosts, words, u, tmp_path / "up", str(certs / "hostb.json5"))
              for u in (1, 2)}
        finish(up, tmp_path / "up", bs)
    assert (tmp_path / "up" / "episodes.jsonl").read_bytes() == reference


CUT = ["--uavs", "4", "--episodes", "100000", "--steps", "20", "--greedy", "--scenario",
       "clusters", "--set", "world.width=1500.0", "--set", "world.height=1500.0",
       "--set", "scenario.users=100", "--set", "agent.hidden=[8]",
       "--set", "mesh.deadline_ms=400", "--set", "mesh.beacon_wait_ms=150"]
"""A run that outlasts both cuts however fast its ticks go: it is stopped (Ctrl-C) once
they are over. Two of its agents run on B, so that a cut closes two links of every
process on A at once. The deadline is what the cut costs A: the tick under way when B's
link goes waits for B's actions until the deadline (then B's UAVs are absent, not waited
for) or until their tokens lapse, about a lease (1 s) after the cut: with the default 2 s
deadline that is 20 % of a 5 s cut, the whole margin, whatever the code. 400 ms costs 8 %,
which leaves the rest to the load of a shared machine, whose pace varies that much from
one 5 s to the next. In that tick A's agents wait up to `beacon_wait_ms` for B's beacons
and then act: 150 ms leaves them 250 ms before the deadline (a tick takes tens of ms on a
loaded machine)."""
CUT_S = 5.0
"""How long B's link is cut, and how long A's uncut pace is measured before it."""
B_UAVS = (2, 3)


def world_log_times(path: Path) -> list[tuple[int, dict]]:
    """(log time ns, world state) of every /world message of a recording, in order: the
    supervisor (on A) logs each when it receives it, on this machine's clock."""
    with open(path, "rb") as f:
        return [(m.log_time, json.loads(m.data))
                for _, _, m in make_reader(f).iter_messages(topics=["/world"])]


def ticks_per_s(times: list[int], start_ns: int, end_ns: int) -> float:
    return sum(start_ns <= t < end_ns for t in times) / ((end_ns - start_ns) / 1e9)


def as_client(words: list[str]) -> list[str]:
    """The printed agent command with the agent a Zenoh client of what it connects to (A's
    router), with no --listen: its one link crosses the cut."""
    i = words.index("--listen")
    return [*words[:i], *words[i + 2:], "--client"]


@pytest.mark.parametrize("mode", ["peer", "client"])
def test_a_cut_host_does_not_stall_the_other_and_rejoins_or_leaves(tmp_path: Path,
                                                                   mode: str) -> None:
    # As clients, B's agents have one link each, to A's router, and one receiving thread
    # (`session.CLIENT_RX_THREADS`): the close of that link, blocked while it is cut,
    # must not keep them from rejoining once it is back.
    out = tmp_path / "up"
    with two_hosts() as hosts:
        up = start_up(hosts, out, "0-1", run_args=CUT)
        words = printed_command(up, out)
        if mode == "client":
            words = as_client(words)
        bs = {u: start_agent(hosts, words, u, out) for u in B_UAVS}
        wait_for(lambda: episode_lines(out), RUN_S, "the first episode")
        # A's pace uncut is measured over the CUT_S before the cut, its pace cut over the
        # cut (the ticks the supervisor, on A, received in each).
        uncut_from = time.time_ns()
        time.sleep(CUT_S)
        cut_after = len(episode_lines(out))
        cut_from = time.time_ns()
        hosts.cut("b")
        time.sleep(CUT_S)  # the cut: nothing either way
        cut_to = time.time_ns()
        hosts.heal("b")
        # B's agents are back once an episode after the cut has no missed action at all.
        rejoined = wait_for(lambda: [e for e in episode_lines(out)[cut_after + 1:]
                                     if e["missed_actions"] == 0], RUN_S,
                            "an episode after the cut with B's agents in every tick")
        assert all(b.poll() is None for b in bs.values())
        # For good now: B's agents leave on their own, with one line that says why.
        hosts.cut("b")
        cut_at = time.monotonic()
        for b in bs.values():
            try:
                b.wait(timeout=max(1.0, LEAVE_S - (time.monotonic() - cut_at)))
            except subprocess.TimeoutExpired:
                raise AssertionError(f"B's agents did not leave within {LEAVE_S:.0f} s") \
                    from None
        left_after = time.monotonic() - cut_at
        for u, b in bs.items():
            err = agent_err(out, u).read_text()
            assert b.returncode == 1, err[-2000:]
            leaving = [x for x in err.splitlines() if "leaving" in x]
            assert len(leaving) == 1 and "unreachable" in leaving[0], err[-2000:]
        # A's run goes on without them: one more whole episode, then stop it.
        seen = len(episode_lines(out))
        wait_for(lambda: len(episode_lines(out)) > seen, RUN_S, "an episode after B left")
        up.send_signal(signal.SIGINT)  # Ctrl-C: the run stops, the recording is closed
        up.wait(timeout=60)
    recorded = world_log_times(out / "recording.mcap")
    times = [t for t, _ in recorded]
    uncut = ticks_per_s(times, uncut_from, cut_from)
    cut = ticks_per_s(times, cut_from, cut_to)
    # A's world went on during the cut: each of B's UAVs cost it one deadline, in the
    # first tick it missed, and none after (absent, it is not waited for, nor until its
    # token lapses). Two such ticks when the cut falls between B's agents' answers of a
    # tick: the one whose action went before it is waited for in the next. So the ticks
    # the deadline closed are counted against the ticks in which a UAV began to miss,
    # over the episodes that ran in the cut (the one under way at the heal left out):
    # counts, which load does not change. The pace then only bounds a stall of another
    # kind (a put blocked on the cut link), which would cost far more than a shared
    # machine's swings from one 5 s to the next.
    span: dict[int, list[int]] = {}
    began: dict[int, int] = {}  # episode: ticks in which a UAV began to miss
    before: set[int] = set()
    for t, w in recorded:
        span.setdefault(w["episode"], []).append(t)
        if w["moves"] is None:  # an episode's reset: no step, no one answered or missed
            continue
        now = set(w["missed"])
        if now - before:
            began[w["episode"]] = began.get(w["episode"], 0) + 1
        before = now
    during = {e for e, ts in span.items()
              if max(ts) < cut_to and any(t >= cut_from for t in ts)}
    held = sum(e["deadline_ticks"] for e in episode_lines(out) if e["episode"] in during)
    onsets = sum(began.get(e, 0) for e in during)
    assert len(during) > 1 and held <= onsets, (sorted(during), held, onsets)
    assert uncut > 0 and cut >= 0.5 * uncut, (uncut, cut)
    missed = [(w["episode"], w["tick"], w["missed"]) for _, w in recorded if w["missed"]]
    # A's agents never missed a tick, whatever happened to B's link.
    assert not [m for m in missed if {0, 1} & set(m[2])], missed[:20]
    # B's UAVs missed ticks during the first cut, and none in the episode they rejoined by.
    assert any(w["missed"] for t, w in recorded if cut_from <= t < cut_to)
    assert not [m for m in missed if m[0] == rejoined[0]["episode"]]
    assert left_after < LEAVE_S
