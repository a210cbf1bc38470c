"""`zuav eval`: run a trained run's policies greedily and record the same metrics.

The run's config.toml and saved policies (`zuav.run.policies`) are loaded; the settings
change only in ``run.learn = False`` (so epsilon is 0 and nothing is stored or trained)
and ``run.episodes``. The episodes are numbered from 0 again, so the world replays the
training run's episodes 0, 1, ... (the same users, the same SUMO traffic). The output is
an ordinary run directory (default RUN_DIR/eval) written by the reference runner
`zuav.sim.run`, so every reader of run directories reads it too.

With ``--mesh`` (`evaluate_mesh`) the same evaluation runs as `zuav up` does: one
process per UAV over Zenoh, the policies served to the agents by the supervisor (run.json
``start_from``), greedy DQN agents without torch; it writes the same episodes.jsonl as
the in-process evaluation, byte for byte, plus the recording.

Greedy evaluation is deterministic: the same run and episode count give the same
episodes.jsonl. The bests C_j*, (x*, y*), C_o* start from the saved ones and keep
updating during the evaluation, as they do in any greedy run (docs/model.md, section 11).
"""

from __future__ import annotations

import copy
from contextlib import closing
from pathlib import Path
from typing import Any

from zuav import limits
from zuav.config import Settings
from zuav.errors import InputError
from zuav.progress import Bar
from zuav.run.policies import DIRNAME, check_manifest, load_policies, read_manifest
from zuav.run.runlog import RunDir, new_run_id, read_run

EVAL_DIRNAME = "eval"


def eval_settings(settings: Settings, episodes: int, sumo_cfg: str | None = None) -> Settings:
    """The training settings with learning off and `episodes` episodes; with `sumo_cfg`,
    on that SUMO scenario instead of the run's (its area, a seeded take-off layout)."""
    s = copy.deepcopy(settings)
    s.run.learn = False
    s.run.episodes = episodes
    if sumo_cfg is not None:
        from zuav.scenarios.sumo import resolve_area

        sc = s.scenario
        sc.name, sc.sumo_cfg = "sumo", str(Path(sumo_cfg).expanduser().resolve())
        sc.sumo_net = sc.sumo_routes = ""
        s.world.takeoff = []  # the training layout may lie outside the new area
        s = resolve_area(s).resolved()
    s.run.tensorboard = ""  # the training's scalars are not mixed with the evaluation's
    return s.validate()


def eval_dir(run_dir: str | Path, out_dir: str | Path | None = None) -> Path:
    """Where the evaluation of RUN_DIR goes: `out_dir`, default RUN_DIR/eval, or the
    first of RUN_DIR/eval-2, eval-3, ... that is free if an evaluation is there already
    (a finished result is never written over)."""
    if out_dir is not None:
        return Path(out_dir)
    base = Path(run_dir) / EVAL_DIRNAME
    target, k = base, 2
    while target.exists() and (not target.is_dir() or any(target.iterdir())):
        target, k = base.with_name(f"{EVAL_DIRNAME}-{k}"), k + 1
    return target


def check_policies(run_dir: Path, settings: Settings) -> dict[str, Any]:
    """RUN_DIR's policies manifest, checked against the settings (approach, fleet) and
    for every policy file; InputError (one line) otherwise."""
    m = check_manifest(run_dir, settings)
    for name in m["files"]:
        if not (run_dir / DIRNAME / str(name)).is_file():
            raise InputError(f"{run_dir / DIRNAME / str(name)} is missing")
    return m


def evaluate_mesh(run_dir: str | Path, episodes: int, out_dir: str | Path | None = None,
                  show_progress: bool = False, sumo_cfg: str | None = None) -> int:
    """`evaluate` over the mesh: a `zuav up` run on this machine (loopback) whose agents
    start from RUN_DIR's policies; its exit code (0: complete). Raises InputError, before
    anything is written, as `evaluate` does."""
    from zuav.nodes import launcher
    from zuav.nodes.children import agent_torch
    from zuav.run.runlog import prepare_mesh_run

    run_dir = Path(run_dir)
    settings, _ = read_run(run_dir)
    s = eval_settings(settings, episodes, sumo_cfg)
    manifest = check_policies(run_dir, s)
    too_few = limits.check_fleet(s.world.uavs, torch=not agent_torch(s))
    if too_few is not None:
        raise InputError(too_few)
    target = eval_dir(run_dir, out_dir)
    run_id = new_run_id()
    prepare_mesh_run(target, s, run_id, evaluates=manifest["run"],
                     policies=str(run_dir / DIRNAME),
                     start_from=str((run_dir / DIRNAME).resolve()))
    return launcher.up(target, lease_ms=s.mesh.lease_ms, progress=show_progress,
                       torch=not agent_torch(s))


def evaluate(run_dir: str | Path, episodes: int, out_dir: str | Path | None = None,
             show_progress: bool = False, sumo_cfg: str | None = None) -> list[dict[str, Any]]:
    """Evaluate RUN_DIR's policies for `episodes` greedy episodes; the episode lines.

    With `sumo_cfg`, the policies fly over that SUMO scenario instead (`eval_settings`).

    Writes a run directory at `eval_dir(run_dir, out_dir)`. Raises InputError, before
    anything is written, for a directory that is not a run, has no policies, or an
    `out_dir` that is not empty.
    """
    from zuav import sim
    from zuav.scenarios import build_user_source

    run_dir = Path(run_dir)
    settings, _ = read_run(run_dir)
    manifest = read_manifest(run_dir)  # no policies: say so before anything is built
    s = eval_settings(settings, episodes, sumo_cfg)
    agents = load_policies(run_dir, s)
    with (closing(build_user_source(s)) as users,
          RunDir.create(eval_dir(run_dir, out_dir), s, new_run_id()) as rundir):
        # In run.json now: an evaluation killed before its end is still one (`Resume`).
        rundir.update(evaluates=manifest["run"], policies=str(run_dir / "policies"))
        with Bar(s, quiet=not show_progress) as bar:
            return sim.run(s, out=rundir, progress=bar, agents=agents, users=users)
