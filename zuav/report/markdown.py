"""report.md, and `make_report`: the figures and the table of some runs, written."""

from __future__ import annotations

import math
from collections.abc import Iterable
from dataclasses import dataclass, field
from pathlib import Path

from zuav.errors import InputError
from zuav.report.figures import CURVES, after_figure, curve_figure, trajectory_figure
from zuav.report.runs import (
    AFTER_SIZE,
    CURVE_SIZE,
    METRICS,
    PAPER_CLAIMS,
    Group,
    Run,
    approach_name,
    caveats,
    groups_of,
    load_runs,
    percent_vs,
    points_vs,
    reference,
    trajectory_size,
)


# -- report.md -------------------------------------------------------------------------
def _pm(mean: float, std: float, fmt: str) -> str:
    return f"{mean:{fmt}} ± {std:{fmt}}"


def _pct(v: float | None) -> str:
    return "n/a" if v is None or not math.isfinite(v) else f"{v:+.1f} %"


def markdown(runs: list[Run], groups: list[Group], figures: list[Path],
             notes: list[str] | None = None) -> str:
    lines = ["# zuav report", ""]
    sources = sorted({r.source_text() for r in runs})
    lines += [f"{len(runs)} run{'s' if len(runs) != 1 else ''}. After training means: "
              + "; ".join(sources) + ".", ""]
    if notes:
        lines += ["**Caveats.**", "", *(f"- {n}" for n in notes), ""]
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
    notes: list[str] = field(default_factory=list)
    """The caveats (`caveats`), also at the top of report.md."""


TRAJECTORIES_GLOB = "trajectories-[0-9][0-9]-*.png"
"""The names of the trajectory figures a report writes, one per run."""


def make_report(run_dirs: Iterable[str | Path], out: str | Path,
                episodes_shown: list[int] | None = None,
                after: str | tuple[int, int] = "auto") -> Report:
    """Write the figures and report.md of the runs into `out` (created if needed; an
    earlier report's files there are replaced, its trajectory figures of other runs
    removed, any other file left); `after` as `parse_after` returns it."""
    runs, left_out = load_runs(run_dirs, after)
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
    # A report made here before, of other runs, left trajectory figures of runs this one
    # has not: they would sit beside it as if they were of it.
    for old in out.glob(TRAJECTORIES_GLOB):
        if old.name not in figures:
            old.unlink(missing_ok=True)
    md = out / "report.md"
    notes = left_out + caveats(runs, groups)
    md.write_text(markdown(runs, groups, [out / n for n in figures], notes), encoding="utf-8")
    return Report(md, figures, runs, groups, notes)
