"""`python -m zuav`, and the `zuav` command (`entry`)."""

from __future__ import annotations

import signal
import sys

STOP_SIGNALS = (signal.SIGINT, signal.SIGTERM, signal.SIGHUP)
"""`zuav.interrupt.STOP_SIGNALS`, named here before anything of zuav is imported."""


def entry() -> None:
    """The `zuav` command. A Ctrl-C while Python still imports zuav (a process of a run
    that has just been started: the terminal's Ctrl-C goes to all of them) ends it with
    code 130 and no traceback, as one a moment later does; a zuav parent starts its
    children with the stop signals blocked (`zuav.interrupt.starting_children`), so one
    that came before this point is taken here."""
    try:
        if hasattr(signal, "pthread_sigmask"):  # blocked by a zuav parent while we started
            signal.pthread_sigmask(signal.SIG_UNBLOCK, STOP_SIGNALS)
        from zuav.cli import main
    except KeyboardInterrupt:
        sys.exit(130)
    main()


if __name__ == "__main__":
    entry()
