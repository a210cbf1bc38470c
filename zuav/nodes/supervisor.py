"""`zuav supervisor`: starts and watches the run's processes and writes its records.

It serves the run's settings on ``zuav/<run>/config`` (so a process started on another
machine needs nothing but the run id and an endpoint), watches every liveliness token,
and writes the run directory: the same ``config.toml``, ``episodes.jsonl`` and CSV files
as `zuav sim`, plus ``recording.mcap`` with every tick's world state, every action applied and
the metrics. With `spawn`, it starts the env and one agent per UAV as child processes
and stops them when the run ends.

With `adopt`, it replaces a supervisor that died while the run goes on (`zuav up` starts
it): it continues the run directory (no line lost or repeated: the env answers
``episodes`` with every episode line it published), starts a new recording segment,
finds the env and the agents among the processes of its process group (so it can still
restart, kill and freeze them), and serves the checkpoints it finds on disk.

The node wires its parts, each with its own module and `on_*` entry points:

    children.Children              the env and agent processes: start, adopt, restart,
                                   chaos, stop
    checkpoint_store.CheckpointStore  collect, store, serve checkpoints; save policies
    ledger.EpisodeLedger           each episode line written once, in order
    world_ledger.WorldLedger       each world state handled once, in order, gaps fetched
    faults.FaultLog                faults, recorded and counted per episode
    zuav.run.recording.Recorder        the MCAP recording
"""

from __future__ import annotations

import logging
import time
from collections import defaultdict
from pathlib import Path
from typing import Any

import zenoh

from zuav.mesh import codec, keys
from zuav.mesh.messages import Action, AgentStats, Control, Episode, Starting, WorldState
from zuav.model.metrics import fleet_hovered
from zuav.nodes.actor import Node
from zuav.nodes.checkpoint_store import CheckpointStore
from zuav.nodes.children import Children
from zuav.nodes.faults import FaultLog
from zuav.nodes.ledger import EpisodeLedger
from zuav.nodes.scene_feed import SceneFeed
from zuav.nodes.segments import SegmentBook
from zuav.nodes.start_watch import StartWatch
from zuav.nodes.wire import record_other_kinds
from zuav.nodes.world_ledger import WorldLedger
from zuav.progress import Bar, Joining, Progress, phase
from zuav.run.files import describe_os_error, is_storage_error
from zuav.run.learning import Collector
from zuav.run.recording import Recorder
from zuav.run.runlog import RunDir, read_episodes

log = logging.getLogger("zuav.supervisor")

FLUSH_S = 1.0
"""The recording's chunk in progress is ended at least this often (and at every episode
line): a supervisor killed outright loses at most about this much of the recording."""
LOOP_S = 0.25
"""How long the main loop handles messages before it looks at the processes again."""
STATE_QUERY_S = 5.0
"""Timeout of one query for an agent's snapshot."""
EPISODES_QUERY_S = 2.0
"""Timeout of the query for the env's episode lines."""
WORLDS_QUERY_S = 2.0
"""Timeout of a query for the world states of an episode the env still holds."""
ADOPT_WAIT_S = 5.0
"""How long a supervisor that takes over waits for the tokens of what it adopted."""
FIRST_TICK_WAIT_S = 2.0
"""How long a supervisor that takes over waits for its first world state."""
END_WAIT_S = 30.0
"""After `done`: how long to wait for the last episode line, statistics, checkpoints."""
TELL_ENV_S = 10.0
"""Then how long to stay for the env's `written` query (it asks within a second or so)."""
PROGRESS_EVERY = 50
"""The progress bar moves every this many ticks (and at each episode line)."""


class SupervisorNode(Node):
    role = "supervisor"

    def __init__(self, run_dir: Path, conf: zenoh.Config, connect: str | None = None,
                 spawn: bool = False, progress: bool = False, lease_ms: int = 1000,
                 agents: list[int] | None = None, first_episode: int = 0,
                 adopt: bool = False, env_listen: str | None = None,
                 live: str | None = None, zenoh_config: str | None = None,
                 live_fd: int | None = None) -> None:
        self.adopt = adopt
        self.live = live  # --live [HOST:]PORT: the Foxglove WebSocket server (SceneFeed)
        self.live_fd = live_fd  # the socket listening there, from zuav up's launcher
        self.rundir = RunDir.adopt(run_dir) if adopt else RunDir.open(run_dir)
        if adopt:  # the run goes on from its last whole episode line
            lines = read_episodes(run_dir)
            first_episode = int(lines[-1]["episode"]) + 1 if lines else 0
        self.first_episode = first_episode
        super().__init__(self.rundir.run_id, conf)
        self.settings = s = self.rundir.settings
        self.config_toml = s.resolved().to_toml()
        self.spawn = spawn
        self.show_progress = progress
        self.members: set[tuple[str, int | None]] = set()
        self.ticks = 0
        self.finished = False
        self.failed: str | None = None
        self.unsaved: str | None = None
        """Why the run, every episode line written, is not `complete` (no policies, or
        an episode in which no action reached the env)."""
        self.hovered: list[int] = []  # episodes in which no action reached the env
        self.bar: Bar | None = None
        self.last_line: dict[str, Any] | None = None
        self.first_tick: tuple[int, int] | None = None
        self.worlds = WorldLedger(self.on_state, self.query_worlds,
                                  None if adopt else (first_episode, -1))
        self.acted: tuple[int, set[int]] = (-1, set())  # the last step's episode, who acted
        self.stats_seen: defaultdict[int, set[int]] = defaultdict(set)
        self.adoption: dict[str, Any] | None = None
        self.env_ended: str | None = None
        """How the env ended if its `done` never came (`Children.env_ended`)."""
        self.told_env = False
        """The env was told that every episode line is written (it leaves on that)."""
        self.env_waiting = False
        """The env asked `written` with lines missing here: it ended the run meanwhile."""
        self.faults = FaultLog(lambda kind, msg: self.recorder.write(kind, msg), first_episode)
        self.ledger = EpisodeLedger(first_episode, self.on_line, self.query_episodes)
        self.store = CheckpointStore(self.rundir, self.faults, self.drops, self.ask_state,
                                     first_episode, from_disk=adopt)
        self.children = Children(
            self.rundir, self.faults,
            list(range(s.world.uavs)) if agents is None else agents, connect, env_listen,
            lease_ms, checkpoint_of=lambda j: self.store.latest.get(j, -1),
            # Every episode line in, an agent that leaves has finished (it may have
            # waited for its last snapshot to be taken), even before `done` is heard.
            finished=lambda: self.finished or self.ledger.done >= s.run.episodes,
            stopping=self.stop_requested.is_set,
            adopting=adopt, zenoh_config=zenoh_config)
        self.learning = Collector(self.settings.world.uavs, self.write_learning, first_episode)
        self.learning.absent = self.children.given_up  # the same set: not waited for
        self.joining = Joining(self.settings, quiet=not progress or adopt)

    # -- lifecycle ---------------------------------------------------------------------
    def on_start(self) -> None:
        run = self.run
        self.recorder = Recorder.for_run(self.rundir.path, run, self.config_toml)
        self.segments = SegmentBook(self.rundir.path, self.rundir.meta,
                                    self.settings.mesh.record_every, self.recorder.path)
        self.segments.count_earlier()
        if not self.adopt and self.first_episode > 0:  # a resumed run: a new part
            meta = self.rundir.meta
            self.rundir.update(**self.children.counters(), episodes_done=self.first_episode,
                               resumes=[
                *(meta.get("resumes") or []),
                {"time": time.time(), "first_episode": self.first_episode,
                 "segment": self.recorder.path.name}])
        self.scene = SceneFeed(self.rundir.path, self.settings, self.live, self.live_fd)
        self.queryable(keys.config(run), self.on_config_query)
        self.queryable(keys.written(run), self.on_written_query)
        self.queryable(keys.stored_all(run), self.on_stored_query)
        for j in range(self.settings.world.uavs):
            self.queryable(keys.checkpoint(run, j),
                           lambda q, j=j: self.store.on_checkpoint_query(q, j))
        self.watch_liveliness(keys.alive_all(run), self.on_alive)
        self.subscribe(keys.world(run), self.on_world)
        self.subscribe(keys.episode(run), self.on_episode)
        self.subscribe(keys.agent_stats_all(run), self.on_stats)
        self.subscribe(keys.control(run), self.on_control)
        starting = self.publisher(keys.message_key(Starting.KIND, run))
        self.start_watch = StartWatch(
            self.children.agents, self.settings.mesh.start_timeout_s,
            tell=lambda uavs, waited: starting.put(codec.encode(Starting(run=run, uavs=uavs,
                                                                         waited_s=waited))),
            say=lambda line: phase(line, not self.show_progress))
        record_other_kinds(self, self.recorder.write,  # a plugin's kinds: recorded only
                           (WorldState, Action, Episode, AgentStats, Control))
        self.token(keys.alive(run, "supervisor"))
        if self.spawn and self.children.env_local and self.children.connect:
            # What a process of this host connects to: the router and the env's own port
            # (the env dials no peer, so one that connects only to the router may never
            # reach it: docs/protocol.md).
            self.rundir.update(endpoints={
                "router": self.children.connect,
                "env": self.children.env_local})
        if self.spawn and self.adopt:
            self.failed = self.children.adopt(
                env_needed=self.ledger.done < self.settings.run.episodes)
        elif self.spawn:
            self.children.start(self.first_episode)

    def main(self) -> int:
        s = self.settings
        if self.adopt:
            if self.ledger.done >= s.run.episodes and "env" not in self.children.procs:
                self.finished = True  # the dead supervisor saw the run through
                self.ledger.fetched.append(s.run.episodes - 1)  # its statistics are not coming
            if not self.failed:
                self.adopt_run()
        with Bar(s, quiet=not self.show_progress, first_episode=self.first_episode) as bar:
            self.bar = bar
            while not self.finished:
                self.pump(lambda: self.finished, timeout=LOOP_S)
                if self.stop_requested.is_set():
                    return 130
                self.failed = self.children.check(self.agents_alive()) or self.failed
                if self.first_tick is None and not self.adopt:  # the run's start
                    self.failed = self.start_watch.look(self.agents_alive()) or self.failed
                ended = None if self.failed else self.children.env_ended()
                if ended is not None:
                    self.env_ended = ended
                    # Its `done` came while this supervisor could not hear it (frozen, or
                    # busy adopting the run), or the env died: finish as after `done`,
                    # boundedly (END_WAIT_S); the episode lines say which it was.
                    log.warning("the env process has ended (%s) but its `done` never came: "
                                "waiting up to %.0f s for the run's last episode lines",
                                "exit code 0" if ended == "cleanly" else
                                "started by an earlier supervisor, exit code unknown",
                                END_WAIT_S)
                    self.finished = True
                self.store.ask_due()
                if self.env_waiting and self.ledger.done < s.run.episodes:
                    self.ledger.fetch()  # (at most every FETCH_EVERY_S)
                if time.monotonic() - self.recorder.flushed_at >= FLUSH_S:
                    self.recorder.flush()  # what a killed supervisor loses: at most this
                if self.failed:
                    log.error("run failed: %s", self.failed)
                    return 1
            # `done` may overtake the last Episode line and the agents' last statistics:
            # wait for them, boundedly (an agent that died since will not send its own),
            # with the bar still up: the last episode's figures end it, on its line.
            last = s.run.episodes - 1
            agents = self.agents_alive()  # as `done` came

            def complete() -> bool:
                # Statistics sent while no supervisor ran are not waited for.
                return (self.ledger.done >= s.run.episodes and not self.store.collecting
                        and (last in self.ledger.fetched or agents <= self.stats_seen[last]))

            end = time.monotonic() + END_WAIT_S
            while not self.pump(complete, timeout=LOOP_S) and time.monotonic() < end:
                if self.stop_requested.is_set():
                    return 130
                self.store.ask_due()
                if self.ledger.done < s.run.episodes:
                    self.ledger.fetch()
        if self.ledger.done < s.run.episodes:
            why = (f"{self.ledger.done} of {s.run.episodes} episode lines came before the "
                   f"env ended; `zuav up --resume {self.rundir.path}` continues the run")
            if self.env_ended == "unknown":  # it may have died: the run failed
                self.failed = self.failed or f"the env process is gone: {why}"
                log.error("run failed: %s", self.failed)
            else:  # it ended the run: the lines of the gap are lost (`interrupted`)
                log.error("run interrupted: %s", why)
            return 1
        lacking = self.store.save_policies()
        if lacking:
            # Their agents left first (a supervisor frozen over the run's end, and then
            # killed or woken too late): the run has no policies, so it is not complete.
            self.unsaved = (f"the last episode's checkpoints of UAVs {lacking} never "
                            "reached a supervisor (their agents left first): no policies "
                            f"were saved; `zuav up --resume {self.rundir.path}` runs the "
                            "episodes after the last checkpoint every UAV has again")
            log.error("run interrupted: %s", self.unsaved)
        if self.hovered:
            why = (f"no action reached the env in episode(s) "
                   f"{', '.join(str(e + 1) for e in self.hovered)} (counted from 1): every "
                   "UAV hovered throughout, so they do not measure the approach")
            self.unsaved = f"{self.unsaved}; {why}" if self.unsaved else why
            log.error("run interrupted: %s", why)
        # The env stays until it is told every line is written (`written`): stay to tell
        # it, boundedly (it asks once its agents have left; one of ours ends with us).
        self.pump(lambda: self.told_env or ("env", None) not in self.members,
                  timeout=TELL_ENV_S)
        return 1 if self.unsaved else 0

    def on_failure(self, exc: BaseException) -> None:
        if isinstance(exc, OSError) and is_storage_error(exc):  # one line; on_stop: `failed`
            self.failed = describe_os_error(exc, self.rundir.path)
            log.error("run failed: %s", self.failed)
        else:
            super().on_failure(exc)

    def on_stop(self) -> None:
        self.children.stop()
        try:
            self.store.give_up_all("before the run ended")
        except OSError:  # its fault could not be recorded (a full disk): on_failure said
            pass
        try:
            self.recorder.close()
        except OSError as e:
            self.failed = self.failed or describe_os_error(e, self.recorder.path)
        try:
            self.scene.close()
        except (OSError, RuntimeError) as e:  # the SDK's MCAP writer, on a full disk
            self.failed = self.failed or f"cannot close scene.mcap: {e}"
        try:
            self._close_rundir()
        except OSError as e:  # run.json could not be written: it is left as it was
            log.error("cannot write %s: %s", self.rundir.path / "run.json",
                      describe_os_error(e, self.rundir.path))

    def _close_rundir(self) -> None:
        if self.failed:
            status = "failed"
        elif self.finished and self.ledger.done >= self.settings.run.episodes \
                and not self.unsaved:
            status = "complete"
        else:
            status = "interrupted"
        self.learning.flush()
        if self.bar:
            self.bar.finish()
        self.rundir.note(bad_messages=self.drops.as_dict(),
                         **self.segments.report(self.recorder.closed), **self.worlds.report(),
                         **self.children.counters(), **self.asks_answered())
        if self.adoption is not None:  # what was known only later (the entry is run.json's)
            self.adoption["first_tick"] = list(self.first_tick) if self.first_tick else None
            self.adoption["episodes_fetched"] = list(self.ledger.fetched)
        self.rundir.close(status, self.failed or self.unsaved)

    def asks_answered(self) -> dict[str, Any]:
        """run.json `checkpoint_asks`: per UAV, the checkpoint asks answered over the
        run's parts (asks, not restores: `restored` says what was loaded)."""
        total = {int(j): int(n) for j, n in
                 (self.rundir.meta.get("checkpoint_asks") or {}).items()}
        for j, n in self.store.asks.items():
            total[j] = total.get(j, 0) + n
        return {"checkpoint_asks": {str(j): n for j, n in sorted(total.items())}} \
            if total else {}

    def adopt_run(self) -> None:
        """Take over from a dead supervisor: the tokens of what runs, the episode lines
        published while no supervisor ran (from the env), the checkpoints it was
        collecting, the agents that died meanwhile; then record the restart."""
        s = self.settings
        ours = set(self.children.agents)
        self.pump(lambda: ("env", None) in self.members and ours <= self.agents_alive(),
                  timeout=ADOPT_WAIT_S)
        self.ledger.fetch(force=True)
        # The checkpoints of the last checkpoint episode written, where they are missing
        # (the dead supervisor was collecting them).
        last = max((e for e in range(self.ledger.done) if s.is_checkpoint_episode(e)),
                   default=None)
        if last is not None:
            self.collect(last, only={j for j in range(s.world.uavs)
                                     if self.store.latest.get(j, -1) < last})
        over = self.ledger.done >= s.run.episodes  # the env stayed for its lines: no more ticks
        if not over:
            self.pump(lambda: self.first_tick is not None, timeout=FIRST_TICK_WAIT_S)
            self.children.replace_lost()  # (after the run, its agents left on `done`)
        entry = {"time": time.time(), "segment": self.recorder.path.name,
                 "first_tick": list(self.first_tick) if self.first_tick else None,
                 "episodes_written_before": self.first_episode,
                 "episodes_fetched": list(self.ledger.fetched),
                 "agents_adopted": self.children.adopted_agents(),
                 "agents_lost": list(self.children.lost),
                 "checkpoints": {str(j): e for j, e in sorted(self.store.latest.items())},
                 "torn_writes_removed": list(self.store.torn_removed)}
        self.adoption = entry
        meta = self.rundir.meta
        self.rundir.update(supervisor_restarts=int(meta.get("supervisor_restarts", 0)) + 1,
                           adoptions=[*(meta.get("adoptions") or []), entry])
        self.faults.on_fault(
            "supervisor_restarted", -1,
            f"adopted the env and agents {entry['agents_adopted']}; recording from "
            f"{entry['first_tick']} in {entry['segment']}; episode lines fetched from "
            f"the env: {self.ledger.fetched}; checkpoints on disk: {entry['checkpoints']}"
            + (f"; torn writes removed: {entry['torn_writes_removed']}"
               if entry["torn_writes_removed"] else ""))

    # -- the mesh, for the parts --------------------------------------------------------
    def agents_alive(self) -> set[int]:
        """The agents whose liveliness tokens are up."""
        return {u for role, u in self.members if role == "agent" and u is not None}

    def collect(self, episode: int, only: set[int] | None = None) -> None:
        """Ask every live agent (of `only`) for its snapshot of `episode` or a later one:
        those whose tokens are up, and those that acted in its last step seen (a token
        can reach us later than the agent's actions reach the env, through another
        host's router)."""
        alive = self.agents_alive()
        if self.acted[0] == episode:
            alive |= self.acted[1]
        self.store.collect(episode, alive if only is None else alive & only)

    def ask_state(self, j: int) -> None:
        key = keys.agent_state(self.run, j)

        def on_reply(reply: Any) -> None:
            data = self.reply_body(reply, key, "state")  # UAV j's own, signed
            if data is not None:
                self.store.on_state_reply(key, data)
        self.get(key, on_reply, timeout=STATE_QUERY_S)

    def query_episodes(self) -> list[Episode]:
        """Every episode line the env published (one reply per line, all on one key)."""
        return self.fetch(keys.episodes(self.run), Episode, timeout=EPISODES_QUERY_S)

    def query_worlds(self, episode: int) -> list[WorldState]:
        """The world states of `episode` the env still holds (those of another episode
        are dropped)."""
        key = keys.worlds(self.run, episode)
        got = self.fetch(key, WorldState, timeout=WORLDS_QUERY_S)
        for w in got:
            if w.episode != episode:
                self.drops.drop(WorldState.KIND, "wrong_episode", key)
        return [w for w in got if w.episode == episode]

    # -- handlers ----------------------------------------------------------------------
    def on_config_query(self, query: Any) -> None:
        query.reply(query.key_expr, self.config_toml.encode())

    def on_written_query(self, query: Any) -> None:
        """How many episode lines are in episodes.jsonl (those of earlier parts too), in
        decimal: the env leaves a run it ended once that is all of them."""
        query.reply(query.key_expr, str(self.ledger.done).encode())
        if self.ledger.done >= self.settings.run.episodes:
            self.told_env = True
        else:  # it has ended the run and has the lines we lack: the main loop fetches them
            self.env_waiting = True

    def on_stored_query(self, query: Any) -> None:
        """The episode of the asking UAV's latest stored checkpoint, in decimal (-1 for
        none): its agent leaves a run it ended once that is its last snapshot's."""
        key = str(query.key_expr)
        try:
            j = keys.parse_key(key).uav
        except ValueError:
            self.drops.drop("stored", "bad_key", key)
            return
        if j is None or j >= self.settings.world.uavs:
            self.drops.drop("stored", "unknown_uav", key)
            return
        query.reply(query.key_expr, str(self.store.latest.get(j, -1)).encode())

    def on_alive(self, sample: Any) -> None:
        try:
            member = keys.parse_alive(str(sample.key_expr))
        except ValueError:
            return
        joined = sample.kind == zenoh.SampleKind.PUT
        was_member = member in self.members
        (self.members.add if joined else self.members.discard)(member)
        log.info("%s %s", "joined" if joined else "left", member)
        role, uav = member
        if joined and not was_member and self.ledger.done == self.first_episode:
            self.joining(role, self.members)  # the start-up phases
        if role == "env" and (joined or was_member):
            self.children.on_env_token(joined)
        if role == "agent" and uav is not None and not joined and was_member:
            self.children.on_agent_down(uav)  # once per token: a repeated DELETE changes nothing

    def on_world(self, sample: Any) -> None:
        w = self.decode(sample, WorldState)
        if w is not None:
            why = self.worlds.on_world(w)
            if why is not None:
                self.drops.drop(WorldState.KIND, why, str(sample.key_expr))

    def on_state(self, w: WorldState) -> None:
        """The world ledger's next world state: recorded, shown, counted."""
        if w.tick > 0:
            self.acted = (w.episode, set(range(self.settings.world.uavs)) - set(w.missed))
        if w.tick > 0 and self.records(w.tick - 1):
            self.record_actions(w)  # the actions of the step, before the world after it
        if self.records(w.tick):
            self.recorder.write("world", w)
        self.scene.world(w)
        if self.first_tick is None:
            self.first_tick = (w.episode, w.tick)
        self.faults.at_episode(w.episode)
        self.rundir.write_tick(w)
        if w.tick > 0:
            if self.records(w.tick):
                self.ticks += 1
                self.segments.add(w.episode, w.tick)
            self.children.on_tick()
            if self.bar and self.ticks % PROGRESS_EVERY == 0:
                self.bar(Progress(w.episode, w.tick, self.ticks, self.last_line))

    def on_episode(self, sample: Any) -> None:
        e = self.decode(sample, Episode)
        if e is not None:
            self.ledger.on_episode(e)

    def on_line(self, e: Episode) -> None:
        """The ledger's next episode line: recorded, written, checkpoints collected."""
        self.recorder.write("episode", e)
        line = dict(e.metrics)
        faults = self.faults.take_counts(e.episode)
        line["agent_deaths"] = faults["died"]
        line["agent_restarts"] = faults["restarted"]
        self.rundir.note(segments=self.segments.now())  # written with the line
        self.rundir.write_episode(line)
        self.recorder.flush()
        self.faults.at_episode(e.episode + 1)
        self.last_line = dict(e.metrics)
        if fleet_hovered(line, self.settings):
            self.hovered.append(e.episode)
        if self.settings.is_checkpoint_episode(e.episode):
            self.collect(e.episode)
        if self.bar:
            self.bar(Progress(e.episode, self.settings.run.steps, self.ticks, self.last_line))

    def record_actions(self, w: WorldState) -> None:
        """The actions the env applied in the step to `w` (of tick ``w.tick - 1``), one
        `Action` record per UAV that acted: read from the world state, so that no
        agent's action has to reach the supervisor too."""
        if w.moves is None or w.actions is None:
            return
        missed, goals = set(w.missed), set(w.goals)
        for j in range(w.moves.shape[0]):
            if j not in missed:
                self.recorder.write("action", Action(
                    run=w.run, episode=w.episode, tick=w.tick - 1, uav=j, dx=float(w.moves[j, 0]),
                    dy=float(w.moves[j, 1]), action=int(w.actions[j]), goal=j in goals))

    def records(self, tick: int) -> bool:
        """Whether the recording holds this tick's world state and actions
        (`mesh.record_every`)."""
        n = self.settings.mesh.record_every
        return n > 0 and tick % n == 0

    def on_stats(self, sample: Any) -> None:
        st = self.decode(sample, AgentStats)
        if st is not None:
            self.recorder.write("stats", st)
            self.stats_seen[st.episode].add(st.uav)
            self.learning.add(st.episode, st.uav, st.stats)
            if "restored_episode" in st.stats:  # its first since it restored (or not)
                digest = st.stats.get("restored_digest")
                self.store.on_restored(st.uav, int(st.stats["restored_episode"]),
                                       None if digest is None else int(digest))

    def write_learning(self, line: dict[str, Any]) -> None:
        self.rundir.write_learning(line)
        if self.bar:
            self.bar.learning(line)

    def on_control(self, sample: Any) -> None:
        c = self.decode(sample, Control)
        if c is None:
            return
        self.recorder.write("control", c)
        if c.command == "done":
            self.finished = True
        elif c.command == "stop":
            self.failed = f"the env stopped the run: {c.reason}"
