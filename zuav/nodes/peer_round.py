"""An agent's round with its peers, each tick: the grid cells it listens on, its beacon
(or share) out, its peers' in, and the wait for them (steps 2 and 3 of `zuav.nodes.agent`).

- **Cells.** Beacons go under the grid cell of the sender's position
  (``beacon/<cx>/<cy>/<uav>``); an agent subscribes to the 3 x 3 cells around where it
  is and around where its move takes it, only (`follow`). Cells are the communication
  range plus two steps wide, so that block holds every UAV whose beacon can change its
  neighbour table (see docs/protocol.md).
- **Filing.** Beacons and shares are checked and filed on Zenoh's own thread as they
  arrive (`PeerMail`); the node's thread is woken once, when the last one it waits for
  is in, not once per message.
- **The wait** (`wait`): until every expected sender's is in, the sender's liveliness
  goes, or `beacon_wait_ms` passes; a message still missing is asked for from its
  sender's ``latest`` queryable (`fetch_missing`).

The round holds the state of these (the mail, the cells' subscriptions and publishers,
the latest payload served, the tokens lost while relinking) and uses its node's Zenoh
declarations, its inbox pump and its view of the env (`AgentNode`).
"""

from __future__ import annotations

import logging
import time
from typing import TYPE_CHECKING, Any

import zenoh

from zuav.agents.base import Shared
from zuav.mesh import codec, keys
from zuav.mesh.codec import encode
from zuav.mesh.messages import Beacon, Share
from zuav.model.neighbours import Beacon as ModelBeacon
from zuav.model.neighbours import beacon_reach, link_drops
from zuav.nodes import wire
from zuav.nodes.agent_end import ENV_GONE_S
from zuav.nodes.peer_mail import PeerMail, Tick
from zuav.nodes.stall import Relinks, relink_s

if TYPE_CHECKING:
    from zuav.config import Settings
    from zuav.nodes.agent import AgentNode

log = logging.getLogger("zuav.agent")

LATEST_GET_S = 1.0
"""How long a `latest` query for a missing beacon or share may take."""


def cell_size(settings: Settings) -> float:
    """Beacon grid cell width: the beacon reach (the range plus two steps), so that the
    3 x 3 block around a UAV holds every UAV whose beacon can change its table."""
    return beacon_reach(settings.neighbours.comm_range, settings.world.step_size)


class PeerRound:
    """UAV `node.uav`'s round with its peers. `start` declares what the round listens
    on, once the node's settings are known."""

    def __init__(self, node: AgentNode) -> None:
        self.node = node
        self.uav, self.run = node.uav, node.run
        self.mail = PeerMail(self.uav, node.drops,
                             lambda: node.inbox.put((self.on_peers_in, None)),
                             handled=lambda: node.processed[:2], episode=lambda: node.episode,
                             lost=self.link_drops)
        # Peers' tokens lost while this agent's links are made again after a stall of
        # its own: links, not peers gone (`wait`).
        self.relinks = Relinks(lambda: node.stalls,
                               lambda: relink_s(node.settings.mesh.lease_ms))
        self.held_again: float | None = None  # when the env last asked again (`wait`)
        self.latest_payload = b""
        self.cell_subs: dict[tuple[int, int], Any] = {}
        self.cell_centres: tuple[tuple[int, int], ...] = ()
        self.beacon_pubs: dict[tuple[int, int], Any] = {}
        self.shares = False
        self.cell_size = 0.0

    def start(self, settings: Settings, takeoff: Any, communicates: bool,
              shares: bool) -> None:
        """Declare the peers' liveliness watch and the ``latest`` queryable, the cells
        around `takeoff` (an agent that communicates) or the shares (one that shares)."""
        node = self.node
        self.shares = shares
        self.cell_size = cell_size(settings)
        if communicates or shares:
            node.watch_liveliness(keys.alive_all(self.run), self.on_alive)
            node.queryable(keys.latest_beacon(self.run, self.uav), self.on_latest_query)
        if communicates:
            self.follow(takeoff, takeoff)
        if shares:
            self.share_pub = node.publisher(keys.share(self.run, self.uav))
            node.subscribe_direct(keys.share_all(self.run), self.on_share)

    def count(self, **n: int) -> None:
        """Add to this episode's traffic counters."""
        self.mail.count(**n)

    def link_drops(self, sender: int, episode: int, tick: int) -> bool:
        """Whether the (chaos) link from `sender` loses its beacon of (episode, tick)."""
        c = self.node.settings.chaos
        return link_drops(c.seed, self.uav, sender, episode, tick, c.drop_beacon)

    def env_asks_again(self, tick: Tick, now: float) -> None:
        """An `Obs.again` of `tick` came: if the round waits for that tick, the env still
        holds it (`wait`)."""
        if self.mail.waits_for(tick):
            self.held_again = now

    # -- Zenoh's threads ---------------------------------------------------------------
    def on_beacon(self, sample: Any) -> None:
        # Never its own beacon: its publisher does not deliver to its own session.
        b = self.node.decode(sample, Beacon, cell_size=self.cell_size)
        if b is not None:
            self.mail.keep_beacon(b, bytes_received=len(sample.payload), beacons_received=1)

    def on_share(self, sample: Any) -> None:
        sh = self.node.decode(sample, Share)
        if sh is not None:
            self.mail.keep_share(sh, bytes_received=len(sample.payload), shares_received=1)

    def on_peers_in(self, _: None) -> None:
        """A wake-up only: the peers' messages `wait` waits for are all in."""

    def on_alive(self, sample: Any) -> None:
        try:
            role, uav = keys.parse_alive(str(sample.key_expr))
        except ValueError:
            return
        if role == "agent" and uav is not None:
            put = sample.kind == zenoh.SampleKind.PUT
            if not self.relinks.token(uav, put):  # (a loss after a stall: a link)
                self.mail.peer(uav, put)

    def on_latest_query(self, query: Any) -> None:
        """The latest beacon, or for an agent that shares (and sends no beacons) the
        latest share."""
        payload = self.latest_payload
        if payload:  # superseded next tick: never wait for a stuck link (see fetch_missing)
            query.reply(query.key_expr, payload, congestion_control=zenoh.CongestionControl.DROP)

    def on_latest_reply(self, key: str, reply: Any) -> None:
        kind = Share if self.shares else Beacon  # what `latest` serves (see there)
        node = self.node
        body = node.reply_body(reply, key, kind.KIND)  # UAV `sender`'s own, signed
        if body is None:
            return
        try:
            sender = keys.parse_key(key).uav
            b = codec.decode(body, kind, run=self.run)
        except (ValueError, codec.BadMessage) as e:
            node.drops.drop(kind.KIND, getattr(e, "reason", "wrong_key"), key)
            return
        why = "id_mismatch" if b.uav != sender else node.absurd(b)
        if why is not None:
            node.drops.drop(kind.KIND, why, key)
            return
        if isinstance(b, Share):
            self.mail.keep_share(b, beacons_fetched=1)
        else:
            self.mail.keep_beacon(b, beacons_fetched=1)

    # -- the node's thread -------------------------------------------------------------
    def follow(self, here: Any, next_xy: Any) -> None:
        """Subscribe to the 3 x 3 cells around `here` and around `next_xy`, only."""
        centres = tuple(keys.cell_of(float(x), float(y), self.cell_size)
                        for x, y in (here, next_xy))
        if centres == self.cell_centres:
            return  # most ticks: the same two cells, the same subscriptions
        self.cell_centres = centres
        wanted: set[tuple[int, int]] = set()
        for c in centres:
            wanted.update(keys.cells_around(*c))
        node = self.node
        for cell in list(self.cell_subs):
            if cell not in wanted:
                node.undeclare(self.cell_subs.pop(cell))
        for cell in sorted(wanted - set(self.cell_subs)):
            self.cell_subs[cell] = node.subscribe_direct(
                keys.beacon_cell(self.run, *cell), self.on_beacon)

    def send_beacon(self, b: ModelBeacon, episode: int, to: list[int]) -> None:
        """Publish our beacon in the cell of our position, with a MAC for each UAV that
        waits for it (`to`: the Obs's `expect`, which is symmetric)."""
        cell = keys.cell_of(b.x, b.y, self.cell_size)
        pub = self.beacon_pubs.get(cell)
        if pub is None:
            for old in list(self.beacon_pubs):
                self.node.undeclare(self.beacon_pubs.pop(old))
            pub = self.beacon_pubs[cell] = self.node.publisher(
                keys.beacon(self.run, *cell, self.uav), remote_only=True)
        payload = encode(wire.beacon_message(b, self.run, episode))
        self.latest_payload = payload
        pub.put_to(payload, to)
        self.count(bytes_sent=len(payload), beacons_sent=1)

    def send_share(self, sh: Shared, episode: int) -> None:
        payload = encode(wire.share_message(sh, self.run, episode))
        self.latest_payload = payload
        self.share_pub.put(payload)
        self.count(bytes_sent=len(payload), shares_sent=1)

    def fetch_missing(self, missing: set[int]) -> None:
        for uav in sorted(missing):
            # DROP: a query to a peer whose link is stuck must not hold this tick up
            # (the default, BLOCK, waits for room in that link's queue).
            key = keys.latest_beacon(self.run, uav)
            self.node.get(key, lambda r, key=key: self.on_latest_reply(key, r),
                          timeout=LATEST_GET_S, congestion_control=zenoh.CongestionControl.DROP)

    def wait(self, store: str, tick: Tick, expect: set[int]) -> dict[int, Any]:
        """The beacons (or shares: `store`) of `tick`, once every expected sender's is in
        (or the sender is gone); peers' messages of that tick and older are then forgotten.

        A message still missing after a tenth of the wait is asked for from its sender's
        latest queryable (a subscription declared an instant too late, a lost sample),
        and again after twice as long each time (at 0.1, 0.3 and 0.7 of the wait): a
        sender that is only slow (a loaded machine) answers with its previous tick's, so
        asking it every tenth would only add to the load that makes it late (with ten
        agents, 810 queries a tick instead of 270).

        Time this process did not run (a stall: `zuav.nodes.stall`) does not count. For a
        while after a stall of its own (`relink_s`: its links are being made again) a
        peer's token that goes is its link, not the peer gone (`Relinks`): the wait for
        that peer does not run out while its token is away, and lasts a full wait from
        its return (its beacon, lost with the link, is asked for); unless a newer Obs
        came (the env went on without this agent: the tick is over).

        While the env is unreachable the wait does not run out (it ends `ENV_GONE_S`
        later at most): a sender whose Obs was lost with the env's links gets it again
        when the env is back (`Obs.again`), and its beacon then comes. Nor while the env
        asks this agent again for the tick (an `Obs.again` of it): the env holds the tick
        while its links are made again after a stall, and a sender whose link is not
        back yet gets the Obs later than this one; each ask is a full wait more.
        """
        node = self.node
        wait_s = node.settings.mesh.beacon_wait_ms / 1000.0
        end, pause = time.monotonic() + wait_s, wait_s / 10
        stalled = node.stalls.stalled
        self.held_again = None
        mail = self.mail
        mail.expect(store, tick, expect)
        while not node.pump(mail.all_in, timeout=max(0.0, min(pause, end - time.monotonic()))):
            if node.stop_requested.is_set():
                break
            if node.stalls.stalled > stalled:  # this process did not run: nothing waited
                end += node.stalls.stalled - stalled
                stalled = node.stalls.stalled
            missing = mail.still_missing()
            if self.relinks.active():
                # After a stall of this agent's own its links are being made again: the
                # beacon of a peer whose token went with one comes once it is back
                # (asked for then), and the env holds the tick meanwhile, unless it went
                # on (a newer Obs came). Other peers are waited for as ever.
                since = self.relinks.since(missing)
                if since is not None:
                    if any((o.episode, o.tick) > tick for o in node.pending):
                        break
                    end = max(end, min(since, time.monotonic()) + wait_s)
                    pause = wait_s / 10
            else:
                for gone in self.relinks.settle():  # lost and never back: gone after all
                    mail.peer(gone, False)
            away = node.end.env_away()
            if away is not None and away < ENV_GONE_S:
                # The env is unreachable (frozen, cut off): no tick ends without it, and
                # back, it sends the tick's Obs again to whoever lost it. A sender still
                # missing may be one of those: waited for, a full wait from its return.
                end = max(end, time.monotonic() + wait_s)
            if self.held_again is not None:  # the env asked again: it holds the tick
                end = max(end, self.held_again + wait_s)
            if time.monotonic() >= end:
                self.count(beacon_timeouts=1)
                log.warning("uav %d: %s of %s missing after %.0f ms", self.uav, store,
                            sorted(missing), wait_s * 1000)
                break
            self.fetch_missing(missing)
            pause *= 2
        return mail.take(store, tick)
