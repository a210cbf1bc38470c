"""The report's figures: curves over the episodes, the after-training bars, the
trajectories over the users (matplotlib, Agg)."""

from __future__ import annotations

import gzip
import json
import re
from collections.abc import Iterable
from pathlib import Path
from typing import Any

import numpy as np

from zuav import registry
from zuav.errors import InputError, ZuavError
from zuav.report.runs import (
    AFTER_SIZE,
    CURVE_SIZE,
    DPI,
    SOURCE_TEXT,
    Group,
    Run,
    _order_key,
    approach_name,
    reference,
    trajectory_size,
)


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
