"""Model objects <-> mesh messages, by field name: the one place where they meet.

A message carries every field of the model object it stands for, under the same name,
plus what only the wire needs (the run id, the episode, the env's barrier lists). So a
field added to both `zuav.agents.LocalObs` and `zuav.mesh.messages.Obs` travels
without a line here; `tests/test_wire.py` checks that every model field has its
message field.

=======================  ==========================  ===============================
model object             message                     added on the wire
=======================  ==========================  ===============================
`LocalObs` (agents)      `Obs`                       run, deadline_ms, expect, live
`model.neighbours.Beacon`  `Beacon`                  run, episode
`Shared` (agents)        `Share`                     run, episode
=======================  ==========================  ===============================
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import fields
from functools import cache
from operator import attrgetter
from typing import Any, TypeVar

from zuav.agents.base import LocalObs, Shared
from zuav.mesh.messages import Beacon, Obs, Share
from zuav.model.neighbours import Beacon as ModelBeacon

T = TypeVar("T")

PAIRS: tuple[tuple[type, type], ...] = ((LocalObs, Obs), (ModelBeacon, Beacon), (Shared, Share))
"""(model class, message class): each model field is a message field of the same name."""


@cache
def _names(cls: type) -> tuple[str, ...]:
    return tuple(f.name for f in fields(cls))


@cache
def _getter(cls: type) -> Callable[[Any], tuple[Any, ...]]:
    """The values of model class `cls`'s fields, in their order, read off any object in
    one call; its fields are its constructor's positional parameters, in that order."""
    fs = fields(cls)
    assert all(f.init and not f.kw_only for f in fs), f"{cls.__name__}: positional fields"
    get = attrgetter(*(f.name for f in fs))
    return get if len(fs) > 1 else lambda obj: (get(obj),)


def to_message(cls: type[T], obj: Any, **wire: Any) -> T:
    """The message of class `cls` for model object `obj`: its fields by name, plus the
    wire-only fields given as keywords (run, episode...)."""
    return cls(**{n: getattr(obj, n) for n in _names(type(obj))}, **wire)


def from_message(cls: type[T], msg: Any) -> T:
    """The model object of class `cls` a message carries (its fields by name)."""
    return cls(*_getter(cls)(msg))


def obs_message(local: LocalObs, run: str, **wire: Any) -> Obs:
    """The env's `Obs` of one UAV's `LocalObs`."""
    return to_message(Obs, local, run=run, **wire)


def local_obs(obs: Obs) -> LocalObs:
    return from_message(LocalObs, obs)


def beacon_message(b: ModelBeacon, run: str, episode: int) -> Beacon:
    return to_message(Beacon, b, run=run, episode=episode)


def model_beacon(b: Beacon) -> ModelBeacon:
    return from_message(ModelBeacon, b)


def share_message(sh: Shared, run: str, episode: int) -> Share:
    return to_message(Share, sh, run=run, episode=episode)


def shared(sh: Share) -> Shared:
    return from_message(Shared, sh)
