"""The supervisor's child processes: start, adopt, restart, inject faults, stop.

With `spawn`, the supervisor starts the env and one agent per local UAV as child
processes (`subprocess`, never fork after a session is open; the agents forked from a
zygote that has opened none, `zuav.nodes.zygote`). An agent that dies (its
liveliness token goes, or its process ends) is restarted from its latest checkpoint, up
to ``mesh.max_restarts`` times; then its UAV hovers. A supervisor that replaces a dead
one adopts the processes the dead one started, found in the process group
(`procgroup.Adopted`). ``--chaos`` kills and freezes agents with a seeded chance per
tick (`on_tick`). What a successor must know (restarts, given up) goes to run.json at
once.

Slow is not dead. A process whose liveliness token went is declared dead only when it
really cannot answer: its process ended, or it is stopped (SIGSTOP: state ``T`` in
/proc). One that is still there and running was only slow (a loaded machine starves
its Zenoh threads past the lease): it gets `SLOW_GRACE_S` to come back before it is
judged hung and replaced. An agent on another machine is never restarted by us.
"""

from __future__ import annotations

import logging
import os
import signal
import subprocess
import time
from collections.abc import Callable
from typing import Any

import numpy as np

from zuav import spawn
from zuav.config import Settings
from zuav.interrupt import starting_children
from zuav.mesh.session import local_endpoint
from zuav.nodes.faults import FaultLog
from zuav.nodes.procgroup import (
    Adopted,
    Child,
    lifeline_fds,
    node_pids,
    stopped,
)
from zuav.nodes.zygote import Zygote
from zuav.registry import APPROACHES
from zuav.run.runlog import RunDir

log = logging.getLogger("zuav.supervisor")

EXIT_WAIT_S = 0.5
"""An agent whose token went and that is going away ends within this (else it is hung)."""
ADOPTED_DECIDE_S = 0.5
"""How long after an adopted agent's token went it is judged (a `done` may be coming)."""
ENV_TOKEN_GONE_S = 10.0
"""How long the env's liveliness token may be gone, its process stopped (SIGSTOP), while
the run goes on, before it is judged frozen for good: it is ended and the run fails
(resumable). A shorter freeze costs only time: woken, the env waits for its links and
asks its agents again (`zuav.nodes.env`). Less than the agents' own patience with an
unreachable env (`agent_end.ENV_GONE_S`), so that the run is still whole when it wakes."""
SLOW_GRACE_S = 60.0
"""How long a process whose token went but that still runs (not stopped, not ended) may
stay away before it is judged hung and ended: a loaded machine makes processes slow, not
dead (issue #13)."""
KILL_WAIT_S = 5.0
"""How long an adopted process may take to end on SIGKILL before it is reported."""
STOP_GRACE_S = 5.0
"""How long children get to end on their own at the run's end before SIGKILL."""


def node_command(role: str, run: str, connect: list[str], lease_ms: int,
                 *extra: str) -> list[str]:
    """The command line that starts a node of this run on this machine."""
    return spawn.command(role, "--run", run,
                         *[a for e in connect for a in ("--connect", e)],
                         "--lease-ms", str(lease_ms), *extra)


def agent_torch(settings: Settings) -> list[str]:
    """``--no-torch`` for the agents of a run that need no torch (a greedy DQN fleet),
    else nothing."""
    s = settings.run
    return [] if APPROACHES[s.approach].needs_torch(s.learn) else ["--no-torch"]


class Children:
    """The env and the local agents, as processes we started or adopted."""

    def __init__(self, rundir: RunDir, faults: FaultLog, local_agents: list[int],
                 connect: str | None, env_listen: str | None, lease_ms: int,
                 checkpoint_of: Callable[[int], int], finished: Callable[[], bool],
                 stopping: Callable[[], bool], adopting: bool = False,
                 zenoh_config: str | None = None) -> None:
        self.rundir, self.run, self.settings = rundir, rundir.run_id, rundir.settings
        self.faults = faults
        self.local_agents = local_agents
        self.connect = connect
        # With env_listen, the env accepts peers on that fixed endpoint and every agent
        # connects to it as well as to the router: a restarted agent then rejoins the run
        # through the env when the router is gone.
        self.env_listen = env_listen
        self.lease_ms = lease_ms
        self.relinking: Callable[[], bool] = lambda: False
        """Whether the supervisor's links are being made again after a stall of its own
        (its agents' tokens then go and come back: said once, not per agent)."""
        self.zenoh_config = zenoh_config
        """The supervisor's Zenoh config file (TLS, access control), given to every child:
        an access-control list binds only the process that holds it (deploy/README.md)."""
        self.checkpoint_of = checkpoint_of
        """The episode of UAV j's latest stored checkpoint (-1: none), for the log."""
        self.finished = finished
        self.stopping = stopping
        self.procs: dict[str, Child] = {}
        self.agents: dict[int, Child] = {}
        """The agents we drive (started or adopted), by UAV; not those given up."""
        # run.json's `restarts` count over the whole run, resumes included. The budget
        # (mesh.max_restarts) is per part: a supervisor that takes over goes on with it,
        # a resumed run (every agent started afresh) gets it whole again, and what was
        # given up before moves to `given_up_before_resume`.
        meta = rundir.meta
        total = {int(j): int(n) for j, n in (meta.get("restarts") or {}).items()}
        if adopting:
            self.before = {int(j): int(n) for j, n in
                           (meta.get("restarts_before_resume") or {}).items()}
            self.given_up: set[int] = set(meta.get("given_up") or [])
            self.given_up_before: list[int] = list(meta.get("given_up_before_resume") or [])
        else:
            self.before, self.given_up = total, set()
            self.given_up_before = sorted(set(meta.get("given_up_before_resume") or [])
                                          | set(meta.get("given_up") or []))
        self.restarts: dict[int, int] = {j: n - self.before.get(j, 0)
                                         for j, n in total.items()
                                         if n - self.before.get(j, 0) > 0}
        """This part's restarts (the budget); run.json has the totals."""
        self.frozen: dict[int, tuple[Child, float]] = {}
        self.adopted_down: dict[int, float] = {}
        """Adopted agents whose token went: when to decide (a `done` may be on its way)."""
        self.slow: dict[int, float] = {}
        """Agents whose token went while their process still runs: when to give up
        waiting for them to come back (SLOW_GRACE_S)."""
        self.env_token_gone_at: float | None = None
        """When the env's token went (None: it is up, or was never seen)."""
        self.lost: list[int] = []
        """Agents of ours with no process when we adopted."""
        self.chaos = np.random.default_rng([self.settings.chaos.seed, 0xC4A05])
        self.zygote: Zygote | None = None
        """What the local agents are forked from (`warm`)."""
        self.cold = False
        """The zygote failed: agents start as new processes."""

    @property
    def env_local(self) -> str | None:
        """The env's own endpoint for a process of this host (None: it has none)."""
        return local_endpoint(self.env_listen) if self.env_listen else None

    def note_endpoints(self) -> None:
        """run.json's ``endpoints``: what a process of this host connects to, the router
        and the env's own port (the env dials no peer, so one that connects only to the
        router may never reach it: docs/protocol.md)."""
        if self.env_local and self.connect:
            self.rundir.update(endpoints={"router": self.connect, "env": self.env_local})

    # -- starting ----------------------------------------------------------------------
    def start(self, first_episode: int) -> None:
        """The env, then every local agent (restoring checkpoints in a resumed run)."""
        assert self.connect, "spawning needs the endpoint children connect to"
        # Every agent and the supervisor connect to the env's own port, so the env need
        # dial no peer, and never redials one whose host was cut off (make_config).
        if self.local_agents:
            self.warm()  # its imports, while the env starts
        hub = ["--hub"] if self.settings.mesh.hub else []
        listen = ["--listen", self.env_listen, "--no-dial", *hub] if self.env_listen else []
        self._popen("env", node_command("env", self.run, [self.connect], self.lease_ms,
                                        *listen, "--first-episode", str(first_episode),
                                        *self.key_option("env"), *self.config_option()))
        # A resumed run's agents, and an evaluation's (run.json start_from: they fly
        # trained policies), start from what the supervisor serves them.
        restore = first_episode > 0 or bool(self.rundir.meta.get("start_from"))
        for j in self.local_agents:
            self.start_agent(j, restore=restore)

    def key_option(self, principal: str) -> list[str]:
        """``--key FILE``: the node's credentials in the run directory (made with it)."""
        from zuav.mesh.identity import credential_path

        return ["--key", str(credential_path(self.rundir.path, principal))]

    def config_option(self) -> list[str]:
        """``--zenoh-config FILE``, the supervisor's own, if it has one."""
        return [] if self.zenoh_config is None else ["--zenoh-config", self.zenoh_config]

    def _popen(self, name: str, cmd: list[str]) -> subprocess.Popen[bytes]:
        # The launcher's lifeline, passed on: this child stops when the launcher is gone.
        with starting_children():
            p = self.procs[name] = subprocess.Popen(cmd, stdin=subprocess.DEVNULL,
                                                    env=spawn.environment(),
                                                    pass_fds=lifeline_fds())
        return p

    def warm(self) -> Zygote | None:
        """The agents' zygote (`zuav.nodes.zygote`), started if it is not yet: None if
        ``mesh.fork_agents`` is off or it failed (then agents start as new processes)."""
        if self.zygote is None and self.settings.mesh.fork_agents and not self.cold:
            try:
                self.zygote = Zygote(torch=not agent_torch(self.settings))
            except OSError as e:
                self.cold = True
                log.warning("agents start as new processes: no zygote (%s)", e)
        return self.zygote

    def _spawn_agent(self, name: str, cmd: list[str]) -> Child:
        """An agent process: forked from the zygote, or else a new process."""
        zygote = self.warm()
        if zygote is not None:
            try:
                p = self.procs[name] = zygote.start(cmd, fds=lifeline_fds())
                return p
            except OSError as e:
                log.warning("agents start as new processes from now on: %s", e)
                self.cold = True
                self.zygote = None
                zygote.close()
        return self._popen(name, cmd)

    def start_agent(self, j: int, restore: bool = False) -> None:
        assert self.connect is not None
        # A client of the env (started with --hub): one link, where a peer of every
        # process had one each (docs/architecture.md, "Topology"). The env alone: a
        # client that failed over to the router while the env was frozen would reach it
        # again only through two routers, after the env's links to them are made again.
        if self.env_local and self.settings.mesh.hub:
            connect, client = [self.env_local], ["--client"]
        else:
            connect, client = [self.connect, *([self.env_local] if self.env_local else [])], []
        cmd = node_command("agent", self.run, connect, self.lease_ms, "--uav", str(j), *client,
                           *(["--restore"] if restore else []), *agent_torch(self.settings),
                           *self.key_option(f"uav/{j}"), *self.config_option())
        self.agents[j] = self._spawn_agent(f"agent-{j}", cmd)

    def adopt(self, env_needed: bool) -> str | None:
        """The env and our agents, as the processes of our group that run them; the
        reason the run cannot go on, if there is no env and it is `env_needed`."""
        pgid = os.getpgrp()
        failed = None
        env = node_pids(pgid, "env")
        if env:
            self.procs["env"] = Adopted(max(env))
        elif env_needed:
            failed = ("no env process to adopt: the run cannot go on; `zuav up --resume "
                      f"{self.rundir.path}` continues it from its last checkpoint")
        for j in self.local_agents:
            pids = node_pids(pgid, "agent", j)
            if pids:
                p = self.agents[j] = self.procs[f"agent-{j}"] = Adopted(max(pids))
                p.send_signal(signal.SIGCONT)  # the dead supervisor may have frozen it
            elif j not in self.given_up:
                self.lost.append(j)
        return failed

    def adopted_agents(self) -> list[int]:
        return sorted(j for j, p in self.agents.items() if isinstance(p, Adopted))

    def replace_lost(self) -> None:
        """Restart the agents that died while no supervisor ran."""
        for j in self.lost:
            self.replace_agent(j, "gone while no supervisor ran")

    # -- watching ----------------------------------------------------------------------
    def check(self, alive: set[int]) -> str | None:
        """Look at every process (each loop of the supervisor): why the run fails, if it
        does. `alive` are the agents whose tokens are up."""
        now = time.monotonic()
        failed = None
        env = self.procs.get("env")
        # (An adopted env that is gone may have ended the run: `env_ended` says so, and
        # the episode lines decide.)
        if isinstance(env, subprocess.Popen) and env.poll() not in (None, 0):
            failed = f"the env process exited with code {env.returncode}"
        gone = self.env_token_gone_at
        # Stopped (frozen): judged at once; still running: only slow, given much longer.
        env_grace = ENV_TOKEN_GONE_S if env is not None and stopped(env.pid) else SLOW_GRACE_S
        if failed is None and gone is not None and now - gone > env_grace \
                and not self.finished() and not self.stopping() \
                and (env is None or env.poll() is None):
            if env is not None:
                env.kill()  # frozen or hung: waking, it would step without its agents
            failed = (f"the env was unreachable for over {env_grace:g} s (frozen, "
                      f"hung or cut off) and was ended; `zuav up --resume "
                      f"{self.rundir.path}` continues the run from its last checkpoint")
        for j, due in list(self.adopted_down.items()):
            if now >= due:
                del self.adopted_down[j]
                self.adopted_gone(j)
        for j, due in list(self.slow.items()):
            p = self.agents.get(j)
            if j in alive or p is None:
                del self.slow[j]  # it came back: it was only slow
                if p is not None:
                    self.note("agent %d is back: it was slow, not dead", j)
            elif self.finished() or self.stopping() or p.poll() == 0:
                del self.slow[j]  # the run is ending, or it left as it should
            elif p.poll() is not None or stopped(p.pid) or now >= due:
                del self.slow[j]
                hung = p.poll() is None and not stopped(p.pid)
                self.end_and_replace(j, p, f"away for over {SLOW_GRACE_S:g} s while "
                                           "running: hung" if hung else None)
        for j, p in list(self.agents.items()):
            if p.poll() not in (None, 0) and j not in alive and j not in self.slow:
                self.on_agent_down(j)  # it died before its token was ever seen
        return failed

    def note(self, *line: Any) -> None:
        """A warning, or only information while the links are being made again after a
        stall of the supervisor's (the supervisor says that once)."""
        (log.info if self.relinking() else log.warning)(*line)

    def end_and_replace(self, j: int, p: Child, detail: str | None = None) -> None:
        """Agent j cannot answer (ended, stopped or hung): end it if it is still there,
        and replace it."""
        if p.poll() is None:
            self.frozen.pop(j, None)
            p.kill()
            try:
                p.wait(timeout=KILL_WAIT_S)
            except subprocess.TimeoutExpired:
                log.warning("agent %d (pid %d) did not end on SIGKILL", j, p.pid)
        if detail is None:
            detail = (f"exit code {p.returncode}" if not isinstance(p, Adopted)
                      else "started by an earlier supervisor: exit code unknown")
        self.replace_agent(j, detail)

    def slow_or_dead(self, j: int, p: Child) -> bool:
        """Agent j's token went: True if it is dead (ended or stopped), else it is only
        slow and gets SLOW_GRACE_S (`check` decides)."""
        if p.poll() is not None or stopped(p.pid):
            return True
        if j not in self.slow:
            self.note("agent %d: its token went but its process runs: slow, not dead "
                      "(waiting up to %g s)", j, SLOW_GRACE_S)
            self.slow[j] = time.monotonic() + SLOW_GRACE_S
        return False

    def env_ended(self) -> str | None:
        """How the env process ended, if it did and `check` does not fail the run for it:
        ``"cleanly"`` (one we started, exit code 0: it ran every episode and said `done`,
        which a supervisor frozen at that moment never heard) or ``"unknown"`` (one an
        earlier supervisor started: its exit code is not ours to see, and whether it
        ended the run is for its episode lines to say). None while it runs."""
        env = self.procs.get("env")
        if isinstance(env, subprocess.Popen) and env.poll() == 0:
            return "cleanly"
        if isinstance(env, Adopted) and env.poll() is not None:
            return "unknown"
        return None

    def on_env_token(self, up: bool) -> None:
        """The env's token came or went (`check` decides, after ENV_TOKEN_GONE_S)."""
        self.env_token_gone_at = None if up else (self.env_token_gone_at or time.monotonic())

    def on_agent_down(self, j: int) -> None:
        """Agent j's token went away (or its process ended): restart it if it is ours."""
        p = self.agents.get(j)
        if p is None:
            if not self.finished():
                self.faults.on_fault("missing", j, "not started by this supervisor: "
                                                   "not restarted")
            return
        if isinstance(p, Adopted):
            # Its exit code is unknown: decide in a moment (check), once a `done` that
            # may be on its way is in.
            self.adopted_down.setdefault(j, time.monotonic() + ADOPTED_DECIDE_S)
            return
        try:
            code = p.wait(timeout=EXIT_WAIT_S)
        except subprocess.TimeoutExpired:
            code = None
        if code == 0 or self.finished() or self.stopping():
            return  # it finished the run, or the run is ending
        if code is None and not self.slow_or_dead(j, p):
            return  # its token lapsed but it runs: slow (check decides later)
        self.end_and_replace(j, p)  # ended, or stopped (frozen): it cannot answer

    def adopted_gone(self, j: int) -> None:
        """An adopted agent's token went a moment ago: unless the run is ending, it died
        (or froze: then it is ended) and is replaced."""
        p = self.agents.get(j)
        if not isinstance(p, Adopted) or self.finished() or self.stopping():
            return
        if p.poll() is None and not self.slow_or_dead(j, p):
            return  # its token lapsed but it runs: slow (check decides later)
        self.end_and_replace(j, p)

    def replace_agent(self, j: int, detail: str) -> None:
        """Agent j died: restart it from its latest checkpoint, or give up on it."""
        self.faults.on_fault("died", j, detail)
        n = self.restarts.setdefault(j, 0)  # run.json lists every UAV that died
        if n >= self.settings.mesh.max_restarts:
            self.given_up.add(j)
            self.agents.pop(j, None)
            self.faults.on_fault("gave_up", j, f"after {n} restarts its UAV hovers "
                                               "for the rest of the run")
        else:
            self.restarts[j] = n + 1
            self.start_agent(j, restore=True)
            self.faults.on_fault("restarted", j, f"restart {n + 1}; the latest stored "
                                                 f"checkpoint is of episode "
                                                 f"{self.checkpoint_of(j)} (run.json "
                                                 "`restored` says which one it loaded)")
        # What a supervisor that replaces this one must know.
        self.rundir.update(**self.counters())

    def counters(self) -> dict[str, object]:
        """run.json's restarts (over the whole run) and given_up (in this part)."""
        total = dict(self.before)
        for j, n in self.restarts.items():
            total[j] = total.get(j, 0) + n
        out: dict[str, object] = {
            "restarts": {str(k): n for k, n in sorted(total.items())},
            "given_up": sorted(self.given_up)}
        if self.before:
            out["restarts_before_resume"] = {str(k): n for k, n in sorted(self.before.items())}
        if self.given_up_before:
            out["given_up_before_resume"] = self.given_up_before
        return out

    # -- chaos -------------------------------------------------------------------------
    def on_tick(self) -> None:
        """--chaos: per tick, kill or freeze each agent we drive with a seeded chance,
        and let frozen ones go on once their time is up."""
        c = self.settings.chaos
        now = time.monotonic()
        for j, (p, until) in list(self.frozen.items()):
            if now >= until:
                del self.frozen[j]
                if p.poll() is None:
                    p.send_signal(signal.SIGCONT)
        if c.kill_agent <= 0.0 and c.stop_agent <= 0.0:
            return
        for j, p in sorted(self.agents.items()):
            r = self.chaos.random()
            if j in self.frozen or p.poll() is not None:
                continue
            if r < c.kill_agent:
                p.kill()
                self.faults.on_fault("chaos_kill", j, "SIGKILL")
            elif r < c.kill_agent + c.stop_agent:
                p.send_signal(signal.SIGSTOP)
                self.frozen[j] = (p, now + c.stop_seconds)
                self.faults.on_fault("chaos_stop", j, f"SIGSTOP for {c.stop_seconds:g} s")

    # -- stopping ----------------------------------------------------------------------
    def stop(self, grace_s: float = STOP_GRACE_S) -> None:
        """Let children finish on their own (they stop on `done`), then end them."""
        end = time.monotonic() + grace_s
        for p in self.procs.values():
            if p.poll() is None and not self.finished():
                p.terminate()
        for p in self.procs.values():
            try:
                p.wait(timeout=max(end - time.monotonic(), 0.1))
            except subprocess.TimeoutExpired:
                p.kill()
                p.wait()
        if self.zygote is not None:
            self.zygote.close()
            self.zygote = None
