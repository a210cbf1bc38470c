"""`zuav.nodes.sole.check`: a node started by hand looks for its own token, and counts
what it sees only once its view of the run's tokens is whole."""

from __future__ import annotations

import threading
from types import SimpleNamespace
from typing import Any

import pytest

from zuav.errors import ZuavError
from zuav.nodes import sole

RUN_TOKENS = "zuav/r/alive/**"
MINE = "zuav/r/alive/agent/3/p3"
SUPERVISOR = "zuav/r/alive/supervisor/"
ENV = "zuav/r/alive/env/pe"


class Routes:
    """A session whose liveliness queries answer, one after the other, what `views`
    gives (the last one ever after): the routes to the run's tokens being made."""

    def __init__(self, *views: list[str]) -> None:
        self.views, self.asked = list(views), 0
        self.info = SimpleNamespace(routers_zid=lambda: [1], peers_zid=lambda: [])

    def liveliness(self) -> Any:
        return self

    def get(self, key: str, timeout: float) -> list[Any]:
        assert key == RUN_TOKENS
        view = self.views[min(self.asked, len(self.views) - 1)]
        self.asked += 1
        return [SimpleNamespace(ok=SimpleNamespace(key_expr=k)) for k in view]


class Conf:
    def get_json(self, key: str) -> str:
        return "1000"


def look(session: Routes, last: bool, whole_with: str | None = SUPERVISOR) -> bool:
    return sole.check(session, Conf(), MINE, RUN_TOKENS, threading.Event(), "taken",
                      last=last, whole_with=whole_with)


@pytest.fixture(autouse=True)
def quick(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setattr(sole, "SOLE_WAIT_S", 0.3)
    monkeypatch.setattr(sole, "LINK_LOOK_S", 0.001)
    monkeypatch.setattr(sole, "SOLE_LOOK_S", 0.001)


def test_a_token_up_behind_routes_not_made_yet_still_refuses_the_last_look() -> None:
    # A loaded machine: the first looks see nothing, then only the env's token, and
    # only then the whole run, the other process of this identity included. Before, the
    # last look took the first empty answer as "none there", and a second agent of the
    # UAV joined the run beside the first.
    routes = Routes([], [], [ENV], [ENV, SUPERVISOR + "ps", MINE])
    with pytest.raises(ZuavError, match="taken"):
        look(routes, last=True)
    assert routes.asked >= 4


def test_a_whole_view_without_the_token_lets_the_node_start() -> None:
    routes = Routes([], [ENV], [ENV, SUPERVISOR + "ps"])
    assert look(routes, last=True) is True
    assert routes.asked == 3


def test_the_first_look_leaves_an_unwhole_view_to_the_last(
        monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setattr(sole, "SOLE_SYNC_S", 0.05)
    assert look(Routes([ENV]), last=False) is False  # not known yet: looked at again


def test_the_last_look_of_a_runs_first_node_waits_at_most_its_patience(
        monkeypatch: pytest.MonkeyPatch) -> None:
    # The supervisor, or a node of a run whose supervisor is not up: no token to see.
    monkeypatch.setattr(sole, "SOLE_WHOLE_S", 0.05)
    assert look(Routes([]), last=True) is True
    assert look(Routes([]), last=True, whole_with=None) is True  # the supervisor: at once


def test_a_token_that_goes_within_the_wait_is_a_process_just_ended() -> None:
    routes = Routes([SUPERVISOR + "ps", MINE], [SUPERVISOR + "ps"])
    assert look(routes, last=False) is True
