"""The command line's common parts: the `zuav` group (one-line user errors, help by
kind of command), the shared option decorators (run settings, mesh, credentials), and
the helpers the commands share (settings resolution, a new run directory, storage
errors, the node runner `served`)."""

from __future__ import annotations

import contextlib
import functools
import signal
import sys
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import Any

import click

from zuav import registry
from zuav.config import PRESETS, Settings
from zuav.errors import ZuavError
from zuav.progress import plural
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
    sends one to the whole group each time) or hang-up is ignored, so that it cannot
    interrupt the interpreter's own shutdown with a traceback."""
    import os

    from zuav.nodes.procgroup import LIFELINE_CHILD_DELAY_S, watch_lifeline

    # Started by `zuav up`: stop once its launcher is gone, even killed (the env and the
    # agents give the supervisor a moment to stop them first).
    watch_lifeline(LIFELINE_CHILD_DELAY_S if node.role in ("env", "agent") else 0.0)
    try:
        rc = node.serve()
    finally:
        signal.signal(signal.SIGINT, signal.SIG_IGN)
        signal.signal(signal.SIGHUP, signal.SIG_IGN)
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
    """Turn ZuavError from the library into UserError, and a write the disk refused
    anywhere in the command (`storage_errors`) into one line and exit code 1."""

    @functools.wraps(fn)
    def wrapper(*args: Any, **kwargs: Any) -> Any:
        try:
            where = kwargs.get("out") or "the output directory"
            with storage_errors(click.get_current_context().command_path, Path(where)):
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
                          "line 'x,y' is a header (or any columns among them x and y, "
                          "taken by name), '#' lines are skipped; commas, semicolons "
                          "(decimal commas then) or tabs (overrides --scenario)."),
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
                          "freezes, both runners drop beacons alike); drop:stats:P loses "
                          "agents' statistics on the way to zuav up's supervisor."),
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

    try:
        _, meta = read_run(path)
    except ZuavError as e:  # removed while it ran (the supervisor said so), or unreadable
        meta = {"status": "gone: no run directory left there" if not path.exists()
                else f"unreadable ({e})"}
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


def check_zenoh_config(path: str, protocol: str = "tcp") -> None:
    """A --zenoh-config file Zenoh cannot load, or one without the certificates its
    `protocol` (tls) needs, is bad input: one line, nothing starts."""
    from zuav.mesh.session import make_config

    try:  # every process of a run listens and connects on `protocol`
        make_config("router", base_file=path, listen=[f"{protocol}/127.0.0.1:0"],
                    connect=[f"{protocol}/127.0.0.1:7447"])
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
