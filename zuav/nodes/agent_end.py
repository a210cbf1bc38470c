"""When an agent leaves a run: the env's word, its presence and the supervisor's.

An agent leaves once the env said `done` (or `stop`) and:
- it has handled the last tick `done` names, and a supervisor says it stored the
  snapshot of that episode (the ``stored`` queryable, asked every `DONE_POLL_S` once
  the snapshot was served: a reply sent is not a reply received); or
- the last tick never came, `DONE_GRACE_S` after `done`; or
- started by hand (no `zuav up` to start a successor), the supervisor has been gone
  `ALONE_GONE_S`, counted from `done` at the earliest; or
- no supervisor took the snapshot within `SNAPSHOT_STAY_S` (it says so).
Before `done`, an agent whose env has been gone `ENV_GONE_S` (before the env was ever
seen: the run's start timeout) leaves with one line (`env_lost`).

The rules hold no Zenoh: the node feeds them (`on_control`, `on_env_token`,
`on_supervisor_token`, `on_stored`) and asks (`finished`, `stored_ask_due`).
"""

from __future__ import annotations

import logging
import time

from zuav.mesh.messages import Control

log = logging.getLogger("zuav.agent")

DONE_GRACE_S = 15.0
"""After `done`, an agent whose last tick never came leaves at the latest this long
later (a lost Obs must not keep it forever)."""
SNAPSHOT_STAY_S = 120.0
"""After `done`, an agent whose last snapshot no supervisor has taken yet stays, up to
this long (as the env stays for `written`, `env.WRITTEN_WAIT_S`): a supervisor frozen or
killed over the run's end is replaced, and its successor collects the snapshot the
run's policies are made of."""
ALONE_GONE_S = 10.0
"""An agent no `zuav up` started leaves once the supervisor has been gone this long,
counted from `done` at the earliest (no one starts a successor)."""
DONE_POLL_S = 0.5
"""After `done`, how often the agent looks whether it may leave."""
ENV_GONE_S = 15.0
"""An agent whose env has been unreachable this long (its liveliness token gone: the
run ended or failed, or this host is cut off) leaves with a one-line message: longer
than a link cut the run rides out (a few seconds), bounded for a run that is over."""


class AgentEnd:
    """One agent's end of the run: what it heard, and whether it may leave."""

    def __init__(self, run: str, uav: int, start_timeout_s: float, alone: bool) -> None:
        self.run, self.uav, self.start_timeout_s = run, uav, start_timeout_s
        self.alone = alone
        """Started by hand (no `zuav up`'s lifeline): no supervisor takes over."""
        self.done_episode: int | None = None
        """The episode `done` names (-1: `stop`); None before either."""
        self.done_at = 0.0
        self.stopped_by: str | None = None
        """The reason of the env's `stop`, if it ended the run before its end."""
        now = time.monotonic()
        self.env_gone_since: float | None = now
        """When the env's token went (at start: not seen yet); None while it is up."""
        self.env_seen = False
        self.supervisor_gone_since: float | None = now
        """When the supervisor's token went (at start: not seen yet); None while up."""
        self.stored_episode = -1
        """What the supervisor says it stored of this UAV (`keys.stored`)."""
        self.stored_asked = 0.0

    @property
    def done(self) -> bool:
        return self.done_episode is not None

    def on_control(self, c: Control) -> None:
        if c.command in ("done", "stop"):
            if self.done_episode is None:
                self.done_at = time.monotonic()
            self.done_episode = c.episode
            if c.command == "stop":
                self.stopped_by = c.reason or "no reason given"

    def on_env_token(self, up: bool) -> None:
        self.env_seen |= up
        self.env_gone_since = None if up else (self.env_gone_since or time.monotonic())

    def on_supervisor_token(self, up: bool) -> None:
        self.supervisor_gone_since = None if up else (self.supervisor_gone_since
                                                      or time.monotonic())

    def on_stored(self, episode: int) -> None:
        self.stored_episode = max(self.stored_episode, episode)

    def env_away(self) -> float | None:
        """How long the env's token has been gone, None while it is up."""
        since = self.env_gone_since
        return None if since is None else time.monotonic() - since

    def env_lost(self) -> str | None:
        """Why to leave a run whose env is gone, if it has been too long; None if not.
        Before the env is first seen the bound is the run's start timeout (the env
        waits that long for its agents), after that `ENV_GONE_S`."""
        gone = self.env_away()
        if gone is None or self.done:
            return None
        never = not self.env_seen
        if gone < (max(self.start_timeout_s, ENV_GONE_S) if never else ENV_GONE_S):
            return None
        if never:
            return (f"no env of run {self.run!r} within {gone:.0f} s (has it started? "
                    "is the --connect endpoint right?)")
        return (f"the env of run {self.run!r} has been unreachable for {gone:.0f} s: the "
                "run ended or failed, or this host is cut off from it")

    def finished(self, processed: tuple[int, int, bool], snapshot_episode: int) -> bool:
        """Whether to leave now: `processed` is the last tick handled (episode, tick,
        last), `snapshot_episode` the episode of the agent's last snapshot."""
        if self.done_episode is None:
            return False
        if self.done_episode < 0:
            return True
        waited = time.monotonic() - self.done_at
        ep, _, last = processed
        if not (ep >= self.done_episode and last):
            return waited > DONE_GRACE_S
        if snapshot_episode < self.done_episode or self.stored_episode >= self.done_episode:
            return True
        gone = self.supervisor_gone_since
        if gone is not None and self.alone \
                and time.monotonic() - max(gone, self.done_at) >= ALONE_GONE_S:
            return True  # started by hand: no supervisor will take over (one whose token
            # never reached us has the time from `done` to ask for the snapshot)
        if waited > SNAPSHOT_STAY_S:
            log.warning("uav %d: no supervisor took the snapshot of episode %d within "
                        "%.0f s of the run's end; leaving", self.uav, snapshot_episode,
                        SNAPSHOT_STAY_S)
            return True
        return False

    def stored_ask_due(self, served_episode: int) -> bool:
        """Whether to ask the supervisor now what it stored (after `done`, once the last
        snapshot has been served, every `DONE_POLL_S`)."""
        now = time.monotonic()
        if self.done_episode is None or served_episode < self.done_episode \
                or now - self.stored_asked < DONE_POLL_S:
            return False
        self.stored_asked = now
        return True
