"""The node commands: the processes `zuav up` starts, which run by hand across machines
(`env`, `agent`, `supervisor`, `router`), the agents' `zygote`, and `keys` (a node's
credentials out of a run directory)."""

from __future__ import annotations

from pathlib import Path

import click

from zuav.cli.base import (
    UserError,
    check_run_id,
    cli,
    key_option,
    load_key,
    mesh_options,
    peer_config,
    run_id_option,
    served,
    uav_list,
    user_errors,
    zenoh_config_option,
)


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


@cli.command(hidden=True)  # the supervisor's, never a user's: not in `zuav --help`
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
