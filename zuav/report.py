"""`zuav report`: the paper's figures and a table, from one or more run directories.

Figures (PNG, `DPI` dots per inch, sizes below):

    cdr_episodes.png       CDR against the episode, one line per run      CURVE_SIZE
    ee_episodes.png        total EE (bits/J) against the episode          CURVE_SIZE
    energy_episodes.png    total energy (kJ) against the episode          CURVE_SIZE
    after_training.png     CDR (mean over the steps, and the last step's),
                           EE normalised to DACEMAD-DDQN's mean, and
                           energy per approach, bars over seeds           AFTER_SIZE
    trajectories-<i>-<approach>-<scenario>-s<seed>.png
                           each run's UAV paths over the users at the
                           episodes shown, 3-D (x, y, h) and top view     trajectory_size(n)

and ``report.md``: the after-training numbers per approach and scenario, in three tables
of at most nine columns (the runs; the CDRs; EE and energy) (mean ± std over
the seeds, i.e. over the runs of that approach and scenario), each approach's difference
to DACEMAD-DDQN in percent next to the paper's claims, and the numbers of every run.

Runs are labelled "approach / scenario / seed N" from their config.toml. Curves show the
raw per-episode values faintly and a trailing moving average over them (under 6 episodes:
only the values, as dots on a line; the title says which). The bars of after_training.png
carry error bars and a dot per run only when some approach has several runs. Episodes are
counted from 1 in figures and in ``--episodes-shown`` (the paper's "10th" and "250th"
episodes), i.e. episodes.jsonl's ``episode`` + 1.

"After training" is, for each run (``--after auto``): its ``eval/`` run directory's
episodes when there is one (`zuav eval`, greedy), the whole run when the run itself is
greedy (run.learn = false, e.g. an eval directory given directly), else the last 10 % of
its training episodes (at least one). ``--after eval`` requires the eval/ directory;
``--after A-B`` takes training episodes A to B (counted from 1), as the authors' box
plots over episodes 200-250 do. Figure titles and the table say which.

Per run, a metric after training is the mean over those episodes of the episode's value
(episodes.jsonl: ``cdr``, ``cdr_last``, ``ee_bits_per_joule``, ``energy_j``; a run
written before ``cdr_last`` existed shows n/a for it). Differences are of the group
means, within one scenario, two ways: relative, (approach - DACEMAD-DDQN) / DACEMAD-DDQN
x 100 % (the paper's "DACEMAD-DDQN beats CMAD-DDQN in CDR by about 21 %" reads as -21 %),
and for the CDRs also absolute, (approach - DACEMAD-DDQN) x 100 in points of CDR, which
is how the authors computed their 21 / 33 / 18 % (AUTHORS-CODE.md).

Users under the trajectories: static layouts are regenerated from config.toml
(`zuav.scenarios.build_user_source`); for SUMO scenarios they are the users of a few
ticks of that episode in recording.mcap (`zuav up`); without a recording none are drawn.

Length: over 400 lines because it is one command's whole output: the runs it reads,
the groups and differences the table and the figures share, and each figure; the parts
are small functions, and a second reader of runs imports them from here.
"""

from __future__ import annotations

import gzip
import json
import math
import re
from collections.abc import Iterable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from zuav import registry
from zuav.config import Settings
from zuav.errors import InputError, ZuavError
from zuav.run.runlog import read_episodes, read_run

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


def load_run(path: str | Path, after: str | tuple[int, int] = "auto") -> Run:
    """A run directory with its episodes; InputError if it is not one or has none.
    `after` is what `parse_after` returns."""
    p = Path(path)
    settings, meta = read_run(p)
    episodes = _episodes(p)
    if not episodes:
        raise InputError(f"{p} has no finished episodes (episodes.jsonl is empty)")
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


def load_runs(paths: Iterable[str | Path],
              after: str | tuple[int, int] = "auto") -> list[Run]:
    runs = [load_run(p, after) for p in paths]
    if not runs:
        raise InputError("no run directories given")
    seen: dict[str, int] = {}
    for r in runs:
        seen[r.label] = seen.get(r.label, 0) + 1
    for r in runs:
        if seen[r.label] > 1:
            r.label += f" [{r.path.name}]"
    return runs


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


# -- figures ---------------------------------------------------------------------------
def smooth(y: np.ndarray, window: int) -> np.ndarray:
    """Trailing moving average; the first points average over what there is."""
    y = np.asarray(y, dtype=float)
    c = np.concatenate([[0.0], np.cumsum(y)])
    i = np.arange(1, len(y) + 1)
    lo = np.maximum(0, i - window)
    return (c[i] - c[lo]) / (i - lo)


def smoothing_window(n: int) -> int:
    """Episodes per moving average: a twentieth of the run, at least 3 once there are 6."""
    return 1 if n < 6 else max(3, round(n / 20))


def curve_title(title: str, n: int) -> str:
    """A curve figure's title: what its lines are (a run of under 6 episodes has no
    moving average, only each episode's value)."""
    w = smoothing_window(n)
    if w == 1:
        return f"{title} against the episode (each episode)"
    return (f"{title} against the episode (faint: each episode; bold: moving average over "
            f"{w} episodes)")


def after_title(groups: list[Group], sources: list[str]) -> str:
    """after_training.png's title: bars are means over the runs of an approach; dots
    (each run) and error bars only where some approach has more than one run."""
    what = ("mean ± std over seeds; dots: runs" if any(len(g.runs) > 1 for g in groups)
            else "one run each")
    return f"After training, per approach ({what}) - from " + " and ".join(sources)


def _figure(size: tuple[float, float]) -> Any:
    from matplotlib.figure import Figure  # lazily: only the figures need matplotlib

    return Figure(figsize=size, dpi=DPI, layout="constrained")


def _save(fig: Any, path: Path) -> Path:
    fig.savefig(path, dpi=DPI, format="png")  # no tight bbox: the size is figsize x DPI
    return path


def _colours(n: int) -> list[Any]:
    from matplotlib import colormaps

    cmap = colormaps["tab10"] if n <= 10 else colormaps["tab20"]
    return [cmap(i % cmap.N) for i in range(n)]


CURVES = {
    "cdr": ("cdr_episodes.png", "CDR", "connected to deployed users ratio", 1.0),
    "ee_bits_per_joule": ("ee_episodes.png", "total EE", "bits per joule", 1.0),
    "energy_j": ("energy_episodes.png", "total energy", "kJ per episode", 1e-3),
}


LINESTYLES = ("-", "--", ":", "-.")
"""Runs whose curves coincide are told apart by the line style (and the legend says so)."""


def identical_to(runs: list[Run], metric: str) -> list[int | None]:
    """For each run, the first earlier run with exactly the same curve, or None."""
    curves = [r.curve(metric) for r in runs]
    return [next((k for k in range(i) if len(curves[k][1]) == len(c[1])
                  and np.array_equal(curves[k][0], c[0]) and np.array_equal(curves[k][1], c[1])),
                 None) for i, c in enumerate(curves)]


def curve_figure(runs: list[Run], metric: str, path: Path) -> Path:
    _, title, unit, scale = CURVES[metric]
    fig = _figure(CURVE_SIZE)
    ax = fig.add_subplot()
    same = identical_to(runs, metric)
    for i, (r, colour) in enumerate(zip(runs, _colours(len(runs)), strict=True)):
        x, y = r.curve(metric)
        y = y * scale
        w = smoothing_window(len(y))
        twin = same[i]
        label = r.label if twin is None else f"{r.label} (the same as {runs[twin].label})"
        # the n-th copy of a curve: the n-th line style after the solid one
        style = LINESTYLES[0 if twin is None else
                           (1 + sum(1 for k in same[:i] if k == twin)) % len(LINESTYLES)]
        if w > 1:
            ax.plot(x, y, color=colour, alpha=0.25, linewidth=0.8, linestyle=style)
        ax.plot(x, smooth(y, w), color=colour, linewidth=1.8, label=label, linestyle=style,
                marker="o" if len(y) < 6 else None, markersize=4)
    ax.set_title(curve_title(title, max(len(r.episodes) for r in runs)))
    from matplotlib.ticker import MaxNLocator

    ax.xaxis.set_major_locator(MaxNLocator(integer=True))
    ax.set_xlabel("episode")
    ax.set_ylabel(f"{title} ({unit})")
    ax.grid(True, alpha=0.3)
    ax.legend(fontsize="small", loc="best")
    return _save(fig, path)


def after_figure(runs: list[Run], groups: list[Group], path: Path) -> tuple[Path, bool]:
    """The bars per approach; returns the path and whether EE is normalised."""
    scenarios = list(dict.fromkeys(g.scenario for g in groups))
    normalised = all(reference(groups, s) is not None for s in scenarios)
    fig = _figure(AFTER_SIZE)
    axes = fig.subplots(1, 4)
    approaches = sorted({g.approach for g in groups}, key=_order_key)
    colour = dict(zip(approaches, _colours(len(approaches)), strict=True))
    labels = [approach_name(g.approach) + (f"\n{g.scenario}" if len(scenarios) > 1 else "")
              for g in groups]
    xs = np.arange(len(groups))
    panels = [("cdr", "CDR (mean over the steps)", 1.0),
              ("cdr_last", "CDR (last step)", 1.0), ("ee_bits_per_joule", "EE", 1.0),
              ("energy_j", "total energy (kJ)", 1e-3)]
    for ax, (metric, title, scale) in zip(axes, panels, strict=True):
        means, stds, points = [], [], []
        for g in groups:
            k = scale
            if metric == "ee_bits_per_joule" and normalised:
                ref = reference(groups, g.scenario)
                k = 1.0 / ref.mean(metric) if ref and ref.mean(metric) else float("nan")
            v = g.values(metric) * k
            means.append(float(np.mean(v)))
            stds.append(float(np.std(v, ddof=1)) if len(v) > 1 else 0.0)
            points.append(v)
        many = any(len(g.runs) > 1 for g in groups)
        ax.bar(xs, means, width=0.6, yerr=stds if many else None, capsize=4,
               color=[colour[g.approach] for g in groups], alpha=0.85)
        ax.set_xlim(-0.6, max(len(groups), 3) - 0.4)  # a lone bar is not a wall
        if many:  # each run a dot, over the bar (a lone run's is the bar's top)
            for x, v in zip(xs, points, strict=True):
                ax.plot(np.full(len(v), x), v, "o", color="k", markerfacecolor="white",
                        markersize=5, zorder=3)
        if metric == "ee_bits_per_joule":
            title = ("EE normalised to the DACEMAD-DDQN mean" if normalised
                     else "EE (bits/J; no DACEMAD-DDQN run to normalise to)")
        ax.set_title(title)
        ax.set_xticks(xs, labels, fontsize="small")
        ax.grid(True, axis="y", alpha=0.3)
    sources = sorted({SOURCE_TEXT[r.source] for r in runs})
    fig.suptitle(after_title(groups, sources))
    return _save(fig, path), normalised


def parse_shown(text: str | None) -> list[int] | None:
    """'10,250' -> [10, 250] (episodes counted from 1); None means first and last."""
    if text is None or not text.strip():
        return None
    try:
        out = [int(p) for p in text.split(",") if p.strip()]
    except ValueError:
        raise InputError(f"--episodes-shown: expected episode numbers like 10,250, "
                         f"got {text!r}") from None
    if not out or any(n < 1 for n in out):
        raise InputError(f"--episodes-shown: episodes are counted from 1, got {text!r}")
    return sorted(set(out))


def read_trajectories(path: Path, episodes: Iterable[int]) -> dict[int, np.ndarray]:
    """{episode index: (ticks, uavs, 2) positions} of trajectory.csv.gz, for `episodes`
    only (the file is in episode order, so reading stops after the last one)."""
    want = set(episodes)
    last = max(want)
    rows: dict[int, list[tuple[int, int, float, float]]] = {e: [] for e in want}
    f = path / "trajectory.csv.gz"
    if not f.is_file():
        raise InputError(f"{path} has no trajectory.csv.gz")
    try:
        with gzip.open(f, "rt", encoding="utf-8", newline="") as fh:
            fh.readline()  # header
            for line in fh:
                cut = line.find(",")
                ep = int(line[:cut])
                if ep > last:
                    break
                if ep in want:
                    _, t, j, x, y = line.split(",", 5)[:5]
                    rows[ep].append((int(t), int(j), float(x), float(y)))
    except (OSError, EOFError, ValueError) as e:
        # A run cut short leaves a truncated gzip stream: keep what was read.
        if not any(rows.values()):
            raise InputError(f"{f} cannot be read: {e}") from None
    out = {}
    for ep, rs in rows.items():
        if not rs:
            continue
        ticks = max(t for t, *_ in rs) + 1
        uavs = max(j for _, j, *_ in rs) + 1
        xy = np.full((ticks, uavs, 2), np.nan)
        for t, j, x, y in rs:
            xy[t, j] = (x, y)
        out[ep] = xy
    return out


_WORLD_HEAD = re.compile(rb'"episode":(\d+),"tick":(\d+)')


def users_from_recording(run_dir: Path, episode: int, steps: int,
                         snapshots: int = 4) -> np.ndarray | None:
    """Users of a few ticks of `episode` (0-based) from the recording's /world
    messages (`user_xy`), stacked; None when there is no recording or no users in it."""
    from zuav.run.recording import read_records, segments

    if not (found_segments := segments(run_dir)):
        return None
    ticks = sorted({round(i * steps / max(snapshots - 1, 1)) for i in range(snapshots)})
    found: dict[int, np.ndarray] = {}
    margin = 2_000_000_000  # 2 s around the episode's summaries: ordering across keys
    try:
        for seg in found_segments:
            ends = {int(json.loads(data)["episode"]): t
                    for _, t, data in read_records(seg, ["/episode"])}
            start = ends[episode - 1] - margin if episode - 1 in ends else None
            end = ends[episode] + margin if episode in ends else None
            for _, _, data in read_records(seg, ["/world"], start, end):
                head = _WORLD_HEAD.search(data, 0, 200)
                if head is None:
                    continue
                ep, t = int(head.group(1)), int(head.group(2))
                if ep > episode or len(found) == len(ticks):
                    break  # /world messages come in tick order
                if ep != episode or t not in ticks or t in found:
                    continue
                xy = json.loads(data).get("user_xy")
                if xy:
                    found[t] = np.asarray(xy, dtype=float).reshape(-1, 2)
    except Exception:  # noqa: BLE001 - an unreadable recording only costs the users
        return None
    if not found:
        return None
    return np.concatenate([found[t] for t in sorted(found)])


def users_for(run: Run, episode: int) -> tuple[np.ndarray | None, str]:
    """The users to draw under the trajectories of `episode`, and where they came from."""
    s = run.settings
    if s.scenario.name in registry.scenario_names(static=True):
        from zuav.scenarios import build_user_source

        try:
            src = build_user_source(s)
        except ZuavError:
            return None, "users file not found"
        try:
            return src.reset(episode).xy, f"{s.scenario.name} users from config.toml"
        finally:
            src.close()
    xy = users_from_recording(run.path, episode, s.run.steps)
    if xy is None:
        return None, "users not recorded (no recording.mcap)"
    return xy, "users of a few ticks, from recording.mcap"


def trajectory_figure(run: Run, shown: list[int], path: Path) -> Path:
    """The UAV paths of `run` at the episodes `shown` (counted from 1)."""
    trajectories = read_trajectories(run.path, [n - 1 for n in shown])
    s = run.settings
    w, h, alt = s.world.width, s.world.height, s.world.altitude
    fig = _figure(trajectory_size(len(shown)))
    colours = _colours(s.world.uavs)
    for row, n in enumerate(shown):
        xy = trajectories.get(n - 1)
        users, users_note = users_for(run, n - 1)
        ax3 = fig.add_subplot(len(shown), 2, 2 * row + 1, projection="3d")
        ax2 = fig.add_subplot(len(shown), 2, 2 * row + 2)
        if users is not None:
            ax3.scatter(users[:, 0], users[:, 1], np.zeros(len(users)), s=1.5, c="0.6",
                        alpha=0.4, depthshade=False, rasterized=True)
            ax2.scatter(users[:, 0], users[:, 1], s=1.5, c="0.6", alpha=0.4,
                        rasterized=True)
        if xy is not None:
            for j in range(xy.shape[1]):
                c = colours[j % len(colours)]
                px, py = xy[:, j, 0], xy[:, j, 1]
                pz = np.full(len(px), alt)
                ax3.plot(px, py, pz, color=c, linewidth=1.2)
                ax3.scatter([px[0]], [py[0]], [alt], color=c, marker="o", s=18)
                ax3.scatter([px[-1]], [py[-1]], [alt], color=c, marker="^", s=30)
                ax2.plot(px, py, color=c, linewidth=1.2)
                ax2.plot(px[0], py[0], "o", color=c, markersize=4)
                ax2.plot(px[-1], py[-1], "^", color=c, markersize=6)
        ax3.set_xlim(0, w)
        ax3.set_ylim(0, h)
        ax3.set_zlim(0, alt * 1.25)
        ax3.set_xlabel("x (m)")
        ax3.set_ylabel("y (m)")
        ax3.set_zlabel("h (m)")
        missing = "" if xy is not None else " - not in trajectory.csv.gz"
        ax3.set_title(f"episode {n}{missing}: 3-D", fontsize="medium")
        ax2.set_xlim(0, w)
        ax2.set_ylim(0, h)
        ax2.set_aspect("equal")
        ax2.set_xlabel("x (m)")
        ax2.set_ylabel("y (m)")
        ax2.set_title(f"episode {n}: top view (o take-off, ^ end; {users_note})",
                      fontsize="medium")
        ax2.grid(True, alpha=0.3)
    from matplotlib.lines import Line2D

    handles = [Line2D([], [], color=colours[j % len(colours)], linewidth=2, label=f"UAV {j}")
               for j in range(s.world.uavs)]
    fig.legend(handles=handles, loc="upper right", fontsize="small", title="colour",
               ncol=1 if s.world.uavs <= 12 else 2)
    fig.suptitle(f"UAV trajectories: {run.label}")
    return _save(fig, path)


# -- report.md -------------------------------------------------------------------------
def _pm(mean: float, std: float, fmt: str) -> str:
    return f"{mean:{fmt}} ± {std:{fmt}}"


def _pct(v: float | None) -> str:
    return "n/a" if v is None or not math.isfinite(v) else f"{v:+.1f} %"


def markdown(runs: list[Run], groups: list[Group], figures: list[Path]) -> str:
    lines = ["# zuav report", ""]
    sources = sorted({r.source_text() for r in runs})
    lines += [f"{len(runs)} run{'s' if len(runs) != 1 else ''}. After training means: "
              + "; ".join(sources) + ".", ""]
    lines += ["## After training, per approach", "",
              "Mean ± std over the runs (seeds) of each approach and scenario; each run's value "
              "is its mean over the after-training episodes. \"vs DACEMAD-DDQN\" is "
              "(approach - DACEMAD-DDQN) / DACEMAD-DDQN x 100 % of the means in the same "
              "scenario; \"paper\" is the paper's claim read the same way (DACEMAD-DDQN ahead "
              "by 21 % = -21 %).", ""]
    # Three tables of a few columns each, one row per approach and scenario in each: the
    # runs, the CDRs, EE and energy (one table of 18 columns does not fit a page).
    heads = [["approach", "scenario", "runs", "seeds", "after training"],
             ["approach", "scenario", "CDR", "CDR vs DACEMAD-DDQN", "CDR diff (points)",
              "CDR last step", "CDR last vs DACEMAD-DDQN", "CDR last diff (points)",
              "CDR paper"],
             ["approach", "scenario", "EE (bits/J)", "EE / DACEMAD-DDQN mean",
              "EE vs DACEMAD-DDQN", "EE paper", "energy (kJ)", "energy vs DACEMAD-DDQN"]]
    tables: list[list[str]] = [["| " + " | ".join(h) + " |", "|" + "---|" * len(h)]
                               for h in heads]
    for g in groups:
        ref = reference(groups, g.scenario)
        is_ref = ref is g
        cdr, ee, en = (g.mean(m) for m in METRICS)
        if ref is not None and ref.mean("ee_bits_per_joule"):
            k = 1.0 / ref.mean("ee_bits_per_joule")
            ee_norm = _pm(ee * k, g.std("ee_bits_per_joule") * k, ".3f")
        else:
            ee_norm = "n/a"

        def vs(metric: str, g: Group = g, ref: Group | None = ref) -> str:
            if ref is None:
                return "n/a"
            if ref is g:
                return "-"
            return _pct(percent_vs(g.mean(metric), ref.mean(metric)))

        def points(metric: str, g: Group = g, ref: Group | None = ref) -> str:
            if ref is None:
                return "n/a"
            if ref is g:
                return "-"
            d = points_vs(g.mean(metric), ref.mean(metric))
            return "n/a" if not math.isfinite(d) else f"{d:+.1f}"

        claim = PAPER_CLAIMS.get(g.approach, {})
        last = g.mean("cdr_last")
        key = [approach_name(g.approach), g.scenario]
        rows = [[str(len(g.runs)), ", ".join(str(r.seed) for r in g.runs), g.sources],
                [_pm(cdr, g.std("cdr"), ".4f"), vs("cdr"), points("cdr"),
                 _pm(last, g.std("cdr_last"), ".4f") if math.isfinite(last) else "n/a",
                 vs("cdr_last"), points("cdr_last"),
                 "-" if is_ref or "cdr" not in claim else _pct(claim["cdr"])],
                [_pm(ee, g.std("ee_bits_per_joule"), ".4g"), ee_norm,
                 vs("ee_bits_per_joule"),
                 "-" if is_ref or "ee" not in claim else _pct(claim["ee"]),
                 _pm(en / 1000, g.std("energy_j") / 1000, ".4g"), vs("energy_j")]]
        for t, row in zip(tables, rows, strict=True):
            t.append("| " + " | ".join(key + row) + " |")
    for t in tables:
        lines += [*t, ""]
    lines += ["The paper's claims come from its SUMO (Dublin city) scenario after 2000 "
              "training episodes; it also reports that MADDPG consumes the most energy and "
              "DACEMAD-DDQN the least. It does not say whether its CDR percentages are relative "
              "or in points of CDR; the authors' code computes them as mean(DACEMAD-DDQN) - "
              "mean(other), in points, from the last step's CDR over training episodes "
              "200-250 (AUTHORS-CODE.md): compare \"CDR last diff (points)\" with "
              "--after 201-250 to read them that way.", ""]
    lines += ["## Per run", "",
              "| run | label | episodes | after training | CDR | CDR last step | EE (bits/J) "
              "| energy (kJ) |",
              "|---|---|---|---|---|---|---|---|"]
    for r in runs:
        last = r.value("cdr_last")
        lines.append(f"| {r.path} | {r.label} | {len(r.episodes)} | {r.source_text()} | "
                     f"{r.value('cdr'):.4f} | "
                     f"{f'{last:.4f}' if math.isfinite(last) else 'n/a'} | "
                     f"{r.value('ee_bits_per_joule'):.4g} | "
                     f"{r.value('energy_j') / 1000:.4g} |")
    lines += ["", "## Figures", ""]
    lines += [f"- [{p.name}]({p.name})" for p in figures]
    return "\n".join(lines) + "\n"


@dataclass
class Report:
    """What `make_report` wrote."""

    markdown: Path
    figures: dict[str, tuple[float, float]]
    """File name -> figure size in inches (pixels: size x DPI)."""
    runs: list[Run]
    groups: list[Group]


def make_report(run_dirs: Iterable[str | Path], out: str | Path,
                episodes_shown: list[int] | None = None,
                after: str | tuple[int, int] = "auto") -> Report:
    """Write the figures and report.md of the runs into `out` (created if needed);
    `after` as `parse_after` returns it."""
    runs = load_runs(run_dirs, after)
    for r in runs:
        n = len(r.episodes)
        for k in episodes_shown or []:
            if k > n:
                raise InputError(f"--episodes-shown {k}: {r.path} has {n} episodes")
    out = Path(out)
    try:
        out.mkdir(parents=True, exist_ok=True)
    except OSError as e:
        raise InputError(f"cannot create {out}: {e}") from None
    groups = groups_of(runs)
    figures: dict[str, tuple[float, float]] = {}
    for metric in METRICS:
        p = curve_figure(runs, metric, out / CURVES[metric][0])
        figures[p.name] = CURVE_SIZE
    p, _ = after_figure(runs, groups, out / "after_training.png")
    figures[p.name] = AFTER_SIZE
    for i, r in enumerate(runs):
        shown = episodes_shown or sorted({1, len(r.episodes)})
        name = f"trajectories-{i:02d}-{r.approach}-{r.scenario}-s{r.seed}.png"
        p = trajectory_figure(r, shown, out / name)
        figures[p.name] = trajectory_size(len(shown))
    md = out / "report.md"
    md.write_text(markdown(runs, groups, [out / n for n in figures]), encoding="utf-8")
    return Report(md, figures, runs, groups)
