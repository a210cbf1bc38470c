"""`zuav agent --uav N`: one UAV's learner in its own process.

Per tick (the same order as `zuav sim`, see `zuav.agents.base`):

1. an `Obs` of (episode, t) arrives from the env;
2. the agent publishes its beacon under the grid cell of its position; it listens only
   to the 3 x 3 cells around it;
3. it waits for the beacons of (episode, t) from the UAVs the Obs names in `expect`
   (the live UAVs that can change its neighbour table this tick: those within the
   range plus two steps), until all are in, a sender's liveliness goes, or
   `beacon_wait_ms` passes; a beacon still missing is fetched from its sender (steps
   2 and 3 are `zuav.nodes.peer_round`).
   An agent of a centralised-critic approach (MADDPG, `Agent.shares`) sends no beacon;
   it publishes its `Share` on ``uav/<uav>/share`` and waits, the same way, for the
   shares of every UAV the Obs names in `live` (it subscribes to every UAV's share);
4. it acts: first it listens to the cells around where the move takes it (so they
   are declared before anyone sends the next tick's beacons), then it publishes its
   `Action`, then it learns on a worker thread: training overlaps the world's step and
   the next tick's beacon round, and the next `act` waits for it.
"""

from __future__ import annotations

import logging
import sys
import time
from collections.abc import Callable
from concurrent.futures import Future, ThreadPoolExecutor
from typing import Any

import zenoh

from zuav.agents import AgentTick, make_agent
from zuav.config import Settings
from zuav.errors import ZuavError
from zuav.mesh import keys
from zuav.mesh.codec import encode
from zuav.mesh.messages import Action, AgentStats, Control, Obs
from zuav.model.neighbours import link_drops
from zuav.model.world import Border
from zuav.nodes import wire
from zuav.nodes.actor import SETTINGS_SUPERVISED_S, SETTINGS_WAIT_S, Node
from zuav.nodes.agent_end import DONE_POLL_S, AgentEnd
from zuav.nodes.intake import other_version_line
from zuav.nodes.peer_round import PeerRound
from zuav.nodes.procgroup import lifeline_fd
from zuav.progress import say
from zuav.registry import APPROACHES
from zuav.run import checkpoint

log = logging.getLogger("zuav.agent")

CHECKPOINT_GET_S = 10.0
"""How long a restarted agent waits for each of its asks for its checkpoint (MiBs)."""
CHECKPOINT_WAIT_S = SETTINGS_WAIT_S
"""How long it keeps asking while it has not seen the supervisor's token (as for the
settings: 60 s); once seen, up to `SETTINGS_SUPERVISED_S` (a supervisor that is there but
slow: a resumed run starting on a loaded machine)."""
ENV_POLL_S = 0.5
"""How often an agent waiting for its next Obs looks whether its env is still there."""
STATS_KEPT = 16
"""How many of its last episodes' statistics an agent keeps for the supervisor to ask
for (``stats_sent``: a message lost on the way is asked for within seconds)."""


def set_torch_threads(n: int) -> None:
    """torch's thread count on this thread, if this process has torch.

    The agent module never imports torch: `zuav agent` does, before its Zenoh session
    opens (imported after one, torch took 26 s and then hung, #15), unless the run's
    agents need none (``--no-torch``: a greedy DQN agent flies a numpy network)."""
    torch = sys.modules.get("torch")
    if torch is not None:
        torch.set_num_threads(n)


def learner_pool(threads: Callable[[], int]) -> ThreadPoolExecutor:
    """The one thread updates run on, with torch's thread count `threads()` (read when
    the thread starts: after the settings came).

    OpenMP keeps its thread count per thread: in a thread torch.set_num_threads was
    never called on, torch's ops use every core, and OpenMP's workers spin between
    them. Left so, a 4-UAV tick took 137 ms instead of 12 ms, with 10 times the CPU."""
    return ThreadPoolExecutor(max_workers=1, thread_name_prefix="learn",
                              initializer=lambda: set_torch_threads(threads()))


class AgentNode(Node):
    role = "agent"

    def __init__(self, run: str, uav: int, conf: zenoh.Config,
                 settings: Settings | None = None, restore: bool = False) -> None:
        super().__init__(run, conf)
        self.restore = restore
        self.snapshot = b""
        self.snapshot_episode = -1
        self.served_episode = -1  # a reply sent: not yet one received
        self.restored: tuple[int, int | None] | None = None
        set_torch_threads(1)
        self.settings = settings  # type: ignore[assignment]  # fetched in on_start if None
        self.uav = uav
        self.pending: list[Obs] = []
        self.sent: tuple[int, int, bytes] = (-1, -1, b"")  # the last action sent
        self.heard = (-1, 0.0)
        """The latest episode an Obs was accepted of, and when the last Obs came."""
        self.processed: tuple[int, int, bool] = (-1, -1, False)
        self.episode = -1
        # The beacon round: the cells, the peers' messages by tick and the traffic
        # counts (filed on Zenoh's threads), the wait for them.
        self.peers = PeerRound(self)
        # One update at a time runs on this thread while the node handles the next tick's
        # messages (torch releases the GIL); `act` waits for it, so the order of
        # updates and actions is exactly zuav sim's.
        self.learner_thread = learner_pool(lambda: self.settings.run.threads)
        self.learning: Future[float | None] | None = None
        self.stale = 0
        self.incompatible: str | None = None  # another zuav's run: `other_version`
        self.drops_before = 0
        self.stats_sent: dict[int, bytes] = {}
        """The encoded statistics of the last `STATS_KEPT` episodes, by episode."""

    def on_start(self) -> None:
        run = self.run
        if self.settings is None:
            self.settings = self.fetch_settings()
        s = self.settings
        if not 0 <= self.uav < s.world.uavs:
            raise ZuavError(f"--uav {self.uav} is not in this run's fleet of {s.world.uavs}")
        if APPROACHES[s.run.approach].needs_torch(s.run.learn) and "torch" not in sys.modules:
            raise ZuavError(f"this run's agents need torch (approach {s.run.approach}, "
                            f"learning {'on' if s.run.learn else 'off'}): start `zuav agent` "
                            "without --no-torch")
        self.end = AgentEnd(run, self.uav, s.mesh.start_timeout_s, alone=lifeline_fd() is None)
        self.agent = make_agent(s, self.uav)
        set_torch_threads(s.run.threads)
        if self.restore:
            self.restore_checkpoint()
        self.takeoff = s.takeoff_positions()[self.uav]
        self.border = Border.from_settings(s)
        self.action_pub = self.publisher(keys.action(run, self.uav))
        self.stats_pub = self.publisher(keys.agent_stats(run, self.uav))
        self.subscribe(keys.obs(run, self.uav), self.on_obs)
        self.subscribe(keys.control(run), self.on_control)
        self.watch_liveliness(keys.alive_signed(run, "env"), self.on_env_alive)
        self.watch_liveliness(keys.alive_signed(run, "supervisor"), self.on_supervisor_alive)
        self.queryable(keys.agent_state(run, self.uav), self.on_state_query)
        self.queryable(keys.stats_sent(run, self.uav), self.on_stats_query)
        self.peers.start(s, self.takeoff, self.agent.communicates, self.agent.shares)
        # The token says "ready": the env starts the run once every agent has one.
        self.token(self.alive_key())

    # -- handlers ----------------------------------------------------------------------
    def on_obs(self, sample: Any) -> None:
        obs = self.decode(sample, Obs)
        if obs is None:
            return
        for name in ("expect", "live"):
            ids = getattr(obs, name)
            if self.uav in ids or len(set(ids)) != len(ids):
                self.drops.drop(Obs.KIND, f"bad_field:{name}", str(sample.key_expr))
                return
        # An Obs episodes ahead of the last one is absurd (the env goes one episode at a
        # time, and the Obs come in order), unless none came for a lease: then this agent
        # was frozen or cut off, and the env went on without it.
        now = time.monotonic()
        if self.heard[0] >= 0 and obs.episode > self.heard[0] + 1 \
                and now - self.heard[1] < self.settings.mesh.lease_ms / 1000.0:
            self.drops.drop(Obs.KIND, "absurd_episode", str(sample.key_expr))
            return
        self.heard = (max(self.heard[0], obs.episode), now)
        self.peers.count(bytes_received=len(sample.payload))
        if obs.again:
            self.peers.env_asks_again((obs.episode, obs.tick), now)
        self.pending.append(obs)

    def on_state_query(self, query: Any) -> None:
        if self.snapshot:
            # MiBs: at a low priority, so that the ticks' small messages on the same link
            # go first; BLOCK (the default), since a lost checkpoint is worse than a wait.
            query.reply(query.key_expr, self.snapshot, priority=zenoh.Priority.DATA_LOW)
            self.served_episode = self.snapshot_episode

    def on_stats_query(self, query: Any) -> None:
        """The statistics of the last `STATS_KEPT` episodes, one reply each, oldest first."""
        for body in self.stats_sent.values():
            query.reply(query.key_expr, body)

    def restore_checkpoint(self) -> None:
        """Continue from the supervisor's latest checkpoint of this UAV, if it has one."""
        key = keys.checkpoint(self.run, self.uav)

        def take(data: bytes) -> bool:
            if not data:
                log.info("uav %d: no checkpoint yet, starting afresh", self.uav)
                self.restored = (-1, None)  # said so in its first statistics
                return True
            header, state = checkpoint.decode(data, source=key, run=self.run, uav=self.uav)
            self.agent.set_state(state)
            self.restored = (int(header["episode"]), checkpoint.digest(state))
            log.info("uav %d: restored from the checkpoint of episode %d", self.uav,
                     header["episode"])
            return True

        self.ask_supervisor(key, "checkpoint", take, timeout_s=CHECKPOINT_WAIT_S,
                            supervised_s=SETTINGS_SUPERVISED_S, get_s=CHECKPOINT_GET_S)

    def on_env_alive(self, sample: Any) -> None:
        self.end.on_env_token(sample.kind == zenoh.SampleKind.PUT)

    def on_supervisor_alive(self, sample: Any) -> None:
        self.end.on_supervisor_token(sample.kind == zenoh.SampleKind.PUT)

    def on_control(self, sample: Any) -> None:
        c = self.decode(sample, Control)
        if c is not None:
            self.end.on_control(c)

    def finished(self) -> bool:
        return self.end.finished(self.processed, self.snapshot_episode)

    def ask_stored(self) -> None:
        """Ask the supervisor what it stored of this UAV, when due (`AgentEnd`)."""
        if not self.end.stored_ask_due(self.served_episode):
            return
        key = keys.stored(self.run, self.uav)

        def on_reply(reply: Any) -> None:
            body = self.reply_body(reply, key, "stored")  # the supervisor's, signed
            try:
                episode = int(body.decode("ascii")) if body is not None else None
            except (UnicodeDecodeError, ValueError):
                self.drops.drop("stored", "bad_reply", key)
                return
            if episode is not None:
                self.end.on_stored(episode)
        self.get(key, on_reply, timeout=DONE_POLL_S)

    # -- the loop ----------------------------------------------------------------------
    def main(self) -> int:
        while not self.finished():
            self.pump(lambda: bool(self.pending) or self.finished(),
                      timeout=DONE_POLL_S if self.end.done else ENV_POLL_S)
            if self.incompatible is not None:
                say(f"zuav agent {self.uav}: {self.incompatible}; leaving")
                return 2
            if self.stop_requested.is_set():
                return 130
            lost = None if self.pending else self.end.env_lost()
            if lost is not None:
                say(f"zuav agent {self.uav}: {lost}; leaving")
                return 1
            while self.pending:
                self.step(self.pending.pop(0))
            self.ask_stored()
        if self.end.stopped_by is not None:  # not the run's end: say so, and fail
            say(f"zuav agent {self.uav}: the env stopped the run ({self.end.stopped_by}); "
                "leaving")
            return 1
        if self.end.alone:  # started by hand: `zuav up`'s lines are not this host's
            say(f"zuav agent {self.uav}: run {self.run} ended; leaving")
        return 0

    def step(self, obs: Obs) -> None:
        agent, peers = self.agent, self.peers
        if (obs.episode, obs.tick) <= self.processed[:2]:
            if obs.last and (obs.episode, obs.tick, False) == self.processed:
                self.ended_after_acting(obs)
            elif obs.again and self.sent[:2] == (obs.episode, obs.tick):
                self.action_pub.put(self.sent[2])  # the same bytes: a copy is ignored
            else:
                self.stale += 1  # a duplicate, or older than what was already answered
            return
        if obs.episode != self.episode:  # normally at tick 0; later if we joined late
            self.finish_learning()
            agent.begin_episode(obs.episode)
            self.episode = obs.episode
        if agent.shares:
            self.finish_learning()  # a share reads the target networks the update changes
        this = AgentTick(agent, wire.local_obs(obs))  # the order of every runner
        tick = (obs.episode, obs.tick)
        heard, gathered = {}, {}
        if this.beacon is not None:
            peers.send_beacon(this.beacon, obs.episode, obs.expect)
            # A beacon the (chaos) link loses is neither heard nor waited for.
            heard = {k: wire.model_beacon(b) for k, b in peers.wait("beacons", tick, {
                k for k in obs.expect if not peers.link_drops(k, obs.episode, obs.tick)}).items()}
        if this.share is not None:
            peers.send_share(this.share, obs.episode)
            gathered = {k: wire.shared(sh) for k, sh in
                        peers.wait("shares", tick, set(obs.live)).items()}
        self.finish_learning()  # act uses the networks the last update left
        move = this.act(heard, gathered)
        if agent.communicates:  # before the action: see the module docstring
            if obs.last:
                peers.follow((obs.x, obs.y), self.takeoff)  # the next episode starts there
            elif move is not None:
                peers.follow((obs.x, obs.y), self.border.point(obs.x + float(move[0]),
                                                              obs.y + float(move[1])))
        if move is not None:
            payload = encode(Action(run=self.run, episode=obs.episode, tick=obs.tick, uav=self.uav,
                                    dx=float(move[0]), dy=float(move[1]), action=agent.last_action,
                                    goal=agent.goal_hit))
            self.action_pub.put(payload)
            self.sent = (obs.episode, obs.tick, payload)
            self.peers.count(bytes_sent=len(payload))
        self.processed = (obs.episode, obs.tick, obs.last)
        if self.settings.run.learn and agent.learns:
            self.learning = self.learner_thread.submit(agent.learn)
        if obs.last:
            self.finish_episode(obs.episode)

    def ended_after_acting(self, obs: Obs) -> None:
        """The tick we answered is the episode's last after all (``goal.end_at = "hit"``:
        every UAV has reached its goal, and our move is not made): the episode ends here,
        as `zuav sim`'s does after that tick's actions."""
        self.processed = (obs.episode, obs.tick, True)
        if self.agent.communicates:
            self.peers.follow((obs.x, obs.y), self.takeoff)  # the next episode starts there
        self.finish_episode(obs.episode)

    def finish_episode(self, episode: int) -> None:
        """After an episode's last tick: its statistics, and a snapshot if it is a
        checkpoint episode (the supervisor collects it)."""
        self.finish_learning()
        stats = self.agent.end_episode()
        stats.update(self.peers.mail.take_traffic())
        stats["bad_messages"] = self.drops.total - self.drops_before
        stats["torch_loaded"] = int("torch" in sys.modules)  # a greedy DQN agent: 0 (#15)
        stats["stale_obs"] = self.stale
        if self.restored is not None:  # the first episode since a restart
            stats["restored_episode"], digest = self.restored
            if digest is not None:
                stats["restored_digest"] = digest
            self.restored = None
        self.drops_before, self.stale = self.drops.total, 0
        s = self.settings
        if s.is_checkpoint_episode(episode):
            self.snapshot = checkpoint.encode(self.agent.get_state(), run=self.run,
                                              uav=self.uav, episode=episode,
                                              approach=s.run.approach)
            self.snapshot_episode = episode
        body = encode(AgentStats(run=self.run, uav=self.uav, episode=episode, stats=stats))
        self.stats_sent[episode] = body
        while len(self.stats_sent) > STATS_KEPT:
            del self.stats_sent[next(iter(self.stats_sent))]
        c = self.settings.chaos  # drop:stats: lost on the way, receiver -1 the supervisor
        if not link_drops(c.seed, -1, self.uav, episode, -1, c.drop_stats):
            self.stats_pub.put(body)

    def finish_learning(self) -> None:
        if self.learning is not None:
            self.learning.result()  # re-raises what the update raised
            self.learning = None

    def on_stop(self) -> None:
        self.learner_thread.shutdown(wait=True)

    def other_version(self, expect: type, version: str, key: str) -> None:
        """The env's or the supervisor's messages of another schema: this agent cannot
        take part in the run, so it leaves (exit code 2) with that line, rather than
        join and never act. Another agent's are only said (`Node.other_version`)."""
        senders = expect.SENDER if isinstance(expect.SENDER, tuple) else (expect.SENDER,)
        if self.incompatible is None and ("env" in senders or "supervisor" in senders):
            self.incompatible = other_version_line(expect, version, key)
            self.request_stop("another zuav version")
        elif self.incompatible is None:
            super().other_version(expect, version, key)

    def on_unaddressed(self, kind: str, size: int) -> None:
        """A beacon for others only (a UAV in our cells but out of reach): counted in
        the traffic, not heard."""
        self.peers.count(beacons_unaddressed=1, bytes_received=size)

