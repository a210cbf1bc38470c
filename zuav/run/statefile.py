"""The file format of checkpoints and policies: a header and an agent's state, read
without torch and without running anything from the file.

    MAGIC (b"ZUAVSTATE\\n") + msgpack {"header": {...}, "state": tree}

The tree is plain data: None, bools, numbers, strings, bytes, lists and dicts (string
or integer keys), plus three tagged maps, each a dict of exactly one key:

    {"__ndarray__": [dtype, shape, raw bytes]}   a numpy array or a torch tensor
                                                 (little-endian, C order)
    {"__tuple__": [...]}                         a tuple
    {"__int__": "123..."}                        an integer beyond 64 bits (a PCG64 state)

A tensor is written as its array: `unpack` gives numpy arrays, and a learner's
`set_state` makes tensors of what it trains (`zuav.agents.learner.as_tensors`), so a
greedy agent reads its weights with numpy alone (`zuav.agents.greedy`). Only numeric
and boolean dtypes are accepted; msgpack decodes data, never objects.

Files written by zuav before this format (schema 1) are ``torch.save`` archives (a zip):
`load_torch_archive` reads them with ``torch.load(weights_only=True)`` when torch is
installed, and says in one line that torch is needed when it is not.
"""

from __future__ import annotations

import io
import sys
from typing import Any

import msgpack
import numpy as np

from zuav.errors import InputError

MAGIC = b"ZUAVSTATE\n"
TORCH_ARCHIVE = b"PK\x03\x04"
"""How a schema-1 file (a torch.save zip archive) starts."""
_ND, _TUPLE, _INT = "__ndarray__", "__tuple__", "__int__"
_TAGS = (_ND, _TUPLE, _INT)
_KINDS = "biuf"
"""dtype kinds an array may have: bool, signed and unsigned integers, floats."""


def _tensor_array(value: Any) -> np.ndarray | None:
    """`value` as a numpy array if it is a torch tensor (torch imported by someone)."""
    torch = sys.modules.get("torch")
    if torch is not None and isinstance(value, torch.Tensor):
        return value.detach().cpu().contiguous().numpy()
    return None


def to_tree(value: Any) -> Any:
    """`value` as the plain tree `pack` writes (arrays and tensors tagged)."""
    arr = _tensor_array(value)
    if arr is None and isinstance(value, np.ndarray):
        arr = value
    if arr is not None:
        if arr.dtype.kind not in _KINDS:
            raise TypeError(f"cannot save an array of dtype {arr.dtype}")
        a = np.asarray(arr, dtype=arr.dtype.newbyteorder("<"), order="C")  # 0-d stays 0-d
        return {_ND: [a.dtype.str, list(a.shape), a.tobytes()]}
    if isinstance(value, np.generic):
        return value.item()
    if isinstance(value, dict):
        if set(value) & set(_TAGS):
            raise ValueError(f"a state dict may not use the keys {_TAGS}")
        for k in value:
            if not isinstance(k, str | int) or isinstance(k, bool):
                raise TypeError(f"cannot save a dict key of type {type(k).__name__}")
        return {k: to_tree(v) for k, v in value.items()}
    if isinstance(value, list):
        return [to_tree(v) for v in value]
    if isinstance(value, tuple):
        return {_TUPLE: [to_tree(v) for v in value]}
    if isinstance(value, bool) or value is None or isinstance(value, float | str | bytes):
        return value
    if isinstance(value, int):
        return value if -(2**63) <= value < 2**64 else {_INT: str(value)}
    raise TypeError(f"cannot save a {type(value).__name__} in a state file")


def from_tree(value: Any) -> Any:
    """Undo `to_tree`; ValueError for a malformed tag."""
    if isinstance(value, dict):
        if len(value) == 1 and next(iter(value)) in _TAGS:
            (tag, body), = value.items()
            if tag == _TUPLE and isinstance(body, list):
                return tuple(from_tree(v) for v in body)
            if tag == _INT and isinstance(body, str) and body.lstrip("-").isdigit():
                return int(body)
            if tag == _ND:
                return _array(body)
            raise ValueError(f"malformed {tag} entry")
        return {k: from_tree(v) for k, v in value.items()}
    if isinstance(value, list):
        return [from_tree(v) for v in value]
    return value


def _array(body: Any) -> np.ndarray:
    if not (isinstance(body, list) and len(body) == 3 and isinstance(body[0], str)
            and isinstance(body[1], list) and isinstance(body[2], bytes)
            and all(isinstance(n, int) and n >= 0 for n in body[1])):
        raise ValueError("malformed array entry")
    dtype = np.dtype(body[0])
    if dtype.kind not in _KINDS or dtype.hasobject:
        raise ValueError(f"an array of dtype {dtype} is not accepted")
    count = int(np.prod(body[1], dtype=np.int64))
    if count * dtype.itemsize != len(body[2]):
        raise ValueError(f"array of shape {body[1]} and dtype {dtype} has {len(body[2])} bytes")
    # A copy: writable, and it does not keep the whole file's buffer alive.
    return np.frombuffer(body[2], dtype=dtype, count=count).reshape(tuple(body[1])).astype(
        dtype.newbyteorder("="), copy=True)


def pack(header: dict[str, Any], state: Any) -> bytes:
    """A state file's bytes."""
    return MAGIC + msgpack.packb({"header": to_tree(header), "state": to_tree(state)},
                                 use_bin_type=True)


def is_torch_archive(data: bytes) -> bool:
    return data[:4] == TORCH_ARCHIVE


def unpack(data: bytes, source: str, what: str) -> tuple[dict[str, Any], Any]:
    """(header, state) of a state file; InputError naming `source` (a `what`, e.g.
    "zuav checkpoint") if it is not one."""
    if not data.startswith(MAGIC):
        raise InputError(f"{source} is not a {what}"
                         + (" (empty)" if not data else " (no zuav state header)"))
    try:
        obj = msgpack.unpackb(memoryview(data)[len(MAGIC):], raw=False, strict_map_key=False)
        header, state = obj["header"], from_tree(obj["state"])
    except (ValueError, TypeError, KeyError, msgpack.ExtraData, msgpack.UnpackException) as e:
        first = str(e).strip().splitlines()[0] if str(e).strip() else type(e).__name__
        raise InputError(f"{source} is not a {what}: {first[:200]}") from None
    if not isinstance(header, dict):
        raise InputError(f"{source} is not a {what} (no header)")
    return header, state


def load_torch_archive(data: bytes, source: str, what: str) -> Any:
    """The object of a schema-1 file (``torch.save``), read with
    ``torch.load(weights_only=True)`` (tensors, numbers, strings and containers only);
    InputError if torch is not installed or the archive is not whole."""
    try:
        import torch
    except ImportError:
        raise InputError(f"{source} is a schema-1 {what} (a torch.save archive, written by "
                         "zuav before checkpoint schema 2); reading it needs torch "
                         "(pip install torch), or write it again with this zuav") from None
    try:
        return torch.load(io.BytesIO(data), map_location="cpu", weights_only=True)
    except Exception as e:  # noqa: BLE001 - corrupt, truncated or unsafe: whatever torch says
        first = str(e).strip().splitlines()[0] if str(e).strip() else type(e).__name__
        raise InputError(f"{source} is not a {what}: {first[:200]}") from None


def from_torch_plain(value: Any) -> Any:
    """A schema-1 tree as the state a learner loads: ``{"__ndarray__": tensor}`` (how
    schema 1 stored a numpy array) back to the array; tensors stay tensors."""
    if isinstance(value, dict):
        if set(value) == {_ND}:
            return value[_ND].numpy()
        return {k: from_torch_plain(v) for k, v in value.items()}
    if isinstance(value, list):
        return [from_torch_plain(v) for v in value]
    if isinstance(value, tuple):
        return tuple(from_torch_plain(v) for v in value)
    return value
