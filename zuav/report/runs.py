"""The runs a report reads (episodes, settings, what \"after training\" is), and the
numbers its table and figures share: groups per approach and scenario, differences."""

from __future__ import annotations

import math
from collections.abc import Iterable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from zuav import registry
from zuav.config import Settings
from zuav.errors import InputError, ZuavError
from zuav.progress import plural
from zuav.run.runlog import is_run_dir, read_episodes, read_run, runs_below

DPI = 100
CURVE_SIZE = (9.0, 5.0)
AFTER_SIZE = (20.0, 5.0)
TRAJECTORY_PANEL = (7.0, 6.0)
"""Width and height of one trajectory panel; a figure has two per episode shown."""
AFTER_SHARE = 0.10
"""The share of a training run's last episodes that stands for "after training"."""
METRICS = ("cdr", "ee_bits_per_joule", "energy_j")
"""What every episode line has."""

REFERENCE = "dacemad"
PAPER_CLAIMS = {"cmad": {"cdr": -21.0, "ee": -65.0}, "mad": {"cdr": -33.0, "ee": -80.0},
                "maddpg": {"cdr": -18.0, "ee": -85.0}}
"""MODEL.md: DACEMAD-DDQN beats CMAD-DDQN, MAD-DDQN and MADDPG in CDR by about 21, 33 and
18 %, in EE (normalised to DACEMAD-DDQN's mean) by about 65, 80 and 85 %; as differences
of each approach to DACEMAD-DDQN. The paper measured them in the SUMO city scenario."""

SOURCE_TEXT = {"eval": "greedy evaluation (eval/)", "greedy": "greedy run",
               "last": "last 10 % of training", "range": "training episodes"}


def trajectory_size(shown: int) -> tuple[float, float]:
    """Figure size (inches) of a trajectory figure with `shown` episodes."""
    return (2 * TRAJECTORY_PANEL[0], TRAJECTORY_PANEL[1] * shown)


def approach_name(approach: str) -> str:
    return registry.label(approach)  # labels and order: zuav.registry.APPROACHES


_order_key = registry.order_key


# -- reading runs ------------------------------------------------------------------------
def _episodes(path: Path) -> list[dict[str, Any]]:
    try:
        lines = read_episodes(path)
    except ValueError as e:
        if isinstance(e, ZuavError):
            raise
        raise InputError(f"{path}/episodes.jsonl is not JSON lines: {e}") from None
    for line in lines:
        if not isinstance(line, dict) or not all(
                isinstance(line.get(k), int | float) for k in ("episode", *METRICS)):
            raise InputError(f"{path}/episodes.jsonl: a line lacks episode, "
                             + ", ".join(METRICS))
    return lines


@dataclass
class Run:
    """One run directory as the report reads it."""

    path: Path
    settings: Settings
    meta: dict[str, Any]
    episodes: list[dict[str, Any]]
    after: list[dict[str, Any]] = field(default_factory=list)
    """The episodes the after-training numbers come from."""
    source: str = "last"
    """Where `after` comes from: "eval", "greedy" or "last"."""
    label: str = ""

    @property
    def approach(self) -> str:
        return self.settings.run.approach

    @property
    def scenario(self) -> str:
        return self.settings.scenario.name

    @property
    def seed(self) -> int:
        return self.settings.run.seed

    def value(self, metric: str) -> float:
        """The metric after training: its mean over `after` (nan if the lines lack it)."""
        return float(np.mean([e.get(metric, math.nan) for e in self.after]))

    def curve(self, metric: str) -> tuple[np.ndarray, np.ndarray]:
        """(episode numbers from 1, values) over the whole run."""
        x = np.array([e["episode"] + 1 for e in self.episodes], dtype=float)
        return x, np.array([e[metric] for e in self.episodes], dtype=float)

    def source_text(self) -> str:
        n = len(self.after)
        what = SOURCE_TEXT[self.source]
        if self.source == "range":
            what += f" {self.after[0]['episode'] + 1}-{self.after[-1]['episode'] + 1}"
        return f"{what}, {n} episode{'s' if n != 1 else ''}"


def parse_after(text: str | None) -> str | tuple[int, int]:
    """--after: 'auto', 'eval', or 'A-B' -> (A, B), episodes counted from 1."""
    t = (text or "auto").strip()
    if t in ("auto", "eval"):
        return t
    lo, sep, hi = t.partition("-")
    try:
        a, b = int(lo), int(hi)
    except ValueError:
        a = b = 0
    if not sep or a < 1 or b < a:
        raise InputError(f"--after: expected auto, eval or episodes A-B counted from 1 "
                         f"(e.g. 201-250), got {text!r}")
    return (a, b)


def load_run(path: str | Path, after: str | tuple[int, int] = "auto",
             episodes: list[dict[str, Any]] | None = None) -> Run:
    """A run directory with its episodes (`episodes`, if they are read already);
    InputError if it is not one or has none. `after` is what `parse_after` returns."""
    p = Path(path)
    settings, meta = read_run(p)
    if episodes is None:
        episodes = _episodes(p)
    if not episodes:
        raise InputError(f"{p} has no finished episodes (its episodes.jsonl is empty or "
                         "was never made)")
    run = Run(p, settings, meta, episodes)
    ev = p / "eval"
    if isinstance(after, tuple):
        a, b = after
        run.after = [e for e in episodes if a <= e["episode"] + 1 <= b]
        run.source = "range"
        if not run.after:
            raise InputError(f"--after {a}-{b}: {p} has no episodes in that range "
                             f"(it has {len(episodes)})")
    elif (ev / "episodes.jsonl").is_file() and (ev / "config.toml").is_file():
        lines = _episodes(ev)
        if lines:
            run.after, run.source = lines, "eval"
    if not run.after and after == "eval":
        raise InputError(f"--after eval: {p} has no eval/ run (make one with zuav eval)")
    if not run.after:
        if not settings.run.learn:
            run.after, run.source = episodes, "greedy"
        else:
            n = max(1, math.ceil(AFTER_SHARE * len(episodes)))
            run.after, run.source = episodes[-n:], "last"
    label = f"{approach_name(run.approach)} / {run.scenario} / seed {run.seed}"
    if not settings.run.learn:
        label += " (greedy)"
    if meta.get("status") != "complete":
        label += f" ({meta.get('status', 'unknown')})"
    run.label = label
    return run


def load_runs(paths: Iterable[str | Path], after: str | tuple[int, int] = "auto"
              ) -> tuple[list[Run], list[str]]:
    """The runs `paths` name, their labels made unique, and what was left out. Each path
    is a run directory, or a folder of runs (a study's directory, ``runs/``: every run
    directory below it, `runs_below`), whose runs with no finished episode yet are left
    out and said; a path that is neither is refused (`load_run` says why)."""
    runs: list[Run] = []
    left_out: list[str] = []
    for path in map(Path, paths):
        below = [] if is_run_dir(path) else runs_below(path)
        if not below:
            runs.append(load_run(path, after))
            continue
        read = [(r, _episodes(r)) for r in below]
        unfinished = [r.name for r, lines in read if not lines]
        if len(unfinished) == len(below):
            held = plural(len(below), "run directory", "run directories")
            raise InputError(f"{path} holds {held}, none with a finished episode yet")
        runs += [load_run(r, after, lines) for r, lines in read if lines]
        if unfinished:
            one = len(unfinished) == 1
            left_out.append(f"{path}: {len(unfinished)} of its {len(below)} runs "
                            f"{'has' if one else 'have'} no finished episode yet and "
                            f"{'is' if one else 'are'} left out ({', '.join(unfinished)})")
    if not runs:
        raise InputError("no run directories given")
    seen: dict[str, int] = {}
    for r in runs:
        seen[r.label] = seen.get(r.label, 0) + 1
    for r in runs:
        if seen[r.label] > 1:
            r.label += f" [{r.path.name}]"
    return runs, left_out


# -- the numbers -------------------------------------------------------------------------
@dataclass
class Group:
    """The runs of one approach in one scenario (one per seed)."""

    approach: str
    scenario: str
    runs: list[Run]

    def values(self, metric: str) -> np.ndarray:
        return np.array([r.value(metric) for r in self.runs])

    def mean(self, metric: str) -> float:
        return float(np.mean(self.values(metric)))

    def std(self, metric: str) -> float:
        """Sample standard deviation over the runs (0 for a single run)."""
        v = self.values(metric)
        return float(np.std(v, ddof=1)) if len(v) > 1 else 0.0

    @property
    def sources(self) -> str:
        return "; ".join(sorted({r.source_text() for r in self.runs}))


def groups_of(runs: list[Run]) -> list[Group]:
    """Runs grouped by (approach, scenario), in scenario order then approach order."""
    out: dict[tuple[str, str], Group] = {}
    for r in runs:
        out.setdefault((r.approach, r.scenario), Group(r.approach, r.scenario, [])).runs.append(r)
    scenarios = list(dict.fromkeys(r.scenario for r in runs))
    return sorted(out.values(), key=lambda g: (scenarios.index(g.scenario),
                                               _order_key(g.approach)))


WORLD_SECTIONS = ("world", "radio", "energy", "scenario")
"""The settings of the world a run flies in. The runs of one scenario that a report puts
side by side should agree on these and on `RUN_KEYS`; an approach's own sections (agent,
reward, goal, maddpg, neighbours) differ between approaches by design, and mesh and chaos
are how a run was carried out."""
RUN_KEYS = ("preset", "episodes", "steps", "learn")


def caveats(runs: list[Run], groups: list[Group]) -> list[str]:
    """What makes the report's comparisons weaker than they look: the runs of a scenario
    in different worlds (`WORLD_SECTIONS`, `RUN_KEYS`), a learning run that has not
    finished its episodes (running, interrupted, failed: its last episodes are not the
    end of its training), a seed run more than once in a group (its spread is then not
    over seeds). A line each; none for a sound set."""
    out: list[str] = []
    for scenario in dict.fromkeys(r.scenario for r in runs):
        flat = [_world_of(r) for r in runs if r.scenario == scenario]
        differ = [k for k in flat[0] if len({repr(f.get(k)) for f in flat}) > 1]
        if differ:
            shown = "; ".join(f"{k} ({', '.join(dict.fromkeys(_short(f.get(k)) for f in flat))})"
                              for k in differ[:4])
            more = f" and {len(differ) - 4} more" if len(differ) > 4 else ""
            out.append(f"{scenario}: the runs differ in {shown}{more}: their numbers are not "
                       "of one world")
    for r in runs:
        planned = r.settings.run.episodes
        if r.source == "last" and len(r.episodes) < planned:
            first, last = r.after[0]["episode"] + 1, r.after[-1]["episode"] + 1
            which = f"episode {first}" if first == last else f"episodes {first}-{last}"
            out.append(f"{r.label}: {len(r.episodes)} of its {planned} episodes finished: its "
                       f"after-training numbers are of {which}, not of the end of its training")
    for g in groups:
        seeds = [r.seed for r in g.runs]
        twice = sorted({x for x in seeds if seeds.count(x) > 1})
        if twice:
            out.append(f"{approach_name(g.approach)} / {g.scenario}: seed "
                       f"{', '.join(map(str, twice))} run more than once "
                       f"({len(g.runs)} runs, seeds {', '.join(map(str, seeds))}): its ± is "
                       "not a spread over seeds")
    return out


def _short(value: Any) -> str:
    text = repr(value)
    return text if len(text) <= 30 else text[:27] + "..."


def _world_of(run: Run) -> dict[str, Any]:
    d = run.settings.to_dict()
    flat = {f"{sec}.{k}": v for sec in WORLD_SECTIONS for k, v in d[sec].items()}
    flat.update({f"run.{k}": d["run"][k] for k in RUN_KEYS})
    return flat


def reference(groups: list[Group], scenario: str) -> Group | None:
    """The DACEMAD-DDQN group of a scenario, if there is one."""
    return next((g for g in groups if g.scenario == scenario and g.approach == REFERENCE),
                None)


def percent_vs(value: float, ref: float) -> float | None:
    """(value - ref) / ref x 100, or None when the reference is 0."""
    return (value - ref) / ref * 100.0 if ref else None


def points_vs(value: float, ref: float) -> float:
    """(value - ref) x 100: the absolute difference of two ratios, in points."""
    return (value - ref) * 100.0
