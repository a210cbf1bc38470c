"""Who is in the run, as the supervisor sees it: the liveliness tokens it watches, as a
set of members (the env, the agents, by role and UAV), and each change as an event; and
who acted in the last step the env applied (a token can reach the supervisor later than
the agent's actions reach the env, through another host's router)."""

from __future__ import annotations

import logging
from dataclasses import dataclass

from zuav.mesh import keys

log = logging.getLogger("zuav.supervisor")

Member = tuple[str, int | None]
"""(role, UAV id or None): ``("env", None)``, ``("agent", 3)``..."""


@dataclass(frozen=True)
class Change:
    """A token that came or went."""

    role: str
    uav: int | None
    joined: bool
    was_member: bool

    @property
    def new(self) -> bool:
        """A member that was not one (a repeated PUT is no news)."""
        return self.joined and not self.was_member

    @property
    def gone(self) -> bool:
        """A member that left (once per token: a repeated DELETE changes nothing)."""
        return not self.joined and self.was_member


class Members:
    """The run's members now (`now`), from its liveliness tokens."""

    def __init__(self) -> None:
        self.now: set[Member] = set()
        self.acted: tuple[int, set[int]] = (-1, set())
        """The last step's episode and the UAVs that acted in it."""

    def on_token(self, key: str, put: bool) -> Change | None:
        """A token's sample: the change it makes, None for a key that is no member's."""
        try:
            member = keys.parse_alive(key)
        except ValueError:
            return None
        was = member in self.now
        (self.now.add if put else self.now.discard)(member)
        log.info("%s %s", "joined" if put else "left", member)
        return Change(member[0], member[1], put, was)

    def agents(self) -> set[int]:
        """The agents whose tokens are up."""
        return {u for role, u in self.now if role == "agent" and u is not None}

    def on_step(self, episode: int, acted: set[int]) -> None:
        """The env applied a step of `episode` with actions of `acted`."""
        self.acted = (episode, acted)

    def live(self, episode: int) -> set[int]:
        """The agents live in `episode`: their tokens are up, or they acted in its last
        step seen."""
        return self.agents() | (self.acted[1] if self.acted[0] == episode else set())

    def __contains__(self, member: object) -> bool:
        return member in self.now
