"""A run's process limits, open files and threads: raised as far as the system allows,
and checked against what a fleet needs before a run starts.

The run's hub (the env, or a host's router) holds a link per agent, each a socket, on
top of about twenty files of its own: a 60-UAV run needs some 85 open files in the env.
And every process of a run has threads (an agent 8, more while it learns; the env, the
supervisor and the router about 40 each: Zenoh's runtime), all counted against the
user's limit on processes (`ulimit -u`, which counts threads), with the user's other
processes. Shells often allow fewer files than the system would (`ulimit -n`: 1024,
256 on macOS, against a hard limit of thousands), and shared machines fewer processes;
a process that runs out fails in whatever it opens or starts next (an import, a
socket, Zenoh's runtime, which panics), far from the cause, and the run's processes
with it.

So every zuav process raises its soft limits to the hard ones at start
(`raise_limits`, as servers such as Ray's do), and `zuav up` refuses a fleet that the
limits cannot hold (`check_fleet`), in one line that names the setting.
"""

from __future__ import annotations

import os

try:
    import resource
except ImportError:  # not POSIX: nothing to raise or check
    resource = None  # type: ignore[assignment]

__all__ = ["FILES_PER_HUB", "OPEN_FILES_CAP", "THREADS_PER_AGENT", "THREADS_PER_RUN",
           "check_fleet", "files_needed", "raise_limits", "threads_needed"]

OPEN_FILES_CAP = 1 << 16
"""The highest soft open-file limit set: code that walks every possible descriptor (a
child's close_fds on an old kernel) would take long past it, and no run needs more."""
FILES_PER_HUB = 64
"""A hub's open files besides one per agent: Zenoh's runtime (epoll, event and timer
descriptors), the listening sockets, the run's files; 23 measured with 60 agents, so
this leaves a margin."""
THREADS_PER_AGENT = 10
"""An agent's threads: 7 or 8 measured (Zenoh's runtime as a client, zuav's own), one
more for its learner, and a margin for torch's."""
THREADS_PER_RUN = 160
"""The threads of the rest of a run on one host: the env, the supervisor and the router
about 40 each (Zenoh's 32 receiving threads among them) at 10 and at 100 UAVs, the
launcher, the zygote, and a margin."""


def _raise(which: int, cap: int | None = None) -> int:
    soft, hard = resource.getrlimit(which)
    want = hard if cap is None or (hard != resource.RLIM_INFINITY and hard < cap) else cap
    if soft == resource.RLIM_INFINITY or (want != resource.RLIM_INFINITY and soft >= want):
        return soft
    try:
        resource.setrlimit(which, (want, hard))
    except (ValueError, OSError):  # a sandbox that refuses: keep what there is
        return soft
    return want


def raise_limits() -> None:
    """Raise this process's soft limits on open files (at most `OPEN_FILES_CAP`) and on
    processes to its hard ones; its children inherit them."""
    if resource is None:
        return
    _raise(resource.RLIMIT_NOFILE, OPEN_FILES_CAP)
    if hasattr(resource, "RLIMIT_NPROC"):
        _raise(resource.RLIMIT_NPROC)


def files_needed(agents: int) -> int:
    """The open files of the process that holds a link per agent (the env as the hub)."""
    return agents + FILES_PER_HUB


def threads_needed(agents: int) -> int:
    """The threads of a run of `agents` agents on one host."""
    return agents * THREADS_PER_AGENT + THREADS_PER_RUN


def _limit(which: int) -> int | None:
    soft = resource.getrlimit(which)[0]
    return None if soft == resource.RLIM_INFINITY else soft


def _tasks_of_this_user() -> int:
    """The threads this user's processes hold now (what `ulimit -u` counts), or 0 where
    there is no /proc to count them in."""
    uid, n = os.getuid(), 0
    try:
        pids = [p for p in os.listdir("/proc") if p.isdigit()]
    except OSError:
        return 0
    for pid in pids:
        try:
            if os.stat(f"/proc/{pid}").st_uid == uid:
                n += len(os.listdir(f"/proc/{pid}/task"))
        except OSError:  # gone meanwhile, or not ours to look at
            continue
    return n


def _exempt() -> bool:
    """Root: its processes are not held to `ulimit -u`."""
    return os.geteuid() == 0


def check_fleet(agents: int, local: int | None = None) -> str | None:
    """Why this host cannot run the env (a link to each of `agents` agents), the
    supervisor and `local` of the agents (default: all) under its limits, raised first
    (one line), or None."""
    if resource is None:
        return None
    raise_limits()
    files, need = _limit(resource.RLIMIT_NOFILE), files_needed(agents)
    if files is not None and files < need:
        hard = resource.getrlimit(resource.RLIMIT_NOFILE)[1]
        return (f"{agents} agents need about {need} open files in the env (a link to each), "
                f"and this shell allows {files} (`ulimit -n`; hard limit {hard}): raise the "
                "limit, or run some of the agents on another host (deploy/README.md)")
    if not hasattr(resource, "RLIMIT_NPROC") or _exempt():
        return None
    procs = _limit(resource.RLIMIT_NPROC)
    if procs is None:
        return None
    here = agents if local is None else local
    need, held = threads_needed(here), _tasks_of_this_user()
    if procs - held < need:
        hard = resource.getrlimit(resource.RLIMIT_NPROC)[1]
        return (f"{here} agents and the run's other processes need about {need} threads, "
                f"and this user may start {max(0, procs - held)} more (`ulimit -u` {procs}, "
                f"hard limit {hard}, counts threads; {held} held now): raise the limit, or "
                "run some of the agents on another host (deploy/README.md)")
    return None
