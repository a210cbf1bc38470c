"""When an agent leaves a run (`zuav.nodes.agent_end`), on a clock the test moves: the
env's `done` or `stop`, the last tick handled, the supervisor's word that it stored the
last snapshot, the supervisor's and the env's tokens."""

from __future__ import annotations

from types import SimpleNamespace

import pytest

from zuav.mesh.messages import Control
from zuav.nodes import agent_end
from zuav.nodes.agent_end import (
    ALONE_GONE_S,
    DONE_GRACE_S,
    DONE_POLL_S,
    ENV_GONE_S,
    SNAPSHOT_STAY_S,
    AgentEnd,
)

LAST = (4, 100, True)
"""The last tick of episode 4 handled."""


class Clock:
    def __init__(self) -> None:
        self.t = 1000.0

    def __call__(self) -> float:
        return self.t


@pytest.fixture
def clock(monkeypatch: pytest.MonkeyPatch) -> Clock:
    c = Clock()
    monkeypatch.setattr(agent_end, "time", SimpleNamespace(monotonic=c))
    return c


def end_of(alone: bool = False) -> AgentEnd:
    e = AgentEnd("r1", 2, start_timeout_s=120.0, alone=alone)
    e.on_env_token(True)
    e.on_supervisor_token(True)
    return e


def done(e: AgentEnd, episode: int = 4, command: str = "done", reason: str = "") -> None:
    e.on_control(Control(run="r1", command=command, episode=episode, reason=reason))


def test_an_agent_stays_until_the_supervisor_says_it_stored_the_last_snapshot(
        clock: Clock) -> None:
    e = end_of()
    assert not e.finished(LAST, snapshot_episode=4)  # no `done` yet
    done(e)
    assert not e.finished((4, 99, False), snapshot_episode=3)  # the last tick not yet
    assert not e.finished(LAST, snapshot_episode=4)  # the snapshot not stored yet
    assert not e.stored_ask_due(served_episode=3)  # not served: nothing to ask about
    assert e.stored_ask_due(served_episode=4)
    assert not e.stored_ask_due(served_episode=4)  # at most every DONE_POLL_S
    clock.t += DONE_POLL_S
    assert e.stored_ask_due(served_episode=4)
    e.on_stored(3)  # an older one: still not
    assert not e.finished(LAST, snapshot_episode=4)
    e.on_stored(4)
    assert e.finished(LAST, snapshot_episode=4)


def test_an_agent_with_no_snapshot_of_the_last_episode_leaves_once_it_is_handled(
        clock: Clock) -> None:
    e = end_of()
    done(e)
    assert e.finished(LAST, snapshot_episode=3)  # a run without checkpoints there


def test_a_last_tick_that_never_comes_is_waited_for_done_grace_s(clock: Clock) -> None:
    e = end_of()
    done(e)
    clock.t += DONE_GRACE_S
    assert not e.finished((4, 60, False), snapshot_episode=3)
    clock.t += 0.01
    assert e.finished((4, 60, False), snapshot_episode=3)


def test_a_snapshot_no_supervisor_takes_is_waited_for_snapshot_stay_s(clock: Clock) -> None:
    e = end_of()
    done(e)
    clock.t += SNAPSHOT_STAY_S
    assert not e.finished(LAST, snapshot_episode=4)
    clock.t += 0.01
    assert e.finished(LAST, snapshot_episode=4)


def test_started_by_hand_it_leaves_once_the_supervisor_is_gone_alone_gone_s_after_done(
        clock: Clock) -> None:
    e, up = end_of(alone=True), end_of(alone=False)
    for x in (e, up):
        x.on_supervisor_token(False)
    clock.t += 60.0  # gone long before `done`: counted from `done`
    for x in (e, up):
        done(x)
    clock.t += ALONE_GONE_S - 0.01
    assert not e.finished(LAST, snapshot_episode=4)
    clock.t += 0.02
    assert e.finished(LAST, snapshot_episode=4)
    assert not up.finished(LAST, snapshot_episode=4)  # zuav up starts a successor


def test_stop_ends_it_at_once_and_says_why(clock: Clock) -> None:
    e = end_of()
    done(e, episode=-1, command="stop", reason="no agent joined")
    assert e.finished((-1, -1, False), snapshot_episode=-1)
    assert e.stopped_by == "no agent joined"


def test_an_env_gone_too_long_is_a_reason_to_leave_before_done(clock: Clock) -> None:
    e = end_of()
    e.on_env_token(False)
    clock.t += ENV_GONE_S - 0.01
    assert e.env_lost() is None and e.env_away() == pytest.approx(ENV_GONE_S - 0.01)
    clock.t += 0.02
    assert "unreachable for 15 s" in (e.env_lost() or "")
    e.on_env_token(True)
    assert e.env_lost() is None and e.env_away() is None
    never = AgentEnd("r1", 2, start_timeout_s=120.0, alone=False)  # no env seen yet
    clock.t += 119.0
    assert never.env_lost() is None  # the env waits that long for its agents
    clock.t += 2.0
    assert "no env of run 'r1'" in (never.env_lost() or "")
    done(never)
    assert never.env_lost() is None  # after `done` the env may go
