"""The ablation: which mechanism makes DACEMAD-DDQN win or lose.

    python scripts/ablation.py --out results/ablation --jobs 2          # the study
    python scripts/ablation.py --scale smoke --out /tmp/abl --jobs 2    # every code path
    python scripts/ablation.py --time --out results/ablation-time       # measure the scale
    python scripts/ablation.py --out results/ablation --report-only     # report what is done

Variants, each a list of settings over a preset (`zuav --preset`):

    paper             the paper's text (zuav's defaults)
    authors           the mechanisms of the authors' code (AUTHORS-CODE.md)
    paper+<m>         paper with the one authors mechanism <m> switched on
    authors-<m>       authors with <m> switched off (its paper value)

for every mechanism <m> of `MECHANISMS`. Each variant trains DACEMAD-DDQN, CMAD-DDQN and
MAD-DDQN (MADDPG under the two presets only) with `zuav sim`, on the SUMO city and the
static clusters layout, for every seed. A variant that does not change an approach's
settings (a reward mechanism and MAD-DDQN, say) is not trained again: its numbers are
the base preset's run (the summary says "= paper" / "= authors").

After training, each run's numbers are its last 20 % of training episodes (the authors'
episodes 200-250 of 250; `zuav report --after A-B`). The script writes one `zuav report`
per scenario and variant (OUT/report/<scenario>/<variant>/) and OUT/ablation.md: per
scenario, variant and approach the mean ± std over seeds of both CDRs (mean over the
steps, last step), EE and energy, and DACEMAD-DDQN's lead over the best other approach
in points of CDR.

The SUMO city costs most of a run (SUMO's warm-up and steps, docs/performance.md), and
its traffic is a pure function of (seed, episode, tick) and the scenario settings, never
of the UAVs: so the city's vehicles are recorded once per seed and traffic (`zuav trace
record` into ``OUT/traces/<city-sSEED-KEY>/``, KEY the `source_key` of the settings the
traffic depends on) and every city run with that key replays them (``--set
scenario.trace=DIR``) instead of running SUMO again. The replay gives the same users at
the same positions (float64, bit for bit), so the same episodes.jsonl as a live run
(tests/test_ablation.py); `--live-sumo` runs SUMO in every run instead.

Scales (`--scale`): ``ablation`` (100 episodes x 50 steps, batch 64, an update every 4
steps: 8,906 CPU s measured, 74 minutes on 2 cores, docs/performance.md section 4),
``before`` (the first 10 of 250 episodes at the authors' cap of 2101 steps, no update:
their files' episodes 1-10), ``learn`` (20 episodes at that cap, batch 128, an update
every 4 steps), ``paper`` (MODEL.md's 250 x 1500, for bigger machines) and ``smoke`` (a
few ticks).

Every recording and every run is a plain `zuav` command executed by zuav.study, as
scripts/reproduce.py's are: `--jobs` at a time in a local pool, or one Ray task each on
a cluster (`--ray auto|ADDRESS`; OUT on a filesystem the workers share, or
`--ray-collect`, which then runs SUMO in every city run); a run directory already
complete is kept and one whose `zuav sim` stopped short is resumed, so an interrupted
ablation continues where it stopped (`--fresh` starts over); a failed run is tried
again `--retries` times; OUT/traces.json and OUT/study.json hold every recording's
and run's status, attempts and CPU time, and the ETA.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from zuav import study
from zuav.study import RunSpec

APPROACHES = ("dacemad", "damad", "cmad", "mad", "maddpg")
PRESET_ONLY = ("maddpg",)
"""Approaches trained under the two presets only, not under each single-mechanism variant."""
SCENARIOS = ("city", "clusters")
DQN = ("dacemad", "damad", "cmad", "mad")
GOAL = ("dacemad", "damad")
"""The approaches with the dense goal (DAMAD-DDQN: DACEMAD-DDQN without communication)."""
BASELINES = ("cmad", "mad", "maddpg")
"""The paper's baselines: DACEMAD-DDQN's lead is over the best of these."""


@dataclass(frozen=True)
class Mechanism:
    """One mechanism of the authors' code: its settings in `paper` and in `authors`."""

    what: str
    affects: tuple[str, ...]
    paper: dict[str, str]
    authors: dict[str, str]


MECHANISMS: dict[str, Mechanism] = {
    "coop_zero": Mechanism(
        "an unchanged neighbourhood total gives 0, not -C_o/C_o*", ("dacemad", "cmad"),
        {"reward.coop_unchanged": '"negative"'}, {"reward.coop_unchanged": '"zero"'}),
    "own_sign": Mechanism(
        "the own term is +1/0/-1, not +-C_j/C_j*", GOAL,
        {"reward.own_term": '"ratio"'}, {"reward.own_term": '"sign"'}),
    "bests_before": Mechanism(
        "bests updated before the reward, ratios (C+1)/(C*+1)", GOAL,
        {"reward.bests": '"after"'}, {"reward.bests": '"before"'}),
    "nearest": Mechanism(
        "C_o is the K nearest others, no range, no C_o*", ("dacemad", "cmad"),
        {"reward.neighbourhood": '"range"', "neighbours.comm_range": "1000.0"},
        {"reward.neighbourhood": '"nearest"', "neighbours.comm_range": "4300.0"}),
    "goal": Mechanism(
        "the dense goal: 150 and terminal within 40 m of (x*, y*), hover after 7 hits, "
        "the episode ends once all reached it", GOAL,
        {"goal.enabled": "false"}, {"goal.enabled": "true"}),
    "strict": Mechanism(
        "the goal square is open, |x - x*| < 40 (3 x 3 lattice cells, not 5 x 5)", GOAL,
        {"goal.strict": "false"}, {"goal.strict": "true"}),
    "end_at_hit": Mechanism(
        "the episode ends at the step of the last first hit, not one step later", GOAL,
        {"goal.end_at": '"next"'}, {"goal.end_at": '"hit"'}),
    "lock": Mechanism(
        "the hover lock: a UAV hovers for the rest of the episode after 7 goal hits", GOAL,
        {"goal.hover_after": "0"}, {"goal.hover_after": "7"}),
    "pre_move": Mechanism(
        "an unstored random move starts every episode", APPROACHES,
        {"world.pre_move": "false"}, {"world.pre_move": "true"}),
    "box_reflect": Mechanism(
        "the UAVs kept within [100, 990] x [100, 900] m, reflecting off its border", APPROACHES,
        {"world.box": "[]", "world.border": '"clip"'},
        {"world.box": "[0.1, 0.1, 0.99, 0.9]", "world.border": '"reflect"'}),
    "energy_fixed": Mechanism(
        "their runs' energy constants (a move 2603.948 J, a hover 1.75 J)", APPROACHES,
        {"energy.move_j": "0.0", "energy.hover_j": "0.0", "energy.battery_mah": "16000.0"},
        {"energy.move_j": "2603.948", "energy.hover_j": "1.75",
         "energy.battery_mah": "100000.0"}),
    "energy_running": Mechanism(
        "omega from the episode's running energy figures", DQN,
        {"reward.energy_term": '"step"'}, {"reward.energy_term": '"running"'}),
    "start_c": Mechanism(
        "the first reward of an episode compares C_j with an old C of 50", DQN,
        {"reward.start_c": "-1"}, {"reward.start_c": "50"}),
    "area_disc": Mechanism(
        "1 km area and the 180 m coverage disc (MADDPG's too)", APPROACHES,
        {"world.width": "3000.0", "world.height": "3000.0", "radio.coverage": '"sinr"',
         "radio.coverage_radius": "0.0", "scenario.fit": '"bbox"'},
        {"world.width": "1000.0", "world.height": "1000.0", "radio.coverage": '"disc"',
         "radio.coverage_radius": "180.0", "scenario.fit": '"scale"'}),
    "trace_replay": Mechanism(
        "the same SUMO trace replayed every episode", APPROACHES,
        {"scenario.traffic": '"fresh"'}, {"scenario.traffic": '"replay"'}),
    "takeoff": Mechanism(
        "their ten fixed take-off positions (470 m x 540 m of the 1 km area)", APPROACHES,
        {"world.takeoff_layout": '"spread"'}, {"world.takeoff_layout": '"authors"'}),
    "energy_plus": Mechanism(
        "the induced-power term with the printed '+'", APPROACHES,
        {"energy.induced_sign": '"minus"'}, {"energy.induced_sign": '"plus"'}),
    "learner": Mechanism(
        "RMSprop eps 0.01 and greedy actions from the target network", DQN,
        {"agent.rmsprop_eps": "1e-8", "agent.greedy_net": '"online"'},
        {"agent.rmsprop_eps": "0.01", "agent.greedy_net": '"target"'}),
}
"""Each authors mechanism, as zuav settings (the SUMO city is scaled into the 1 km area by
scenario.fit; static layouts are drawn in it)."""


@dataclass(frozen=True)
class Scale:
    episodes: int
    steps: int
    batch: int
    target_update: int
    train_every: int
    sumo_warmup: float
    seeds: int
    extra: tuple[str, ...] = ()
    """More settings of the scale."""
    window: tuple[int, int] | None = None
    """The episodes (from 1) a run's numbers are read from; None: the last 20 %."""

    def sets(self) -> list[str]:
        return [f"agent.batch_size={self.batch}", f"agent.target_update={self.target_update}",
                f"agent.train_every={self.train_every}",
                f"scenario.sumo_warmup={self.sumo_warmup}", *self.extra]


SCALES = {
    # Chosen by measurement (docs/performance.md): epsilon decays over 100 episodes.
    "ablation": Scale(100, 50, 64, 100, 4, 120.0, 3),
    "paper": Scale(250, 1500, 1024, 1000, 1, 600.0, 3),
    "smoke": Scale(2, 8, 8, 10, 1, 5.0, 1),
    # Before learning: the first 10 of 250 episodes at the authors' cap (2101 steps),
    # epsilon as in a 250-episode run (1 -> 0.96), and no update (a batch no buffer of
    # 10 episodes fills): what the authors' files show for episodes 1-10.
    "before": Scale(10, 2101, 100000, 1000, 1, 600.0, 3,
                    ("agent.buffer_size=100000", "agent.eps_episodes=250"), (1, 10)),
    # Learning at the authors' cap, as much as 2 cores hold in an hour: 20 episodes of
    # up to 2101 steps, epsilon over the 20, batch 128, an update every 4 steps.
    "learn": Scale(20, 2101, 128, 250, 4, 600.0, 2),
}
SMOKE_SETS = ["world.uavs=3", "scenario.users=60", "agent.hidden=[16]",
              "agent.buffer_size=64"]
"""What --scale smoke adds: a tiny fleet, so that a test runs every code path quickly."""


@dataclass
class Job:
    scenario: str
    variant: str
    approach: str
    seed: int
    preset: str
    sets: dict[str, str] = field(default_factory=dict)
    alias: str | None = None
    """The variant whose run stands for this one (the settings are the same)."""

    @property
    def name(self) -> str:
        return f"{self.scenario}-{self.variant}-{self.approach}-s{self.seed}"

    def run_name(self) -> str:
        return (f"{self.scenario}-{self.alias}-{self.approach}-s{self.seed}"
                if self.alias else self.name)


def variants(mechanisms: list[str], sides: str = "both",
             presets: tuple[str, ...] = ("paper", "authors"),
             ) -> list[tuple[str, str, dict[str, str], str | None]]:
    """(name, preset, sets, mechanism) of every variant: the presets, and each mechanism
    switched on in paper (`sides` "on" or "both") and off in authors ("off" or "both")."""
    out: list[tuple[str, str, dict[str, str], str | None]] = [
        (p, p, {}, None) for p in presets]
    if sides in ("on", "both"):
        out += [(f"paper+{m}", "paper", MECHANISMS[m].authors, m) for m in mechanisms]
    if sides in ("off", "both"):
        out += [(f"authors-{m}", "authors", MECHANISMS[m].paper, m) for m in mechanisms]
    return out


def plan(scenarios: list[str], approaches: list[str], mechanisms: list[str],
         seeds: range, sides: str = "both",
         variant_approaches: tuple[str, ...] | None = None,
         presets: tuple[str, ...] = ("paper", "authors")) -> list[Job]:
    """Every run; `variant_approaches` (default: all but MADDPG) are the approaches trained
    under the single-mechanism variants that change them, the others under the presets
    only (a variant that does not change an approach's settings reuses the preset's run,
    whichever approach)."""
    jobs = []
    for seed in seeds:
        for sc in scenarios:
            for name, preset, sets, mech in variants(mechanisms, sides, presets):
                for ap in approaches:
                    if mech is not None and ap in PRESET_ONLY:
                        continue
                    alias = None
                    if mech is not None and ap not in MECHANISMS[mech].affects:
                        alias = preset  # the same settings in effect: the preset's run
                    elif mech is not None and variant_approaches is not None \
                            and ap not in variant_approaches:
                        continue
                    jobs.append(Job(sc, name, ap, seed, preset, dict(sets), alias))
    return jobs


def zuav_args(job: Job, scale: Scale, out: Path | str, smoke: bool) -> list[str]:
    args = ["sim", "--out", str(out), "--quiet", "--preset", job.preset,
            "--approach", job.approach, "--scenario", job.scenario, "--seed", str(job.seed),
            "--episodes", str(scale.episodes), "--steps", str(scale.steps)]
    for s in [*scale.sets(), *(SMOKE_SETS if smoke else []),
              *(f"{k}={v}" for k, v in job.sets.items())]:
        args += ["--set", s]
    return args


def settings_of(args: list[str]):
    """The resolved settings of a `zuav sim` command line (without the "sim")."""
    from zuav.cli import cli
    from zuav.resolve import resolve_settings

    ctx = cli.commands["sim"].make_context("sim", list(args))
    return resolve_settings(**ctx.params)


def source_key(settings) -> str:
    """What a run's users depend on (`zuav.scenarios.trace.source_key`): runs with the
    same key see the same users, and replay one trace."""
    from zuav.scenarios.trace import source_key as key

    return key(settings)


def cost(job: Job, scale: Scale) -> float:
    """A run's weight in the study's ETA: its steps, MADDPG's two networks twice."""
    return scale.episodes * scale.steps * (2.0 if job.approach == "maddpg" else 1.0)


def run_spec(job: Job, scale: Scale, smoke: bool, trace: Path | None = None,
             memory_mb: int = 1536) -> RunSpec:
    """A job as a plain `zuav sim` run of the study; with `trace`, its users replayed
    from that recorded trace (`scenario.trace`)."""
    args = zuav_args(job, scale, "{out}", smoke)
    if trace is not None:
        args += ["--set", f"scenario.trace={json.dumps(str(trace.resolve()))}"]
    return RunSpec(job.name, (tuple(args),), cost=cost(job, scale), memory_mb=memory_mb)


def trace_spec(job: Job, scale: Scale, smoke: bool, folder: Path,
               memory_mb: int = 1536) -> RunSpec:
    """The recording of `folder` (`zuav trace record`, with the job's `zuav sim` options)
    as a run of the study, done when its trace.json says complete."""
    from zuav.scenarios.trace import TRACE_FILE

    args = ["trace", "record", *zuav_args(job, scale, "{out}", smoke)[1:]]
    return RunSpec(folder.name, (tuple(args),), cost=scale.episodes * scale.steps,
                   memory_mb=memory_mb, marker=TRACE_FILE)


def trace_dirs(jobs: list[Job], scale: Scale, out: Path, smoke: bool) -> dict[str, Path]:
    """The trace folder of every city job that trains: one per `source_key`, so that a
    variant that changes the traffic (scenario.traffic, scenario.fit) gets its own."""
    dirs = {}
    for j in jobs:
        if j.scenario == "city" and not j.alias:
            key = source_key(settings_of(zuav_args(j, scale, out / "unused", smoke)[1:]))
            dirs[j.name] = out / "traces" / f"{j.scenario}-s{j.seed}-{key}"
    return dirs


def adopt_old_trace(folder: Path, job: Job, scale: Scale, smoke: bool) -> bool:
    """A trace the script recorded before `zuav trace record` existed (key.txt, then one
    .npz per episode, no trace.json): given its trace.json when every episode is there and
    its key is the job's, so that it is kept, not recorded again."""
    from zuav.run.files import write_atomic
    from zuav.scenarios.trace import FORMAT, TRACE_FILE, made_for

    if (folder / TRACE_FILE).exists() or not (folder / "key.txt").is_file():
        return False
    settings = settings_of(zuav_args(job, scale, folder / "unused", smoke)[1:])
    key = source_key(settings)
    if (folder / "key.txt").read_text().strip() != key or not all(
            (folder / f"{ep}.npz").is_file() for ep in range(settings.run.episodes)):
        return False
    write_atomic(folder / TRACE_FILE, json.dumps(
        {"status": "complete", "format": FORMAT, "key": key,
         "episodes": settings.run.episodes, "steps": settings.run.steps,
         "adopted": "recorded by scripts/ablation.py before zuav trace record",
         "made_for": made_for(settings)}, indent=1) + "\n")
    return True


def trace_specs(jobs: list[Job], scale: Scale, smoke: bool, dirs: dict[str, Path],
                memory_mb: int = 1536) -> list[RunSpec]:
    """One recording per folder of `dirs` (an old script's complete trace is adopted)."""
    want: dict[Path, Job] = {}
    for j in jobs:
        if j.name in dirs:
            want.setdefault(dirs[j.name], j)
    specs = []
    for d, j in want.items():
        if adopt_old_trace(d, j, scale, smoke):
            print(f"trace {d.name}: recorded by an earlier version of this script, kept",
                  flush=True)
        specs.append(trace_spec(j, scale, smoke, d, memory_mb))
    return specs


def run_phase(specs: list[RunSpec], out: Path, executor: study.Executor, retries: int,
              fresh: bool, **where) -> int:
    """One study (traces, or runs) through zuav.study; the number of runs that failed."""
    if not specs:
        return 0
    done = study.run_study(specs, out, executor, retries=retries, fresh=fresh, **where)
    return done.counts()["failed"]


def after_range(episodes: int) -> tuple[int, int]:
    """The last 20 % of training, counted from 1 (200-250 of 250 is 201-250)."""
    return (episodes - max(1, math.ceil(0.2 * episodes)) + 1, episodes)


def summarise(jobs: list[Job], runs: Path, out: Path, scale: Scale,
              every_report: bool = True) -> Path:
    """OUT/report/<scenario>/<variant>/ (only the two presets' without `every_report`)
    and OUT/ablation.md."""
    from zuav.report import approach_name, load_run, make_report

    rng = scale.window or after_range(scale.episodes)
    cell: dict[tuple[str, str, str], dict[str, tuple[float, float, int]]] = {}
    for sc in dict.fromkeys(j.scenario for j in jobs):
        for var in dict.fromkeys(j.variant for j in jobs):
            group = [j for j in jobs if j.scenario == sc and j.variant == var]
            if not group:
                continue
            dirs = [runs / j.run_name() for j in group]
            if every_report or var in ("paper", "authors"):
                make_report(dirs, out / "report" / sc / var, after=rng)
            for ap in dict.fromkeys(j.approach for j in group):
                mine = [runs / j.run_name() for j in group if j.approach == ap]
                vals = [load_run(d, rng) for d in mine]
                first = [load_run(d, (1, min(10, scale.episodes))) for d in mine]
                stats = {}
                for m in ("cdr", "cdr_last", "ee_bits_per_joule", "energy_j", "steps"):
                    v = [r.value(m) for r in vals]
                    stats[m] = (sum(v) / len(v), float(_std(v)), len(v))
                v = [r.value("cdr") for r in first]
                stats["cdr_first"] = (sum(v) / len(v), float(_std(v)), len(v))
                cell[(sc, var, ap)] = stats
    read = ("before learning: no update is made" if scale.window
            else "after training: the last 20 %")
    lines = ["# Ablation: which mechanism carries DACEMAD-DDQN's lead", "",
             f"Scale: {scale}. The numbers are of training episodes {rng[0]}-{rng[1]} "
             f"({read}). Mean ± std over seeds. \"lead\" is DACEMAD-DDQN's CDR minus "
             "the best other approach's, in points (the authors' way of computing 21/33/18 "
             "%), for the mean-over-steps CDR and the last-step CDR. \"steps\" is the mean "
             "episode length (the dense goal can end an episode early); \"CDR, episodes "
             "1-10\" is the first ten training episodes (epsilon near 1: before learning). "
             "\"seeds\" is how many seeds the cell has.", ""]
    for m, mech in MECHANISMS.items():
        lines.append(f"- `{m}`: {mech.what}")
    lines.append("")
    for sc in dict.fromkeys(j.scenario for j in jobs):
        lines += [f"## {sc}", "", "| variant | approach | CDR | CDR last step | EE (bits/J) "
                  "| energy (kJ) | steps | CDR, episodes 1-10 | seeds | run |",
                  "|---|---|---|---|---|---|---|---|---|---|"]
        leads = []
        for var in dict.fromkeys(j.variant for j in jobs):
            aps = [j for j in jobs if j.scenario == sc and j.variant == var and j.seed ==
                   min(x.seed for x in jobs)]
            aps = [j for j in aps if (sc, var, j.approach) in cell]
            for j in aps:
                st = cell[(sc, var, j.approach)]
                lines.append(
                    f"| {var} | {approach_name(j.approach)} | {_pm(st['cdr'])} | "
                    f"{_pm(st['cdr_last'])} | {_pm(st['ee_bits_per_joule'], '.4g')} | "
                    f"{_pm(st['energy_j'], '.4g', 1e-3)} | {st['steps'][0]:.1f} | "
                    f"{_pm(st['cdr_first'], '.3f')} | {st['cdr'][2]} | "
                    f"{'= ' + j.alias if j.alias else 'trained'} |")
            own = cell.get((sc, var, "dacemad"))
            others = [cell[(sc, var, j.approach)] for j in aps if j.approach in BASELINES]
            damad = cell.get((sc, var, "damad"))
            if own and (others or damad):
                leads.append((var, *[100 * (own[m][0] - max(o[m][0] for o in others))
                                     if others else math.nan for m in ("cdr", "cdr_last")],
                              100 * (own["cdr_last"][0] - damad["cdr_last"][0])
                              if damad else math.nan))
        lines += ["", "| variant | DACEMAD-DDQN lead over the best baseline, CDR (points) | "
                  "lead, CDR last step (points) | DACEMAD - DAMAD, CDR last step (points) |",
                  "|---|---|---|---|"]
        lines += [f"| {v} | {a:+.1f} | {b:+.1f} | {c:+.1f} |" for v, a, b, c in leads]
        lines.append("")
    lines += lead_spread(jobs, runs, out, rng)
    path = out / "ablation.md"
    path.write_text("\n".join(lines) + "\n", encoding="utf-8")
    return path


def lead_spread(jobs: list[Job], runs: Path, out: Path, rng: tuple[int, int]) -> list[str]:
    """Per scenario and variant, DACEMAD-DDQN's lead (last-step CDR) over the best
    baseline and over DAMAD-DDQN seed by seed, its mean and spread, and the figures:
    the leads as bars (OUT/<scenario>-leads.png), and, under the authors preset, the
    episode length and the last-step CDR over episodes per approach
    (OUT/<scenario>-authors-steps.png, -cdr_last.png)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from zuav.report import approach_name, load_run

    lines = ["## The leads seed by seed (last-step CDR, points; mean ± std over seeds)", "",
             "| scenario | variant | over the best baseline | over DAMAD-DDQN | seeds |",
             "|---|---|---|---|---|"]
    for sc in dict.fromkeys(j.scenario for j in jobs):
        bars: list[tuple[str, float, float, float, float]] = []
        for var in dict.fromkeys(j.variant for j in jobs):
            group = [j for j in jobs if j.scenario == sc and j.variant == var]
            over_base, over_damad = [], []
            for seed in sorted({j.seed for j in group}):
                got = {j.approach: load_run(runs / j.run_name(), rng).value("cdr_last")
                       for j in group if j.seed == seed}
                if "dacemad" not in got:
                    continue
                base = [got[a] for a in BASELINES if a in got]
                if base:
                    over_base.append(100 * (got["dacemad"] - max(base)))
                if "damad" in got:
                    over_damad.append(100 * (got["dacemad"] - got["damad"]))
            if not (over_base or over_damad):
                continue
            mb, sb = _mean(over_base), _std(over_base)
            md, sd = _mean(over_damad), _std(over_damad)
            bars.append((var, mb, sb, md, sd))
            lines.append(f"| {sc} | {var} | {_signed(mb, sb)} | {_signed(md, sd)} | "
                         f"{max(len(over_base), len(over_damad))} |")
        if bars:
            fig, ax = plt.subplots(figsize=(8, 0.45 * len(bars) + 1.5))
            y = np.arange(len(bars))
            ax.barh(y - 0.2, [b[1] for b in bars], 0.4, xerr=[b[2] for b in bars],
                    label="over the best baseline")
            ax.barh(y + 0.2, [0 if math.isnan(b[3]) else b[3] for b in bars], 0.4,
                    xerr=[0 if math.isnan(b[4]) else b[4] for b in bars],
                    label="over DAMAD-DDQN")
            ax.set_yticks(y, [b[0] for b in bars])
            ax.axvline(0, color="k", lw=0.8)
            ax.set_xlabel("DACEMAD-DDQN's lead, last-step CDR (points)")
            ax.set_title(f"{sc}: the lead per variant (episodes {rng[0]}-{rng[1]})")
            ax.legend(loc="lower right", fontsize=8)
            fig.tight_layout()
            fig.savefig(out / f"{sc}-leads.png", dpi=110)
            plt.close(fig)
        authors = [j for j in jobs if j.scenario == sc and j.variant == "authors"]
        for metric, label in (("steps", "episode length (steps)"),
                              ("cdr_last", "last-step CDR")):
            fig, ax = plt.subplots(figsize=(7, 4))
            for ap in dict.fromkeys(j.approach for j in authors):
                curves = [load_run(runs / j.run_name()).curve(metric) for j in authors
                          if j.approach == ap]
                n = min(len(c[0]) for c in curves)
                ax.plot(curves[0][0][:n], np.mean([c[1][:n] for c in curves], axis=0),
                        marker="o", label=approach_name(ap))
            ax.set_xlabel("episode")
            ax.set_ylabel(label)
            ax.set_title(f"{sc}, authors preset: {label} (mean over seeds)")
            ax.legend(fontsize=8)
            fig.tight_layout()
            fig.savefig(out / f"{sc}-authors-{metric}.png", dpi=110)
            plt.close(fig)
    return lines + [""]


def _signed(mean: float, sd: float) -> str:
    return "n/a" if math.isnan(mean) else f"{mean:+.1f} ± {sd:.1f}"


def _mean(v: list[float]) -> float:
    return sum(v) / len(v) if v else math.nan


def _std(v: list[float]) -> float:
    if len(v) < 2:
        return 0.0
    mean = sum(v) / len(v)
    return math.sqrt(sum((x - mean) ** 2 for x in v) / (len(v) - 1))


def _pm(st: tuple[float, float, int], fmt: str = ".4f", k: float = 1.0) -> str:
    mean, sd, _ = st
    return "n/a" if not math.isfinite(mean) else f"{mean * k:{fmt}} ± {sd * k:{fmt}}"


def measure(scale: Scale, scenarios: list[str], approaches: list[str], out: Path,
            episodes: int, total_jobs: list[Job], executor: study.Executor, live: bool,
            retries: int) -> dict:
    """Time one run per (scenario, approach) of `episodes` episodes at the scale, as the
    study runs them (zuav.study: a process per run), and extrapolate the whole ablation's
    CPU time and wall time (with the city's trace recorded once per seed and traffic unless
    `live`). A run's CPU time is its process's start-up (measured by a run of one step)
    plus its episodes."""
    probe = Scale(episodes, scale.steps, scale.batch, scale.target_update, scale.train_every,
                  scale.sumo_warmup, 1)
    root = out / "time"
    trace = root / "traces" / "city-trace"
    specs = []
    if "city" in scenarios and not live:
        specs = [trace_spec(Job("city", "paper", "hover", 0, "paper"), probe, False, trace)]
        run_phase(specs, root, executor, retries, True, runs_dir="traces",
                  study_file="traces.json")
    one_step = Scale(1, 1, scale.batch, scale.target_update, scale.train_every, 0.0, 1)
    specs = [RunSpec("start-up", (tuple(zuav_args(Job("clusters", "paper", "dacemad", 0,
                                                      "paper"), one_step, "{out}", False)),))]
    for sc in scenarios:
        for ap in approaches:
            specs.append(run_spec(Job(sc, "paper", ap, 0, "paper"), probe, False,
                                  trace if sc == "city" and not live else None))
    if run_phase(specs, root, executor, retries, True):
        raise SystemExit(f"a probe failed: see {root / study.STUDY_FILE}")
    runs = study.read_study(root)["runs"]
    start = float(runs.pop("start-up")["cpu_s"])
    per_episode: dict[str, dict[str, float]] = {}
    for name, r in runs.items():
        sc, _, ap, _ = name.split("-")
        per_episode.setdefault(sc, {})[ap] = round((r["cpu_s"] - start) / episodes, 3)
        print(f"{sc} {ap}: {per_episode[sc][ap]:.2f} CPU s per episode "
              f"({r['seconds'] / episodes:.2f} s wall)", flush=True)
    trace_cpu = 0.0
    if "city" in scenarios and not live:
        trace_cpu = study.read_study(root, "traces.json")["runs"][trace.name]["cpu_s"] / episodes
        print(f"city trace: {trace_cpu:.2f} CPU s per episode", flush=True)
    trained = [j for j in total_jobs if not j.alias]
    cpu_total = sum(start + per_episode[j.scenario][j.approach] * scale.episodes
                    for j in trained)
    traces = (len(set(trace_dirs(total_jobs, scale, out, False).values()))
              if trace_cpu else 0)
    cpu_total += traces * trace_cpu * scale.episodes
    n = executor.jobs or os.cpu_count() or 1
    result = {"scale": scale.__dict__, "probe_episodes": episodes,
              "start_up_cpu_s": start, "cpu_s_per_episode": per_episode,
              "trace_cpu_s_per_episode": round(trace_cpu, 3),
              "traces": traces, "runs": len(trained),
              "cpu_s_total": round(cpu_total), "core_hours": round(cpu_total / 3600, 2),
              f"wall_min_at_{n}_cores": round(cpu_total / n / 60, 1)}
    print(json.dumps(result, indent=1), flush=True)
    return result


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0],
                                formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--scale", choices=sorted(SCALES), default="ablation")
    p.add_argument("--out", type=Path, default=None,
                   help="output directory (default: results/ablation-<scale>)")
    p.add_argument("--seeds", type=int, default=None, help="seeds 0..N-1 (default: the scale's)")
    p.add_argument("--approaches", default=",".join(APPROACHES))
    p.add_argument("--scenarios", default=",".join(SCENARIOS))
    p.add_argument("--mechanisms", default=",".join(MECHANISMS))
    p.add_argument("--sides", choices=("both", "off", "on"), default="both",
                   help="the single-mechanism variants: each switched off in authors "
                        "(off), on in paper (on), or both")
    p.add_argument("--presets", default="paper,authors",
                   help="the presets whose runs are trained, each with every approach")
    p.add_argument("--variant-approaches", default="",
                   help="approaches trained under the single-mechanism variants (default: "
                        "all but MADDPG); the others run under the two presets only")
    p.add_argument("--live-sumo", action="store_true",
                   help="run SUMO in every city run instead of replaying one trace per seed "
                        "and traffic (implied by --ray-collect: the workers share no traces)")
    p.add_argument("--time", type=int, nargs="?", const=5, default=None, metavar="EPISODES",
                   help="only measure: one run of EPISODES (default 5) episodes per scenario "
                        "and approach, and the whole ablation's time extrapolated from them")
    p.add_argument("--report-only", action="store_true",
                   help="train nothing: report the runs already complete (an ablation "
                        "stopped part-way; each cell says how many seeds it has), "
                        "with the figures of the two presets only")
    study.add_arguments(p)
    a = p.parse_args()
    executor = study.executor_from_args(p, a)
    scale = SCALES[a.scale]
    chosen = {}
    for name, text, known in (("approach", a.approaches, APPROACHES),
                              ("scenario", a.scenarios, SCENARIOS),
                              ("mechanism", a.mechanisms, tuple(MECHANISMS))):
        given = [x for x in text.split(",") if x]
        bad = sorted(set(given) - set(known))
        if bad or (not given and name != "mechanism"):
            p.error(f"unknown {name} {', '.join(bad) or '(none)'}; "
                    f"choose from {', '.join(known)}")
        chosen[name] = given
    live = a.live_sumo or executor.files == "collect"
    if live and not a.live_sumo and "city" in chosen["scenario"]:
        print("--ray-collect: the workers share no recorded traces, so every city run "
              "runs SUMO itself (--live-sumo)", flush=True)
    seeds = range(a.seeds if a.seeds is not None else scale.seeds)
    out = a.out or Path("results") / f"ablation-{a.scale}"
    runs = out / "runs"
    va = tuple(x for x in a.variant_approaches.split(",") if x) or None
    presets = tuple(x for x in a.presets.split(",") if x)
    if not presets or set(presets) - {"paper", "authors"}:
        p.error(f"--presets {a.presets!r}: choose paper, authors or both")
    if "authors" not in presets and a.sides != "on" and chosen["mechanism"]:
        p.error("--sides off/both needs the authors preset (the variants alias its runs)")
    if "paper" not in presets and a.sides != "off" and chosen["mechanism"]:
        p.error("--sides on/both needs the paper preset (the variants alias its runs)")
    jobs = plan(chosen["scenario"], chosen["approach"], chosen["mechanism"], seeds, a.sides,
                va, presets)
    if a.report_only:
        done = [j for j in jobs if study.complete(runs / j.run_name())]
        if not done:
            p.error(f"--report-only: no complete run under {runs}")
        md = summarise(done, runs, out, scale, every_report=False)
        print(f"{len(done)} of {len(jobs)} runs complete: {md}")
        return 0
    try:
        if a.time is not None:
            res = measure(scale, chosen["scenario"], chosen["approach"], out, a.time, jobs,
                          executor, live, a.retries)
            (out / "time.json").write_text(json.dumps(res, indent=1) + "\n")
            return 0
        print(f"ablation at scale {a.scale} ({scale}): {len(jobs)} runs, "
              f"{sum(not j.alias for j in jobs)} to train, into {out}", flush=True)
        t0 = time.monotonic()
        smoke = a.scale == "smoke"
        dirs = {} if live else trace_dirs(jobs, scale, out, smoke)
        failed = run_phase(trace_specs(jobs, scale, smoke, dirs, a.memory), out, executor,
                           a.retries, False, runs_dir="traces", study_file="traces.json")
        if failed:
            print(f"{failed} traces failed (see {out / 'traces.json'}); not training",
                  file=sys.stderr)
            return 1
        specs = [run_spec(j, scale, smoke, dirs.get(j.name), a.memory)
                 for j in jobs if not j.alias]
        failed = run_phase(specs, out, executor, a.retries, a.fresh)
    except KeyboardInterrupt:
        print(f"interrupted: the complete runs are kept; the same command continues "
              f"({out / study.STUDY_FILE})", file=sys.stderr)
        return 130
    except ConnectionError as e:
        print(f"cannot join the Ray cluster {a.ray}: {str(e).splitlines()[0]}", file=sys.stderr)
        return 2
    if failed:
        print(f"{failed} runs failed (see {out / study.STUDY_FILE}); not reporting",
              file=sys.stderr)
        return 1
    md = summarise(jobs, runs, out, scale)
    (out / "scale.json").write_text(json.dumps(
        {"scale": a.scale, **scale.__dict__, "seeds": len(seeds), **chosen,
         "runs": len(jobs), "trained": sum(not j.alias for j in jobs),
         "wall_s": round(time.monotonic() - t0)}, indent=1) + "\n")
    print(f"done in {time.monotonic() - t0:.0f} s: {md}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
