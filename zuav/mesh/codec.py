"""msgpack encoding of the mesh messages, with strict validation on decode.

Wire format
-----------
A message is one msgpack map: ``"k"`` the message kind (``KIND`` of its class), ``"v"``
the schema version (`SCHEMA_VERSION`), and one entry per dataclass field, named as the
field. Floats are msgpack float64 (lossless), ints msgpack ints, strings UTF-8 str.

A numpy array is a map of exactly three entries::

    {"dtype": "<f8", "shape": [n, 2], "data": <bin: the C-order little-endian bytes>}

``dtype`` is a little-endian numpy type string (``"<f8"``, ``"<i8"``, ``"<f4"``,
``"<i2"``). The
bytes are copied verbatim, so float64 arrays are bit-identical in every process. This
form (rather than a msgpack ext type) keeps recordings readable by any msgpack tool.
Decoded arrays are read-only views of the payload.

Validation
----------
`decode` trusts nothing: payload size, msgpack syntax, kind, version, the exact set of
fields (a missing field and an *extra* field are both rejected), every field's type and
range (``bool`` is never accepted for an ``int``; ``int`` is accepted for a ``float``
and converted; floats must be finite), array dtype and shape consistency, the run, and
the agreement between the message and the key it arrived on. Any failure raises
`BadMessage` whose ``reason`` is a short stable slug:

==========================  ====================================================
reason                      meaning
==========================  ====================================================
``too_large``               payload over `MAX_PAYLOAD` bytes
``not_msgpack``             not one complete msgpack object (garbage, truncated,
                            trailing bytes, non-string map keys)
``not_a_map``               valid msgpack, but not a map
``wrong_version``           ``"v"`` missing or not `SCHEMA_VERSION`
``wrong_kind``              ``"k"`` missing or not the expected kind
``missing_field:<name>``    a field is absent
``extra_field:<name>``      an unknown entry is present
``bad_field:<name>``        wrong type or out of range (incl. NaN/inf, bool for
                            int, negative counts, array dtype/shape)
``wrong_run``               message run differs from the expected run or the key's
``wrong_key``               the key is not a zuav key of this message's kind
``id_mismatch``             the UAV id in the message differs from the key's
``cell_mismatch``           a beacon's position is not in the cell of its key
``action_out_of_range``     an action's move is longer than ``max_step``
==========================  ====================================================

Speed: each message class gets a decoder and an encoder generated from its fields' wire
rules (`zuav.mesh.messages.Wire`) the first time the kind is used (no per-field
reflection at run time), and instances are built through the slot descriptors. Decoding
an `Obs` or a `Beacon` costs a few microseconds.

Length: over 400 lines because the checkers, the code generator that calls them and the
drop accounting of what they reject are one job, the trust boundary of the wire.
"""

from __future__ import annotations

import math
import operator
import threading
from typing import Any, TypeVar

import msgpack
import numpy as np

from zuav.mesh import keys
from zuav.mesh.drops import BadMessage, DropCounter  # noqa: F401 - re-exported
from zuav.mesh.messages import (
    KINDS,
    SCHEMA_VERSION,
    Action,
    Beacon,
    FieldError,
    Wire,
    wire_rules,
)

__all__ = [
    "MAX_PAYLOAD",
    "ACTION_TOLERANCE",
    "BadMessage",
    "DropCounter",
    "decode",
    "encode",
    "own_key",
]


MAX_PAYLOAD = 16 * 1024 * 1024
"""Largest payload `decode` accepts, bytes (16 MiB)."""

ACTION_TOLERANCE = 1e-9
"""Slack on ``max_step`` for an action's move length, metres."""

M = TypeVar("M")
_INF = math.inf


# -- field rules ------------------------------------------------------------------
# Each field's rule is declared on the message class (`zuav.mesh.messages.Wire`); the
# decoder and encoder of a kind are generated from those rules the first time it is used.

# -- checkers used by the generated code --------------------------------------------

def _bad(name: str, detail: str = "") -> BadMessage:
    return BadMessage(f"bad_field:{name}", detail)


def _key_error(d: dict, expected: frozenset[str]) -> BadMessage:
    missing = sorted(expected.difference(d))
    if missing:
        return BadMessage(f"missing_field:{missing[0]}")
    extra = sorted(str(k) for k in set(d).difference(expected))
    return BadMessage(f"extra_field:{extra[0]}")


_VALID_RUNS: set[str] = set()


def _run_slow(v: Any) -> str:
    """Validate a run id not seen before and remember it (bounded)."""
    if not keys.is_valid_run(v):
        raise _bad("run", repr(v)[:80])
    if len(_VALID_RUNS) > 1024:
        _VALID_RUNS.clear()
    _VALID_RUNS.add(v)
    return v


_ARRAY_KEYS = frozenset({"dtype", "shape", "data"})
_DTYPES: dict[str, np.dtype] = {s: np.dtype(s) for s in ("<f8", "<i8", "<f4", "<i2")}


def _arr(v: Any, name: str, dtypes: tuple[str, ...], cols: int, nonneg: bool,
         optional: bool) -> np.ndarray | None:
    """Decode and check one wire array (see the module docstring)."""
    if v is None and optional:
        return None
    if type(v) is not dict or v.keys() != _ARRAY_KEYS:
        raise _bad(name, "not an array map")
    dt, shape, data = v["dtype"], v["shape"], v["data"]
    if type(dt) is not str or dt not in dtypes:
        raise _bad(name, f"dtype {dt!r}")
    if type(shape) is not list or len(shape) != (2 if cols else 1) or not all(
            type(s) is int and s >= 0 for s in shape) or (cols and shape[1] != cols):
        raise _bad(name, f"shape {shape!r}")
    dtype = _DTYPES[dt]
    count = shape[0] * (cols or 1)
    if type(data) is not bytes or len(data) != count * dtype.itemsize:
        raise _bad(name, "data length does not match shape")
    a = np.frombuffer(data, dtype=dtype)
    if cols:
        a = a.reshape(shape[0], cols)
    if count:
        lo = a.min()  # NaN propagates through min and max and fails every comparison
        if dtype.kind == "f":
            if not ((lo >= 0.0) if nonneg else (lo > -_INF)) or not a.max() < _INF:
                raise _bad(name, "negative or not finite" if nonneg else "not finite")
        elif nonneg and lo < 0:
            raise _bad(name, "negative")
    return a


def _bounds(a: np.ndarray | None, name: str, length: int | None, lo: float | None,
            hi: float | None) -> None:
    """An array's fixed length and element range (NaN fails both comparisons); an
    optional array that is absent (None) passes."""
    if a is None:
        return
    if length is not None and a.shape != (length,):
        raise _bad(name, f"expected {length} numbers")
    if a.size and not ((lo is None or a.min() >= lo) and (hi is None or a.max() <= hi)):
        raise _bad(name, f"expected numbers in [{lo}, {hi}]")


def _natlist(v: Any, name: str) -> list[int]:
    if type(v) is not list or not all(type(j) is int and j >= 0 for j in v):
        raise _bad(name, "expected a list of ints >= 0")
    return v


def _flat(v: Any, name: str, allowed: tuple[type, ...]) -> dict:
    if type(v) is not dict:
        raise _bad(name, "expected a map")
    for k, x in v.items():
        t = type(x)
        if type(k) is not str or t not in allowed or (t is float and not -_INF < x < _INF):
            raise _bad(name, f"entry {k!r}")
    return v


_METRIC_TYPES = (int, float, str, bool, type(None))
_STAT_TYPES = (int, float)


def _post(check: Any, m: Any) -> None:
    """A message's cross-field rules (its ``check``), as a `BadMessage`."""
    try:
        check(m)
    except FieldError as e:
        raise _bad(e.name, e.detail) from None


# -- code generation ------------------------------------------------------------------

def _gen_field_check(name: str, f: Wire, var: str) -> list[str]:
    """Source lines that read `f` from dict `d` into `var` and check it."""
    n = repr(name)
    get = f"    {var} = d[{n}]"
    t = f.tag
    if t == "run":
        return [get, f"    if type({var}) is not str or {var} not in _VALID_RUNS:",
                f"        {var} = _run_slow({var})"]
    if t == "nat":
        return [get, f"    if type({var}) is not int or {var} < 0: raise _bad({n})"]
    if t == "int":
        cond = [f"type({var}) is not int"]
        if f.lo is not None:
            cond.append(f"{var} < {f.lo}")
        if f.hi is not None:
            cond.append(f"{var} > {f.hi}")
        return [get, f"    if {' or '.join(cond)}: raise _bad({n})"]
    if t in ("flt", "fnn", "fpos"):
        rng = {"flt": f"-_INF < {var} < _INF", "fnn": f"0.0 <= {var} < _INF",
               "fpos": f"0.0 < {var} < _INF"}[t]
        if f.hi is not None:
            rng += f" and {var} <= {float(f.hi)!r}"
        return [get,
                f"    if type({var}) is not float:",
                f"        if type({var}) is not int: raise _bad({n})",
                f"        {var} = float({var})",
                f"    if not ({rng}): raise _bad({n})"]
    if t == "bool":
        return [get, f"    if type({var}) is not bool: raise _bad({n})"]
    if t == "str":
        return [get, f"    if type({var}) is not str: raise _bad({n})"]
    if t == "choice":
        return [get, f"    if type({var}) is not str or {var} not in {f.choices!r}: "
                     f"raise _bad({n})"]
    if t == "arr":
        return [f"    {var} = _arr(d[{n}], {n}, {f.dtypes!r}, {f.cols}, {f.nonneg}, "
                f"{f.optional})"] + ([f"    _bounds({var}, {n}, {f.length!r}, {f.lo!r}, {f.hi!r})"]
                                     if (f.length, f.lo, f.hi) != (None, None, None) else [])
    if t == "natlist":
        return [f"    {var} = _natlist(d[{n}], {n})"]
    if t == "metrics":
        return [f"    {var} = _flat(d[{n}], {n}, _METRIC_TYPES)"]
    if t == "stats":
        return [f"    {var} = _flat(d[{n}], {n}, _STAT_TYPES)"]
    raise AssertionError(f"unknown field tag {t}")  # pragma: no cover


def _gen_encode_value(name: str, f: Wire) -> str:
    a = f"m.{name}"
    if f.tag == "arr":
        return f"_earr({a}, {name!r}, {f.dtypes!r}, {f.cols}, {f.optional})"
    if f.tag == "natlist":
        return f"[_index(j) for j in {a}]"
    if f.tag in ("metrics", "stats"):
        return f"dict({a})"
    return a


def _earr(a: Any, name: str, dtypes: tuple[str, ...], cols: int,
          optional: bool) -> dict | None:
    """One array in its wire form; converts to the canonical dtype when lossless."""
    if a is None:
        if optional:
            return None
        raise TypeError(f"{name} must be an array, got None")
    a = np.asarray(a)
    dt = a.dtype.newbyteorder("<").str if a.dtype.byteorder == ">" else a.dtype.str
    if dt not in dtypes:
        if not np.can_cast(a.dtype, dtypes[0], casting="safe"):
            raise TypeError(f"{name}: dtype {a.dtype} does not fit {dtypes[0]}")
        dt = dtypes[0]
    a = np.ascontiguousarray(a, dtype=dt)
    if a.ndim != (2 if cols else 1) or (cols and a.shape[1] != cols):
        raise TypeError(f"{name}: shape {a.shape} is not ({'n, ' + str(cols) if cols else 'n,'})")
    return {"dtype": dt, "shape": list(a.shape), "data": a.tobytes()}


class _Local(threading.local):
    def __init__(self) -> None:
        self.packer = msgpack.Packer(use_bin_type=True, default=_np_scalar)


def _np_scalar(obj: Any) -> Any:
    """msgpack fallback: numpy scalars become the Python scalar they hold."""
    if isinstance(obj, np.generic):
        return obj.item()
    raise TypeError(f"cannot encode {type(obj).__name__} {obj!r:.60}")


_local = _Local()


def _pack(obj: dict) -> bytes:
    return _local.packer.pack(obj)


def _slot(cls: type, name: str) -> Any:
    """The slot descriptor of field `name` (on `cls` or the base class declaring it)."""
    return next(c.__dict__[name] for c in cls.__mro__ if name in c.__dict__)


def _build(cls: type) -> tuple[Any, Any]:
    """Generate the decoder ``(dict) -> msg`` and the encoder ``(msg) -> bytes`` of cls."""
    spec = wire_rules(cls)
    kind = cls.KIND  # type: ignore[attr-defined]
    names = [name for name, _ in spec]
    check = getattr(cls, "check", None)
    ns: dict[str, Any] = {
        "_bad": _bad, "_key_error": _key_error, "_run_slow": _run_slow,
        "_VALID_RUNS": _VALID_RUNS, "_arr": _arr, "_natlist": _natlist, "_flat": _flat,
        "_bounds": _bounds, "_METRIC_TYPES": _METRIC_TYPES, "_STAT_TYPES": _STAT_TYPES,
        "_INF": _INF, "_KEYS": frozenset(["k", "v", *names]), "_new": object.__new__,
        "_cls": cls, "_post": _post, "_check": check, "_earr": _earr,
        "_index": operator.index, "_pack": _pack,
    }
    lines = [f"def _decode_{kind}(d):",
             "    if d.keys() != _KEYS: raise _key_error(d, _KEYS)"]
    for i, (name, f) in enumerate(spec):
        lines += _gen_field_check(name, f, f"v{i}")
        ns[f"_set{i}"] = _slot(cls, name).__set__
    lines.append("    o = _new(_cls)")
    lines += [f"    _set{i}(o, v{i})" for i in range(len(spec))]
    if check is not None:
        lines.append("    _post(_check, o)")
    lines.append("    return o")
    lines.append("")
    entries = ", ".join(f"{name!r}: {_gen_encode_value(name, f)}" for name, f in spec)
    lines.append(f"def _encode_{kind}(m):")
    lines.append(f"    return _pack({{'k': {kind!r}, 'v': {SCHEMA_VERSION}, {entries}}})")
    exec(compile("\n".join(lines) + "\n", f"<zuav.mesh.codec:{kind}>", "exec"), ns)  # noqa: S102
    return ns[f"_decode_{kind}"], ns[f"_encode_{kind}"]


_DECODERS: dict[type, Any] = {}
_ENCODERS: dict[type, Any] = {}
_HAS_UAV: set[type] = set()
_BUILD_LOCK = threading.Lock()


def _coders(cls: type) -> bool:
    """Build the codec of a registered message class (once); False if it is none."""
    with _BUILD_LOCK:
        if cls in _DECODERS:
            return True
        if KINDS.get(getattr(cls, "KIND", None)) is not cls:
            return False
        dec, enc = _build(cls)
        if cls.SCOPE in ("uav", "cell"):  # type: ignore[attr-defined]
            _HAS_UAV.add(cls)
        _ENCODERS[cls] = enc
        _DECODERS[cls] = dec
        return True


for _cls in list(KINDS.values()):
    _coders(_cls)
del _cls


# -- public API ------------------------------------------------------------------------

def encode(msg: Any, *, check: bool = False) -> bytes:
    """The msgpack payload of a message.

    Lossless: floats as float64, arrays as their raw bytes. numpy scalars are accepted
    in scalar fields; arrays are converted to the field's dtype when that is lossless
    (``TypeError`` otherwise). With ``check=True`` the payload is also decoded and a
    message that the receivers would reject raises ``ValueError`` naming the reason
    (about 2x the cost; meant for tests and debugging).
    """
    enc = _ENCODERS.get(type(msg))
    if enc is None and _coders(type(msg)):
        enc = _ENCODERS[type(msg)]
    if enc is None:
        raise TypeError(f"not a mesh message: {type(msg).__name__}")
    payload: bytes = enc(msg)
    if check:
        try:
            decode(payload, type(msg))
        except BadMessage as e:
            raise ValueError(f"cannot encode {msg.KIND} message: {e}") from None
    return payload


_KEY_CACHE: dict[str, keys.ParsedKey] = {}


def _parse_key(key: str) -> keys.ParsedKey:
    pk = _KEY_CACHE.get(key)
    if pk is None:
        try:
            pk = keys.parse_key(key)
        except ValueError:
            raise BadMessage("wrong_key", f"{key!r:.120}") from None
        if len(_KEY_CACHE) >= 4096:
            _KEY_CACHE.clear()
        _KEY_CACHE[key] = pk
    return pk


def own_key(body: bytes, cell_size: float | None = None) -> str | None:
    """The key a message's body names for itself, unchecked: its kind (``k``), its
    ``run`` and, by the kind's scope, its ``uav`` (a beacon's cell: the cell of its ``x``
    and ``y`` in a grid of `cell_size`). None for a body that is no message of a known
    kind, or a beacon without `cell_size`. For a payload refused on one key, to see
    which key it was sealed for (`zuav.mesh.identity.Identity.misrouted`)."""
    if len(body) > MAX_PAYLOAD:
        return None
    try:
        d = msgpack.unpackb(body, raw=False, strict_map_key=True)
        cls = KINDS.get(d.get("k")) if type(d) is dict else None
        if cls is None:
            return None
        scope, run = cls.SCOPE, d.get("run")  # type: ignore[attr-defined]
        if scope == "cell":
            if cell_size is None:
                return None
            cx, cy = keys.cell_of(float(d["x"]), float(d["y"]), cell_size)
            return keys.beacon(run, cx, cy, d["uav"])
        return keys.message_key(cls.KIND, run,  # type: ignore[attr-defined]
                                d.get("uav") if scope == "uav" else None)
    except Exception:  # noqa: BLE001 - whatever the body is, it names no key
        return None


def decode(payload: bytes | bytearray | memoryview, expect: type[M], key: str | None = None,
           *, max_step: float | None = None, run: str | None = None,
           cell_size: float | None = None) -> M:
    """Decode and validate one message of class `expect`; `BadMessage` on any fault.

    key:        the key the payload arrived on. For obs, action, stats and beacon
                messages the UAV id in the key must equal the message's (``id_mismatch``);
                for every kind the key must be of the message's kind and run.
    max_step:   for an `Action`, the longest allowed move, metres
                (``action_out_of_range`` beyond ``max_step + ACTION_TOLERANCE``).
    run:        the expected run id (``wrong_run`` otherwise).
    cell_size:  for a `Beacon` with a key, the grid cell size: the key's cell must be
                the cell of the beacon's (x, y) (``cell_mismatch``).
    """
    dec = _DECODERS.get(expect)
    if dec is None and _coders(expect):
        dec = _DECODERS[expect]
    if dec is None:
        raise TypeError(f"not a mesh message class: {expect!r}")
    if len(payload) > MAX_PAYLOAD:
        raise BadMessage("too_large", f"{len(payload)} bytes")
    try:
        d = msgpack.unpackb(payload, raw=False, strict_map_key=True)
    except Exception as e:  # noqa: BLE001 - any parse failure, incl. RecursionError
        raise BadMessage("not_msgpack", type(e).__name__) from None
    if type(d) is not dict:
        raise BadMessage("not_a_map", type(d).__name__)
    v = d.get("v")
    if type(v) is not int or v != SCHEMA_VERSION:
        raise BadMessage("wrong_version", f"{v!r:.40}")
    if d.get("k") != expect.KIND:  # type: ignore[attr-defined]
        raise BadMessage("wrong_kind", f"{d.get('k')!r:.40}")
    msg = dec(d)
    if run is not None and msg.run != run:
        raise BadMessage("wrong_run", f"{msg.run!r} != {run!r}")
    if key is not None:
        pk = _parse_key(key)
        if pk.kind != expect.KIND:  # type: ignore[attr-defined]
            raise BadMessage("wrong_key", f"{pk.kind} key for a {expect.KIND} message")  # type: ignore[attr-defined]
        if pk.run != msg.run:
            raise BadMessage("wrong_run", f"key run {pk.run!r} != {msg.run!r}")
        if expect in _HAS_UAV and pk.uav != msg.uav:
            raise BadMessage("id_mismatch", f"key uav {pk.uav} != {msg.uav}")
        if cell_size is not None and expect is Beacon \
                and keys.cell_of(msg.x, msg.y, cell_size) != pk.cell:
            raise BadMessage("cell_mismatch", f"({msg.x}, {msg.y}) not in {pk.cell}")
    if max_step is not None and expect is Action:
        lim = max_step + ACTION_TOLERANCE
        if msg.dx * msg.dx + msg.dy * msg.dy > lim * lim:
            raise BadMessage("action_out_of_range",
                             f"|({msg.dx}, {msg.dy})| > {max_step}")
    return msg
