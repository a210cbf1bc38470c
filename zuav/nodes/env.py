"""`zuav env`: the process that owns the world.

Each tick it publishes to every UAV what that UAV can measure about itself (an `Obs`),
waits for the tick's `Action` of every live agent up to the deadline, and steps the
world. A UAV whose action is late or missing hovers for that tick and the miss is
counted: a dead or slow agent never holds the world up for longer than the deadline.
After each step it publishes the `WorldState` (for the supervisor's recording, the
actions it applied included), right after the next tick's Obs, so that the agents do
not wait for it; and at the end of an episode its `Episode` line: the episode is the
same `EpisodeRun` as `zuav sim`.

Membership is liveliness: an agent is live while its token ``alive/agent/<j>`` exists,
and waited for while it answers: one that misses a deadline is *absent*, not waited for
(nor its beacon by its neighbours: it leaves their `Obs.expect`) until an action of its
arrives, so the other UAVs' ticks go on at their own pace. A UAV that falls silent
costs the rest one deadline, in the first tick it misses, not one per tick until its
token lapses: a cut-off host one (two when the cut falls between its agents' answers of
a tick), a token that outlives its agent one (a process on the mesh that saw the token
key can declare it again; a hung process keeps its session).
The world never runs ahead of a silent fleet: with no agent to wait for (every one
absent or gone), a tick still waits the deadline for any action, so that agents that
come back find the tick they can answer, and the env does not finish the run alone.

A stall of the env itself (SIGSTOP, a suspended VM: `zuav.nodes.stall`) is not a miss:
the deadline counts only time the env ran. A stall longer than the lease has its agents
close their links to it (they saw it silent), losing what was in flight; for a while
after it (`relink_s`, and while a token lost meanwhile is not back, up to
`RELINK_MAX_S`), an agent whose token goes is still waited for, and the Obs of the
tick is sent again (`Obs.again`) to each one still silent once its link is back, which
answers with the same action again. So a freeze of the env costs time, never a tick.
The env never relays neighbour data; it tells each agent only which UAV ids' beacons of
the tick to wait for (`Obs.expect`), so that lockstep agents wait for exactly those and
nothing else (see docs/protocol.md). The env does not know the approach: an agent that
does not communicate ignores `expect`, and the env never imports torch.
"""

from __future__ import annotations

import dataclasses
import itertools
import logging
import time
from typing import Any

import numpy as np
import zenoh

from zuav.agents.base import LocalObs
from zuav.config import Settings
from zuav.errors import ZuavError
from zuav.mesh import keys
from zuav.mesh.codec import encode
from zuav.mesh.messages import Action, Control, Episode, Obs, Starting, WorldState
from zuav.model.episode import EpisodeEnd, EpisodeRun
from zuav.model.neighbours import beacon_reach
from zuav.model.world import Tick, World
from zuav.nodes import wire
from zuav.nodes.actor import SETTINGS_GET_S, Node
from zuav.nodes.procgroup import lifeline_fd
from zuav.nodes.stall import Relinks, relink_s
from zuav.nodes.world_ledger import WorldHistory
from zuav.progress import say
from zuav.registry import APPROACHES
from zuav.scenarios import build_user_source

log = logging.getLogger("zuav.env")

DONE_REPEAT_S = 5.0
"""After the run (or on `stop`), the env says so until every agent has left, up to this
long."""
DONE_EVERY_S = 0.5
"""How often it says it meanwhile."""
WRITTEN_WAIT_S = 120.0
"""Then it stays, up to this long, until a supervisor says it has written every episode
line (its `written` queryable): the lines of a supervisor that died or froze over the
run's end are fetched from this env by the one that takes over, not lost."""
ALONE_GONE_S = 10.0
"""An env no `zuav up` started (by hand, `zuav prepare`: no one starts a supervisor to
take over) leaves the run it ended once the supervisor has been gone this long, without
its word: the supervisor stays for that word only `TELL_ENV_S` (10 s)."""
WRITTEN_ASK_S = 2.0
"""How long one ask for `written` lasts before the env looks whether the supervisor
is still there."""
BACK_WITHIN = 4
"""An absent agent is waited for again once an action of its comes for this episode and
one of the last this many ticks (an old action replayed does not bring it back)."""
ASK_AGAIN_S = 0.5
"""After a stall, how often the env sends the tick's Obs again to the agents still
silent (an Obs sent before an agent's subscription is back over its new link is lost)."""
SUPERVISOR = -1
"""The supervisor, in `EnvNode.relinks`."""


class EnvNode(Node):
    role = "env"

    def __init__(self, run: str, conf: zenoh.Config, settings: Settings | None = None,
                 first_episode: int = 0) -> None:
        super().__init__(run, conf)
        self.settings = settings  # type: ignore[assignment]  # fetched in on_start if None
        self.first_episode = first_episode
        self.live: set[int] = set()
        self.absent: set[int] = set()  # live, but not waited for until they act
        # The tick being waited for, and the actions received for it.
        self.current: tuple[int, int] = (-1, -1)
        self.waiting: set[int] = set()
        self.actions: dict[int, Action] = {}
        self.tick_obs: dict[int, Obs] = {}  # the Obs of the tick being collected
        self.worlds = WorldHistory()  # the world states published, for `worlds`
        self.world_tick = -1  # the tick of the last one (WorldState.previous)
        self.late = 0
        self.drops_before = 0
        self.episode_lines: list[bytes] = []  # every Episode published, for `episodes`
        self.supervisor_gone_since: float | None = time.monotonic()  # None: its token is up
        self.relinks = Relinks(lambda: self.stalls, lambda: self.relink_s)
        self.start_deadline = 0.0  # the run's start waits for its agents until this

    def on_start(self) -> None:
        run = self.run
        if self.settings is None:
            self.settings = self.fetch_settings()
        s = self.settings
        self.n = s.world.uavs
        self.expect_range = beacon_reach(s.neighbours.comm_range, s.world.step_size)
        self.deadline_s = s.mesh.deadline_ms / 1000.0
        self.names_live = APPROACHES[s.run.approach].shares  # Obs.live: sharing agents
        self.users = build_user_source(self.settings)
        self.world = World(self.settings, self.users)
        self.end = EpisodeEnd(self.settings)
        self.obs_keys = [keys.obs(run, j) for j in range(self.n)]  # (sealed every tick)
        self.obs_pub = [self.publisher(k) for k in self.obs_keys]
        self.world_pub = self.publisher(keys.world(run))
        self.episode_pub = self.publisher(keys.episode(run))
        self.control_pub = self.publisher(keys.control(run))
        self.queryable(keys.episodes(run), self.on_episodes_query)
        self.queryable(keys.query_all("worlds", run), self.on_worlds_query)
        self.subscribe(keys.action_all(run), self.on_action)
        self.subscribe(keys.message_key(Starting.KIND, run), self.on_starting)
        self.watch_liveliness(keys.alive_all(run), self.on_alive)
        self.token(self.alive_key())

    # -- handlers ----------------------------------------------------------------------
    def on_alive(self, sample: Any) -> None:
        try:
            role, uav = keys.parse_alive(str(sample.key_expr))
        except ValueError:
            self.drops.drop("alive", "bad_key", str(sample.key_expr))
            return
        put = sample.kind == zenoh.SampleKind.PUT
        if role == "supervisor":
            self.supervisor_gone_since = None if put \
                else (self.supervisor_gone_since or time.monotonic())
            self.relinked(SUPERVISOR, put)
            if put and self.relinking():
                self.world_again()
        if role != "agent" or uav is None or uav >= self.n:
            return
        self.relinked(uav, put)
        if put:
            self.live.add(uav)
            if uav in self.waiting:  # back after a stall: what it sent may be lost
                self.ask_again(uav)
        else:
            self.live.discard(uav)
            self.absent.discard(uav)
            if not self.relinking():
                self.waiting.discard(uav)

    def on_starting(self, sample: Any) -> None:
        """The supervisor's agents still starting: wait for them a start timeout more."""
        m = self.decode(sample, Starting)
        if m is not None and m.uavs:
            self.start_deadline = max(self.start_deadline, time.monotonic()
                                      + self.settings.mesh.start_timeout_s)

    def on_episodes_query(self, query: Any) -> None:
        """Every Episode published so far, one reply each, in order: a supervisor that
        replaced one that died writes the episode lines it did not receive."""
        for line in self.episode_lines:
            query.reply(query.key_expr, line)

    def on_worlds_query(self, query: Any) -> None:
        """The world states of the key's episode still held, one reply each, in order:
        a supervisor that missed one (`zuav.nodes.world_ledger`) records it from here."""
        episode = keys.parse_key(str(query.key_expr)).episode
        for data in self.worlds.of(episode if episode is not None else -1):
            query.reply(query.key_expr, data)

    def on_action(self, sample: Any) -> None:
        a = self.decode(sample, Action, max_step=self.settings.world.step_size)
        if a is None:
            return
        if a.uav >= self.n:
            self.drops.drop(Action.KIND, "unknown_uav", str(sample.key_expr))
        elif (a.episode, a.tick) == self.current and (
                a.uav in self.waiting or (a.uav in self.absent and a.uav not in self.actions)):
            self.actions[a.uav] = a
            self.waiting.discard(a.uav)
            self.absent.discard(a.uav)
        else:
            self.late += 1  # an answer to a tick already stepped, or a duplicate
            episode, t = self.current
            if a.episode == episode and t - BACK_WITHIN <= a.tick < t:
                self.back(a.uav)  # not an old action replayed

    def back(self, uav: int) -> None:
        """An absent agent acted, late: waited for again, from the tick being collected
        on (its action of that tick is likely on its way)."""
        if uav in self.absent:
            log.info("UAV %d acts again: waited for again", uav)
            self.absent.discard(uav)
            if uav in self.live and uav not in self.actions and self.current != (-1, -1):
                self.waiting.add(uav)

    # -- the run -----------------------------------------------------------------------
    def main(self) -> int:
        s = self.settings
        # Every agent's token, and every Obs publisher matched by its agent's subscriber
        # (the token and the subscription may reach us by different paths).
        # Agents that are still starting (their supervisor says their processes make
        # progress) are waited for as long as they do; the others, the start timeout.
        def joined() -> bool:
            return len(self.live) == self.n and all(p.matching_status.matching
                                                    for p in self.obs_pub)
        begun = time.monotonic()
        self.start_deadline = begun + s.mesh.start_timeout_s
        started = False
        while not self.stop_requested.is_set():
            left = self.start_deadline - time.monotonic()
            if left <= 0:
                started = joined()
                break
            if self.pump(joined, timeout=min(left, 1.0)):
                started = True
                break
        if not started:
            if self.stop_requested.is_set():
                return 130
            missing = sorted(set(range(self.n)) - self.live)
            log.error("only %d of %d agents joined within %.0f s (missing: UAVs %s); give "
                      "them more time with --set mesh.start_timeout_s=SECONDS", len(self.live),
                      self.n, time.monotonic() - begun, ", ".join(map(str, missing)) or "none")
            self.tell_agents(encode(Control(run=self.run, command="stop",
                                            reason="agents missing")))
            return 1
        for episode in range(self.first_episode, s.run.episodes):
            if not self.run_episode(episode):
                return 130
        self.finish(s.run.episodes - 1)
        return 0

    def finish(self, last_episode: int) -> None:
        """Say `done` until every agent has left, then stay for the supervisor's word."""
        self.tell_agents(encode(Control(run=self.run, command="done", episode=last_episode)))
        self.await_lines_written()

    def tell_agents(self, control: bytes) -> None:
        """Put a `done` or `stop` until every agent has left (they leave on it), up to
        a few seconds: one sent just before the session closes could otherwise be lost
        (as the hub, the env is its agents' way to the rest of the mesh)."""
        end = time.monotonic() + DONE_REPEAT_S
        while self.live and time.monotonic() < end and not self.stop_requested.is_set():
            self.control_pub.put(control)
            self.pump(lambda: not self.live, timeout=DONE_EVERY_S)
        self.control_pub.put(control)

    def await_lines_written(self) -> None:
        """Stay (serving `episodes`) until a supervisor has written every episode line,
        and its agents have left (their snapshots taken), up to WRITTEN_WAIT_S; past
        that, say what may be lost. An env no `zuav up`
        started also leaves once the supervisor has been gone ALONE_GONE_S, and says
        how it left on one line."""
        episodes = self.settings.run.episodes
        key = keys.written(self.run)
        alone = lifeline_fd() is None  # no launcher: no supervisor will take over

        def take(body: bytes) -> bool | None:
            try:
                written = int(body.decode("ascii"))
            except (UnicodeDecodeError, ValueError):
                self.drops.drop("written", "bad_reply", key)
                return None
            return True if written >= episodes else None  # not all yet: ask again

        end = time.monotonic() + WRITTEN_WAIT_S
        while time.monotonic() < end:
            gone = self.supervisor_gone_since
            if alone and gone is not None and time.monotonic() - gone >= ALONE_GONE_S:
                self.say(f"the supervisor has been gone {time.monotonic() - gone:.0f} s "
                         "without saying it wrote every episode line")
                return
            try:
                if self.ask_supervisor(key, "written", take, timeout_s=WRITTEN_ASK_S,
                                       supervised_s=WRITTEN_ASK_S, get_s=SETTINGS_GET_S):
                    # The env is its agents' hub (their Zenoh router): it leaves after
                    # them, as they wait for their last snapshot to be taken.
                    self.pump(lambda: not self.live, timeout=max(0.0, end - time.monotonic()))
                    if alone:
                        self.say("the supervisor has written every episode line")
                return  # (or asked to stop)
            except ZuavError:
                pass  # no answer yet: ask again
        lost = (f"no supervisor said it had written all {episodes} episode lines within "
                f"{WRITTEN_WAIT_S:.0f} s: the lines it missed are lost (`zuav up --resume` "
                "runs those episodes again)")
        if alone:
            self.say(lost)
        else:
            log.warning("%s", lost)

    def say(self, how: str) -> None:
        """The one line an env no `zuav up` started leaves with."""
        say(f"zuav env: run {self.run} ended ({self.settings.run.episodes} episodes); "
            f"{how}; leaving")

    def run_episode(self, episode: int) -> bool:
        ep = EpisodeRun(self.world, self.end, episode, self.settings.world.pre_move)
        for st in ep.starts:
            if st.moves is None:
                self.publish_world(st.tick, [], users=True)
            else:  # the pre-move: no agent's, the world's own
                self.publish_world(st.tick, [], users=self.users.dynamic, moves=st.moves,
                                   actions=st.actions)
        world: tuple[Tick, list[int], np.ndarray] | None = None
        while True:
            last = ep.last
            self.publish_obs(ep.tick, last)
            if world is not None:  # after the Obs: the agents' next tick does not wait for it
                self.publish_world(world[0], world[1], users=self.users.dynamic, moves=world[2])
                world = None
            if last:
                break
            moves, missed, timed_out = self.collect_actions(episode, ep.tick.tick)
            if self.stop_requested.is_set():
                return False
            if missed:
                ep.meter.count("missed_actions", len(missed))
            if timed_out:
                ep.meter.count("deadline_ticks")
            if ep.ended_by(j for j, a in self.actions.items() if a.goal):
                # The episode ended at this tick, after its actions, which are not made:
                # the same tick again, marked last, tells the agents so.
                self.publish_obs(ep.tick, True)
                break
            world = (ep.move(moves), missed, moves)
        ep.meter.count("late_actions", self.late)
        ep.meter.count("bad_messages", self.drops.total - self.drops_before)
        self.late, self.drops_before = 0, self.drops.total
        line = encode(Episode(run=self.run, episode=episode, metrics=ep.line()))
        self.episode_lines.append(line)
        self.episode_pub.put(line)
        return True

    def collect_actions(self, episode: int, t: int) -> tuple[np.ndarray, list[int], bool]:
        """Wait for every live agent's action of (episode, t), up to the deadline: the
        moves, the UAVs without an action, and whether the deadline closed the step (a
        live agent was still silent) rather than the last answer or a death.

        With no agent to wait for (all absent), all are waited for; with none live at
        all, the deadline passes. After a stall, the wait goes on while the links are
        made again (`relinking`), asking the silent agents again."""
        self.current = (episode, t)
        self.actions = {}
        self.waiting = (self.expected() - self.absent) or set(self.live)

        def answered() -> bool:
            return not self.waiting and bool(self.live) and (
                not self.relinking() or self.supervisor_gone_since is None)
        self.pump(answered, timeout=self.deadline_s)
        while not answered() and self.relinking() and not self.stop_requested.is_set():
            for j in sorted(self.waiting):
                self.ask_again(j)
            self.world_again()
            self.pump(answered, timeout=ASK_AGAIN_S)
        if self.relinking():
            self.world_again()
        self.current = (-1, -1)
        self.tick_obs = {}
        # Live and silent to the deadline: absent. Not when the run is being stopped: a
        # Ctrl-C stops the agents too, and none of them is late.
        late = set() if self.stop_requested.is_set() else self.waiting & self.live
        for j in sorted(late):
            log.warning("UAV %d missed the deadline: not waited for until it acts again", j)
            self.absent.add(j)
        moves = np.zeros((self.n, 2))
        for j, a in self.actions.items():
            moves[j] = (a.dx, a.dy)
        missed = sorted(set(range(self.n)) - set(self.actions))
        return moves, missed, bool(late)

    @property
    def relink_s(self) -> float:
        """How long after a stall the env's links may still be being made again
        (`zuav.nodes.stall.relink_s`)."""
        return relink_s(self.settings.mesh.lease_ms)

    def relinking(self) -> bool:
        """A stall of the env's own ended lately (`relink_s`), or a token lost since is
        not back yet (up to `zuav.nodes.stall.RELINK_MAX_S`): its links may be being made
        again."""
        if self.relinks.active():
            return True
        self.relinks.settle()
        return False

    def expected(self) -> set[int]:
        """The agents a tick waits for and names to their neighbours: the live ones and,
        while the env relinks, those whose token it lost meanwhile (each a link being
        made again: not waited for, it would miss the tick, and its neighbours would act
        without its beacon)."""
        if not self.relinking():
            return set(self.live)
        return self.live | {j for j in self.relinks.lost if j != SUPERVISOR}

    def relinked(self, who: int, put: bool) -> None:
        """A token (`SUPERVISOR` or a UAV's) came or went: one that goes while the
        env's links are being made again extends that while it is not back."""
        self.relinks.token(who, put)

    def world_again(self) -> None:
        """Publish the last world state again: one put as the env stalled may have been
        lost with the supervisor's link (a copy that came is ignored as one)."""
        if self.worlds.last is not None:
            self.world_pub.put(self.worlds.last)

    def ask_again(self, uav: int) -> None:
        """Send UAV `uav` the Obs of the tick being collected again (`Obs.again`): the
        action it sent, or the Obs itself, may have been lost with a link."""
        obs = self.tick_obs.get(uav)
        if obs is None or self.current == (-1, -1):
            return
        obs = self.tick_obs[uav] = dataclasses.replace(obs, again=obs.again + 1)
        self.obs_pub[uav].put(encode(obs))

    def expected_beacons(self, tick: Tick, awaited: list[int]) -> list[list[int]]:
        """For every UAV, the UAVs of `awaited` (live, not absent) whose beacons of this
        tick can change its neighbour table: those within range now, and those that were
        in range at the previous tick (within range + 2 steps now, as both may have moved
        a step)."""
        xy = tick.uav_xy
        d = np.hypot(xy[:, None, 0] - xy[None, :, 0], xy[:, None, 1] - xy[None, :, 1])
        live = np.zeros(self.n, dtype=bool)
        live[awaited] = True
        near = (d <= self.expect_range) & live[None, :]
        np.fill_diagonal(near, False)
        rows, cols = np.nonzero(near)  # row-major: each row's columns in order
        ends = np.searchsorted(rows, np.arange(1, self.n + 1)).tolist()
        cols = cols.tolist()
        return [cols[a:b] for a, b in itertools.pairwise([0, *ends])]

    def publish_obs(self, tick: Tick, last: bool) -> None:
        awaited = sorted(self.expected() - self.absent)
        expect = self.expected_beacons(tick, awaited)
        deadline_ms = self.settings.mesh.deadline_ms
        live = awaited if self.names_live else []
        self.tick_obs = {}
        bodies = []
        for j, local in enumerate(LocalObs.of_tick(tick, last)):
            # An absent UAV waits for no beacon (none is sealed for it): it acts at once,
            # its action comes in time, and it is back.
            obs = wire.obs_message(
                local, self.run, deadline_ms=deadline_ms,
                expect=[] if j in self.absent else expect[j],
                live=[k for k in live if k != j])
            if not last:
                self.tick_obs[j] = obs
            bodies.append((self.obs_keys[j], encode(obs)))
        # One signature for the tick's Obs (a Merkle root), not one per UAV.
        assert self.identity is not None
        for pub, payload in zip(self.obs_pub, self.identity.seal_batch(bodies), strict=True):
            pub.put_sealed(payload)

    def publish_world(self, tick: Tick, missed: list[int], users: bool,
                      moves: np.ndarray | None = None,
                      actions: np.ndarray | None = None) -> None:
        """The world after a step, with the actions applied in it: `moves` (from
        `collect_actions`) and `self.actions`' indices and goals (the supervisor records
        those, so it need not receive every agent's action), or the pre-move's `actions`;
        None after a reset."""
        goals: list[int] = []
        if moves is not None and actions is None:
            actions = np.full(self.n, -1, dtype=np.int64)
            for j, a in self.actions.items():
                actions[j] = a.action
            goals = sorted(j for j, a in self.actions.items() if a.goal)
        data = encode(WorldState(
            run=self.run, episode=tick.episode, tick=tick.tick, uav_xy=tick.uav_xy,
            connected=tick.connected, energy=tick.energy, bits=tick.bits,
            battery=tick.battery, users=tick.n_users, connected_total=tick.connected_total,
            missed=missed,
            user_ids=tick.users.ids if users else None,
            user_xy=tick.users.xy.astype(np.float32) if users else None,
            moves=moves, actions=actions, goals=goals, serving=tick.serving.astype(np.int16),
            previous=self.world_tick))
        self.world_tick = tick.tick
        self.worlds.add(tick.episode, data)
        self.world_pub.put(data)

    def on_stop(self) -> None:
        users = getattr(self, "users", None)
        if users is not None:
            users.close()
