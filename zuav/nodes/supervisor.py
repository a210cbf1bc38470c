"""`zuav supervisor`: starts and watches the run's processes and writes its records.

It serves the run's settings (``zuav/<run>/config``), watches every liveliness token and
writes the run directory: what `zuav sim` writes, plus the MCAP recording. With `spawn`
it starts the env and an agent per UAV; with `adopt` it takes over a run whose
supervisor died. The node only wires its parts, hands each message to those that
declared it (`zuav.nodes.routing`) and acts on what they return (docs/architecture.md,
"The supervisor").
"""

from __future__ import annotations

import contextlib
import logging
import time
from pathlib import Path
from typing import Any

import zenoh

from zuav.mesh import codec, keys
from zuav.mesh.messages import AgentStats, Episode, Starting, WorldState
from zuav.nodes.actor import Node
from zuav.nodes.adoption import Adoption, take_over
from zuav.nodes.asks import Asks
from zuav.nodes.checkpoint_store import CheckpointStore
from zuav.nodes.children import Children
from zuav.nodes.faults import FaultLog
from zuav.nodes.ledger import EpisodeLedger
from zuav.nodes.lines import LineWriter
from zuav.nodes.members import Members
from zuav.nodes.routing import Part, deliver, route, subscribe_routes
from zuav.nodes.run_end import END_WAIT_S, TELL_ENV_S, RunEnd
from zuav.nodes.scene_feed import SceneFeed
from zuav.nodes.screen import Screen
from zuav.nodes.segments import SegmentBook
from zuav.nodes.stall import relink_s
from zuav.nodes.start_watch import StartWatch
from zuav.nodes.stats_ledger import StatsLedger
from zuav.nodes.tape import Tape
from zuav.nodes.world_ledger import WorldLedger
from zuav.run.files import describe_os_error, is_storage_error
from zuav.run.learning import Collector
from zuav.run.recording import Recorder
from zuav.run.runlog import RunDir

log = logging.getLogger("zuav.supervisor")

LOOP_S = 0.25
"""How long the main loop handles messages before it looks at the processes again."""


class SupervisorNode(Node):
    role = "supervisor"

    def __init__(self, run_dir: Path, conf: zenoh.Config, connect: str | None = None,
                 spawn: bool = False, progress: bool = False, lease_ms: int = 1000,
                 agents: list[int] | None = None, first_episode: int = 0,
                 adopt: bool = False, env_listen: str | None = None,
                 live: str | None = None, zenoh_config: str | None = None,
                 live_fd: int | None = None) -> None:
        self.adopt, self.spawn = adopt, spawn
        self.live = (live, live_fd)  # --live [HOST:]PORT, its socket from zuav up: SceneFeed
        self.rundir = RunDir.adopt(run_dir) if adopt else RunDir.open(run_dir)
        if adopt:  # the run goes on from its last whole episode line
            first_episode = self.rundir.next_episode()
        self.first_episode = first_episode
        super().__init__(self.rundir.run_id, conf)
        self.settings = s = self.rundir.settings
        self.config_toml = s.resolved().to_toml()
        self.members = Members()
        self.failed: str | None = None
        self.first_tick: tuple[int, int] | None = None
        self.adoption: Adoption | None = None
        self.recorder = Recorder.for_run(self.rundir.path, self.run, self.config_toml)
        self.segments = SegmentBook(self.rundir.path, self.rundir.meta, s.mesh.record_every,
                                    self.recorder.path)
        self.tape = Tape(self.recorder, self.segments, self.rundir, s.mesh.record_every)
        self.faults = FaultLog(self.recorder.write, first_episode)
        self.asks = Asks(self.run, self.get, self.fetch, self.reply_body, self.reply_message,
                         self.drops)
        self.worlds = WorldLedger(self.asks.worlds, None if adopt else (first_episode, -1))
        self.ledger = EpisodeLedger(first_episode, self.asks.episodes)
        self.stats = StatsLedger(lambda j: self.asks.stats(j, self.on_fetched_stats))
        self.store = CheckpointStore(
            self.rundir, self.faults, self.drops,
            lambda j: self.asks.state(j, self.store.on_state_reply), first_episode,
            from_disk=adopt, awaited=self.stats.first_awaited)
        self.end = RunEnd(s, self.rundir.path, self.ledger, self.store)
        self.lines = LineWriter(s, self.rundir, self.recorder, self.segments, self.faults,
                                self.end)
        self.children = Children(
            self.rundir, self.faults, list(range(s.world.uavs)) if agents is None else agents,
            connect, env_listen, lease_ms, checkpoint_of=lambda j: self.store.latest.get(j, -1),
            finished=self.end.over, stopping=self.stop_requested.is_set, adopting=adopt,
            zenoh_config=zenoh_config)
        self.learning = Collector(s.world.uavs, self.write_learning, first_episode,
                                  waiting=self.stats.waiting)
        self.screen = Screen(s, progress, first_episode, adopt)
        self.children.relinking = lambda: self.stalls.within(relink_s(lease_ms))
        self.parts: tuple[Part, ...] = (self.tape, self.worlds, self.ledger, self.stats,
                                        self.end, self.store)
        """The parts that declare what they handle, answer and do in time (`Part`)."""
        self.events = {WorldState: self.on_state, Episode: self.on_line,  # what they return
                       AgentStats: self.on_stats}

    def on_start(self) -> None:
        run, s = self.run, self.settings
        self.segments.count_earlier()
        if not self.adopt and self.first_episode > 0:  # a resumed run: a new part
            self.rundir.note_resumed(self.first_episode, self.recorder.path.name,
                                     **self.children.counters())
        self.scene = SceneFeed(self.rundir.path, s, *self.live)
        config = self.config_toml.encode()
        self.queryable(keys.config(run), lambda q: q.reply(q.key_expr, config))
        for part in self.parts:
            for key, answer in part.answers(run).items():
                self.queryable(key, answer)
        self.watch_liveliness(keys.alive_all(run), self.on_alive)
        subscribe_routes(self, route(part.handles() for part in self.parts), self.events)
        starting = self.publisher(keys.message_key(Starting.KIND, run))
        self.start_watch = StartWatch(
            self.children.agents, s.mesh.start_timeout_s,
            tell=lambda uavs, waited: starting.put(
                codec.encode(Starting(run=run, uavs=uavs, waited_s=waited))),
            say=self.screen.say)
        self.token(self.alive_key())
        if self.spawn:
            self.children.note_endpoints()
            if self.adopt:
                self.failed = self.children.adopt(env_needed=not self.end.lines_in)
            else:
                self.children.start(self.first_episode)

    def main(self) -> int:
        if self.adopt and self.end.lines_in and "env" not in self.children.procs:
            self.end.seen_through()  # the dead supervisor saw the run through
        if self.adopt and not self.failed:
            self.adoption = take_over(self)
        with self.screen:
            while not self.end.finished:
                self.pump(lambda: self.end.finished, timeout=LOOP_S)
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
            last = self.settings.run.episodes - 1
            while not self.pump(lambda: self.end.complete(agents - self.stats.given_up[last]),
                                timeout=LOOP_S) \
                    and time.monotonic() < end:
                if self.stop_requested.is_set():
                    return 130
                self.store.due()
                deliver(self.events, self.stats.due())
                deliver(self.events, self.end.due())
        for out in (self.worlds.due(force=True), self.worlds.give_up()):
            deliver(self.events, out)  # the last world states behind a gap, if any
        verdict = self.end.verdict()
        self.failed = self.failed or self.end.stopped or verdict.failed
        if verdict.tell_env:  # the env stays until it is told every line is written:
            # stay to tell it, boundedly (it asks once its agents have left).
            self.pump(lambda: self.end.told_env or ("env", None) not in self.members,
                      timeout=TELL_ENV_S)
        return verdict.code

    def look(self) -> None:
        """The main loop's round between messages: the processes, the run's start, the
        env's end, then each part's `due` (the checkpoints to ask for, a gap in the world
        states, the lines the env waits with, the recording's flush)."""
        self.failed = self.failed or self.end.stopped
        self.screen.stalls(self.stalls)
        self.failed = self.children.check(self.members.agents()) or self.failed
        self.learning.absent = set(self.children.given_up)  # not waited for
        self.learning.write_ready()  # those whose missing statistics are no longer asked for
        if self.first_tick is None and not self.adopt:  # the run's start
            self.failed = self.start_watch.look(self.members.agents()) or self.failed
        ended = None if self.failed else self.children.env_ended()
        if ended is not None:  # its `done` came while we could not hear it, or it died
            self.end.env_gone(ended, END_WAIT_S)
        for part in self.parts:
            deliver(self.events, part.due())

    def on_failure(self, exc: BaseException) -> None:
        if isinstance(exc, OSError) and is_storage_error(exc):  # one line; on_stop: `failed`
            self.failed = describe_os_error(exc, self.rundir.path)
            log.error("run failed: %s", self.failed)
        else:
            super().on_failure(exc)

    def on_stop(self) -> None:
        self.children.stop()
        # What is held behind a gap, and the checkpoints still awaited, are recorded
        # before the recording closes; on a full disk each step fails on its own.
        with contextlib.suppress(OSError):  # (on_failure said why)
            deliver(self.events, self.worlds.give_up())
        with contextlib.suppress(OSError):
            self.store.give_up_all("before the run ended")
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
        self.screen.finish()
        misrouted = self.drops.misrouted_as_dict()
        self.rundir.note(bad_messages=self.drops.as_dict(),
                         **({"misrouted": misrouted} if misrouted else {}),
                         **self.segments.report(self.recorder.closed), **self.worlds.report(),
                         **self.children.counters(), **self.stats.report(),
                         **self.store.asks_report(self.rundir.meta))
        if self.adoption is not None:
            self.adoption.close(self.first_tick, self.ledger.fetched)
        self.rundir.close(self.end.status(self.failed), self.failed or self.end.unsaved)

    # -- handlers ----------------------------------------------------------------------
    def on_alive(self, sample: Any) -> None:
        c = self.members.on_token(str(sample.key_expr), sample.kind == zenoh.SampleKind.PUT)
        if c is None:
            return
        if c.new and self.ledger.done == self.first_episode:
            self.screen.joined(c.role, self.members.now)  # the start-up phases
        if c.role == "env" and (c.joined or c.was_member):
            self.children.on_env_token(c.joined)
        if c.role == "agent" and c.uav is not None and c.gone:
            self.children.on_agent_down(c.uav)

    def on_state(self, w: WorldState) -> None:
        """The world ledger's next world state: recorded, shown, counted."""
        if w.tick > 0:
            self.members.on_step(w.episode, set(range(self.settings.world.uavs)) - set(w.missed))
        self.tape.on_state(w)
        self.scene.world(w)
        self.first_tick = self.first_tick or (w.episode, w.tick)
        self.faults.at_episode(w.episode)
        if w.tick > 0:
            self.children.on_tick()
        self.screen.on_tick(w, self.tape.ticks)

    def on_line(self, e: Episode) -> None:
        """The ledger's next episode line: written, checkpoints collected, shown."""
        w = self.lines.write(e)
        self.stats.expect(w.episode, self.members.live(w.episode))
        if w.checkpoint:  # every agent live in it: its snapshot of it or of a later one
            self.store.collect(w.episode, self.members.live(w.episode))
        self.screen.on_line(w.episode, w.metrics, self.tape.ticks)

    def on_stats(self, st: AgentStats) -> None:
        """An agent's statistics of an episode, once (the stats ledger's): recorded,
        counted, filed for its learning record."""
        self.tape.recorder.write_message(st)
        self.end.on_stats(st)
        self.store.on_stats(st)
        self.learning.add(st.episode, st.uav, st.stats)

    def on_fetched_stats(self, st: AgentStats) -> None:
        deliver(self.events, self.stats.on_fetched(st))

    def write_learning(self, line: dict[str, Any]) -> None:
        self.rundir.write_learning(line)
        self.screen.on_learning(line)
