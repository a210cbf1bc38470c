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

Memory is the same: a fleet larger than the host's free memory (or its container's
limit, a cgroup's ``memory.max``) brings the kernel's OOM killer, which ends processes
of the run one after another, far from the cause; the supervisor restarts them into the
same shortage. `check_fleet` refuses such a fleet too (`memory_needed`). And a limit on
each process's address space (`ulimit -v`, common on shared login nodes) below what one
of the run's processes reserves (`VIRTUAL_PER_PROCESS`: Zenoh's threads and their
allocator arenas, torch) made the env abort in Zenoh ("memory allocation of 1 bytes
failed") and the run fail on "exit code -6": it is raised to the hard limit as the
others are, and a hard limit below it refused.
"""

from __future__ import annotations

import os

try:
    import resource
except ImportError:  # not POSIX: nothing to raise or check
    resource = None  # type: ignore[assignment]

__all__ = ["FILES_PER_HUB", "OPEN_FILES_CAP", "THREADS_PER_AGENT", "THREADS_PER_RUN",
           "VIRTUAL_PER_PROCESS", "check_address_space", "check_fleet", "files_needed",
           "memory_needed", "raise_limits", "threads_needed"]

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


MIB = 1 << 20
MEMORY_PER_AGENT = 64 * MIB
"""An agent that loads torch and learns: 43-47 MiB of PSS measured (forked from the
zygote, torch's pages shared), with a margin for its replay buffer and batches."""
MEMORY_PER_GREEDY_AGENT = 20 * MIB
"""An agent without torch (a greedy DQN fleet): 12-13 MiB of PSS measured."""
MEMORY_PER_RUN = 512 * MIB
"""The rest of a run on one host: the env (93 MiB at 100 UAVs and 10,000 users), the
supervisor (86), the router (33), the launcher and the zygote, and a margin."""
VIRTUAL_PER_PROCESS = 2 << 30
"""The address space one process of a run may reserve: 1.27-1.35 GiB of peak virtual
size measured (VmPeak) for the env, the supervisor, the router and a learning agent of
a 3-UAV run on this 2-core machine (each thread's stack and malloc arena count, so a
machine with more cores reserves more), with a margin."""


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
    """Raise this process's soft limits on open files (at most `OPEN_FILES_CAP`), on
    processes and on its address space to its hard ones; its children inherit them."""
    if resource is None:
        return
    _raise(resource.RLIMIT_NOFILE, OPEN_FILES_CAP)
    if hasattr(resource, "RLIMIT_NPROC"):
        _raise(resource.RLIMIT_NPROC)
    if hasattr(resource, "RLIMIT_AS"):
        _raise(resource.RLIMIT_AS)


def files_needed(agents: int) -> int:
    """The open files of the process that holds a link per agent (the env as the hub)."""
    return agents + FILES_PER_HUB


def threads_needed(agents: int) -> int:
    """The threads of a run of `agents` agents on one host."""
    return agents * THREADS_PER_AGENT + THREADS_PER_RUN


def memory_needed(agents: int, torch: bool = True) -> int:
    """The bytes of memory a run of `agents` agents needs on one host."""
    return agents * (MEMORY_PER_AGENT if torch else MEMORY_PER_GREEDY_AGENT) + MEMORY_PER_RUN


def _read_int(path: str) -> int | None:
    try:
        with open(path) as f:
            text = f.read().strip()
    except OSError:
        return None
    return int(text) if text.isdigit() else None  # "max": no limit


CGROUPS = "/sys/fs/cgroup"
"""Where the cgroup file systems are mounted (v2 there, v1 under memory/)."""
OWN_CGROUP = "/proc/self/cgroup"


def _cgroup_room() -> int | None:
    """The memory this process's cgroup (and those above it) may still take: the least
    of limit minus usage (cgroup v2's memory.max, v1's limit_in_bytes), or None."""
    rooms: list[int] = []
    try:
        with open(OWN_CGROUP) as f:
            lines = f.read().splitlines()
    except OSError:
        return None
    for line in lines:
        _, controllers, path = (line.split(":", 2) + ["", ""])[:3]
        if controllers == "":  # v2
            root, limit_file, used_file = CGROUPS, "memory.max", "memory.current"
        elif "memory" in controllers.split(","):  # v1
            root, limit_file = f"{CGROUPS}/memory", "memory.limit_in_bytes"
            used_file = "memory.usage_in_bytes"
        else:
            continue
        d = root + path.rstrip("/")  # from this process's group up to the root
        while d.startswith(root):
            limit, used = _read_int(f"{d}/{limit_file}"), _read_int(f"{d}/{used_file}")
            if limit is not None and used is not None and limit < 1 << 60:  # v1: no limit
                rooms.append(max(0, limit - used))
            if d == root:
                break
            d = d.rsplit("/", 1)[0]
    return min(rooms) if rooms else None


def available_memory() -> int | None:
    """The memory a new run may take on this host: the kernel's MemAvailable, or less
    if this process's cgroup has less room; None where neither can be read."""
    avail = None
    try:
        with open("/proc/meminfo") as f:
            for line in f:
                if line.startswith("MemAvailable:"):
                    avail = int(line.split()[1]) * 1024
                    break
    except (OSError, ValueError, IndexError):
        avail = None
    room = _cgroup_room()
    if avail is None or (room is not None and room < avail):
        return room
    return avail


def _gib(n: int) -> str:
    return f"{n / (1 << 30):.1f} GiB"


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


def check_address_space() -> str | None:
    """Why this process (and its children) may not reserve the address space a run's
    process does (`ulimit -v` below `VIRTUAL_PER_PROCESS` once raised to the hard
    limit), in one line, or None."""
    if resource is None:
        return None
    raise_limits()
    if not hasattr(resource, "RLIMIT_AS"):
        return None
    space = _limit(resource.RLIMIT_AS)
    if space is None or space >= VIRTUAL_PER_PROCESS:
        return None
    hard = resource.getrlimit(resource.RLIMIT_AS)[1]
    top = "unlimited" if hard == resource.RLIM_INFINITY else f"{hard // 1024} KiB"
    return (f"a run's process reserves up to about 1.4 GiB of virtual memory (torch, "
            f"Zenoh's and the recorder's threads), and this shell allows {space // MIB} MiB "
            f"a process (`ulimit -v`; hard limit {top}): raise it to "
            f"{_gib(VIRTUAL_PER_PROCESS)} or more (`ulimit -v unlimited`)")


def check_fleet(agents: int, local: int | None = None, torch: bool = True) -> str | None:
    """Why this host cannot run the env (a link to each of `agents` agents), the
    supervisor and `local` of the agents (default: all; `torch`: they load it) under its
    limits, raised first, or in its free memory (one line), or None."""
    here = agents if local is None else local
    need, free = memory_needed(here, torch), available_memory()
    if free is not None and free < need:
        each = (MEMORY_PER_AGENT if torch else MEMORY_PER_GREEDY_AGENT) // MIB
        return (f"{here} agents and the run's other processes need about {_gib(need)} of "
                f"memory on this host (about {each} MiB an agent), and it has "
                f"{_gib(free)} available: run fewer UAVs, or some of the agents on another "
                "host (deploy/README.md)")
    too_little = check_address_space()  # (the limits raised first)
    if too_little is not None or resource is None:
        return too_little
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
    need, held = threads_needed(here), _tasks_of_this_user()
    if procs - held < need:
        hard = resource.getrlimit(resource.RLIMIT_NPROC)[1]
        return (f"{here} agents and the run's other processes need about {need} threads, "
                f"and this user may start {max(0, procs - held)} more (`ulimit -u` {procs}, "
                f"hard limit {hard}, counts threads; {held} held now): raise the limit, or "
                "run some of the agents on another host (deploy/README.md)")
    return None
