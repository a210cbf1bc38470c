"""`zuav up`: the whole run on one machine, as separate OS processes.

The launcher starts a router and a supervisor; the supervisor starts the env and one
agent per UAV. They all share one process group, the run's: the launcher's own when it
leads its group (started from a terminal, or in a new session), so Ctrl-C in a terminal
reaches them all (each stops cleanly on SIGINT). Started by a wrapper that leads the
terminal's foreground group (a bash script, `time ( ... )`, Python's `subprocess.run`),
the launcher stays in that group, where the terminal's Ctrl-C reaches it (it passes the
stop on), and puts its children in a group of their own led by the router, so that
ending the run's group never touches the wrapper. When the run ends or is interrupted
the launcher ends whatever is left of the run's group; and every child holds the
launcher's lifeline (`procgroup.watch_lifeline`), so a launcher killed outright
(SIGKILL) leaves nothing behind either.

If the supervisor dies (killed by a signal, or gone without closing the run), the
launcher starts a new one with ``--adopt``: it finds the env and the agents in this
process group, and the run and its recording go on (at most `MAX_SUPERVISOR_RESTARTS`
times). The launcher is the group's child subreaper, so the processes a dead supervisor
started become its children and are reaped here.
"""

from __future__ import annotations

import json
import os
import signal
import socket
import subprocess
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from types import FrameType

from zuav import spawn
from zuav.errors import ZuavError
from zuav.interrupt import on_stop_signals, starting_children
from zuav.mesh.session import local_endpoint, parse_endpoint
from zuav.nodes.procgroup import (
    LIFELINE_ENV,
    become_subreaper,
    end_group,
    group_members,
    lifeline,
    reap_orphans,
)

MAX_SUPERVISOR_RESTARTS = 3
"""How many times `up` starts a new supervisor after one died."""
EXIT_UNRECOVERABLE = 3
"""`zuav supervisor`'s exit code for an error a restart cannot cure (a full disk, a
refused write): it has said so in one line; no other supervisor is started."""
ROUTER_START_S = 120.0
"""How long the router may take to listen on its port (on a loaded machine importing
zenoh alone was seen to take 60 s)."""
SUPERVISOR_STOP_S = 10.0
"""How long a supervisor asked to stop (SIGINT) may take to close the run (then SIGKILL)."""
ROUTER_STOP_S = 5.0
"""How long the router may take to end on SIGTERM (then SIGKILL)."""
WAIT_POLL_S = 0.2
"""How often the launcher, waiting on the supervisor, reaps orphans and passes a stop on."""


def free_port(host: str = "127.0.0.1") -> int:
    family = socket.AF_INET6 if ":" in host else socket.AF_INET
    with socket.socket(family, socket.SOCK_STREAM) as s:
        s.bind((host, 0))
        return int(s.getsockname()[1])


def port_free(host: str, port: int) -> bool:
    """Whether a listener can bind host:port (as Zenoh's does, a port in TIME_WAIT is)."""
    family = socket.AF_INET6 if ":" in host else socket.AF_INET
    with socket.socket(family, socket.SOCK_STREAM) as s:
        s.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
        try:
            s.bind((host, port))
        except OSError:
            return False
    return True


def wait_for_port(host: str, port: int, proc: subprocess.Popen[bytes], timeout_s: float,
                  stopped: Callable[[], bool] = lambda: False) -> None:
    """Until something accepts on host:port, or `stopped()` (a Ctrl-C, which the router
    gets too); ZuavError if `proc` dies otherwise, or time runs out."""
    end = time.monotonic() + timeout_s
    while time.monotonic() < end:
        if stopped():
            return
        if proc.poll() is not None:
            if stopped():
                return
            raise ZuavError(f"the router exited with code {proc.returncode} before listening "
                            f"on {host}:{port}")
        try:
            with socket.create_connection((host, port), timeout=0.2):
                return
        except OSError:
            time.sleep(0.05)
    raise ZuavError(f"the router did not listen on {host}:{port} within {timeout_s:.0f} s")


def run_status(run_dir: Path) -> str | None:
    try:
        return json.loads((run_dir / "run.json").read_text(encoding="utf-8")).get("status")
    except (OSError, ValueError, AttributeError):
        return None


def died(rc: int, run_dir: Path) -> bool:
    """Whether a supervisor that exited with `rc` died rather than ended the run: killed
    by a signal, or gone with a nonzero code and the run still "running" (a supervisor
    that ends the run, even a failed one, first writes its status and stops its children)."""
    return rc < 0 or (rc != 0 and run_status(run_dir) == "running")


def how(rc: int) -> str:
    if rc < 0:
        try:
            return f"killed by {signal.Signals(-rc).name}"
        except ValueError:
            return f"killed by signal {-rc}"
    return f"exit code {rc}"


@dataclass(frozen=True)
class Layout:
    """Where the processes `up` starts listen and connect.

    Every process listens on `listen_host` (the router on `port`, the env on `env_port`,
    the others on a port the OS picks), so that a process on another host can open a
    direct link to any of them: the mesh is a full mesh of peers, and a peer links to
    another only if one of the two can dial the other (docs/architecture.md). The
    processes started here connect over loopback when `listen_host` is a wildcard
    (0.0.0.0), else to `listen_host` itself. `protocol` is tcp or tls (with a
    `zenoh_config` that holds the certificates); `zenoh_config` (`config_option`) is on
    the command line of every process: the router, the supervisor, and through it the
    env and the agents (its access control binds only a process that holds it).
    """

    listen_host: str = "127.0.0.1"
    port: int = 0
    env_port: int = 0
    protocol: str = "tcp"
    zenoh_config: str | None = None

    @classmethod
    def make(cls, listen_host: str = "127.0.0.1", port: int | None = None,
             env_port: int | None = None, protocol: str = "tcp",
             zenoh_config: str | None = None) -> Layout:
        """Free ports for those not given; ZuavError for an address zuav cannot use."""
        if protocol not in PROTOCOLS:
            raise ZuavError(f"--protocol must be one of {', '.join(PROTOCOLS)}, got {protocol!r}")
        host = listen_host.strip("[]")
        try:
            parse_endpoint(f"tcp/{'[' + host + ']' if ':' in host else host}:1")
            bind = free_port(host)
        except (ValueError, OSError) as e:
            raise ZuavError(f"--listen-host {listen_host}: cannot listen there ({e})") from None
        if port is not None and port == env_port:
            raise ZuavError(f"--env-port {env_port} is the router's --port: give another")
        for option, given in (("--port", port), ("--env-port", env_port)):
            if given is not None and not port_free(host, given):
                raise ZuavError(f"{option} {given}: another process listens there "
                                f"({host}); give another, or leave {option} out for a free one")
        path = None if zenoh_config is None else str(Path(zenoh_config).resolve())
        return cls(host, port or bind, env_port or free_port(host), protocol, path)

    def _ep(self, host: str, port: int) -> str:
        return f"{self.protocol}/{'[' + host + ']' if ':' in host else host}:{port}"

    @property
    def router_listen(self) -> str:
        return self._ep(self.listen_host, self.port)

    @property
    def env_listen(self) -> str:
        return self._ep(self.listen_host, self.env_port)

    @property
    def router_local(self) -> str:
        """The router's endpoint for a process on this host."""
        return local_endpoint(self.router_listen)

    @property
    def env_local(self) -> str:
        return local_endpoint(self.env_listen)

    def remote_connect(self, host: str) -> list[str]:
        """What a process on another host connects to, if this host is `host` there: the
        router, and the env (so that it finds the run when the router is gone)."""
        return [self._ep(host, self.port), self._ep(host, self.env_port)]

    def child_env(self) -> dict[str, str]:
        """The environment of every process started here: each node command reads its
        default --listen from it (ZUAV_LISTEN); a ZUAV_ZENOH_CONFIG of ours is left out
        (the config goes on the command lines, `config_option`)."""
        env = spawn.environment({k: v for k, v in os.environ.items() if k not in NODE_ENV})
        env["ZUAV_LISTEN"] = self._ep(self.listen_host, 0)
        return env

    def config_option(self) -> list[str]:
        """``--zenoh-config FILE`` (an absolute path), or nothing."""
        return [] if self.zenoh_config is None else ["--zenoh-config", self.zenoh_config]


PROTOCOLS = ("tcp", "tls")
"""The link protocols `zuav up` can listen on."""
NODE_ENV = ("ZUAV_LISTEN", "ZUAV_ZENOH_CONFIG")
"""The environment variables node commands read their default mesh options from."""
HOST_PLACEHOLDER = "<address-of-this-host>"
"""Stands for this host's address in `remote_command` when it listens on a wildcard."""
CONFIG_PLACEHOLDER = "HOST.json5"
"""Stands for the other host's Zenoh config (make-certs.sh makes one per host)."""


def remote_command(run_id: str, uav: int, layout: Layout, host: str = HOST_PLACEHOLDER,
                   zenoh_config: str | None = None) -> str:
    """The exact command that starts UAV `uav`'s agent on another host (one line, the
    placeholders single words)."""
    parts = ["zuav", "agent", "--run", run_id, "--uav", str(uav)]
    for e in layout.remote_connect(host):
        parts += ["--connect", e]
    parts += ["--listen", f"{layout.protocol}/0.0.0.0:0"]
    if layout.zenoh_config is not None or layout.protocol == "tls":
        parts += ["--zenoh-config", zenoh_config or CONFIG_PLACEHOLDER]
    return " ".join(parts)


def hand_commands(run_dir: Path, run_id: str, uavs: int, router: str, *,
                  listen_host: str = "0.0.0.0", lease_ms: int = 1000,
                  agent_flags: tuple[str, ...] = (),
                  zenoh_config: str | None = None) -> list[tuple[str, list[str]]]:
    """Every process of a prepared run started by hand, in the order to start them:
    (node, argv), the router (listening on `router`), the supervisor, the env, then one
    agent per UAV, each connecting to `router` and listening on `listen_host` (any free
    port) for its direct links. Key files are named where `make_run_credentials` put
    them; on another host, the copy of that file."""
    from zuav.mesh.identity import credential_path

    e = parse_endpoint(router)
    zc = [] if zenoh_config is None and e.proto != "tls" else \
        ["--zenoh-config", zenoh_config or CONFIG_PLACEHOLDER]
    host = f"[{listen_host}]" if ":" in listen_host else listen_host
    mesh = ["--connect", str(e), "--listen", f"{e.proto}/{host}:0", "--lease-ms",
            str(lease_ms), *zc]

    def key(node: str) -> list[str]:
        return ["--key", str(credential_path(run_dir, node))]

    return [("router", ["zuav", "router", "--listen", str(e), *zc]),
            ("supervisor", ["zuav", "supervisor", "--run-dir", str(run_dir), *mesh]),
            ("env", ["zuav", "env", "--run", run_id, *key("env"), *mesh]),
            *((f"uav/{j}", ["zuav", "agent", "--run", run_id, "--uav", str(j),
                            *key(f"uav/{j}"), *agent_flags, *mesh]) for j in range(uavs))]


def up(run_dir: Path, port: int | None = None, lease_ms: int = 1000,
       progress: bool = True, listen_host: str = "127.0.0.1",
       local_agents: list[int] | None = None, first_episode: int = 0,
       max_supervisor_restarts: int = MAX_SUPERVISOR_RESTARTS,
       live: str | None = None, layout: Layout | None = None,
       live_fd: int | None = None, torch: bool = True) -> int:
    """Run a prepared run directory to the end; returns the (last) supervisor's exit code.

    `layout` says where every process listens (default: loopback, the router on `port`
    on `listen_host`); see `Layout`. `local_agents` are the UAVs whose agents run here
    (default: all); the others are expected to join from elsewhere. A supervisor that
    dies is replaced by one that adopts the run, up to `max_supervisor_restarts` times.
    `live` is `--live [HOST:]PORT`, the supervisor's Foxglove WebSocket server, and
    `live_fd` the socket listening there (opened by the caller, so that a taken port is
    bad input before anything starts): every supervisor, a replacement too, serves on it.
    `torch`: whether the agents load torch (a greedy DQN fleet does not), for the line
    that says what start-up waits for.
    """
    # Leading our group, the run's processes share it; under a wrapper that leads it
    # (and so gets the terminal's Ctrl-C with us) they get one of their own, the
    # router's, so that ending the run's group ends only what we started.
    own_group = os.getpgrp() == os.getpid()
    become_subreaper()
    layout = layout or Layout.make(listen_host, port)
    endpoint = layout.router_local
    local = parse_endpoint(endpoint)
    host, port = local.host, local.port
    router_listen = layout.router_listen
    read_end, write_end = lifeline()  # the write end stays ours: children see us die
    pgid = os.getpgrp()

    def start(cmd: list[str], fds: tuple[int, ...] = ()) -> subprocess.Popen[bytes]:
        kw: dict[str, object] = {}
        if not own_group:
            kw["process_group"] = pgid
        with starting_children():
            try:
                return subprocess.Popen(cmd, stdin=subprocess.DEVNULL, env=child_env,
                                        pass_fds=(read_end, *fds), **kw)  # type: ignore[call-overload]
            except PermissionError:  # the run's group is empty (all of it died): a new one
                return subprocess.Popen(cmd, stdin=subprocess.DEVNULL, env=child_env,
                                        pass_fds=(read_end, *fds), process_group=0)
    py = spawn.command()
    child_env = {**layout.child_env(), LIFELINE_ENV: str(read_end)}
    agents = [] if local_agents is None else ["--agents", ",".join(map(str, local_agents))]
    stop: list[int] = []

    def on_signal(signum: int, frame: FrameType | None) -> None:
        stop.append(signum)

    previous = on_stop_signals(on_signal)
    router = supervisor = None
    from zuav.progress import Stopping, phase, say

    stopping = Stopping(lambda: len(group_members(pgid)), quiet=not progress)

    try:
        phase(f"starting the router on {router_listen}", not progress)
        if not own_group:
            pgid = 0  # the router leads the run's group
        router = start([*py, "router", "--listen", router_listen, "--lease-ms", str(lease_ms),
                        *layout.config_option()])
        if not own_group:
            pgid = router.pid
        assert port is not None
        wait_for_port(host, port, router, timeout_s=ROUTER_START_S, stopped=lambda: bool(stop))
        if stop:  # stopped before the run started: nothing of it ran
            _mark(run_dir, "interrupted", "stopped before it started")
            return 128 + stop[0]
        phase("starting the supervisor, the env and the agents"
              + (" (each loads torch)" if torch else ""), not progress)
        # The env listens on a port of its own that every process also connects to, so
        # that a process restarted after the router died still finds the run.
        command = [*py, "supervisor", "--run-dir", str(run_dir), "--connect", endpoint,
                   "--connect", layout.env_local, "--env-listen", layout.env_listen,
                   "--spawn", *agents, "--lease-ms", str(lease_ms), *layout.config_option(),
                   *(["--progress"] if progress else []),
                   *(["--live", live] if live else []),
                   *(["--live-fd", str(live_fd)] if live and live_fd is not None else [])]
        fds = (live_fd,) if live and live_fd is not None else ()
        supervisor = start([*command, "--first-episode", str(first_episode)], fds)
        restarts = 0
        while True:
            rc = _wait(supervisor, stop, keep={router.pid}, tell=stopping)
            if rc == EXIT_UNRECOVERABLE:
                if run_status(run_dir) == "running":  # it could not say so itself
                    _mark(run_dir, "failed", "the supervisor failed writing the run "
                                             "directory (see its message)")
                return 1
            if stop:  # a supervisor stopped before its handlers were in: by the signal
                return rc if rc >= 0 else 128 + stop[0]
            if not died(rc, run_dir):
                return rc
            if restarts >= max_supervisor_restarts:
                say(f"zuav up: the supervisor died ({how(rc)}) after {restarts} restarts; "
                    f"giving up: the run stops (`zuav up --resume {run_dir}` continues it)")
                _mark(run_dir, "interrupted", f"the supervisor died {restarts + 1} times")
                return rc if rc > 0 else 1
            restarts += 1
            say(f"zuav up: the supervisor died ({how(rc)}); a new one adopts the run "
                f"(restart {restarts} of at most {max_supervisor_restarts})")
            supervisor = start([*command, "--adopt"], fds)
            pgid = os.getpgid(supervisor.pid) if supervisor.poll() is None else pgid
    except ZuavError as e:  # the router could not start: the run never did
        if run_status(run_dir) == "starting":
            _mark(run_dir, "failed", str(e))
        raise
    finally:
        for s in previous:
            signal.signal(s, signal.SIG_IGN)
        if supervisor is not None and supervisor.poll() is None:
            supervisor.send_signal(signal.SIGINT)
            try:
                stopping.wait(supervisor, SUPERVISOR_STOP_S)
            except subprocess.TimeoutExpired:
                supervisor.kill()
        if router is not None and router.poll() is None:
            router.terminate()
            try:
                router.wait(timeout=ROUTER_STOP_S)
            except subprocess.TimeoutExpired:
                router.kill()
        if stop:
            stopping()
        if pgid != os.getpgrp() or own_group:
            end_group(pgid=pgid)
        if stop and run_status(run_dir) in ("starting", "running"):
            # Stopped so early that the supervisor could not say so (its Ctrl-C came
            # before its handlers, while it was still starting).
            _mark(run_dir, "interrupted", "stopped while it was starting")
        reap_orphans(keep=set())
        os.close(write_end)  # what is left (nothing, normally) stops on its own
        os.close(read_end)
        if not stop:  # after a Ctrl-C the caller is ending: a late one (a third press, as
            for s, h in previous.items():  # we finish) must not make it die by SIGINT
                signal.signal(s, h)


def _mark(run_dir: Path, status: str, error: str) -> None:
    """Set run.json's status, or leave it as it is if it cannot be written (full disk)."""
    from zuav.progress import say
    from zuav.run.files import describe_os_error
    from zuav.run.runlog import set_status

    try:
        set_status(run_dir, status, error)
    except OSError as e:
        say(f"zuav up: cannot mark the run {status}: {describe_os_error(e, run_dir)}")


def _wait(supervisor: subprocess.Popen[bytes], stop: list[int], keep: set[int],
          tell: Callable[[], None] = lambda: None) -> int:
    """The supervisor's exit code; meanwhile reap orphans, and pass a stop request on
    (and `tell` how the stopping goes)."""
    forwarded = False
    while True:
        try:
            return supervisor.wait(timeout=WAIT_POLL_S)
        except subprocess.TimeoutExpired:
            pass
        reap_orphans(keep | {supervisor.pid})
        if stop and not forwarded:
            # From a terminal every process got SIGINT already; from `kill` only we did.
            supervisor.send_signal(signal.SIGINT)
            forwarded = True
        if stop:
            tell()
