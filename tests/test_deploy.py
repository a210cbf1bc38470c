"""The deploy/ examples work: they load, the ACL router carries zuav keys only, and
make-certs.sh's per-host configs give a working mutual-TLS link with names checked (a
certificate is refused for an address it does not name). tests/test_two_hosts.py runs
deploy/README.md's two-host layout itself."""

from __future__ import annotations

import json
import shutil
import subprocess
import sys
import threading
from pathlib import Path

import pytest
import zenoh
from meshrun import SMALL, sim, wait_for, wait_matched

from zuav.mesh.session import make_config
from zuav.nodes.launcher import CONFIG_PLACEHOLDER, Layout, free_port, remote_command

DEPLOY = Path(__file__).resolve().parents[1] / "deploy"


@pytest.mark.parametrize("name", sorted(p.name for p in DEPLOY.glob("*.json5")))
def test_every_example_config_loads(name: str) -> None:
    make_config("router" if name.startswith("router") else "peer",
                base_file=str(DEPLOY / name), listen=[])


def exchange(router_conf: zenoh.Config, client_conf: zenoh.Config, keys: list[str]) -> set:
    """Publish once on each key from one client to another through the router."""
    got: set[str] = set()
    seen = threading.Event()
    with zenoh.open(router_conf), zenoh.open(client_conf) as rx, \
            zenoh.open(client_conf) as tx:
        subs = [rx.declare_subscriber(k, lambda s: (got.add(str(s.key_expr)), seen.set()))
                for k in keys]
        try:
            pubs = [tx.declare_publisher(k) for k in keys]
            for _ in range(100):  # until the subscription has reached the publisher side
                if pubs[0].matching_status.matching:
                    break
                seen.wait(0.05)
            for p in pubs:
                p.put(b"x")
            seen.wait(5.0)
            seen.clear()
            seen.wait(0.5)  # the denied one would come right behind the allowed one
        finally:
            for sub in subs:
                sub.undeclare()
    return got


def test_acl_router_carries_only_zuav_keys() -> None:
    port = free_port()
    router = make_config("router", listen=[f"tcp/127.0.0.1:{port}"], scouting_delay_ms=0,
                         base_file=str(DEPLOY / "router-acl.json5"))
    client = make_config("client", connect=[f"tcp/127.0.0.1:{port}"])
    assert exchange(router, client, ["zuav/r/world", "other/secret"]) == {"zuav/r/world"}


def direct_exchange(acl: bool, rounds: int = 20) -> dict[str, int]:
    """An intruder peer, holding no ACL, links straight to a process (no router on the
    way) and publishes `rounds` times on a key outside zuav/ and then on a zuav/ one;
    what that process received, per key. The process holds deploy/router-acl.json5 if
    `acl`."""
    port = free_port()
    target = make_config("peer", listen=[f"tcp/127.0.0.1:{port}"], scouting_delay_ms=0,
                         base_file=str(DEPLOY / "router-acl.json5") if acl else None)
    intruder = make_config("peer", connect=[f"tcp/127.0.0.1:{port}"], listen=[],
                           scouting_delay_ms=0)
    got = {"other/secret": 0, "zuav/r/world": 0}
    lock = threading.Lock()
    all_in = threading.Event()

    def on_sample(s: zenoh.Sample) -> None:
        with lock:
            got[str(s.key_expr)] += 1
            if got["zuav/r/world"] == rounds:
                all_in.set()

    with zenoh.open(target) as rx, zenoh.open(intruder) as tx:
        subs = [rx.declare_subscriber(k, on_sample) for k in got]
        try:
            secret, allowed = tx.declare_publisher("other/secret"), \
                tx.declare_publisher("zuav/r/world")
            assert wait_matched(allowed, 10.0), "the zuav/ subscription never came"
            if not acl:  # the secret one's subscription comes on the same link
                assert wait_matched(secret, 10.0)
            for _ in range(rounds):
                secret.put(b"x")  # first: on the one link, it would come before
                allowed.put(b"x")
            assert all_in.wait(10.0), got
        finally:
            for sub in subs:
                sub.undeclare()
    return got


@pytest.mark.parametrize("acl", [False, True], ids=["no-acl", "acl"])
def test_a_process_s_own_acl_refuses_a_peer_that_bypasses_the_router(acl: bool) -> None:
    # Without an ACL of its own, a process takes anything a direct link brings, whatever
    # the router's ACL says; with it, a key outside zuav/ never reaches it.
    got = direct_exchange(acl)
    assert got == {"other/secret": 0 if acl else 20, "zuav/r/world": 20}


def node_of(pid: int) -> tuple[str, list[str]] | None:
    """(`zuav` node command, its arguments) of a process, None if it runs none."""
    from zuav.nodes.procgroup import command_line

    args = command_line(pid)
    if args is None:
        return None
    if "zuav" not in args or args.index("zuav") + 1 >= len(args):
        return None
    rest = args[args.index("zuav") + 1:]
    node = rest[0] + (f"/{rest[rest.index('--uav') + 1]}" if "--uav" in rest else "")
    return node, rest


@pytest.mark.slow
def test_up_gives_its_zenoh_config_to_every_process_and_the_run_equals_sim(
        tmp_path: Path, up_runs) -> None:
    acl = str(DEPLOY / "router-acl.json5")
    args = [*SMALL, "--greedy"]
    run = up_runs(tmp_path / "up", *args, "--zenoh-config", acl)
    seen: dict[str, list[str]] = {}  # every process of the run, as it was started

    def ended() -> bool:
        for pid in run.members():
            node = node_of(pid)
            # (the agents' zygote opens no session: it forks agents with their own argv)
            if node is not None and node[0] not in ("up", "zygote"):
                seen.setdefault(*node)
        return run.proc.poll() is not None

    wait_for(ended, 240, "the run to end", step=0.02)
    rc, _, err = run.wait(timeout=10)
    assert rc == 0, err[-3000:]
    assert sorted(seen) == ["agent/0", "agent/1", "agent/2", "agent/3", "env", "router",
                            "supervisor"]
    for node, argv in seen.items():  # on its command line: nothing else to inherit
        assert argv[argv.index("--zenoh-config") + 1] == acl, (node, argv)
    assert (tmp_path / "up" / "episodes.jsonl").read_bytes() == \
        (sim(tmp_path / "sim", *args) and (tmp_path / "sim" / "episodes.jsonl").read_bytes())


@pytest.fixture(scope="module")
def certs(tmp_path_factory: pytest.TempPathFactory) -> Path:
    if shutil.which("openssl") is None:
        pytest.skip("needs openssl")
    where = tmp_path_factory.mktemp("certs")
    r = subprocess.run(["bash", str(DEPLOY / "make-certs.sh"), "hosta=127.0.0.1",
                        "hostb=10.18.0.2,uav-b.example.org"], cwd=where,
                       capture_output=True, text=True, timeout=120)
    assert r.returncode == 0, r.stderr
    return where / "certs"


def test_make_certs_names_each_hosts_addresses(certs: Path) -> None:
    r = subprocess.run(["openssl", "x509", "-in", str(certs / "hostb.pem"), "-noout", "-ext",
                        "subjectAltName"], capture_output=True, text=True, check=True)
    for name in ("DNS:hostb", "DNS:uav-b.example.org", "IP Address:10.18.0.2",
                 "IP Address:127.0.0.1", "DNS:localhost"):
        assert name in r.stdout
    text = (certs / "hostb.json5").read_text()
    assert "verify_name_on_connect: true" in text and "enable_mtls: true" in text
    assert (certs / "hostb.json5").stat().st_mode & 0o077 == 0  # it holds the private key
    bad = subprocess.run(["bash", str(DEPLOY / "make-certs.sh"), "bad name=1.2.3.4"],
                         cwd=certs.parent, capture_output=True, text=True, timeout=60)
    assert bad.returncode == 2 and bad.stderr.count("\n") == 1


def test_per_host_tls_configs_link_with_names_checked(certs: Path) -> None:
    port = free_port()
    router = make_config("router", listen=[f"tls/0.0.0.0:{port}"], scouting_delay_ms=0,
                         base_file=str(certs / "hosta.json5"))
    for host in ("127.0.0.1", "localhost"):  # names hosta's certificate has
        client = make_config("client", connect=[f"tls/{host}:{port}"],
                             base_file=str(certs / "hostb.json5"))
        assert exchange(router, client, ["zuav/r/world"]) == {"zuav/r/world"}
    # 127.0.0.2 is this machine too, but hosta's certificate does not name it.
    client = make_config("client", connect=[f"tls/127.0.0.2:{port}"],
                         base_file=str(certs / "hostb.json5"))
    with zenoh.open(router), pytest.raises(zenoh.ZError):
        zenoh.open(client).close()


def test_up_with_tls_needs_a_zenoh_config(tmp_path: Path) -> None:
    r = subprocess.run([sys.executable, "-m", "zuav", "up", "--uavs", "2", "--protocol", "tls",
                        "--out", str(tmp_path / "x")], capture_output=True, text=True,
                       timeout=60)
    assert r.returncode == 2 and r.stderr.count("\n") == 1 and "--zenoh-config" in r.stderr
    assert not (tmp_path / "x").exists()


def test_tls_without_the_hosts_certificates_is_one_line_before_anything_starts(
        tmp_path: Path, certs: Path) -> None:
    # Before, a config whose certificate files were missing (a path mistyped, the files
    # left on another host) started the run: the router failed in its own process
    # ("Missing TLS private key"), two lines, and run.json stayed `starting`.
    missing = tmp_path / "missing.json5"
    tls = {"root_ca_certificate": str(certs / "ca.pem"),
           "listen_certificate": str(certs / "hosta.pem"),
           "listen_private_key": str(tmp_path / "hosta.key")}
    missing.write_text(json.dumps({"transport": {"link": {"tls": tls}}}))
    r = subprocess.run([sys.executable, "-m", "zuav", "up", "--uavs", "2", "--protocol", "tls",
                        "--zenoh-config", str(missing), "--out", str(tmp_path / "x")],
                       capture_output=True, text=True, timeout=60)
    assert r.returncode == 2 and r.stderr.count("\n") == 1, r.stderr
    assert f"transport.link.tls.listen_private_key {tmp_path / 'hosta.key'} does not " \
           "exist" in r.stderr
    assert not (tmp_path / "x").exists()
    (tmp_path / "nothing.json5").write_text("{}")
    with pytest.raises(ValueError, match="no transport.link.tls.root_ca_certificate"):
        make_config("peer", listen=["tls/127.0.0.1:0"], connect=["tls/127.0.0.1:7447"],
                    base_file=str(tmp_path / "nothing.json5"))
    make_config("peer", listen=["tls/127.0.0.1:0"], connect=["tls/127.0.0.1:7447"],
                base_file=str(certs / "hosta.json5"))  # inline (_base64): make-certs.sh's
    make_config("peer", listen=["tcp/127.0.0.1:0"], base_file=str(missing))  # no tls/
    with pytest.raises(ValueError, match="give --zenoh-config FILE"):  # a node by hand
        make_config("client", connect=["tls/127.0.0.1:7447"])


def test_a_router_that_fails_at_start_leaves_the_run_failed_and_resumable(
        tmp_path: Path) -> None:
    # Certificates Zenoh cannot read (inline garbage): the router fails as it listens.
    # Before, run.json stayed `starting`, and inspect and --resume called the folder
    # "not a run directory".
    garbage = tmp_path / "garbage.json5"
    garbage.write_text('{transport: {link: {tls: {root_ca_certificate_base64: "Z2FyYmFnZQ==", '
                       'listen_certificate_base64: "Z2FyYmFnZQ==", '
                       'listen_private_key_base64: "Z2FyYmFnZQ=="}}}}')
    out = tmp_path / "r"
    r = subprocess.run([sys.executable, "-m", "zuav", "up", "--uavs", "2", "--greedy",
                        "--episodes", "1", "--steps", "3", "--scenario", "clusters",
                        "--protocol", "tls", "--zenoh-config", str(garbage), "--out", str(out),
                        "--port", str(free_port())], capture_output=True, text=True, timeout=120)
    assert r.returncode == 2, r.stderr[-2000:]
    meta = json.loads((out / "run.json").read_text())
    assert meta["status"] == "failed" and "the router exited" in meta["error"]
    seen = subprocess.run([sys.executable, "-m", "zuav", "inspect", str(out)],
                          capture_output=True, text=True, timeout=60)
    assert seen.returncode == 0, seen.stderr
    assert "failed" in seen.stdout and "episodes: 0 of 1 done" in seen.stdout
    again = subprocess.run([sys.executable, "-m", "zuav", "up", "--resume", str(out), "--quiet",
                            "--port", str(free_port())], capture_output=True, text=True,
                           timeout=300)
    assert again.returncode == 0, again.stderr[-3000:]
    assert json.loads((out / "run.json").read_text())["status"] == "complete"


def test_remote_command_names_every_endpoint_and_the_config() -> None:
    layout = Layout.make("0.0.0.0", 7447, env_port=7450, protocol="tls",
                         zenoh_config="a.json5")
    cmd = remote_command("r1", 3, layout, "10.0.0.1").split()
    assert cmd[:6] == ["zuav", "agent", "--run", "r1", "--uav", "3"]
    assert " ".join(cmd).count("--connect") == 2
    assert "tls/10.0.0.1:7447" in cmd and "tls/10.0.0.1:7450" in cmd
    assert cmd[cmd.index("--listen") + 1] == "tls/0.0.0.0:0"
    assert cmd[cmd.index("--zenoh-config") + 1] == CONFIG_PLACEHOLDER
    assert layout.router_local == "tls/127.0.0.1:7447"  # this host's own processes
    assert layout.child_env()["ZUAV_LISTEN"] == "tls/0.0.0.0:0"


SHORT_WAIT = ("import zuav.nodes.supervisor_asks as a; "
              "a.SupervisorAsks.fetch_settings.__defaults__ = (6.0, 600.0); "
              "a.WAITING_NOTICE_S = 1.0; from zuav.cli import main; main()")
"""`zuav ...` with the wait for the run's settings cut from 60 s to 6 (notices every 1 s)."""


@pytest.mark.parametrize("reach", ["nothing listens", "a router, but no such run"])
def test_an_agent_started_by_hand_says_what_it_waits_for(tmp_path: Path, reach: str) -> None:
    # An agent on another host whose router is out of reach (a firewall, a wrong
    # address), or reached but with a mistyped run id. Before, it waited a silent
    # minute, then printed a traceback and "no supervisor ... answered".
    from zuav.mesh.credentials import make_run_credentials

    run = "20261224-000000-abcdef"
    make_run_credentials(tmp_path, run, 1)
    port = free_port()
    router = None
    if reach != "nothing listens":
        router = subprocess.Popen([sys.executable, "-m", "zuav", "router", "--listen",
                                   f"tcp/127.0.0.1:{port}"], stdin=subprocess.DEVNULL,
                                  stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
                                  start_new_session=True)
    try:
        if router is not None:
            import socket

            def listening() -> bool:
                with socket.socket() as s:
                    return s.connect_ex(("127.0.0.1", port)) == 0
            wait_for(listening, 60, "the router to listen")
        r = subprocess.run([sys.executable, "-c", SHORT_WAIT, "agent", "--run", run, "--uav",
                            "0", "--connect", f"tcp/127.0.0.1:{port}", "--key",
                            str(tmp_path / "keys" / "uav-0.key")],
                           capture_output=True, text=True, timeout=120)
    finally:
        if router is not None:
            router.kill()
            router.wait()
    assert r.returncode == 2, r.stderr[-3000:]
    assert "Traceback" not in r.stderr
    why = (f"no link to tcp/127.0.0.1:{port} (is that host reachable, and its firewall "
           "open on those ports? deploy/README.md, Network)" if router is None else
           f"linked, but no supervisor of run {run} answers (is the run id the one "
           "`zuav up` printed, and the run still going?)")
    lines = r.stderr.strip().splitlines()
    assert lines[0] == f"zuav agent 0: joining run {run} through tcp/127.0.0.1:{port}"
    assert any(x.startswith(f"zuav agent 0: {why}; still asking, ") for x in lines), r.stderr
    assert lines[-1] == (f"zuav: error: no supervisor of run '{run}' answered on "
                         f"zuav/{run}/config within 6 s: {why}")
