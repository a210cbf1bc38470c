"""Recorded users: a scenario's every tick saved once, and replayed bit for bit.

A user source's ticks are a pure function of the scenario's settings, the run's seed,
its steps, dt and area, and the episode, never of the UAVs (a SUMO city's traffic does
not see the fleet). So the users of many runs that share those settings (a study's
approaches and variants) can be simulated once (`record`, `zuav trace record`) and
replayed (`scenario.trace = DIR`, `TraceUsers`): the same ids and float64 positions at
every tick, hence the same episodes.jsonl as a live run, without SUMO's cost.

A trace directory holds one ``<episode>.npz`` per episode (``ids`` and ``xy`` of every
tick, concatenated, and ``at``, where each tick starts) and ``trace.json``, written last:
the settings it was made for (`made_for`), its episodes and steps. `replay` refuses a
trace made for other settings, or too short for the run, in one line (`InputError`).
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np

from zuav.config import Settings
from zuav.errors import InputError
from zuav.model.users import Users, UserSource
from zuav.run.files import write_atomic

TRACE_FILE = "trace.json"
FORMAT = 1


def made_for(settings: Settings) -> dict[str, Any]:
    """What a run's users depend on: the scenario's settings (but the trace itself), the
    seed, the steps, dt and the area."""
    sc = dataclasses.asdict(settings.scenario)
    sc.pop("trace", None)
    w = settings.world
    return {"scenario": sc, "seed": settings.run.seed, "steps": settings.run.steps,
            "dt": w.dt, "area": [w.width, w.height]}


def source_key(settings: Settings) -> str:
    """A short hash of `made_for` and the episodes: runs with the same key see the same
    users, so one trace serves them all (a study names its traces by it)."""
    d = {**made_for(settings), "episodes": settings.run.episodes}
    return hashlib.sha1(json.dumps(d, sort_keys=True).encode()).hexdigest()[:12]


def read_info(folder: str | Path) -> dict[str, Any]:
    """trace.json of a complete trace; InputError when there is none."""
    path = Path(folder) / TRACE_FILE
    try:
        info = json.loads(path.read_text())
    except FileNotFoundError:
        raise InputError(f"scenario.trace {folder} is not a recorded trace (no {TRACE_FILE}; "
                         "record one with `zuav trace record`)") from None
    except (OSError, ValueError) as e:
        raise InputError(f"scenario.trace {path} cannot be read: {e}") from None
    if not isinstance(info, dict) or info.get("status") != "complete":
        raise InputError(f"scenario.trace {folder} is not a complete trace")
    return info


def _first_difference(a: Any, b: Any, where: str = "") -> str | None:
    """The first key (dotted) whose values differ, or None."""
    if isinstance(a, dict) and isinstance(b, dict):
        for k in sorted(set(a) | set(b)):
            d = _first_difference(a.get(k), b.get(k), f"{where}.{k}" if where else k)
            if d:
                return d
        return None
    return None if a == b else where


def check(folder: str | Path, settings: Settings) -> dict[str, Any]:
    """trace.json of `folder` if it serves the run of `settings`, else InputError."""
    info = read_info(folder)
    want, have = made_for(settings), info.get("made_for", {})
    diff = _first_difference(have, want)
    if diff is not None:
        theirs, ours = have, want
        for part in diff.split("."):
            theirs = theirs.get(part) if isinstance(theirs, dict) else None
            ours = ours.get(part) if isinstance(ours, dict) else None
        name = {"seed": "run.seed", "steps": "run.steps", "dt": "world.dt",
                "area": "world.width x height"}.get(diff, diff)
        raise InputError(f"scenario.trace {folder} was made for other scenario settings: "
                         f"{name} {theirs!r} there, {ours!r} in this run")
    if int(info.get("episodes", 0)) < settings.run.episodes:
        raise InputError(f"scenario.trace {folder} holds {info.get('episodes')} episodes, "
                         f"the run has {settings.run.episodes}")
    return info


class TraceUsers:
    """A `UserSource` replaying a recorded trace: the same ids and float64 positions at
    every tick as the source that made it."""

    dynamic = True

    def __init__(self, folder: str | Path, width: float, height: float) -> None:
        self.folder, self.width, self.height = Path(folder), float(width), float(height)
        self._episode: int | None = None
        self._tick = 0

    def reset(self, episode: int) -> Users:
        path = self.folder / f"{episode}.npz"
        try:
            with np.load(path) as z:
                self._ids, self._xy, self._at = z["ids"], z["xy"], z["at"]
        except (OSError, KeyError, ValueError) as e:
            raise InputError(f"scenario.trace {path} cannot be read: {e}") from None
        self._xy.setflags(write=False)
        self._episode, self._tick = episode, 0
        return self._users()

    def step(self) -> Users:
        self._tick += 1
        return self._users()

    def _users(self) -> Users:
        if self._tick + 1 >= len(self._at):
            raise InputError(f"scenario.trace {self.folder} episode {self._episode} has "
                             f"{len(self._at) - 2} steps")
        a, b = self._at[self._tick], self._at[self._tick + 1]
        return Users(ids=self._ids[a:b], xy=self._xy[a:b])

    def get_state(self) -> dict[str, Any]:
        return {"episode": self._episode, "tick": self._tick}

    def set_state(self, state: dict[str, Any]) -> None:
        if state.get("episode") is None:
            self._episode, self._tick = None, 0
            return
        self.reset(int(state["episode"]))
        self._tick = int(state.get("tick", 0))

    def close(self) -> None:
        pass


def replay(settings: Settings) -> UserSource:
    """The user source of a run with `scenario.trace` set (`check`ed first)."""
    folder = settings.scenario.trace
    check(folder, settings)
    return TraceUsers(folder, settings.world.width, settings.world.height)


def record(settings: Settings, folder: str | Path,
           say: Callable[[str], None] | None = None) -> dict[str, Any]:
    """Simulate the users of the run `settings` once: every tick of every episode into
    `folder` (which must not exist or be empty), trace.json last. Returns trace.json."""
    from zuav.scenarios import build_user_source

    if settings.scenario.trace:
        raise InputError("scenario.trace is set: a trace is recorded from the scenario itself")
    out = Path(folder)
    if out.exists() and (not out.is_dir() or any(out.iterdir())):
        raise InputError(f"{out} already exists and is not empty (a trace goes into a new "
                         "directory)")
    wall, cpu = time.monotonic(), time.process_time()
    src = build_user_source(settings)  # bad input before anything is written
    users = 0
    try:
        out.mkdir(parents=True, exist_ok=True)
        for ep in range(settings.run.episodes):
            ticks = [src.reset(ep)] + [src.step() for _ in range(settings.run.steps)]
            at = np.cumsum([0] + [len(u) for u in ticks])
            users += int(at[-1])
            tmp = out / f"{ep}.tmp.npz"
            np.savez(tmp, ids=np.concatenate([u.ids for u in ticks]),
                     xy=np.concatenate([u.xy for u in ticks]), at=at)
            tmp.replace(out / f"{ep}.npz")
            if say:
                say(f"episode {ep + 1}/{settings.run.episodes}: "
                    f"{users / ((ep + 1) * (settings.run.steps + 1)):.0f} users per tick")
    finally:
        src.close()
    info = {"status": "complete", "format": FORMAT, "key": source_key(settings),
            "episodes": settings.run.episodes, "steps": settings.run.steps,
            "users_per_tick": round(users / (settings.run.episodes
                                             * (settings.run.steps + 1)), 1),
            "seconds": round(time.monotonic() - wall, 1),
            "cpu_s": round(time.process_time() - cpu, 1), "made_for": made_for(settings)}
    write_atomic(out / TRACE_FILE, json.dumps(info, indent=1) + "\n")
    return info
