"""The run's MCAP recording: one channel per message kind, a JSON Schema for each.

Messages are stored as JSON (arrays as lists) so that any MCAP reader (the `mcap` CLI,
Foxglove, `mcap.reader` in Python) can show them without zuav. The resolved settings
are attached as ``config.toml``. A new recording segment is a new file
(``recording.mcap``, then ``recording-1.mcap``, ...): a restarted supervisor never
appends to a file an earlier process may have left unfinished.

The writer (`Recorder`, the supervisor's) and the reader (`segments`, `read_messages`,
used by `zuav inspect` and `zuav report`) are both here, outside the nodes, so readers
need neither Zenoh nor the processes. What is recorded is every message kind the
registry marks as recorded (`zuav.mesh.messages.recorded_kinds`: a kind says so where it
is declared) and `EXTRA_KINDS`, the kinds that are not mesh messages (faults).
"""

from __future__ import annotations

import dataclasses
import json
import re
import time
import typing
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import numpy as np
import orjson
from mcap.reader import NonSeekingReader, make_reader
from mcap.writer import Writer

from zuav.mesh.messages import SCHEMA_VERSION, recorded_kinds
from zuav.version import __version__

_JSON_TYPES = {int: "integer", float: "number", str: "string", bool: "boolean"}
CHUNK_BYTES = 128 * 1024


def json_schema(cls: type) -> dict[str, Any]:
    """A JSON Schema of a message dataclass, descriptions from its field docstrings."""
    props: dict[str, Any] = {}
    hints = typing.get_type_hints(cls)
    for f in dataclasses.fields(cls):
        hint = hints[f.name]
        base = typing.get_origin(hint) or hint
        if base in _JSON_TYPES:
            props[f.name] = {"type": _JSON_TYPES[base]}
        elif base in (list, dict):
            props[f.name] = {"type": "array" if base is list else "object"}
        else:  # numpy arrays (nested lists), possibly None
            props[f.name] = {"type": ["array", "null"]}
    return {"title": cls.__name__, "description": (cls.__doc__ or "").strip().splitlines()[0],
            "type": "object", "properties": props, "required": list(props)}


_ORJSON = orjson.OPT_SERIALIZE_NUMPY | orjson.OPT_NON_STR_KEYS


def to_json(msg: Any) -> bytes:
    """A message dataclass (or a plain dict) as compact JSON: fields in declaration
    order, numpy arrays as nested lists, a non-finite float as null.

    orjson does this in one native pass: the supervisor writes a world state and every
    UAV's action each tick, and the standard library's encoder, with the arrays'
    `tolist` first, took about 0.5 ms of the supervisor's thread per tick."""
    return orjson.dumps(msg, default=_fallback, option=_ORJSON)


def _fallback(obj: Any) -> Any:
    """What orjson leaves to us: an array it does not take natively (not C-contiguous,
    or of an unusual dtype) goes as nested lists."""
    if isinstance(obj, np.ndarray):
        return obj.tolist()
    raise TypeError(f"cannot record a {type(obj).__name__}")


FAULT_SCHEMA = {
    "title": "Fault", "description": "A process fault and what the supervisor did about it",
    "type": "object", "required": ["kind", "uav", "episode", "time_ns", "detail"],
    "properties": {
        "kind": {"type": "string", "enum": ["died", "restarted", "gave_up", "missing",
                                            "checkpoint_missed", "chaos_kill", "chaos_stop",
                                            "supervisor_restarted"]},
        "uav": {"type": "integer"}, "episode": {"type": "integer"},
        "time_ns": {"type": "integer"}, "detail": {"type": "string"},
    },
}

# -- what a run's recording holds: one channel ``/<kind>`` per entry ------------------
EXTRA_KINDS: dict[str, dict[str, Any]] = {"fault": FAULT_SCHEMA}
"""Recorded kinds that are not mesh messages: kind -> JSON Schema."""

SEGMENT = re.compile(r"^recording(?:-(\d+))?\.mcap$")
"""A recording segment's file name: recording.mcap, then recording-1.mcap, ..."""


def segment_name(n: int) -> str:
    return "recording.mcap" if n == 0 else f"recording-{n}.mcap"


def segments(run_dir: Path) -> list[Path]:
    """The recording segments of a run directory, in the order they were written."""
    found = [(int(m.group(1) or 0), p) for p in Path(run_dir).iterdir()
             if (m := SEGMENT.match(p.name))] if Path(run_dir).is_dir() else []
    return [p for _, p in sorted(found)]


def segment_path(run_dir: Path) -> Path:
    """The first unused recording file name of a run directory."""
    n = 0
    while (run_dir / segment_name(n)).exists():
        n += 1
    return run_dir / segment_name(n)


class Recorder:
    """Writes messages to an MCAP file; `close` finishes it (index and summary)."""

    @classmethod
    def for_run(cls, run_dir: Path, run: str, config_toml: str) -> Recorder:
        """A new segment of a run's recording, with every recorded message kind (the
        registry's, plugins' included) and `EXTRA_KINDS`."""
        return cls(segment_path(run_dir), run, config_toml, recorded_kinds(), EXTRA_KINDS)

    def __init__(self, path: Path, run: str, config_toml: str, kinds: list[type],
                 extra_kinds: dict[str, dict[str, Any]] | None = None) -> None:
        self.path = path
        self._file = open(path, "wb")
        # Small chunks: a supervisor killed outright loses at most the one it was filling.
        self._w = Writer(self._file, chunk_size=CHUNK_BYTES)
        self._w.start(profile="zuav", library=f"zuav {__version__}")
        self._w.add_metadata("zuav", {"run": run, "schema_version": str(SCHEMA_VERSION)})
        now = time.time_ns()
        self._w.add_attachment(now, now, "config.toml", "application/toml",
                               config_toml.encode())
        self._channels: dict[str, int] = {}
        self._seq: dict[str, int] = {}
        schemas = {cls.KIND: json_schema(cls) for cls in kinds}
        schemas.update(extra_kinds or {})
        for kind, schema in schemas.items():
            sid = self._w.register_schema(schema["title"], "jsonschema",
                                          json.dumps(schema).encode())
            self._channels[kind] = self._w.register_channel(f"/{kind}", "json", sid)
            self._seq[kind] = 0
        self.messages = 0
        self.closed = False
        self.flushed_at = time.monotonic()

    def write(self, kind: str, msg: Any, log_time_ns: int | None = None) -> None:
        data = to_json(msg)
        t = log_time_ns or time.time_ns()
        self._seq[kind] += 1
        self._w.add_message(self._channels[kind], t, data, t, sequence=self._seq[kind])
        self.messages += 1

    def write_message(self, msg: Any) -> None:
        """A message on its kind's channel (``/<KIND>``)."""
        self.write(msg.KIND, msg)

    def flush(self) -> None:
        """End the chunk being filled and hand everything to the OS: a writer killed
        after this loses nothing written before it (mcap >= 1.6, which has
        `Writer.flush`)."""
        self._w.flush()
        self.flushed_at = time.monotonic()

    def close(self) -> None:
        if not self.closed:
            self.closed = True
            self._w.finish()
            self._file.close()


def read_records(path: Path, topics: list[str], start_ns: int | None = None,
                 end_ns: int | None = None) -> Iterator[tuple[str, int, bytes]]:
    """(topic, log time ns, the message's JSON) of a recording segment, in file order,
    logged in [start_ns, end_ns) if those are given.

    A finished segment is read through its index (only the chunks of the window); one
    whose writer was killed has no summary and may end in a torn record: it is read from
    the start up to its last whole chunk, so every segment stays readable.
    """
    finished = _finished(path)
    with open(path, "rb") as f:
        reader = (make_reader(f) if finished
                  else NonSeekingReader(f, record_size_limit=1 << 30))
        try:
            for _, channel, message in reader.iter_messages(
                    topics=topics, log_time_order=False, starting_at=start_ns,
                    ending_before=end_ns):
                yield channel.topic, message.log_time, message.data
        except Exception:  # noqa: BLE001 - the torn end of a killed writer's segment
            if finished:
                raise


def read_messages(path: Path, topics: list[str], start_ns: int | None = None,
                  end_ns: int | None = None) -> Iterator[tuple[str, int, dict[str, Any]]]:
    """(topic, log time ns, message) of a recording segment (see `read_records`)."""
    for topic, t, data in read_records(path, topics, start_ns, end_ns):
        yield topic, t, json.loads(data)


def _finished(path: Path) -> bool:
    """Whether the file ends with MCAP's closing magic (its writer finished it)."""
    with open(path, "rb") as f:
        f.seek(0, 2)
        if f.tell() < 8:
            return False
        f.seek(-8, 2)
        return f.read(8) == b"\x89MCAP0\r\n"


def world_ticks(path: Path) -> set[tuple[int, int]]:
    """The (episode, tick) of every world state past tick 0 in a recording segment."""
    got = set()
    for _, _, data in read_records(path, ["/world"]):
        # The fields come in declaration order: run, episode, tick first (parsing the
        # whole state, 20 KB in a paper-sized run, would cost 20 times as much).
        m = _EPISODE_TICK.search(data, 0, 200)
        d = m.groupdict() if m else orjson.loads(data)
        if int(d["tick"]) > 0:
            got.add((int(d["episode"]), int(d["tick"])))
    return got


_EPISODE_TICK = re.compile(rb'"episode":(?P<episode>\d+),"tick":(?P<tick>\d+)')


def tick_report(files: list[Path]) -> dict[str, Any]:
    """What the segments of a run's recording hold (`overlap_report`), read from them."""
    return overlap_report([(f.name, world_ticks(f)) for f in files])


def overlap_report(per: list[tuple[str, set[tuple[int, int]]]]) -> dict[str, Any]:
    """Of segments given in the order written (name, their ticks): ``ticks`` the distinct
    (episode, tick) world states of all of them, and ``replaced`` per segment the ticks
    a later segment recorded again (a resumed run runs the episode it was stopped in
    again: the earlier copies are of a run that was thrown away)."""
    ticks: set[tuple[int, int]] = set().union(*(got for _, got in per)) if per else set()
    replaced: dict[str, set[tuple[int, int]]] = {}
    later: set[tuple[int, int]] = set()
    for name, got in reversed(per):
        if got & later:
            replaced[name] = got & later
        later |= got
    return {"ticks": ticks, "replaced": replaced,
            "per_segment": {name: len(got) for name, got in per}}


class TickSpans:
    """The ticks a segment holds, kept as runs ``[episode, first, last]`` of ticks `every`
    apart (one run per episode normally): what run.json's ``segments`` stores, so that
    no one reads a finished segment again to count its ticks."""

    def __init__(self, every: int = 1, spans: list[list[int]] | None = None) -> None:
        self.every = max(int(every), 1)
        self.spans = [[int(e), int(a), int(b)] for e, a, b in spans or []]

    def add(self, episode: int, tick: int) -> None:
        last = self.spans[-1] if self.spans else None
        if last is not None and last[0] == episode and last[2] + self.every == tick:
            last[2] = tick
        elif last is None or last[0] != episode or not last[1] <= tick <= last[2]:
            self.spans.append([episode, tick, tick])

    @classmethod
    def of(cls, ticks: set[tuple[int, int]], every: int = 1) -> TickSpans:
        spans = cls(every)
        for e, t in sorted(ticks):
            spans.add(e, t)
        return spans

    def ticks(self) -> set[tuple[int, int]]:
        return {(e, t) for e, a, b in self.spans for t in range(a, b + 1, self.every)}

    def as_json(self) -> dict[str, Any]:
        return {"every": self.every, "spans": self.spans}

    @classmethod
    def from_json(cls, d: dict[str, Any]) -> TickSpans:
        return cls(int(d.get("every", 1)), d.get("spans") or [])
