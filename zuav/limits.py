"""A process's open-file limit: raised as far as the system allows, and checked against
what a fleet needs before a run starts.

The run's hub (the env, or a host's router) holds a link per agent, each a socket, on
top of about twenty files of its own; a 60-UAV run needs some 85 open files in the env.
Shells often allow fewer than the system would (`ulimit -n`: 1024, and 256 on macOS,
against a hard limit of thousands), and a process that runs out fails in whatever it
opens next (an import, a socket, a checkpoint), far from the cause. So every zuav
process raises its soft limit to the hard one at start (`raise_open_files`, as servers
such as Ray's do), and `zuav up` refuses a fleet the hard limit cannot hold
(`check_open_files`), in one line that names the setting.
"""

from __future__ import annotations

try:
    import resource
except ImportError:  # not POSIX: nothing to raise or check
    resource = None  # type: ignore[assignment]

__all__ = ["FILES_PER_HUB", "OPEN_FILES_CAP", "check_open_files", "open_files_needed",
           "raise_open_files"]

OPEN_FILES_CAP = 1 << 16
"""The highest soft limit set: code that walks every possible descriptor (a child's
close_fds on an old kernel) would take long past it, and no run here needs more."""
FILES_PER_HUB = 64
"""A hub's open files besides one per agent: Zenoh's runtime (epoll, event and timer
descriptors), the listening sockets, the run's files; 23 measured with 60 agents, so
this leaves a margin."""


def raise_open_files() -> int | None:
    """Raise this process's soft open-file limit to its hard one (at most
    `OPEN_FILES_CAP`); the soft limit now, or None where there is none to read."""
    if resource is None:
        return None
    soft, hard = resource.getrlimit(resource.RLIMIT_NOFILE)
    want = OPEN_FILES_CAP if hard == resource.RLIM_INFINITY else min(hard, OPEN_FILES_CAP)
    if soft == resource.RLIM_INFINITY or soft >= want:
        return soft
    try:
        resource.setrlimit(resource.RLIMIT_NOFILE, (want, hard))
    except (ValueError, OSError):  # a sandbox that refuses: keep what there is
        return soft
    return want


def open_files_needed(agents: int) -> int:
    """The open files of the process that holds a link per agent (the env as the hub)."""
    return agents + FILES_PER_HUB


def check_open_files(agents: int) -> str | None:
    """Why this machine cannot hold a hub of `agents` links (one line), or None."""
    if resource is None:
        return None
    soft = raise_open_files()
    need = open_files_needed(agents)
    if soft is None or soft == resource.RLIM_INFINITY or soft >= need:
        return None
    _, hard = resource.getrlimit(resource.RLIMIT_NOFILE)
    return (f"{agents} agents need about {need} open files in the env (a link to each), "
            f"and this shell allows {soft} (`ulimit -n`; hard limit {hard}): raise the "
            "limit, or run some of the agents on another host (deploy/README.md)")
