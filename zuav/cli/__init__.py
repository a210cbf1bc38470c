"""The `zuav` command line: a thin click layer over the library.

Settings are resolved in one order everywhere: the defaults, then `--preset NAME` (a
TOML file shipped in zuav/presets/), then `--config FILE.toml`, then the named options
(`--uavs`, `--episodes`...), then each `--set section.key=value`.
Every user error (a bad option, a malformed config or users file) is one line on
stderr and exit code 2; nothing is created before the input has been checked.

The group and the shared options are `zuav.cli.base`; the user's commands
`zuav.cli.runs`; the node commands `zuav.cli.nodes`.
"""

from __future__ import annotations

import faulthandler
import signal

from zuav import console, limits
from zuav.cli import nodes, runs  # noqa: F401  (each registers its commands on `cli`)
from zuav.cli.base import UserError, cli, resolve_settings, served

__all__ = ["UserError", "cli", "main", "resolve_settings", "served"]


def main() -> None:
    console.open_std_fds()  # closed by the caller (`>&-`): on /dev/null, before any file
    # `kill -USR1 <pid>` prints where every thread of a zuav process is, on its stderr:
    # for a run that seems stuck (it goes on afterwards).
    if hasattr(signal, "SIGUSR1"):
        faulthandler.register(signal.SIGUSR1, all_threads=True)
    console.guard()  # a console that goes away (`| tee` ended) fails no run
    limits.raise_limits()  # open files and threads: as many as the system allows
    cli(prog_name="zuav")


if __name__ == "__main__":
    main()
