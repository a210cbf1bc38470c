"""The approaches: one Agent subclass each, behind one interface (`zuav.agents.base`)."""

from __future__ import annotations

from zuav.agents.base import Agent, LocalObs
from zuav.agents.cmad import CmadAgent
from zuav.agents.dacemad import DacemadAgent
from zuav.agents.hover import HoverAgent, RandomAgent
from zuav.agents.mad import MadAgent
from zuav.agents.maddpg import MaddpgAgent
from zuav.config import Settings

REGISTRY: dict[str, type[Agent]] = {
    "dacemad": DacemadAgent,
    "cmad": CmadAgent,
    "mad": MadAgent,
    "maddpg": MaddpgAgent,
    "hover": HoverAgent,
    "random": RandomAgent,
}


def make_agent(settings: Settings, uav: int) -> Agent:
    """The agent of UAV `uav` for the settings' approach."""
    return REGISTRY[settings.run.approach](settings, uav)


__all__ = ["Agent", "LocalObs", "REGISTRY", "make_agent"]
