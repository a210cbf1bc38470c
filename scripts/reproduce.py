"""Reproduce the paper's comparison: train, evaluate and report every learning approach.

    python scripts/reproduce.py --scale quick --out results/quick
    python scripts/reproduce.py --scale paper --out results/paper --jobs 8
    python scripts/reproduce.py --scale paper --out /shared/paper --ray auto   # a Ray cluster

For every scenario (the three static layouts and the SUMO city), every learning approach
(DACEMAD-DDQN, CMAD-DDQN, MAD-DDQN, MADDPG) and every seed, it trains with `zuav sim`
(the in-process reference runner: `zuav up` gives the same numbers, slower), evaluates
the trained policies greedily with `zuav eval`, and finally draws the figures and
report.md with `zuav report` over all the runs (`OUT/report/`) and over each scenario's
(`OUT/report/<scenario>/`).

Scales (`--scale`):

    paper   MODEL.md as it stands: 250 episodes x 1500 steps, batch 1024, target
            every 1000 updates, 10 greedy evaluation episodes, 3 seeds. On this
            project's 2-core machine one DACEMAD-DDQN run is about 3 hours; all 48
            runs (about 230 core-hours) want a bigger machine (--jobs = its
            cores) or a Ray cluster (--ray).
    quick   20 episodes x 250 steps, batch 128, target every 250 updates, 3
            evaluation episodes, 2 seeds: 32 runs in about 45 minutes on 2 cores.
    smoke   2 episodes x 20 steps, batch 16, 1 evaluation episode, 1 seed: every code
            path in a few minutes (for checking the script, not for results).

Every other setting is MODEL.md's default (10 UAVs, 3 km x 3 km, 1000 static users or
the embedded city's vehicles). The runs are executed by zuav.study: a run whose
directory already holds a complete run and evaluation is kept, and one whose `zuav sim`
stopped short is resumed (`zuav sim --resume`), so an interrupted reproduction
continues where it stopped (`--fresh` starts over); a run that fails is
tried again `--retries` times; OUT/study.json has every run's status and attempts, and
the ETA. Runs go in parallel, each on one torch thread: `--jobs` at a time in a local
pool (default: the cores), or, with `--ray ADDRESS` (or `auto`), one Ray task of one CPU
each on a Ray cluster (`pip install 'zuav[cluster]'`), OUT then on a filesystem the
workers share, or `--ray-collect` to have every run sent back here.
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
import time
from dataclasses import dataclass
from pathlib import Path

from zuav import registry, study
from zuav.study import RunSpec

APPROACHES = ("dacemad", "cmad", "mad", "maddpg")
"""The paper's four, the default; any registered approach may be asked for (damad, ...)."""
SCENARIOS = ("clusters", "cross", "edge", "city")


@dataclass(frozen=True)
class Scale:
    episodes: int
    steps: int
    batch: int
    target_update: int
    eval_episodes: int
    seeds: int


SCALES = {
    "paper": Scale(250, 1500, 1024, 1000, 10, 3),
    "quick": Scale(20, 250, 128, 250, 3, 2),
    "smoke": Scale(2, 20, 16, 10, 1, 1),
}


@dataclass(frozen=True)
class Job:
    scenario: str
    approach: str
    seed: int

    @property
    def name(self) -> str:
        return f"{self.scenario}-{self.approach}-s{self.seed}"


def zuav(*args: str, log: Path) -> None:
    """`python -m zuav ARGS`, its output appended to `log`; RuntimeError on failure."""
    with log.open("a") as f:
        f.write(f"$ zuav {' '.join(args)}\n")
        f.flush()
        rc = subprocess.call([sys.executable, "-m", "zuav", *args], stdout=f,
                             stderr=subprocess.STDOUT, stdin=subprocess.DEVNULL)
    if rc != 0:
        raise RuntimeError(f"zuav {args[0]} exited with {rc}; see {log}")


def spec(job: Job, scale: Scale, memory_mb: int) -> RunSpec:
    """A job as the study runner's RunSpec: train with `zuav sim`, evaluate with `zuav eval`."""
    return RunSpec(
        name=job.name,
        commands=(
            ("sim", "--out", "{out}", "--quiet", "--approach", job.approach,
             "--scenario", job.scenario, "--seed", str(job.seed),
             "--episodes", str(scale.episodes), "--steps", str(scale.steps),
             "--set", f"agent.batch_size={scale.batch}",
             "--set", f"agent.target_update={scale.target_update}"),
            ("eval", "{out}", "--episodes", str(scale.eval_episodes), "--quiet"),
        ),
        outputs=(".", "eval"),
        # For the ETA: steps, MADDPG's two networks and the city's SUMO cost more.
        cost=scale.episodes * scale.steps * (2.0 if job.approach == "maddpg" else 1.0)
        * (1.3 if job.scenario == "city" else 1.0),
        memory_mb=memory_mb)


def main() -> int:
    class Help(argparse.RawDescriptionHelpFormatter, argparse.ArgumentDefaultsHelpFormatter):
        """The docstring as written, and every option's default."""

    p = argparse.ArgumentParser(description=__doc__, formatter_class=Help)
    p.add_argument("--scale", choices=sorted(SCALES), default="quick",
                   help="how big the runs are (see Scales above)")
    p.add_argument("--out", type=Path, default=None,
                   help="output directory (None: results/<scale>)")
    p.add_argument("--seeds", type=int, default=None,
                   help="seeds 0..N-1 (None: the scale's)")
    p.add_argument("--approaches", default=",".join(APPROACHES),
                   help="comma-separated approaches to train (default: the paper's four; "
                        "any registered one, e.g. damad, DACEMAD-DDQN without communication)")
    p.add_argument("--scenarios", default=",".join(SCENARIOS),
                   help="comma-separated scenarios to train in")
    study.add_arguments(p)
    a = p.parse_args()
    executor = study.executor_from_args(p, a)
    scale = SCALES[a.scale]
    approaches = [x for x in a.approaches.split(",") if x]
    scenarios = [x for x in a.scenarios.split(",") if x]
    for name, given, known in (("approach", approaches, registry.approach_names()),
                               ("scenario", scenarios, SCENARIOS)):
        bad = sorted(set(given) - set(known))
        if bad or not given:
            p.error(f"unknown {name} {', '.join(bad) or '(none)'}; choose from {', '.join(known)}")
    seeds = range(a.seeds if a.seeds is not None else scale.seeds)
    out = a.out or Path("results") / a.scale
    runs = out / "runs"
    # Seed by seed, so that a reproduction cut short still has every approach and
    # scenario; within a seed the slow ones (the city, MADDPG) first, so that the pool
    # does not end on a long tail.
    jobs = sorted((Job(sc, ap, s) for sc in scenarios for ap in approaches for s in seeds),
                  key=lambda j: (j.seed, j.scenario != "city", j.approach != "maddpg", j.name))
    print(f"{len(jobs)} runs at scale {a.scale} ({scale}), into {out}", flush=True)
    t0 = time.monotonic()
    try:
        done = study.run_study([spec(j, scale, a.memory) for j in jobs], out, executor,
                               retries=a.retries, fresh=a.fresh)
    except KeyboardInterrupt:
        print(f"interrupted; the same command continues the study ({out / 'study.json'})",
              file=sys.stderr)
        return 130
    except ConnectionError as e:
        print(f"cannot join the Ray cluster {a.ray}: {str(e).splitlines()[0]}", file=sys.stderr)
        return 2
    failed = done.counts()["failed"]
    if failed:
        print(f"{failed} runs failed (see {out / 'study.json'}); not reporting", file=sys.stderr)
        return 1
    # One report over everything (the table), and one per scenario (readable curves:
    # one line per approach and seed).
    report = out / "report"
    zuav("report", *[str(runs / j.name) for j in jobs], "--out", str(report),
         log=out / "report.log")
    for sc in scenarios:
        zuav("report", *[str(runs / j.name) for j in jobs if j.scenario == sc],
             "--out", str(report / sc), log=out / "report.log")
    (out / "scale.json").write_text(json.dumps(
        {"scale": a.scale, **scale.__dict__, "seeds": len(seeds), "approaches": approaches,
         "scenarios": scenarios, "wall_s": round(time.monotonic() - t0)}, indent=1) + "\n")
    print(f"done in {time.monotonic() - t0:.0f} s: {report / 'report.md'}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
