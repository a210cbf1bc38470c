"""The wire rules of message fields: how each field of a message class is checked on
decode and written on encode (`zuav.mesh.codec` generates both from them). A field
declares its rule where it is declared (``x: float = nonneg()``); `zuav.mesh.messages`
re-exports every rule, so a plugin's message imports them from there.
"""

from __future__ import annotations

import dataclasses
from dataclasses import MISSING, dataclass, fields
from typing import Any


@dataclass(frozen=True)
class Wire:
    """How one field is checked on decode and written on encode (``metadata["wire"]``
    of the field; build it with `nat`, `nonneg`, `array`... below)."""

    tag: str
    """run, nat (int >= 0), int (lo..hi), flt (finite), fnn (finite >= 0), fpos
    (finite > 0), bool, str, choice, arr, natlist, metrics, stats."""
    lo: float | None = None
    """int: the smallest value; arr: the smallest element."""
    hi: float | None = None
    """int, fnn: the largest value; arr: the largest element."""
    choices: tuple[str, ...] = ()
    dtypes: tuple[str, ...] = ()
    """arr: accepted wire dtypes, the first one canonical."""
    cols: int = 0
    """arr: 0 for a 1-D array, k for an (n, k) array."""
    length: int | None = None
    """arr (1-D): the exact number of elements, if fixed."""
    nonneg: bool = False
    optional: bool = False


def _w(rule: Wire, default: Any = MISSING, factory: Any = MISSING) -> Any:
    return dataclasses.field(default=default, default_factory=factory,
                             metadata={"wire": rule})


F8, I8, F4, I2 = ("<f8",), ("<i8",), ("<f4",), ("<i2",)
"""Wire dtypes of `array`: float64, int64, float32, int16."""


def run_id() -> Any:
    """A run id (``[A-Za-z0-9_-]{1,64}``)."""
    return _w(Wire("run"))


def nat(default: Any = MISSING) -> Any:
    """An int >= 0 (never a bool)."""
    return _w(Wire("nat"), default)


def integer(lo: int | None = None, hi: int | None = None, default: Any = MISSING) -> Any:
    """An int in [lo, hi] (either bound may be open)."""
    return _w(Wire("int", lo=lo, hi=hi), default)


def real(default: Any = MISSING) -> Any:
    """A finite float (a msgpack int is accepted and converted)."""
    return _w(Wire("flt"), default)


def nonneg(default: Any = MISSING, hi: float | None = None) -> Any:
    """A finite float >= 0 (and <= hi if given)."""
    return _w(Wire("fnn", hi=hi), default)


def positive(default: Any = MISSING) -> Any:
    """A finite float > 0."""
    return _w(Wire("fpos"), default)


def boolean(default: Any = MISSING) -> Any:
    return _w(Wire("bool"), default)


def text(default: Any = MISSING) -> Any:
    return _w(Wire("str"), default)


def choice(choices: tuple[str, ...], default: Any = MISSING) -> Any:
    """One of `choices`."""
    return _w(Wire("choice", choices=tuple(choices)), default)


def array(dtypes: tuple[str, ...], *, cols: int = 0, nonneg: bool = False,
          optional: bool = False, length: int | None = None, lo: float | None = None,
          hi: float | None = None) -> Any:
    """A numpy array (see `zuav.mesh.codec`); optional ones default to None."""
    rule = Wire("arr", lo=lo, hi=hi, dtypes=dtypes, cols=cols, length=length,
                nonneg=nonneg, optional=optional)
    return _w(rule, None) if optional else _w(rule)


def natlist() -> Any:
    """A list of ints >= 0 (empty by default)."""
    return _w(Wire("natlist"), factory=list)


def flat_map(values: str) -> Any:
    """A flat map with str keys: ``metrics`` (int, finite float, str, bool, None) or
    ``stats`` (int, finite float)."""
    assert values in ("metrics", "stats")
    return _w(Wire(values))


def wire_rules(cls: type) -> tuple[tuple[str, Wire], ...]:
    """``(field name, rule)`` of every field of a message class, in order."""
    return tuple((f.name, f.metadata["wire"]) for f in fields(cls))


class FieldError(ValueError):
    """Raised by a message's ``check``: field `name` breaks a rule that spans fields."""

    def __init__(self, name: str, detail: str = "") -> None:
        super().__init__(name, detail)
        self.name, self.detail = name, detail
