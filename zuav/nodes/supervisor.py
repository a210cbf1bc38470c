"""`zuav supervisor`: starts and watches the run's processes and writes its records.

It serves the run's settings (``zuav/<run>/config``), watches every liveliness token and
writes the run directory: what `zuav sim` writes, plus the MCAP recording. With `spawn`
it starts the env and an agent per UAV; with `adopt` it takes over a run whose
supervisor died. The node only wires and feeds its parts (docs/architecture.md, "The
supervisor"): `Children`, `CheckpointStore`, `EpisodeLedger`, `WorldLedger`, `Tape`,
`FaultLog`, `RunEnd`, `Adoption`, `SceneFeed`, `StartWatch`, `Collector`, `Members`,
`Asks`, `LineWriter`.
"""

from __future__ import annotations

import logging
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import zenoh

from zuav.mesh import codec, keys
from zuav.mesh.messages import Action, AgentStats, Control, Episode, Starting, WorldState
from zuav.nodes.actor import Handler, Node
from zuav.nodes.adoption import Adoption, take_over
from zuav.nodes.asks import Asks
from zuav.nodes.checkpoint_store import CheckpointStore
from zuav.nodes.children import Children
from zuav.nodes.faults import FaultLog
from zuav.nodes.ledger import EpisodeLedger
from zuav.nodes.lines import LineWriter
from zuav.nodes.members import Members
from zuav.nodes.run_end import END_WAIT_S, TELL_ENV_S, RunEnd
from zuav.nodes.scene_feed import SceneFeed
from zuav.nodes.segments import SegmentBook
from zuav.nodes.start_watch import StartWatch
from zuav.nodes.tape import Tape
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
        self.adopt, self.spawn, self.show_progress = adopt, spawn, progress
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
        self.members = Members()
        self.finished = False
        self.failed: str | None = None
        self.bar: Bar | None = None
        self.last_line: dict[str, Any] | None = None
        self.first_tick: tuple[int, int] | None = None
        self.acted: tuple[int, set[int]] = (-1, set())  # the last step's episode, who acted
        self.adoption: Adoption | None = None
        self.recorder = Recorder.for_run(self.rundir.path, self.run, self.config_toml)
        self.segments = SegmentBook(self.rundir.path, self.rundir.meta, s.mesh.record_every,
                                    self.recorder.path)
        self.tape = Tape(self.recorder, self.segments, self.rundir, s.mesh.record_every)
        self.faults = FaultLog(self.recorder.write, first_episode)
        self.asks = Asks(self.run, self.get, self.fetch, self.reply_body, self.drops)
        self.worlds = WorldLedger(self.on_state, self.asks.worlds,
                                  None if adopt else (first_episode, -1))
        self.ledger = EpisodeLedger(first_episode, self.on_line, self.asks.episodes)
        self.store = CheckpointStore(
            self.rundir, self.faults, self.drops,
            lambda j: self.asks.state(j, self.store.on_state_reply), first_episode,
            from_disk=adopt)
        self.end = RunEnd(s, self.rundir.path, self.ledger, self.store)
        self.lines = LineWriter(s, self.rundir, self.recorder, self.segments, self.faults,
                                self.end)
        self.children = Children(
            self.rundir, self.faults,
            list(range(s.world.uavs)) if agents is None else agents, connect, env_listen,
            lease_ms, checkpoint_of=lambda j: self.store.latest.get(j, -1),
            # Every episode line in, an agent that leaves has finished (it may have
            # waited for its last snapshot to be taken), even before `done` is heard.
            finished=lambda: self.finished or self.end.lines_in,
            stopping=self.stop_requested.is_set,
            adopting=adopt, zenoh_config=zenoh_config)
        self.learning = Collector(s.world.uavs, self.write_learning, first_episode)
        self.joining = Joining(s, quiet=not progress or adopt)

    # -- lifecycle ---------------------------------------------------------------------
    def on_start(self) -> None:
        run, s = self.run, self.settings
        self.segments.count_earlier()
        if not self.adopt and self.first_episode > 0:  # a resumed run: a new part
            self.rundir.update(**self.children.counters(), episodes_done=self.first_episode,
                               resumes=[*(self.rundir.meta.get("resumes") or []), {
                                   "time": time.time(), "first_episode": self.first_episode,
                                   "segment": self.recorder.path.name}])
        self.scene = SceneFeed(self.rundir.path, s, self.live, self.live_fd)
        self.queryable(keys.config(run), self.on_config_query)
        self.queryable(keys.written(run), self.end.on_written_query)
        self.queryable(keys.query_all("stored", run), self.store.on_stored_query)
        for j in range(s.world.uavs):
            self.queryable(keys.checkpoint(run, j),
                           lambda q, j=j: self.store.on_checkpoint_query(q, j))
        self.watch_liveliness(keys.alive_all(run), self.on_alive)
        record = self.recorder.write_message
        for cls, key, handlers in (  # each sample decoded once, for every part it concerns
                (WorldState, keys.world(run), [self.on_world]),
                (Episode, keys.episode(run), [self.ledger.on_episode]),
                (AgentStats, keys.agent_stats_all(run), [
                    record, self.end.on_stats, self.store.on_stats,
                    lambda st: self.learning.add(st.episode, st.uav, st.stats)]),
                (Control, keys.control(run), [record, self.on_control])):
            self.subscribe(key, self.handing(cls, handlers))
        starting = self.publisher(keys.message_key(Starting.KIND, run))
        self.start_watch = StartWatch(
            self.children.agents, s.mesh.start_timeout_s,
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
            self.rundir.update(endpoints={"router": self.children.connect,
                                          "env": self.children.env_local})
        if self.spawn and self.adopt:
            self.failed = self.children.adopt(env_needed=not self.end.lines_in)
        elif self.spawn:
            self.children.start(self.first_episode)

    def main(self) -> int:
        if self.adopt:
            if self.end.lines_in and "env" not in self.children.procs:
                self.finished = True  # the dead supervisor saw the run through
                self.ledger.fetched.append(self.settings.run.episodes - 1)  # no statistics
            if not self.failed:
                self.adoption = take_over(self)
        with Bar(self.settings, quiet=not self.show_progress,
                 first_episode=self.first_episode) as bar:
            self.bar = bar
            while not self.finished:
                self.pump(lambda: self.finished, timeout=LOOP_S)
                if self.stop_requested.is_set():
                    return 130
                self.look()
                if self.failed:
                    log.error("run failed: %s", self.failed)
                    return 1
            # `done` may overtake the last Episode line and the agents' last statistics:
            # wait for them, boundedly (an agent that died since will not send its own),
            # with the bar still up: the last episode's figures end it, on its line.
            agents = self.members.agents()  # as `done` came
            end = time.monotonic() + END_WAIT_S
            while not self.pump(lambda: self.end.complete(agents), timeout=LOOP_S) \
                    and time.monotonic() < end:
                if self.stop_requested.is_set():
                    return 130
                self.store.ask_due()
                if not self.end.lines_in:
                    self.ledger.fetch()
        self.worlds.retry(force=True)  # the last world states behind a gap, if any
        self.worlds.give_up()
        verdict = self.end.verdict()
        self.failed = self.failed or verdict.failed
        if verdict.tell_env:  # the env stays until it is told every line is written:
            # stay to tell it, boundedly (it asks once its agents have left).
            self.pump(lambda: self.end.told_env or ("env", None) not in self.members,
                      timeout=TELL_ENV_S)
        return verdict.code

    def look(self) -> None:
        """The main loop's round between messages: the processes, the run's start, the
        env's end, the checkpoints due, the lines the env waits with, the recording."""
        self.failed = self.children.check(self.members.agents()) or self.failed
        self.learning.absent = set(self.children.given_up)  # not waited for
        if self.first_tick is None and not self.adopt:  # the run's start
            self.failed = self.start_watch.look(self.members.agents()) or self.failed
        ended = None if self.failed else self.children.env_ended()
        if ended is not None:  # its `done` came while we could not hear it, or it died
            self.end.env_gone(ended, END_WAIT_S)
            self.finished = True
        self.store.ask_due()
        self.worlds.retry()  # a gap in the world states still open
        if self.end.env_waiting and not self.end.lines_in:
            self.ledger.fetch()  # (at most every FETCH_EVERY_S)
        if time.monotonic() - self.recorder.flushed_at >= FLUSH_S:
            self.recorder.flush()  # what a killed supervisor loses: at most this

    def on_failure(self, exc: BaseException) -> None:
        if isinstance(exc, OSError) and is_storage_error(exc):  # one line; on_stop: `failed`
            self.failed = describe_os_error(exc, self.rundir.path)
            log.error("run failed: %s", self.failed)
        else:
            super().on_failure(exc)

    def on_stop(self) -> None:
        self.children.stop()
        try:
            self.worlds.give_up()  # what is held behind a gap: recorded before closing
        except OSError:  # (a full disk: on_failure said)
            pass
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
        self.learning.flush()
        if self.bar:
            self.bar.finish()
        self.rundir.note(bad_messages=self.drops.as_dict(),
                         **self.segments.report(self.recorder.closed), **self.worlds.report(),
                         **self.children.counters(),
                         **self.store.asks_report(self.rundir.meta))
        if self.adoption is not None:
            self.adoption.close(self.first_tick, self.ledger.fetched)
        self.rundir.close(self.end.status(self.failed, self.finished),
                          self.failed or self.end.unsaved)

    # -- the mesh, for the parts --------------------------------------------------------
    def collect(self, episode: int, only: set[int] | None = None) -> None:
        """Ask every live agent (of `only`) for its snapshot of `episode` or a later one:
        those whose tokens are up, and those that acted in its last step seen (a token
        can reach us later than the agent's actions reach the env, through another
        host's router)."""
        alive = self.members.agents()
        if self.acted[0] == episode:
            alive |= self.acted[1]
        self.store.collect(episode, alive if only is None else alive & only)

    # -- handlers ----------------------------------------------------------------------
    def on_config_query(self, query: Any) -> None:
        query.reply(query.key_expr, self.config_toml.encode())

    def on_alive(self, sample: Any) -> None:
        c = self.members.on_token(str(sample.key_expr), sample.kind == zenoh.SampleKind.PUT)
        if c is None:
            return
        if c.new and self.ledger.done == self.first_episode:
            self.joining(c.role, self.members.now)  # the start-up phases
        if c.role == "env" and (c.joined or c.was_member):
            self.children.on_env_token(c.joined)
        if c.role == "agent" and c.uav is not None and c.gone:
            self.children.on_agent_down(c.uav)

    def handing(self, cls: type, handlers: list[Callable[[Any], Any]]) -> Handler:
        """A sample handler that decodes a `cls` message once and hands it to each of
        `handlers` in turn."""
        def on_sample(sample: Any) -> None:
            msg = self.decode(sample, cls)
            if msg is not None:
                for handle in handlers:
                    handle(msg)
        return on_sample

    def on_world(self, w: WorldState) -> None:
        why = self.worlds.on_world(w)
        if why is not None:
            self.drops.drop(WorldState.KIND, why, keys.world(self.run))

    def on_state(self, w: WorldState) -> None:
        """The world ledger's next world state: recorded, shown, counted."""
        if w.tick > 0:
            self.acted = (w.episode, set(range(self.settings.world.uavs)) - set(w.missed))
        self.tape.on_state(w)
        self.scene.world(w)
        if self.first_tick is None:
            self.first_tick = (w.episode, w.tick)
        self.faults.at_episode(w.episode)
        if w.tick > 0:
            self.children.on_tick()
            if self.bar and self.tape.ticks % PROGRESS_EVERY == 0:
                self.bar(Progress(w.episode, w.tick, self.tape.ticks, self.last_line))

    def on_line(self, e: Episode) -> None:
        """The ledger's next episode line: written, checkpoints collected, shown."""
        w = self.lines.write(e)
        self.last_line = w.metrics
        if w.checkpoint:
            self.collect(w.episode)
        if self.bar:
            self.bar(Progress(w.episode, self.settings.run.steps, self.tape.ticks,
                              self.last_line))

    def write_learning(self, line: dict[str, Any]) -> None:
        self.rundir.write_learning(line)
        if self.bar:
            self.bar.learning(line)

    def on_control(self, c: Control) -> None:
        if c.command == "done":
            self.finished = True
        elif c.command == "stop":
            self.failed = f"the env stopped the run: {c.reason}"
