"""An agent's mail from its peers, with no Zenoh: what is filed, what is waited for, what
wakes the agent, what is forgotten, and the traffic counts."""

from __future__ import annotations

import numpy as np

from zuav.mesh.codec import DropCounter
from zuav.mesh.messages import Beacon, Share
from zuav.nodes.peer_mail import PeerMail


def beacon(uav: int, episode: int = 0, tick: int = 1) -> Beacon:
    return Beacon(run="r1", episode=episode, tick=tick, uav=uav, x=1.0, y=2.0, connected=3,
                  energy=4.0, neighbourhood=5)


class Agent:
    """What the mail asks of its node: the tick handled, the episode, the lost links."""

    def __init__(self) -> None:
        self.handled, self.episode, self.woken = (0, 0), 0, 0
        self.cut: set[int] = set()
        self.drops = DropCounter()
        self.mail = PeerMail(0, self.drops, self.wake, lambda: self.handled,
                             lambda: self.episode, lambda k, e, t: k in self.cut)

    def wake(self) -> None:
        self.woken += 1


def test_the_last_awaited_beacon_wakes_the_agent_and_its_tick_is_taken_once() -> None:
    a = Agent()
    mail = a.mail
    mail.keep_beacon(beacon(1), bytes_received=100, beacons_received=1)  # before the wait
    mail.expect("beacons", (0, 1), {1, 2, 3})
    assert mail.still_missing() == {2, 3} and not mail.all_in() and mail.waits_for((0, 1))
    mail.keep_beacon(beacon(2, tick=2))  # the next tick's: filed, not what is waited for
    mail.keep_beacon(beacon(2))
    assert a.woken == 0
    mail.peer(3, alive=False)  # a peer that died is no longer waited for...
    assert mail.still_missing() == set() and mail.all_in()
    assert a.woken == 0  # ...and its token's loss wakes no one: `pump` looks again
    got = mail.take("beacons", (0, 1))
    assert sorted(got) == [1, 2] and not mail.waits_for((0, 1))
    assert mail.take("beacons", (0, 1)) == {}  # forgotten
    assert sorted(mail.take("beacons", (0, 2))) == [2]  # a later tick is kept
    a.handled = (0, 2)
    mail.expect("beacons", (0, 3), {2, 4})
    mail.keep_beacon(beacon(2, tick=3))
    mail.keep_beacon(beacon(4, tick=3))
    assert a.woken == 1  # the last one in
    assert mail.take_traffic()["beacons_received"] == 1
    assert mail.take_traffic()["bytes_received"] == 0  # a new episode's counts


def test_what_the_mail_does_not_file() -> None:
    a = Agent()
    mail = a.mail
    a.handled = (0, 5)
    mail.keep_beacon(beacon(0, tick=6))  # its own
    mail.keep_beacon(beacon(1, tick=5))  # a tick already answered
    a.cut = {2}
    mail.keep_beacon(beacon(2, tick=6))  # lost on its (chaos) link: counted
    mail.keep_beacon(beacon(3, episode=2, tick=1))  # two episodes ahead: absurd
    zeros = np.zeros(2, dtype=np.float32)
    mail.keep_share(Share(run="r1", episode=0, tick=6, uav=0, obs=np.zeros(6, np.float32),
                          action=zeros, target=zeros), shares_received=1)  # its own share
    assert all(not held for held in mail.held.values())
    assert mail.take_traffic() == {**dict.fromkeys(mail.traffic, 0), "beacons_dropped": 1}
    assert a.drops.as_dict() == {"beacon:absurd_episode": 1}
    mail.keep_beacon(beacon(3, episode=1, tick=1))  # the next episode's: kept
    assert (1, 1) in mail.held["beacons"]
