"""The `zuav` command line: a thin click layer over the library.

Settings are resolved in one order everywhere: the defaults, then `--preset NAME` (a
TOML file shipped in zuav/presets/), then `--config FILE.toml`, then the named options
(`--uavs`, `--episodes`...), then each `--set section.key=value`.
Every user error (a bad option, a malformed config or users file) is one line on
stderr and exit code 2; nothing is created before the input has been checked.

Over 400 lines for a reason: one command after another, each with its options and help
texts; the work is in the library (`sim.train`, `evaluate`, `resume`, `launcher.up`).
"""

from __future__ import annotations

import contextlib
import functools
import shlex
import signal
import sys
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import Any

import click

from zuav import registry
from zuav.config import PRESETS, Settings
from zuav.errors import ZuavError
from zuav.progress import learning_note, phase, plural, what_runs
from zuav.version import __version__

_D = Settings()  # the defaults, shown in --help


class UserError(click.ClickException):
    """A user's mistake: one line, exit code 2, no traceback."""

    exit_code = 2

    def show(self, file: Any = None) -> None:
        click.echo(f"zuav: error: {self.format_message()}", err=True)


_HELP_ON_NO_ARGS = getattr(click.exceptions, "NoArgsIsHelpError", ())


HELP_OPTIONS = ["-h", "--help"]


class OneLineGroup(click.Group):
    """The `zuav` group: a usage error (bad option, bad value) is one line too; --help
    lists a user's commands first and the node commands (`NODE_COMMANDS`) apart."""

    USER_COMMANDS = ("up", "sim", "eval", "report", "inspect", "config")
    NODE_COMMANDS = ("agent", "env", "router", "supervisor")

    def command(self, *args: Any, **kwargs: Any) -> Any:
        """Every command takes -h too, however it is invoked (click builds a command's
        help option once, from the first context that asks for it)."""
        kwargs.setdefault("context_settings", {"help_option_names": HELP_OPTIONS})
        return super().command(*args, **kwargs)

    def format_commands(self, ctx: click.Context, formatter: click.HelpFormatter) -> None:
        names = [n for n in self.list_commands(ctx) if not self.commands[n].hidden]
        user = [n for n in self.USER_COMMANDS if n in names]
        user += [n for n in names if n not in user and n not in self.NODE_COMMANDS]
        nodes = [n for n in self.NODE_COMMANDS if n in names]
        limit = formatter.width - 6 - max(map(len, names), default=0)
        for title, group in (("Commands", user), ("Node commands (the processes `zuav up` "
                                                   "starts; by hand, to run across machines)",
                                                   nodes)):
            rows = [(n, self.commands[n].get_short_help_str(limit)) for n in group]
            if rows:
                with formatter.section(title):
                    formatter.write_dl(rows)

    @staticmethod
    def _one_line(e: click.UsageError) -> UserError:
        hint = f" (see '{e.ctx.command_path} --help')" if e.ctx is not None else ""
        return UserError(" ".join(e.format_message().split()) + hint)

    def make_context(self, *args: Any, **kwargs: Any) -> click.Context:
        try:
            return super().make_context(*args, **kwargs)
        except _HELP_ON_NO_ARGS:
            raise
        except click.UsageError as e:
            raise self._one_line(e) from None

    def invoke(self, ctx: click.Context) -> Any:
        try:
            return super().invoke(ctx)
        except _HELP_ON_NO_ARGS:
            raise
        except click.UsageError as e:
            raise self._one_line(e) from None
        except KeyboardInterrupt:  # Ctrl-C before a command's own handling: 130, one line
            click.echo("\nzuav: interrupted", err=True)
            raise SystemExit(130) from None


def served(node: Any) -> int:
    """Run a node process to its end; once it has stopped, a further Ctrl-C (a terminal
    sends one to the whole group each time) is ignored, so that it cannot interrupt the
    interpreter's own shutdown with a traceback."""
    import os
    import signal

    from zuav.nodes.procgroup import LIFELINE_CHILD_DELAY_S, watch_lifeline

    # Started by `zuav up`: stop once its launcher is gone, even killed (the env and the
    # agents give the supervisor a moment to stop them first).
    watch_lifeline(LIFELINE_CHILD_DELAY_S if node.role in ("env", "agent") else 0.0)
    try:
        rc = node.serve()
    finally:
        signal.signal(signal.SIGINT, signal.SIG_IGN)
    if not node.closed_cleanly:
        # Its Zenoh session is still closing on Zenoh's threads (a hundred peers: more
        # than the close's bound). Left to the interpreter's shutdown, those threads were
        # torn down under it and the process aborted (SIGABRT, "exception not rethrown"):
        # a finished env then failed its run. Everything of ours is flushed and closed
        # (on_stop ran), so leave at once with the node's own code.
        sys.stdout.flush()
        sys.stderr.flush()
        os._exit(rc)
    return rc


def user_errors(fn: Callable[..., Any]) -> Callable[..., Any]:
    """Turn ZuavError from the library into UserError."""

    @functools.wraps(fn)
    def wrapper(*args: Any, **kwargs: Any) -> Any:
        try:
            return fn(*args, **kwargs)
        except ZuavError as e:
            raise UserError(str(e)) from None

    return wrapper


def positive(ctx: click.Context, param: click.Parameter, value: int | None) -> int | None:
    if value is not None and value < 1:
        raise click.BadParameter(f"must be at least 1, got {value}")
    return value


def run_options(fn: Callable[..., Any]) -> Callable[..., Any]:
    """The options every command that starts a run takes (`sim`, `up`)."""
    options = [
        click.option("--preset", type=click.Choice(PRESETS),
                     help="Settings to start from: paper (the paper's text; the defaults) "
                          "or authors (the mechanisms of the authors' code). --config, "
                          "the options and --set go over it."),
        click.option("--config", "config_file", type=click.Path(dir_okay=False),
                     help="TOML settings file (see `zuav config`)."),
        click.option("--uavs", type=int, callback=positive,
                     help=f"Number of UAVs. [default: {_D.world.uavs}]"),
        click.option("--episodes", type=int, callback=positive,
                     help=f"Training episodes. [default: {_D.run.episodes}]"),
        click.option("--steps", type=int, callback=positive,
                     help=f"Steps per episode. [default: {_D.run.steps}]"),
        click.option("--scenario", type=click.Choice(registry.scenario_names(option=True)),
                     help="Users: SUMO vehicles in the embedded 3 km city, or a "
                          f"static layout of uneven density. [default: {_D.scenario.name}]"),
        click.option("--users", "users_file", type=click.Path(dir_okay=False),
                     help="CSV file of static users, 'x,y' in metres per line; a first "
                          "line 'x,y' is a header, '#' lines are skipped (overrides "
                          "--scenario)."),
        click.option("--sumo-net", type=click.Path(dir_okay=False),
                     help="Your own SUMO network (.net.xml[.gz]): its vehicles are the users "
                          "and its bounding box the area (overrides --scenario)."),
        click.option("--sumo-routes", type=click.Path(dir_okay=False),
                     help="SUMO routes for --sumo-net (default: seeded random traffic)."),
        click.option("--sumo-cfg", type=click.Path(dir_okay=False), metavar="FILE.sumocfg",
                     help="A SUMO scenario as SUMO runs it: the config's net, route and "
                          "additional files, begin and step length (overrides --scenario; "
                          "see docs/sumo.md)."),
        click.option("--approach", type=click.Choice(registry.approach_names()),
                     help=f"Learning approach. [default: {_D.run.approach}]"),
        click.option("--seed", type=click.IntRange(min=0),
                     help=f"Seed of the run. [default: {_D.run.seed}]"),
        click.option("--threads", type=int, callback=positive,
                     help="torch threads per process (recorded as run.threads). "
                          f"[default: {_D.run.threads}]"),
        click.option("--tensorboard", type=click.Path(file_okay=False), metavar="DIR",
                     help="Also write every episode's figures as TensorBoard scalars into "
                          "DIR (needs: pip install 'zuav[tensorboard]')."),
        click.option("--greedy", is_flag=True, default=None,
                     help="Run the policies greedily: no learning, no exploration."),
        click.option("--chaos", metavar="SPEC",
                     help="Fault injection, e.g. kill:agent:0.001,stop:agent:0.002:0.5,"
                          "drop:beacon:0.1,seed:7 (per agent per tick; zuav up kills and "
                          "freezes, both runners drop beacons alike)."),
        click.option("--set", "overrides", multiple=True, metavar="SECTION.KEY=VALUE",
                     help="Override any setting, e.g. --set agent.lr=3e-4 (repeatable)."),
        click.option("--out", type=click.Path(file_okay=False),
                     help="Run directory to create (default: runs/<id>-<approach>-<scenario>)."),
    ]
    for option in reversed(options):
        fn = option(fn)
    return fn


def resolve_settings(**opts: Any) -> Settings:
    """`zuav.resolve.resolve_settings` of the options, its notes on stderr."""
    from zuav.resolve import resolve_settings as resolve

    return resolve(**opts, note=lambda text: click.echo(text, err=True))


def exit_unless_complete(path: Path, rc: int, what: str) -> None:
    """After a mesh run (`launcher.up`'s exit code `rc`): unless it completed, one line
    with its status and exit with its code (killed by signal N: 128 + N)."""
    from zuav.run.runlog import read_run

    _, meta = read_run(path)
    if rc != 0 or meta.get("status") != "complete":
        click.echo(f"{path}: {what} {meta.get('status')} (exit code {rc})", err=True)
        raise SystemExit(rc if rc > 0 else 128 - rc if rc < 0 else 1)


def echo_summary(path: Path, lines: list[dict[str, Any]]) -> None:
    """The line a finished run ends with: its directory, episodes, last CDR and EE."""
    last = lines[-1]
    click.echo(f"{path}: {plural(len(lines), 'episode')}, last CDR {last['cdr']:.3f}, "
               f"EE {last['ee_bits_per_joule']:.4g} bits/J")


@click.group(cls=OneLineGroup, context_settings={"help_option_names": HELP_OPTIONS,
                                                 "show_default": True})
@click.version_option(__version__, prog_name="zuav")
def cli() -> None:
    """zuav: energy-efficient UAV base-station fleets that learn (DACEMAD-DDQN)."""


live_option = click.option(
    "--live", metavar="[HOST:]PORT",
    help="Stream the fleet to the Foxglove app over its WebSocket protocol while the run "
         "goes on (open ws://HOST:PORT in Foxglove; HOST defaults to 127.0.0.1, this "
         "machine only; subprotocols foxglove.sdk.v1, foxglove.sdk.v1.1 and "
         "foxglove.websocket.v1). A port it cannot listen on is bad input (exit code 2). "
         "See docs/foxglove.md.")


def _interrupt(signum: int, frame: Any) -> None:
    raise KeyboardInterrupt


@cli.command()
@run_options
@live_option
@click.option("--quiet", is_flag=True,
              help="No progress bar and no phases: the run's first and last lines only.")
@user_errors
def sim(out: str | None, quiet: bool, live: str | None, **opts: Any) -> None:
    """Train in one process: the reference runner (same seed, same results).

    Writes a run directory with config.toml, episodes.jsonl and the per-step metrics
    and trajectories (steps.csv.gz, trajectory.csv.gz), the Foxglove scene every
    mesh.scene_every ticks (scene.mcap), and at the end the trained policies (policies/,
    read by `zuav eval`).
    """
    settings = resolve_settings(**opts)
    sink, watch = start_live(live, settings)  # a busy port is bad input too: one line
    # SIGTERM (a timeout, a job scheduler, `docker stop`) stops the run as Ctrl-C does:
    # run.json says interrupted, and the last line says where it stopped.
    term = signal.signal(signal.SIGTERM, _interrupt)
    try:
        phase("loading torch and the scenario", quiet)
        from zuav.sim import RunInterrupted, train

        path, lines = train(settings, out, show_progress=not quiet, watch=watch)
    except RunInterrupted:  # it said where it stopped; before the run: one line (cli)
        raise SystemExit(130) from None
    finally:
        signal.signal(signal.SIGTERM, term)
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


def start_live(address: str | None, settings: Settings) -> tuple[Any, Any]:
    """(sink, watch) of `--live`, or (None, None) without it."""
    if address is None:
        return None, None
    from zuav.foxglove.feed import watcher
    from zuav.foxglove.sink import FoxgloveSink, live_line, parse_address

    host, port = parse_address(address)
    sink = FoxgloveSink(live=(host, port))  # a taken port: one line, exit code 2
    click.echo(live_line(host, sink.port), err=True)
    return sink, watcher(sink, settings.neighbours.comm_range)


zenoh_config_option = click.option(
    "--zenoh-config", type=click.Path(dir_okay=False), metavar="FILE.json5",
    envvar="ZUAV_ZENOH_CONFIG", show_envvar=True,
    help="Zenoh config file to start from (TLS, access control; see deploy/).")


def mesh_options(fn: Callable[..., Any]) -> Callable[..., Any]:
    """How a process joins the mesh (every node command)."""
    options = [
        click.option("--connect", multiple=True, metavar="ENDPOINT",
                     help="Zenoh endpoint to connect to, e.g. tcp/10.0.0.1:7447 (repeatable)."),
        click.option("--listen", multiple=True, metavar="ENDPOINT",
                     envvar="ZUAV_LISTEN", show_envvar=True,
                     help="Endpoint to listen on for direct peer links (repeatable; "
                          "default tcp/127.0.0.1:0: loopback, any free port; the "
                          "processes `zuav up --listen-host` starts get it from "
                          "ZUAV_LISTEN)."),
        click.option("--lease-ms", type=click.IntRange(100, 60000), default=1000,
                     show_default=True,
                     help="Zenoh lease: a frozen process is declared dead after about this."),
        click.option("--log-level", type=click.Choice(["debug", "info", "warning", "error"]),
                     default="warning", show_default=True, help="Logging to stderr."),
        zenoh_config_option,
    ]
    for option in reversed(options):
        fn = option(fn)
    return fn


def key_option(fn: Callable[..., Any]) -> Callable[..., Any]:
    return click.option(
        "--key", "key_file", type=click.Path(dir_okay=False), metavar="FILE",
        help="This node's credentials (its private key and the run's public keys): "
             "RUN_DIR/keys/<node>.key, made with the run; for another machine, "
             "`zuav keys`. Every message is signed and checked (docs/protocol.md).")(fn)


def load_key(key_file: str | None, run_id: str, principal: str) -> Any:
    from zuav.mesh import identity

    if key_file is None:
        raise UserError(f"the {principal} needs --key FILE: its credentials (RUN_DIR/keys/"
                        f"{principal.replace('/', '-')}.key, or `zuav keys`)")
    return identity.load(key_file, run=run_id, principal=principal)


def run_id_option(fn: Callable[..., Any]) -> Callable[..., Any]:
    return click.option("--run", "run_id", required=True,
                        help="Id of the run to join (printed by `zuav up`, in run.json).")(fn)


def peer_config(connect: tuple[str, ...], listen: tuple[str, ...], lease_ms: int,
                log_level: str, mode: str = "peer", zenoh_config: str | None = None,
                dial_peers: bool = True) -> Any:
    import logging

    from zuav.mesh.session import make_config

    logging.basicConfig(level=log_level.upper(), stream=sys.stderr,
                        format="%(asctime)s %(name)s %(levelname)s %(message)s")
    try:
        # No multicast scouting, so there is nothing to wait for at open (scouting delay 0).
        # A client listens nowhere (whatever ZUAV_LISTEN says: its router is its link).
        # A client waits for its router (Zenoh's own would fail at once: an agent started
        # an instant before its env listens), up to CLIENT_OPEN_WAIT_MS.
        from zuav.mesh.session import CLIENT_OPEN_WAIT_MS

        client = mode == "client"
        return make_config(mode, listen=[] if client else list(listen) or ["tcp/127.0.0.1:0"],
                           connect=list(connect), lease_ms=lease_ms, scouting_delay_ms=0,
                           base_file=zenoh_config, dial_peers=dial_peers,
                           timeout_ms=CLIENT_OPEN_WAIT_MS if client else None)
    except ValueError as e:
        raise UserError(str(e)) from None


def check_zenoh_config(path: str) -> None:
    """A --zenoh-config file Zenoh cannot load is bad input: one line, nothing starts."""
    from zuav.mesh.session import make_config

    try:
        make_config("router", base_file=path, listen=[])
    except ValueError as e:
        raise UserError(str(e)) from None


def check_run_id(run_id: str) -> str:
    from zuav.mesh import keys

    try:
        return keys.check_run(run_id)
    except ValueError as e:
        raise click.BadParameter(str(e), param_hint="--run") from None


def uav_list(ctx: click.Context, param: click.Parameter, value: str | None) -> list[int] | None:
    """'0,2,5-7' -> [0, 2, 5, 6, 7]; an empty string is no UAV."""
    if value is None:
        return None
    out: list[int] = []
    try:
        for part in filter(None, (p.strip() for p in value.split(","))):
            lo, _, hi = part.partition("-")
            out.extend(range(int(lo), int(hi or lo) + 1))
    except ValueError:
        raise click.BadParameter(f"expected UAV ids like 0,2,5-7, got {value!r}") from None
    if any(u < 0 for u in out) or len(set(out)) != len(out):
        raise click.BadParameter(f"UAV ids must be distinct and >= 0, got {value!r}")
    return out


def new_run(out: str | None, opts: dict[str, Any]) -> tuple[Path, Settings, str]:
    """A new run's directory, settings and id from the run options; bad input (the
    settings, the users or SUMO files) is reported here, before anything is written."""
    from zuav.run.runlog import default_run_dir, new_run_id
    from zuav.scenarios import build_user_source

    settings = resolve_settings(**opts)
    build_user_source(settings).close()
    run_id = new_run_id()
    return (Path(out) if out else default_run_dir(settings, run_id)), settings, run_id


@contextlib.contextmanager
def storage_errors(command: str, path: Path) -> Iterator[None]:
    """A full disk or a refused write: one line naming the path, exit code 1."""
    from zuav.run.files import describe_os_error, is_storage_error

    try:
        yield
    except OSError as e:
        if not is_storage_error(e):
            raise
        click.echo(f"{command}: {describe_os_error(e, path)}", err=True)
        raise SystemExit(1) from None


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
        check_zenoh_config(zenoh_config)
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
@click.option("--resume", "resume_dir", type=click.Path(file_okay=False),
              help="Continue a run that was stopped or killed, in the same run "
                   "directory (no other run option with it). It keeps every episode up "
                   "to the last one every UAV has a checkpoint of (by default one after "
                   "every episode: all finished ones) and runs the rest again, as an "
                   "uninterrupted run would; a resume that ends short of complete with "
                   "fewer finished episodes than it found, or having finished none, "
                   "leaves the directory as it found it. "
                   "Refused for a complete run and for one still going.")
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
        given = [k for k, v in opts.items() if v not in (None, (), False)]
        if given or out:
            raise UserError("--resume continues a run with its own settings: give no "
                            f"other run option (got {', '.join(given + (['out'] if out else []))})")
        from zuav.run.resume import Resume

        resume = Resume.plan(resume_dir)
        path, settings, run_id = resume.path, resume.settings, resume.run_id
        first_episode = resume.first_episode
    else:
        path, settings, run_id = new_run(out, opts)
    n = settings.world.uavs
    from zuav.mesh.identity import credential_path, make_run_credentials

    if local_agents is not None and any(u >= n for u in local_agents):
        raise UserError(f"--local-agents names a UAV outside the fleet of {n} (0-{n - 1})")
    if protocol == "tls" and zenoh_config is None:
        raise UserError("--protocol tls needs --zenoh-config FILE with this host's "
                        "certificates (deploy/make-certs.sh makes one per host)")
    if zenoh_config is not None:
        check_zenoh_config(zenoh_config)
    layout = launcher.Layout.make(listen_host, port, env_port=env_port, protocol=protocol,
                                  zenoh_config=zenoh_config)
    live_sock = None
    if live is not None:  # as zuav sim: a taken port is bad input, before anything starts
        from zuav.foxglove.sink import listen_socket, live_line, parse_address

        live_host, live_port = parse_address(live)
        live_sock = listen_socket(live_host, live_port)
        live_port = live_sock.getsockname()[1]  # port 0: the one chosen
        live = f"[{live_host}]:{live_port}" if ":" in live_host else f"{live_host}:{live_port}"
    with storage_errors("zuav up", path):
        if resume_dir is None:
            prepare_mesh_run(path, settings, run_id)
            click.echo(f"run {run_id}: {n} agents, writing {path}", err=True)
        else:  # written only now that the input is checked
            resume.apply()
            make_run_credentials(path, run_id, n, fresh=True)  # old payloads: refused
            rerun = (f"; {plural(resume.rerun, 'finished episode')} after the last "
                     "checkpoint of every UAV run again" if resume.rerun else "")
            click.echo(f"run {run_id}: resuming at episode {first_episode + 1} (counted "
                       f"from 1), keeping {plural(first_episode, 'finished episode')}"
                       f"{rerun}", err=True)
    if live_sock is not None:
        click.echo(live_line(live_host, live_port), err=True)
    every = settings.mesh.checkpoint_every
    phase(f"{what_runs(settings, first_episode)}; Ctrl-C stops it, `zuav up --resume {path}` "
          "continues it from its last checkpoint (after "
          + ("every episode)" if every == 1 else f"the first, every {every}th and the last "
             "episode)"), quiet)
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
                         layout=layout,
                         live_fd=None if live_sock is None else live_sock.fileno())
    finally:
        if live_sock is not None:
            live_sock.close()
        if resume_dir is not None and resume.finish():  # it failed: put back as found
            undone = True
            click.echo(f"{path}: the resume ended with fewer finished episodes than the "
                       f"{resume.found} it found, or none of its own: the run directory "
                       "is back as it found it", err=True)
    if undone:
        raise SystemExit(rc if rc > 0 else 128 - rc if rc < 0 else 1)
    from zuav.run.runlog import read_episodes

    exit_unless_complete(path, rc, "run")
    echo_summary(path, read_episodes(path))


@cli.command()
@run_id_option
@click.option("--first-episode", type=click.IntRange(min=0), default=0, show_default=True,
              help="Episode to start from (a resumed run).")
@click.option("--no-dial", is_flag=True,
              help="Dial only the --connect endpoints, no peer that gossip names: for an "
                   "env every other process connects to (`zuav up` starts it so).")
@click.option("--hub", is_flag=True,
              help="Be a Zenoh router on --listen as well: the agents of this host join "
                   "as its clients, one link each (`zuav up` starts it so; see "
                   "docs/architecture.md, \"Topology\").")
@key_option
@mesh_options
@user_errors
def env(run_id: str, first_episode: int, no_dial: bool, hub: bool, key_file: str | None,
        connect: tuple[str, ...], listen: tuple[str, ...], lease_ms: int, log_level: str,
        zenoh_config: str | None) -> None:
    """The environment process: owns the world and steps it tick by tick."""
    from zuav.nodes.env import EnvNode

    ident = load_key(key_file, check_run_id(run_id), "env")
    conf = peer_config(connect, listen, lease_ms, log_level, zenoh_config=zenoh_config,
                       dial_peers=not no_dial, mode="router" if hub else "peer")
    node = EnvNode(run_id, conf, first_episode=first_episode)
    node.identity = ident
    raise SystemExit(served(node))


@cli.command()
@run_id_option
@click.option("--uav", type=click.IntRange(min=0), required=True, help="The UAV this agent flies.")
@click.option("--restore", is_flag=True,
              help="Continue from the supervisor's latest checkpoint of this UAV (a restart).")
@click.option("--no-torch", is_flag=True,
              help="Do not load torch (about 200 MB and 2 s less): for a run whose agents "
                   "need none, such as greedy DQN agents (the supervisor starts them so); "
                   "refused by a run that needs it.")
@click.option("--client", is_flag=True,
              help="Join as a Zenoh client of the --connect endpoint (a router: the env of "
                   "this host, started with --hub, or the host's own `zuav router`): one "
                   "link, no --listen (`zuav up` starts its agents so).")
@key_option
@mesh_options
@user_errors
def agent(run_id: str, uav: int, restore: bool, no_torch: bool, client: bool,
          key_file: str | None, connect: tuple[str, ...], listen: tuple[str, ...],
          lease_ms: int, log_level: str, zenoh_config: str | None) -> None:
    """One UAV's learner, in its own process."""
    ident = load_key(key_file, check_run_id(run_id), f"uav/{uav}")
    if not no_torch:
        import torch  # noqa: F401  before the Zenoh session: see zuav.nodes.agent
    from zuav.nodes.agent import AgentNode

    conf = peer_config(connect, listen, lease_ms, log_level, zenoh_config=zenoh_config,
                       mode="client" if client else "peer")
    node = AgentNode(run_id, uav, conf, restore=restore)
    node.identity = ident
    raise SystemExit(served(node))


@cli.command()
@click.option("--run-dir", type=click.Path(file_okay=False, exists=True), required=True,
              help="Run directory made by `zuav up` (config.toml, run.json).")
@click.option("--spawn", is_flag=True, help="Start the env and the agents on this machine.")
@click.option("--agents", callback=uav_list, metavar="IDS",
              help="With --spawn, the UAVs whose agents to start, e.g. 0-4 (default: all).")
@click.option("--progress", is_flag=True, help="Show a progress bar on stderr.")
@click.option("--first-episode", type=click.IntRange(min=0), default=0, show_default=True,
              help="Episode the run starts from (a resumed run: agents restore the "
                   "checkpoints of the episode before it).")
@click.option("--adopt", is_flag=True,
              help="Take over a run still going whose supervisor died: continue its run "
                   "directory, and with --spawn find its env and agents among this process "
                   "group's processes (zuav up does this).")
@click.option("--env-listen", metavar="ENDPOINT", default=None,
              help="With --spawn: the env accepts peers on this endpoint and every agent "
                   "connects to it besides the first --connect, so that a restarted agent "
                   "rejoins through the env when the router is gone (zuav up does this).")
@click.option("--live", metavar="[HOST:]PORT", default=None,
              help="Serve the fleet to the Foxglove app on this address (zuav up --live).")
@click.option("--live-fd", type=click.IntRange(min=0), default=None, hidden=True,
              help="A socket listening on the --live address, inherited from zuav up.")
@key_option
@mesh_options
@user_errors
def supervisor(run_dir: str, spawn: bool, agents: list[int] | None, progress: bool,
               first_episode: int, adopt: bool, env_listen: str | None, live: str | None,
               live_fd: int | None, key_file: str | None, connect: tuple[str, ...],
               listen: tuple[str, ...], lease_ms: int, log_level: str,
               zenoh_config: str | None) -> None:
    """Watch a run's processes and write its run directory and MCAP recording."""
    from zuav.nodes.supervisor import SupervisorNode

    if spawn and not connect:
        raise click.UsageError("--spawn needs --connect (the endpoint children join)")
    if env_listen is not None:
        from zuav.mesh.session import check_endpoint

        try:  # agents connect to it: a concrete port, like a --connect endpoint
            env_listen = check_endpoint(env_listen)
        except ValueError as e:
            raise click.BadParameter(str(e), param_hint="--env-listen") from None
    from zuav.mesh import identity

    ident = identity.load(key_file or identity.credential_path(run_dir, "supervisor"),
                          principal="supervisor")
    conf = peer_config(connect, listen, lease_ms, log_level, zenoh_config=zenoh_config)
    from zuav.nodes.launcher import EXIT_UNRECOVERABLE
    from zuav.run.files import describe_os_error, is_storage_error

    try:  # a full disk or a refused write: one line (the node's), and no restart
        node = SupervisorNode(Path(run_dir), conf, connect=connect[0] if connect else None,
                              spawn=spawn, progress=progress, lease_ms=lease_ms,
                              agents=agents, first_episode=first_episode, adopt=adopt,
                              env_listen=env_listen, live=live, live_fd=live_fd,
                              zenoh_config=None if zenoh_config is None
                              else str(Path(zenoh_config).resolve()))
    except OSError as e:
        if not is_storage_error(e):
            raise
        click.echo(f"zuav supervisor: {describe_os_error(e, run_dir)}", err=True)
        raise SystemExit(EXIT_UNRECOVERABLE) from None
    node.identity = ident  # its run is checked against the run directory's in serve
    try:
        rc = served(node)
    except OSError as e:
        if not is_storage_error(e):
            raise
        rc = EXIT_UNRECOVERABLE
    raise SystemExit(rc)


@cli.command()
@click.option("--listen", multiple=True, metavar="ENDPOINT", default=("tcp/127.0.0.1:7447",),
              show_default=True, help="Endpoint to accept peers on (repeatable).")
@click.option("--connect", multiple=True, metavar="ENDPOINT",
              help="A router of the run to join (repeatable): a host's own router joins "
                   "the run's router and env, and that host's agents are its clients "
                   "(deploy/README.md, \"Many agents on a host\").")
@click.option("--lease-ms", type=click.IntRange(100, 60000), default=10000,
              show_default=True,
              help="Zenoh lease the router announces: its peers notice it frozen or cut "
                   "off after about this (zuav up gives it the run's mesh.lease_ms).")
@click.option("--log-level", type=click.Choice(["debug", "info", "warning", "error"]),
              default="warning", show_default=True, help="Logging to stderr.")
@zenoh_config_option
@user_errors
def router(listen: tuple[str, ...], connect: tuple[str, ...], lease_ms: int,
           log_level: str, zenoh_config: str | None) -> None:
    """A Zenoh router (in Python): the meeting point of a run's processes."""
    from zuav.nodes.router import RouterNode

    conf = peer_config(connect, listen, lease_ms, log_level, mode="router",
                       zenoh_config=zenoh_config)
    raise SystemExit(served(RouterNode(conf)))


@cli.command()
@click.option("--fd", type=click.IntRange(min=0), required=True,
              help="The socket the supervisor sends its requests on.")
@click.option("--no-torch", is_flag=True, help="Agents that need no torch: not imported.")
def zygote(fd: int, no_torch: bool) -> None:
    """Fork the supervisor's agents from one warm process (started by the supervisor)."""
    from zuav.nodes.zygote import serve

    raise SystemExit(serve(fd, torch=not no_torch))


@cli.command("keys")
@click.option("--run-dir", type=click.Path(file_okay=False, exists=True), required=True,
              help="The run directory (made by `zuav up`), whose keys/ holds every node's.")
@click.option("--uav", type=click.IntRange(min=0), help="The credentials of this UAV's agent.")
@click.option("--env", "env_key", is_flag=True, help="The env's credentials instead.")
@click.option("--out", type=click.Path(dir_okay=False), required=True,
              help="File to write (0600), to copy to the machine that runs the node.")
@user_errors
def keys_cmd(run_dir: str, uav: int | None, env_key: bool, out: str) -> None:
    """Write one node's credentials, for a node started by hand on another machine
    (`zuav agent --key FILE`). Anyone who holds them can speak for that node."""
    from zuav.mesh import identity
    from zuav.run.runlog import read_run

    if (uav is None) == (not env_key):
        raise UserError("give exactly one of --uav N and --env")
    principal = "env" if env_key else f"uav/{uav}"
    _, meta = read_run(Path(run_dir))
    src = identity.credential_path(run_dir, principal)
    if not src.exists():
        raise UserError(f"{run_dir} has no credentials of {principal} ({src})")
    if Path(out).exists():
        raise UserError(f"{out} exists already: not overwritten")
    identity.load(src, run=meta.get("run"), principal=principal).write(out)
    click.echo(f"{out}: the credentials of {principal} in run {meta.get('run')}", err=True)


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
        lines = evaluate(run_dir, episodes, out, show_progress=not quiet, sumo_cfg=sumo_cfg)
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
    """Compare runs as the paper does: CDR (mean over the steps and last step), EE and
    energy over the episodes, the approaches after training (see --after), UAV
    trajectories, and report.md with the numbers next to the paper's claims, as relative
    gains and as absolute differences."""
    from zuav.report import make_report, parse_after, parse_shown

    rep = make_report(run_dirs, out, parse_shown(episodes_shown), after=parse_after(after))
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


def main() -> None:
    cli(prog_name="zuav")


if __name__ == "__main__":
    main()
