"""The in-process reference runner: the world and one agent per UAV, in lockstep.

No mesh, no processes: `run` drives the same model and agent objects as the
distributed runtime, in the same per-tick order (see `zuav.agents.base`), so a run with
the same seed and settings writes the same `episodes.jsonl` either way. It is the
reference for correctness and for speed.
"""

from __future__ import annotations

import shutil
from collections.abc import Callable
from contextlib import closing
from pathlib import Path
from typing import Any

import numpy as np
import torch

from zuav import interrupt, scenarios
from zuav.agents import Agent, make_agent
from zuav.agents.base import lockstep_tick
from zuav.config import Settings
from zuav.interrupt import RunInterrupted
from zuav.model.episode import EpisodeEnd, EpisodeRun
from zuav.model.users import UserSource
from zuav.model.world import Tick, World
from zuav.progress import Bar, Progress, learning_note, phase, plural, warmup_note, what_runs
from zuav.run import checkpoint
from zuav.run.learning import learning_line
from zuav.run.resume import Resume, prune_checkpoints
from zuav.run.runlog import (
    RunDir,
    checkpoint_file,
    default_run_dir,
    new_run_id,
    read_episodes,
    scene_path,
)


def run(settings: Settings, out: RunDir | None = None,
        progress: Callable[[Progress], None] | None = None, every: int = 50,
        agents: list[Agent] | None = None, first_episode: int = 0,
        users: UserSource | None = None,
        watch: Callable[[Tick, World], None] | None = None,
        checkpoints: bool = False) -> list[dict[str, Any]]:
    """Train (or evaluate) for settings.run.episodes episodes; return the episode lines.

    `users` is the scenario's user source if the caller already built it (the CLI does,
    to report bad input before it creates the run directory); the run closes it.
    `watch(tick, world)` sees every tick right after the world made it (`--live`).
    With `checkpoints`, every agent's state goes into `out` after each checkpoint episode
    (`Settings.is_checkpoint_episode`), as `zuav up`'s supervisor stores them: `zuav sim
    --resume` continues from there.
    """
    torch.set_num_threads(settings.run.threads)
    users = users or scenarios.build_user_source(settings)
    world = World(settings, users)
    agents = agents or [make_agent(settings, j) for j in range(world.n)]
    steps = settings.run.steps
    drop = (settings.chaos.seed, settings.chaos.drop_beacon)
    lines: list[dict[str, Any]] = []
    end = EpisodeEnd(settings)
    pre_move = settings.world.pre_move
    done_ticks = 0
    last_line: dict[str, Any] | None = None
    try:
        for episode in range(first_episode, settings.run.episodes):
            for a in agents:
                a.begin_episode(episode)
            ep = EpisodeRun(world, end, episode, pre_move)
            for st in ep.starts:
                if st.moves is not None:
                    done_ticks += 1
                if out:
                    out.write_tick(st.tick)
                if watch:
                    watch(st.tick, world)
            while True:
                interrupt.check()  # a Ctrl-C whose KeyboardInterrupt was lost: stop here
                last = ep.last
                moves = lockstep_tick(agents, ep.tick, last=last, drop=drop)
                for a in agents:
                    a.learn()
                if last or ep.ended_by(j for j, a in enumerate(agents) if a.goal_hit):
                    break
                tick = ep.move(np.array([np.zeros(2) if m is None else m for m in moves]))
                if out:
                    out.write_tick(tick)
                if watch:
                    watch(tick, world)
                done_ticks += 1
                if progress and done_ticks % every == 0:
                    progress(Progress(episode, tick.tick, done_ticks, last_line))
            line = ep.line()
            learning = learning_line(episode, {j: a.end_episode() for j, a in enumerate(agents)})
            lines.append(line)
            last_line = line
            if out:
                # The episode line last: once it is written the episode's checkpoints
                # and learning record are too, so a resume keeps every line (killed
                # before it, the episode runs again, and what came first is cut).
                if checkpoints and settings.is_checkpoint_episode(episode):
                    store_checkpoints(out, agents, episode)
                out.write_learning(learning)
                out.write_episode(line)
            if progress:
                progress(Progress(episode, steps, done_ticks, last_line, learning))
    finally:
        users.close()
    return lines


def store_checkpoints(out: RunDir, agents: list[Agent], episode: int) -> None:
    """Every agent's state after `episode`, in the run directory; the older ones pruned
    (`mesh.keep_checkpoints`)."""
    s = out.settings
    for j, a in enumerate(agents):
        out.write_checkpoint(j, episode, checkpoint.encode(
            a.get_state(), run=out.run_id, uav=j, episode=episode, approach=s.run.approach))
    prune_checkpoints(out.path, len(agents), s.mesh.keep_checkpoints)


def restore_agents(path: Path, agents: list[Agent], run_id: str, episode: int) -> None:
    """Each agent as its checkpoint of `episode` left it (InputError for a bad file)."""
    for j, a in enumerate(agents):
        file = checkpoint_file(path, j, episode)
        _, state = checkpoint.decode(file.read_bytes(), source=str(file), run=run_id, uav=j)
        a.set_state(state)


def train(settings: Settings, out: str | Path | None = None, show_progress: bool = False,
          watch: Callable[[Tick, World], None] | None = None,
          resume: Resume | None = None) -> tuple[Path, list[dict[str, Any]]]:
    """`zuav sim`: a new run directory (`out`, default runs/<id>-...), the run, and the
    trained policies; returns the directory and the episode lines. Bad input (a users
    file, a SUMO network) raises before anything is written; the run directory's status
    is how the run ended (see `RunDir`). `watch` sees every tick (`run`; `--live`);
    every `mesh.scene_every`-th tick goes to the run directory's scene.mcap.

    With `resume` (`Resume.plan` of a stopped run's directory) the run goes on in its
    directory from `resume.first_episode`, its agents restored from their checkpoints of
    the episode before, its scene in the next scene-<k>.mcap; a resume that ends short
    puts the directory back as it found it (`Resume.finish`)."""
    from zuav.foxglove.feed import SceneFile, chain
    from zuav.run.policies import save_policies

    quiet = not show_progress
    first = 0 if resume is None else resume.first_episode
    # looked up when called, so that a caller may stand in its own user source (a
    # recorded trace, a test's)
    with closing(scenarios.build_user_source(settings)) as users:
        agents = [make_agent(settings, j) for j in range(settings.world.uavs)]
        if resume is None:
            run_id = new_run_id()
            path = Path(out) if out else default_run_dir(settings, run_id)
            rundir = RunDir.create(path, settings, run_id)
            scene_file = path / "scene.mcap"
        else:
            run_id, path = resume.run_id, resume.path
            if first > 0:  # a bad checkpoint is refused before anything is written
                restore_agents(path, agents, run_id, first - 1)
            resume.apply()
            rundir = RunDir.open(path)
            scene_file = scene_path(path)
            rundir.note_resumed(first, scene_file.name)
        try:
            with rundir, closing(SceneFile(scene_file, settings)) as scene:
                if resume is None:
                    phase(f"run {run_id}: {what_runs(settings)}, in one process, writing {path}")
                else:
                    phase(f"run {run_id}: {resume.line()}; {what_runs(settings, first)}, in "
                          f"one process, writing {path}")
                phase("Ctrl-C stops it; `zuav sim --resume " f"{path}` continues it", quiet)
                if first == 0:
                    for note in (learning_note(settings), warmup_note(settings)):
                        phase(note or "", quiet or not note)
                try:
                    with Bar(settings, quiet=quiet, first_episode=first) as bar:
                        lines = run(settings, out=rundir, progress=bar, users=users,
                                    agents=agents, watch=chain(scene, watch),
                                    first_episode=first, checkpoints=True)
                except KeyboardInterrupt:
                    done = rundir.meta.get("episodes_done", 0)
                    phase(f"\n{path}: interrupted after {plural(done, 'episode')}", quiet)
                    raise RunInterrupted from None
                save_policies(path, agents, run_id)
            # Complete: nothing is left to resume, and policies/ holds the trained agents.
            shutil.rmtree(path / "checkpoints", ignore_errors=True)
        finally:
            if resume is not None and resume.finish():
                phase(f"{path}: {resume.undone_line()}")
    return path, read_episodes(path) if resume is not None else lines
