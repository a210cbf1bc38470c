"""The env's waiting, in one process and without Zenoh: a UAV that misses a deadline is
absent, waited for by nobody (the env, and through `Obs.expect` its neighbours) until an
action of its arrives; the others' ticks go on without it.

The env's handlers run as in a run (`pump` over its inbox); only the decoding of a
sample is bypassed: the inbox holds `Action` messages themselves.
"""

from __future__ import annotations

import time
from types import SimpleNamespace
from typing import Any

import numpy as np

from zuav.config import Settings
from zuav.mesh import keys
from zuav.mesh.messages import Action
from zuav.nodes.env import BACK_WITHIN, EnvNode

DEADLINE_S = 0.5
QUICK_S = DEADLINE_S / 2
"""A tick every agent answered ends at once; on a loaded machine still well under the
deadline."""


def env_of(n: int) -> EnvNode:
    env = EnvNode("r1", conf=None, settings=Settings())  # type: ignore[arg-type]  # no session
    env.n, env.deadline_s, env.expect_range = n, DEADLINE_S, 100.0
    env.live = set(range(n))

    def decode(sample: Any, kind: type, **_: Any) -> Any:
        return sample  # the inbox holds the messages themselves

    env.decode = decode  # type: ignore[method-assign]
    return env


def act(env: EnvNode, uav: int, tick: int, episode: int = 0) -> None:
    env.inbox.put((env.on_action, Action(run="r1", episode=episode, tick=tick, uav=uav,
                                         dx=1.0, dy=0.0, action=0)))


def collect(env: EnvNode, tick: int) -> tuple[list[int], bool, float]:
    """Collect tick `tick` of episode 0: the UAVs that missed it, whether the deadline
    closed it, and how long it took."""
    t0 = time.monotonic()
    _, missed, timed_out = env.collect_actions(0, tick)
    return missed, timed_out, time.monotonic() - t0


def awaited(env: EnvNode) -> list[int]:
    """Whom the next Obs tell the neighbours to wait for (`Obs.expect`, `Obs.live`)."""
    return sorted(env.live - env.absent)


def test_a_uav_that_misses_a_deadline_is_absent_until_its_action_arrives() -> None:
    env = env_of(3)
    act(env, 0, 0)
    act(env, 1, 0)
    missed, timed_out, took = collect(env, 0)
    assert missed == [2] and timed_out and took >= DEADLINE_S * 0.9
    # Absent after one deadline: neither the env nor its neighbours wait for it.
    assert awaited(env) == [0, 1]
    for t in (1, 2):
        act(env, 0, t)
        act(env, 1, t)
        missed, timed_out, took = collect(env, t)
        assert missed == [2] and not timed_out and took < QUICK_S
    # An action of an absent UAV for the tick being collected is taken, and brings it back.
    act(env, 0, 3)
    act(env, 2, 3)
    act(env, 1, 3)
    missed, timed_out, _ = collect(env, 3)
    assert missed == [] and not timed_out and awaited(env) == [0, 1, 2]


def test_a_late_action_brings_an_absent_uav_back_for_the_tick_being_collected() -> None:
    env = env_of(3)
    act(env, 0, 0)
    act(env, 1, 0)
    collect(env, 0)
    assert awaited(env) == [0, 1]
    # Its action of tick 0 comes during tick 1: waited for again from tick 1 on, so the
    # tick waits for its action of tick 1 too, which comes.
    act(env, 2, 0)
    act(env, 0, 1)
    act(env, 1, 1)
    act(env, 2, 1)
    missed, timed_out, _ = collect(env, 1)
    assert missed == [] and not timed_out and awaited(env) == [0, 1, 2]
    assert env.late == 1


def test_an_old_action_replayed_does_not_bring_an_absent_uav_back() -> None:
    env = env_of(2)
    act(env, 0, 0)
    collect(env, 0)
    for t in range(1, BACK_WITHIN + 2):
        act(env, 0, t)
        collect(env, t)
    act(env, 1, 0)  # more than BACK_WITHIN ticks old
    act(env, 0, BACK_WITHIN + 2)
    missed, timed_out, took = collect(env, BACK_WITHIN + 2)
    assert missed == [1] and not timed_out and took < QUICK_S
    assert awaited(env) == [0]


def test_absent_uavs_leave_their_neighbours_expect_lists() -> None:
    env = env_of(3)
    act(env, 0, 0)
    act(env, 1, 0)
    collect(env, 0)
    tick = SimpleNamespace(uav_xy=np.zeros((3, 2)))  # all three within range
    # UAV 2 waits for its neighbours' beacons; nobody waits for its own.
    assert env.expected_beacons(tick, awaited(env)) == [[1], [0], [0, 1]]  # type: ignore[arg-type]


def test_an_absent_uav_waits_for_no_beacon_so_that_it_is_back_in_time() -> None:
    # Its neighbours seal no beacon for it: were it to wait for theirs, it would answer
    # every tick late and never be back (a restarted agent stayed out for good).
    from zuav.mesh import identity
    from zuav.mesh.codec import decode
    from zuav.mesh.messages import Obs

    env = env_of(3)
    env.names_live = False
    env.identity = identity.generate("r1", 3)["env"]  # a tick's Obs are signed once
    sent: dict[int, bytes] = {}
    env.obs_keys = [keys.obs("r1", j) for j in range(3)]  # (made in on_start)
    env.obs_pub = [SimpleNamespace(put_sealed=lambda p, j=j: sent.__setitem__(
        j, identity.unverified_body(p))) for j in range(3)]  # type: ignore[misc]
    act(env, 0, 0)
    act(env, 1, 0)
    collect(env, 0)  # UAV 2 is absent now
    n = 3
    tick = SimpleNamespace(episode=0, tick=1, uav_xy=np.zeros((n, 2)), altitude=100.0,
                           connected=np.zeros(n, int), energy=np.zeros(n), n_users=10,
                           battery=np.ones(n), covered=np.zeros(n, int), fairness=0.0)
    env.publish_obs(tick, last=False)  # type: ignore[arg-type]
    expect = [decode(sent[j], Obs).expect for j in range(n)]
    assert expect == [[1], [0], []]


def test_a_fleet_all_absent_is_waited_for_not_outrun() -> None:
    # Every agent missed a deadline (the env froze, a host was cut): were nobody waited
    # for, the env would step at once, tick after tick, and finish the run alone before
    # an action of theirs could match the tick under way (every UAV hovering to the end).
    env = env_of(2)
    missed, timed_out, took = collect(env, 0)
    assert missed == [0, 1] and timed_out and took >= DEADLINE_S * 0.9
    assert awaited(env) == []
    act(env, 1, 1)
    missed, _, took = collect(env, 1)  # waited for, both: UAV 1 is back, UAV 0 not
    assert missed == [0] and took >= DEADLINE_S * 0.9 and awaited(env) == [1]


def test_with_no_agent_live_a_tick_still_waits_the_deadline() -> None:
    env = env_of(2)
    env.live = set()
    missed, timed_out, took = collect(env, 0)
    assert missed == [0, 1] and not timed_out and took >= DEADLINE_S * 0.9


class StalledAgo:
    """A `StallWatch` whose last stall ended `ago` seconds back (settable; 0: just now)."""

    stalled = 0.0
    look_s = 0.01

    def __init__(self, ago: float = 0.0) -> None:
        self.ago = ago

    def within(self, seconds: float) -> bool:
        return self.ago < seconds

    def under_way(self) -> bool:
        return False


def stalled_env(n: int, watch: StalledAgo, sent: list[bytes]) -> EnvNode:
    """An env of `n` UAVs after a stall (`watch`), its supervisor there, collecting tick 0
    of episode 0: the Obs it sends go to `sent`, its world states nowhere."""
    from zuav.mesh.messages import Obs

    env = env_of(n)
    env.stalls = watch  # type: ignore[assignment]
    env.supervisor_gone_since = None
    env.obs_pub = [SimpleNamespace(put=sent.append) for _ in range(n)]  # type: ignore[misc]
    env.world_pub = SimpleNamespace(put=lambda p: None)  # type: ignore[assignment]
    env.tick_obs = {j: Obs(run="r1", episode=0, tick=0, uav=j, x=0.0, y=0.0, h=100.0,
                           connected=0, energy=0.0, users=0, battery=1.0, last=False,
                           terminal=False, deadline_ms=200.0, expect=[]) for j in range(n)}
    return env


def token(env: EnvNode, uav: int, put: bool) -> None:
    import zenoh

    from zuav.mesh import keys

    env.inbox.put((env.on_alive, SimpleNamespace(
        key_expr=keys.alive("r1", "agent", uav),  # (its proof taken off on arrival)
        kind=zenoh.SampleKind.PUT if put else zenoh.SampleKind.DELETE)))


def test_after_a_stall_a_lost_token_is_a_link_made_again_and_the_obs_is_sent_again() -> None:
    from zuav.mesh.codec import decode
    from zuav.mesh.messages import Obs

    sent: list[bytes] = []
    env = stalled_env(2, StalledAgo(), sent)
    # UAV 1's link closed while the env was stopped (its token goes), and is made again
    # (it comes back): it is asked again, with the same tick, and answers.
    act(env, 0, 0)
    token(env, 1, put=False)
    token(env, 1, put=True)
    env.inbox.put((lambda _: act(env, 1, 0), None))  # its answer, after the ask
    missed, timed_out, _ = collect(env, 0)
    assert missed == [] and not timed_out
    asked = [decode(p, Obs) for p in sent]
    assert [(o.uav, o.tick, o.again) for o in asked][:1] == [(1, 0, 1)]


def test_a_token_lost_after_a_stall_is_waited_for_past_relink_s_until_it_is_back() -> None:
    # On a loaded machine a link takes longer than `relink_s` to be made again: the
    # agent whose token went while the env relinked is waited for until its token is
    # back (an agent not waited for missed the ticks of that wait: `missed_actions`).
    from zuav.nodes.stall import RELINK_MAX_S

    watch = StalledAgo()
    env = stalled_env(2, watch, [])
    act(env, 0, 0)
    token(env, 1, put=False)  # its link closed while the env was stopped

    def later(_: None) -> None:  # past relink_s, its link is still being made again
        watch.ago = env.relink_s + 1.0
        assert env.relinking()
        env.inbox.put((lambda _: token(env, 1, put=True), None))
        env.inbox.put((lambda _: act(env, 1, 0), None))
    env.inbox.put((later, None))
    missed, timed_out, _ = collect(env, 0)
    assert missed == [] and not timed_out
    assert not env.relinking()  # all back: relinking ends with relink_s
    # An agent that died while the env was stopped is waited for up to RELINK_MAX_S only.
    watch.ago = 0.0
    token(env, 1, put=False)
    env.pump(timeout=0.05)
    watch.ago = RELINK_MAX_S + 1.0
    assert not env.relinking()


def test_a_tick_cut_short_by_a_stop_makes_no_uav_absent(caplog) -> None:
    # Ctrl-C stops every process of the run: the agents that no longer answer are not
    # late, and the env says nothing of them.
    env = env_of(3)
    env.stop_requested.set()
    with caplog.at_level("WARNING", logger="zuav.env"):
        missed, timed_out, _ = collect(env, 0)
    assert missed == [0, 1, 2] and not timed_out
    assert env.absent == set() and "missed the deadline" not in caplog.text
