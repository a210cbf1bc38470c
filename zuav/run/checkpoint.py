"""Checkpoints: one agent's complete state as bytes that travel over the mesh and sit on
disk, written with `zuav.run.files.write_atomic` so that the latest is always readable.

A checkpoint is a `zuav.run.statefile` (schema 2): a header (schema version, run id, UAV,
episode, approach) and the agent's `get_state()`; for a DQN agent the online and target
networks, the optimiser, the replay buffer, the generator state, the counters and the
bests C*, x*, y*, C_o*. It is read without torch (tensors come back as numpy arrays,
which the learner makes tensors of), so a greedy agent and the supervisor need no
torch to check, load or serve one; msgpack decodes data only, so a checkpoint from the
network or the disk never runs code.

Checkpoints of schema 1 (a ``torch.save`` archive, zuav before schema 2) still load
where torch is installed, through ``torch.load(weights_only=True)``; without torch they
are refused in one line that says so. Loading refuses a checkpoint of another run, UAV
or schema version with a one-line message.
"""

from __future__ import annotations

import zlib
from typing import Any

import numpy as np

from zuav.errors import InputError
from zuav.run import statefile
from zuav.run.files import write_atomic  # noqa: F401 - the one writer, named here too

SCHEMA_VERSION = 2
READS = (1, 2)
"""The schemas `decode` reads: 1 (torch.save, needs torch) and 2."""
WHAT = "zuav checkpoint"


def encode(state: dict[str, Any], *, run: str, uav: int, episode: int,
           approach: str) -> bytes:
    header = {"schema": SCHEMA_VERSION, "run": run, "uav": uav, "episode": episode,
              "approach": approach}
    return statefile.pack(header, state)


def decode(data: bytes, *, source: str, run: str | None = None,
           uav: int | None = None) -> tuple[dict[str, Any], dict[str, Any]]:
    """(header, state) of a checkpoint; InputError if it is not one of this run and UAV."""
    if statefile.is_torch_archive(data):
        obj = statefile.load_torch_archive(data, source, WHAT)
        header = obj.get("header") if isinstance(obj, dict) else None
        state = obj.get("state") if isinstance(obj, dict) else None
        schema_of_file = 1
    else:
        header, state = statefile.unpack(data, source, WHAT)
        schema_of_file = SCHEMA_VERSION
    if not isinstance(header, dict) or not isinstance(state, dict):
        raise InputError(f"{source} is not a zuav checkpoint (no header and state)")
    if header.get("schema") != schema_of_file:
        raise InputError(f"{source} has checkpoint schema {header.get('schema')!r}"
                         + (" in a torch.save archive" if schema_of_file == 1 else "")
                         + f"; this zuav reads schemas {', '.join(map(str, READS))}")
    if run is not None and header.get("run") != run:
        raise InputError(f"{source} belongs to run {header.get('run')!r}, not {run!r}")
    if uav is not None and header.get("uav") != uav:
        raise InputError(f"{source} is UAV {header.get('uav')!r}'s, not UAV {uav}'s")
    if schema_of_file == 1:
        state = statefile.from_torch_plain(state)
    return header, state


def digest(state: dict[str, Any]) -> int:
    """A CRC-32 of the online network's weights (to tell which checkpoint an agent holds);
    the same for the weights as tensors or as arrays."""
    online = state.get("learner", {}).get("online", {})
    crc = 0
    for name in sorted(online):
        w = online[name]
        arr = w.detach().contiguous().numpy() if hasattr(w, "detach") else np.asarray(w)
        crc = zlib.crc32(name.encode(), crc)
        crc = zlib.crc32(np.ascontiguousarray(arr).tobytes(), crc)
    return crc
