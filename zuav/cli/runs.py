"""The user's commands: `sim`, `trace record`, `prepare`, `up`, `config`, `eval`,
`report`, `inspect`. Each parses, calls the library and echoes; the work is in the
library (`sim.train`, `launcher.up`, `evaluate`, `report`, `inspect`)."""

from __future__ import annotations

import shlex
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import Any

import click

from zuav import interrupt, limits
from zuav.cli.base import (
    HELP_OPTIONS,
    UserError,
    check_zenoh_config,
    cli,
    echo_summary,
    exit_unless_complete,
    live_option,
    new_run,
    positive,
    resolve_settings,
    run_options,
    start_live,
    storage_errors,
    uav_list,
    user_errors,
    zenoh_config_option,
)
from zuav.progress import learning_note, ordinal, phase, plural, what_runs


@contextmanager
def interrupted_before_start(path: Path) -> Iterator[None]:
    """A Ctrl-C between the making of the run directory and the launcher's taking the
    stop signals (Python's own KeyboardInterrupt then) leaves run.json `interrupted`,
    not `starting`: nothing of the run started, and `--resume` begins it."""
    try:
        yield
    except KeyboardInterrupt:
        from zuav.nodes.launcher import run_status
        from zuav.run.runlog import set_status

        if run_status(path) == "starting":
            set_status(path, "interrupted", "stopped before it started")
        raise


def resume_option(runner: str) -> Any:
    """`--resume RUN_DIR`, of `zuav sim` and `zuav up`."""
    return click.option(
        "--resume", "resume_dir", type=click.Path(file_okay=False),
        help="Continue a run that was stopped or killed, in the same run directory (no "
             "other run option with it). It keeps every episode up to the last one every "
             "UAV has a checkpoint of (by default one after every episode: all finished "
             "ones) and runs the rest again, as an uninterrupted run would; a resume that "
             "ends short of complete with fewer finished episodes than it found, or having "
             "finished none, leaves the directory as it found it. Refused for a complete "
             "run and for one still going"
             + (", and for a run of `zuav up` (its recording is zuav up's)." if runner == "sim"
                else "."))


def plan_resume(resume_dir: str, out: str | None, opts: dict[str, Any], mesh: bool) -> Any:
    """`Resume.plan` of `--resume`, refused with other run options; `zuav sim`'s
    (`mesh` False) also for a run of `zuav up`, whose recording only `zuav up` goes on
    writing."""
    from zuav.run.resume import Resume

    given = [k for k, v in opts.items() if v not in (None, (), False)]
    if given or out:
        raise UserError("--resume continues a run with its own settings: give no "
                        f"other run option (got {', '.join(given + (['out'] if out else []))})")
    resume = Resume.plan(resume_dir)
    if resume.mesh and not mesh:
        raise UserError(f"{resume.path} is a run of zuav up (its recording is recording.mcap): "
                        f"continue it with zuav up --resume {resume.path}")
    return resume


@cli.command()
@run_options
@live_option
@resume_option("sim")
@click.option("--quiet", is_flag=True,
              help="No progress bar and no phases: the run's first and last lines only.")
@user_errors
def sim(out: str | None, quiet: bool, live: str | None, resume_dir: str | None,
        **opts: Any) -> None:
    """Train in one process: the reference runner (same seed, same results).

    Writes a run directory with config.toml, episodes.jsonl and the per-step metrics
    and trajectories (steps.csv.gz, trajectory.csv.gz), the Foxglove scene every
    mesh.scene_every ticks (scene.mcap), every agent's checkpoint after each episode
    (checkpoints/, for --resume), and at the end the trained policies (policies/, read
    by `zuav eval`).
    """
    resume = None
    if resume_dir is not None:
        resume = plan_resume(resume_dir, out, opts, mesh=False)
        settings = resume.settings
    else:
        settings = resolve_settings(**opts)
    too_little = limits.check_address_space()
    if too_little is not None:
        raise UserError(too_little)
    sink, watch = start_live(live, settings)  # a busy port is bad input too: one line
    # SIGTERM (a timeout, a job scheduler, `docker stop`) stops the run as Ctrl-C does:
    # run.json says interrupted, and the last line says where it stopped. Either is kept
    # on record, so a KeyboardInterrupt lost in a library still stops the run.
    try:
        with interrupt.kept():
            phase("loading torch and the scenario", quiet)
            from zuav.sim import train

            path, lines = train(settings, out, show_progress=not quiet, watch=watch,
                                resume=resume)
    except interrupt.RunInterrupted:  # it said where it stopped; before the run: one line (cli)
        raise SystemExit(130) from None
    finally:
        if sink:
            sink.close()
    echo_summary(path, lines)


@cli.group(cls=click.Group, context_settings={"help_option_names": HELP_OPTIONS})
def trace() -> None:
    """Record a scenario's users once, to replay them in many runs (scenario.trace)."""


@trace.command("record", context_settings={"help_option_names": HELP_OPTIONS})
@run_options
@click.option("--quiet", is_flag=True, help="No line per episode.")
@user_errors
def trace_record(out: str | None, quiet: bool, **opts: Any) -> None:
    """Simulate the users of the run these options describe (the options of `zuav sim`)
    once, every tick of every episode, into the new directory --out. A run with the same
    scenario settings, seed, steps and area and `--set scenario.trace=DIR` replays them:
    the same users, so the same episodes.jsonl as with the live scenario."""
    from zuav.scenarios.trace import record

    if out is None:
        raise UserError("--out DIR is required: the directory the trace goes into")
    settings = resolve_settings(**opts)
    info = record(settings, out, None if quiet else lambda m: click.echo(m, err=True))
    click.echo(f"{Path(out).resolve()}: trace of {plural(info['episodes'], 'episode')} x "
               f"{info['steps']} steps, {info['users_per_tick']:g} users per tick, "
               f"{info['seconds']:.0f} s")


@cli.command()
@run_options
@click.option("--router", metavar="ENDPOINT", default="tcp/127.0.0.1:7447",
              show_default=True,
              help="The router's endpoint as the other hosts reach it, e.g. "
                   "tcp/10.0.0.1:7447: the router listens there, every node connects to it.")
@click.option("--listen-host", default="0.0.0.0", show_default=True,
              help="Address each node listens on for its direct links (any free port); "
                   "every process must be reachable by the others (deploy/README.md).")
@zenoh_config_option
@user_errors
def prepare(router: str, listen_host: str, zenoh_config: str | None, out: str | None,
            **opts: Any) -> None:
    """Prepare a run for processes started by hand, on one host or several: write its
    run directory (settings, run.json, every node's credentials) and print the command
    of each process, in the order to start them. The supervisor runs where the run
    directory is; copy each other node's key file to its host."""
    from zuav.mesh.session import parse_endpoint
    from zuav.nodes.children import agent_torch
    from zuav.nodes.launcher import hand_commands
    from zuav.run.runlog import prepare_mesh_run

    try:
        endpoint = parse_endpoint(router)
    except ValueError as e:
        raise click.BadParameter(str(e), param_hint="--router") from None
    if zenoh_config is not None:
        check_zenoh_config(zenoh_config, endpoint.proto)
        zenoh_config = str(Path(zenoh_config).resolve())
    path, settings, run_id = new_run(out, opts)
    with storage_errors("zuav prepare", path):
        prepare_mesh_run(path, settings, run_id)
    commands = hand_commands(path.resolve(), run_id, settings.world.uavs, str(endpoint),
                             listen_host=listen_host, lease_ms=settings.mesh.lease_ms,
                             agent_flags=tuple(agent_torch(settings)),
                             zenoh_config=zenoh_config)
    click.echo(f"run {run_id} prepared in {path} ({settings.world.uavs} agents); start "
               "these processes in this order, the agents on any host, each with its "
               "key file there:", err=True)
    for _, argv in commands:
        click.echo(shlex.join(argv))


@cli.command()
@run_options
@click.option("--port", type=click.IntRange(1, 65535),
              help="Router port (default: any free port).")
@click.option("--listen-host", default="127.0.0.1", show_default=True,
              help="Address every process started here listens on (the router on "
                   "--port); 0.0.0.0 (or an interface's address) lets processes on "
                   "other machines join (deploy/README.md).")
@click.option("--env-port", type=click.IntRange(1, 65535),
              help="The env's own port, which agents on other hosts connect to besides "
                   "the router's (default: any free port; fix it for a firewall).")
@click.option("--protocol", type=click.Choice(["tcp", "tls"]), default="tcp",
              show_default=True,
              help="Link protocol of every process started here; tls needs a "
                   "--zenoh-config with this host's certificates (deploy/make-certs.sh).")
@zenoh_config_option
@click.option("--local-agents", callback=uav_list, metavar="IDS",
              help="UAVs whose agents run on this machine, e.g. 0-4 (default: all); "
                   "the others join with `zuav agent` from other machines.")
@resume_option("up")
@click.option("--quiet", is_flag=True,
              help="No progress bar and no phases: the run's first and last lines only.")
@live_option
@user_errors
def up(out: str | None, port: int | None, listen_host: str, env_port: int | None,
       protocol: str,
       zenoh_config: str | None, local_agents: list[int] | None,
       resume_dir: str | None, quiet: bool, live: str | None, **opts: Any) -> None:
    """Run everything on this machine: a router, a supervisor, the env and one agent
    process per UAV, talking over Zenoh. Takes every option `zuav sim` takes and
    writes the same run directory, plus recording.mcap.

    The defaults are the paper's run, hours long (see the README); `--episodes 3
    --steps 100 --scenario clusters --set agent.batch_size=64` is a one-minute try
    that learns (the README's)."""
    from zuav.nodes import launcher
    from zuav.run.runlog import prepare_mesh_run

    if live is not None:
        from zuav.foxglove.sink import parse_address

        parse_address(live)  # a bad address is bad input: nothing starts
    first_episode = 0
    if resume_dir is not None:
        resume = plan_resume(resume_dir, out, opts, mesh=True)
        path, settings, run_id = resume.path, resume.settings, resume.run_id
        first_episode = resume.first_episode
    else:
        path, settings, run_id = new_run(out, opts)
    n = settings.world.uavs
    from zuav.mesh.identity import credential_path, make_run_credentials
    from zuav.nodes.children import agent_torch

    if local_agents is not None and any(u >= n for u in local_agents):
        raise UserError(f"--local-agents names a UAV outside the fleet of {n} (0-{n - 1})")
    too_few = limits.check_fleet(n, None if local_agents is None else len(local_agents),
                                 torch=not agent_torch(settings))
    if too_few is not None:
        raise UserError(too_few)
    if protocol == "tls" and zenoh_config is None:
        raise UserError("--protocol tls needs --zenoh-config FILE with this host's "
                        "certificates (deploy/make-certs.sh makes one per host)")
    if zenoh_config is not None:
        check_zenoh_config(zenoh_config, protocol)
    layout = launcher.Layout.make(listen_host, port, env_port=env_port, protocol=protocol,
                                  zenoh_config=zenoh_config)
    live_sock = None
    if live is not None:  # as zuav sim: a taken port is bad input, before anything starts
        from zuav.foxglove.sink import listen_socket, live_line, parse_address

        live_host, live_port = parse_address(live)
        live_sock = listen_socket(live_host, live_port)
        live_port = live_sock.getsockname()[1]  # port 0: the one chosen
        live = f"[{live_host}]:{live_port}" if ":" in live_host else f"{live_host}:{live_port}"
    with interrupted_before_start(path):  # a Ctrl-C before the launcher takes them
        with storage_errors("zuav up", path):
            if resume_dir is None:
                prepare_mesh_run(path, settings, run_id)
                click.echo(f"run {run_id}: {plural(n, 'agent')}, writing {path}", err=True)
            else:  # written only now that the input is checked
                resume.apply()
                make_run_credentials(path, run_id, n, fresh=True)  # old payloads: refused
                click.echo(f"run {run_id}: {resume.line()}", err=True)
        if live_sock is not None:
            click.echo(live_line(live_host, live_port), err=True)
        every = settings.mesh.checkpoint_every
        phase(f"{what_runs(settings, first_episode)}; Ctrl-C stops it, `zuav up --resume {path}` "
              "continues it from its last checkpoint (after "
              + ("every episode)" if every == 1 else
                 f"the first, every {ordinal(every)} and the last episode)"), quiet)
        if first_episode == 0:
            note = learning_note(settings)
            phase(note or "", quiet or not note)
        remote = sorted(set(range(n)) - set(range(n) if local_agents is None else local_agents))
        if remote:
            host = layout.listen_host if layout.listen_host not in ("0.0.0.0", "::") \
                else launcher.HOST_PLACEHOLDER
            key = credential_path(path, f"uav/{remote[0]}")
            click.echo(f"waiting for UAVs {', '.join(map(str, remote))} to join: on the other "
                       f"host, one command per UAV (deploy/README.md), with a copy of {key} "
                       f"there (or `zuav keys --run-dir {path} --uav {remote[0]} --out FILE`), "
                       "e.g.\n  " + launcher.remote_command(run_id, remote[0], layout, host)
                       + f" --key {key.name}", err=True)
        undone = False
        try:  # every supervisor of the run serves on the socket opened here
            rc = launcher.up(path, lease_ms=settings.mesh.lease_ms, progress=not quiet,
                             local_agents=local_agents, first_episode=first_episode, live=live,
                             layout=layout, torch=not agent_torch(settings),
                             live_fd=None if live_sock is None else live_sock.fileno())
        finally:
            if live_sock is not None:
                live_sock.close()
            if resume_dir is not None and resume.finish():  # it failed: put back as found
                undone = True
                click.echo(f"{path}: {resume.undone_line()}", err=True)
    if undone:
        raise SystemExit(rc if rc > 0 else 128 - rc if rc < 0 else 1)
    from zuav.run.runlog import read_episodes

    exit_unless_complete(path, rc, "run")
    echo_summary(path, read_episodes(path))


@cli.command("config")
@run_options
@click.option("--no-comments", is_flag=True, help="Values only.")
@user_errors
def config_cmd(out: str | None, no_comments: bool, **opts: Any) -> None:
    """Print the full settings as TOML (defaults, or resolved from the given options)."""
    settings = resolve_settings(**opts)
    click.echo(settings.resolved().to_toml(comments=not no_comments), nl=False)


@cli.command("eval")
@click.argument("run_dir", type=click.Path(file_okay=False))
@click.option("--episodes", type=int, callback=positive, default=10, show_default=True,
              help="Greedy episodes to run (numbered from 0, like the training's).")
@click.option("--out", type=click.Path(file_okay=False),
              help="Run directory to create (default: RUN_DIR/eval, or RUN_DIR/eval-2, -3, "
             "... once that holds an evaluation).")
@click.option("--sumo-cfg", type=click.Path(dir_okay=False), metavar="FILE.sumocfg",
              help="Fly the policies over this SUMO scenario instead of the run's "
                   "(its area; a seeded take-off layout).")
@click.option("--mesh", is_flag=True,
              help="Run it as `zuav up` does: one process per UAV over Zenoh on this "
                   "machine, the policies served by the supervisor (greedy DQN agents "
                   "without torch); the same episodes.jsonl, plus recording.mcap.")
@click.option("--quiet", is_flag=True, help="No progress bar.")
@user_errors
def eval_cmd(run_dir: str, episodes: int, out: str | None, quiet: bool,
             sumo_cfg: str | None, mesh: bool) -> None:
    """Evaluate a finished run (`zuav sim` or `zuav up`): its trained policies fly
    greedily (no learning, no exploration) in the run's settings, and the same metrics
    are written to a new run directory (episodes.jsonl, steps.csv.gz, trajectory.csv.gz)."""
    from zuav.evaluate import eval_dir, evaluate, evaluate_mesh

    target = eval_dir(run_dir, out)
    if out is None and target.name != "eval":
        phase(f"{Path(run_dir) / 'eval'} holds an earlier evaluation: writing {target} "
              "(--out DIR picks another)", quiet)
    out = str(target)
    if mesh:
        from zuav.run.runlog import read_episodes

        with storage_errors("zuav eval", target):
            rc = evaluate_mesh(run_dir, episodes, out, show_progress=not quiet,
                               sumo_cfg=sumo_cfg)
        exit_unless_complete(target, rc, "evaluation")
        lines = read_episodes(target)
    else:
        with interrupt.kept():  # as zuav sim: a Ctrl-C lost in a library still stops it
            lines = evaluate(run_dir, episodes, out, show_progress=not quiet,
                             sumo_cfg=sumo_cfg)
    cdr = sum(x["cdr"] for x in lines) / len(lines)
    ee = sum(x["ee_bits_per_joule"] for x in lines) / len(lines)
    click.echo(f"{target}: {len(lines)} greedy episode{'s' if len(lines) != 1 else ''}, "
               f"mean CDR {cdr:.3f}, EE {ee:.4g} bits/J")


@cli.command()
@click.argument("run_dirs", nargs=-1, required=True, type=click.Path(file_okay=False),
                metavar="RUN_DIR...")
@click.option("--out", type=click.Path(file_okay=False), required=True,
              help="Directory for the PNG figures and report.md (created if needed).")
@click.option("--episodes-shown", metavar="N,N",
              help="Episodes whose trajectories to draw, counted from 1 as in the paper "
                   "(e.g. 10,250; default: each run's first and last).")
@click.option("--after", "after", metavar="auto|eval|A-B", default="auto", show_default=True,
              help="Episodes the after-training bars and table come from: auto (eval/ if "
                   "there, else the last 10 % of training), eval (greedy evaluation, "
                   "required), or training episodes A-B counted from 1 (e.g. 201-250, as "
                   "the authors' box plots).")
@user_errors
def report(run_dirs: tuple[str, ...], out: str, episodes_shown: str | None,
           after: str) -> None:
    """Compare runs as the paper does (each RUN_DIR a run directory, or a folder of
    them: a study's directory, runs/): CDR (mean over the steps and last step), EE and
    energy over the episodes, the approaches after training (see --after), UAV
    trajectories, and report.md with the numbers next to the paper's claims, as relative
    gains and as absolute differences."""
    from zuav.report import make_report, parse_after, parse_shown

    rep = make_report(run_dirs, out, parse_shown(episodes_shown), after=parse_after(after))
    for note in rep.notes:
        click.echo(f"note: {note}", err=True)
    click.echo(f"{out}: {len(rep.figures)} figures and {rep.markdown.name} for "
               f"{len(rep.runs)} run(s) in {len(rep.groups)} approach/scenario group(s)")


@cli.command()
@click.argument("run_dir", type=click.Path(file_okay=False))
@user_errors
def inspect(run_dir: str) -> None:
    """Summarise a run: episodes, ticks recorded per episode, agents, restarts,
    missed actions, dropped bad messages, checkpoints."""
    from zuav.inspect import format_summary, summarize

    click.echo(format_summary(summarize(run_dir)))
