"""What a node asks of its run's supervisor: the run's settings (`fetch_settings`), or
any answer of its queryables (`ask_supervisor`), asked again until it comes, for longer
once the supervisor's token shows it is there, only slow (`watch_supervisor`). A mixin
of `zuav.nodes.actor.Node`, whose session, identity, inbox and drops it uses."""

from __future__ import annotations

import json
import logging
import threading
import time
import tomllib
from collections.abc import Callable
from typing import Any

import zenoh

from zuav.config import Settings
from zuav.errors import ZuavError
from zuav.mesh import keys
from zuav.mesh.handles import QUERY_WINDOW_S
from zuav.mesh.identity import Refused
from zuav.mesh.session import on_zenoh_thread
from zuav.progress import say

log = logging.getLogger("zuav.node")

SETTINGS_WAIT_S = 60.0
"""How long a node keeps asking the supervisor for the run's settings."""
SETTINGS_SUPERVISED_S = 600.0
"""How long it keeps asking once the supervisor's token has been seen: it is there,
only slow to answer (a machine starting a hundred processes at once)."""
SETTINGS_GET_S = 1.0
"""How long each ask may take."""
SETTINGS_RETRY_S = 0.2
"""The pause between two asks."""
WAITING_NOTICE_S = 10.0
"""How often a node started by hand (no `zuav up` over it) says why it still waits for
the run's settings."""
FIRST_NOTICE_S = 3.0
"""When it first says so: a run that answers at once is never waited for aloud."""


def by_hand() -> bool:
    """Whether this node was started by hand (on another host, say), not by `zuav up`:
    then it says what it waits for; under `zuav up`, the launcher does."""
    from zuav.nodes.procgroup import lifeline_fd

    return lifeline_fd() is None


class SupervisorAsks:
    """`Node`'s asks of the supervisor (the node's `get`, `reply_body`, `pump`,
    `session`, `identity`, `drops`, `run` and `stop_requested` are used)."""

    run: str
    role: str
    clock_off: float | None
    conf: Any
    session: Any
    identity: Any
    drops: Any
    stop_requested: threading.Event
    get: Callable[..., Any]
    reply_body: Callable[..., Any]
    pump: Callable[..., Any]

    def fetch_settings(self, timeout_s: float = SETTINGS_WAIT_S,
                       supervised_s: float = SETTINGS_SUPERVISED_S) -> Settings:
        """The run's settings, from the supervisor's ``config`` queryable (retrying), for
        up to `timeout_s`, or `supervised_s` once the supervisor's token has been seen."""
        key = keys.config(self.run)

        def take(body: bytes) -> Settings | None:
            try:
                text = body.decode("utf-8")
                return Settings.from_dict(tomllib.loads(text), source=key).validate()
            except (UnicodeDecodeError, tomllib.TOMLDecodeError, ZuavError) as e:
                self.drops.drop("config", "bad_settings", key)
                log.warning("unusable settings from %s: %s", key, e)
                return None

        got = self.ask_supervisor(key, "config", take, timeout_s=timeout_s,
                                  supervised_s=supervised_s, get_s=SETTINGS_GET_S)
        if got is None:
            raise ZuavError(f"stopped before the settings of run {self.run!r} came")
        return got

    def ask_supervisor(self, key: str, kind: str, take: Callable[[bytes], Any], *,
                       timeout_s: float, supervised_s: float, get_s: float) -> Any:
        """Ask the supervisor's queryable `key` (each ask waiting up to `get_s`, a pause
        between asks) until `take` makes something (not None) of a reply's body, checked
        as the supervisor's (`reply_body`, counted under `kind` if refused); return it.
        Gives up after `timeout_s` of asking, or `supervised_s` once the supervisor's
        token has been seen (`watch_supervisor`), with a one-line ZuavError; None if the
        node is asked to stop meanwhile. Bounded by time, not by a number of asks: an ask
        that reaches no queryable yet (a session whose routes are still coming) returns
        at once. Between asks the inbox is handled (the env, ending, answers `episodes`
        while it asks `written`)."""
        seen, watch = self.watch_supervisor()
        try:
            start = time.monotonic()
            told = start - WAITING_NOTICE_S + FIRST_NOTICE_S
            while not self.stop_requested.is_set():
                now = time.monotonic()
                if now - start >= (supervised_s if seen.is_set() else timeout_s):
                    break
                if kind == "config" and now - told >= WAITING_NOTICE_S and by_hand():
                    told = now
                    left = (supervised_s if seen.is_set() else timeout_s) - (now - start)
                    say(f"zuav {self.speaker()}: {self.waiting_for_run(seen.is_set())}; "
                        f"still asking, {left:.0f} s left")
                for reply in self.get(key, timeout=get_s):
                    body = self.reply_body(reply, key, kind)
                    if body is None:
                        continue
                    got = take(body)
                    if got is not None:
                        return got
                if self.clock_off is not None:  # no answer will come: say why, and go
                    raise ZuavError(
                        f"this host's clock is {self.clock_off:+.0f} s off the clock of the "
                        f"supervisor of run {self.run!r}, and a query may be at most "
                        f"{QUERY_WINDOW_S:.0f} s off: set the hosts' clocks (NTP: "
                        "`timedatectl set-ntp true`, or chrony)")
                self.pump(timeout=SETTINGS_RETRY_S)  # what comes meanwhile is handled
        finally:
            watch.undeclare()
        if self.stop_requested.is_set():
            return None
        if seen.is_set():
            raise ZuavError(f"the supervisor of run {self.run!r} is up but did not answer "
                            f"on {key} within {supervised_s:.0f} s")
        raise ZuavError(f"no supervisor of run {self.run!r} answered on {key} "
                        f"within {timeout_s:.0f} s: {self.waiting_for_run(False)}")

    def speaker(self) -> str:
        """How this node's lines name it: ``agent 3``, ``env``."""
        uav = getattr(self, "uav", None)
        return self.role if uav is None else f"{self.role} {uav}"

    def endpoints(self) -> str:
        """The endpoints this node was told to connect to, as one string."""
        try:
            return ", ".join(json.loads(self.conf.get_json("connect/endpoints")))
        except (ValueError, TypeError, zenoh.ZError):
            return ""

    def waiting_for_run(self, supervisor_seen: bool) -> str:
        """Why the run's settings have not come yet, as far as this node can tell: no
        link to any endpoint it was given, or links and no supervisor of the run."""
        info = self.session.info
        linked = bool(list(info.routers_zid()) or list(info.peers_zid()))
        if not linked:
            where = self.endpoints()
            return (f"no link to {where or 'any node of the run'} (is that host reachable, "
                    "and its firewall open on those ports? deploy/README.md, Network)")
        if supervisor_seen:
            return f"the supervisor of run {self.run} is up, and slow to answer"
        return (f"linked, but no supervisor of run {self.run} answers (is the run id the "
                "one `zuav up` printed, and the run still going?)")

    def watch_supervisor(self) -> tuple[threading.Event, Any]:
        """An Event set once the supervisor's (proven) liveliness token has been seen,
        and the subscriber to undeclare when done: a node that asks the supervisor for
        something waits longer once it knows there is one, only slow. Not cleared when
        the token goes: on a loaded machine a slow supervisor's token lapses and comes
        back (its lease), and an ask that gave up at such an instant lost the run."""
        assert self.session is not None and self.identity is not None
        seen = threading.Event()
        check = self.identity.check_token

        def on_token(sample: Any) -> None:  # Zenoh's thread: an Event is all it touches
            try:
                check(str(sample.key_expr))
            except Refused:
                return
            if sample.kind == zenoh.SampleKind.PUT:
                seen.set()
        return seen, self.session.liveliness().declare_subscriber(
            keys.alive_signed(self.run, "supervisor"), on_zenoh_thread(on_token), history=True)
