"""zuav: DACEMAD-DDQN for energy-efficient UAV base-station fleets."""

from zuav.version import __version__

__all__ = ["__version__"]
