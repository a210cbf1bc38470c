"""The approaches: one Agent subclass each, behind one interface (`zuav.agents.base`).

Which class serves which `run.approach` is `zuav.registry.APPROACHES`.
"""

from __future__ import annotations

from typing import Any

from zuav import registry
from zuav.agents.base import Agent, AgentTick, LocalObs
from zuav.config import Settings
from zuav.errors import ZuavError


def make_agent(settings: Settings, uav: int) -> Agent:
    """The agent of UAV `uav` for the settings' approach. An agent class that shares
    (`Agent.shares`) where its registration does not say so, or the other way round, is
    refused: the env, which never imports an agent class, goes by the registration."""
    approach = registry.APPROACHES[settings.run.approach]
    cls = approach.agent_class()
    if bool(cls.shares) != approach.shares:
        raise ZuavError(
            f"approach {approach.name}'s agents {'share' if cls.shares else 'do not share'}"
            f" (Agent.shares) but its registration says shares={approach.shares}: "
            f"register_approach(..., shares={bool(cls.shares)})")
    return cls(settings, uav)


def __getattr__(name: str) -> Any:
    """REGISTRY: ``{approach: Agent subclass}`` of every registered approach."""
    if name == "REGISTRY":
        return {a.name: a.agent_class() for a in registry.APPROACHES.values()}
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


__all__ = ["Agent", "AgentTick", "LocalObs", "REGISTRY", "make_agent"]
