"""Emulated hosts for tests: network namespaces joined by veth pairs.

`two_hosts()` makes namespaces ``a`` and ``b`` (unique names), each with loopback up and
one end of a veth pair, addressed `A_ADDR` and `B_ADDR` (the addresses live only inside
the test's own namespaces, so any number of tests can use the same ones).
`hosts("a", "b", "c")` makes more, in a star around ``a``: a veth pair from ``a`` to each
other host, the k-th addressed 10.18.k.1 (``a``'s end, `Hosts.hub_addr`) and 10.18.k.2.
`Hosts.start` runs a command in one of them in its own session (process group), `cut` / `heal` take
the link down and up (a partition: ``ip link set DEV down``; this kernel has no netem).
On leaving, every process started here is killed by its process group and both
namespaces are deleted (which deletes the veth pair), whatever happened.

Needs root (or CAP_NET_ADMIN) and iproute2; `skip_reason()` says why not, for a
`pytest.skip`.
"""

from __future__ import annotations

import itertools
import os
import shutil
import signal
import subprocess
from collections.abc import Iterator, Sequence
from contextlib import contextmanager
from typing import Any

A_ADDR = "10.18.0.1"
B_ADDR = "10.18.0.2"
_PREFIX = 24
_count = itertools.count()


def _ip(*args: str, ns: str | None = None, check: bool = True) -> subprocess.CompletedProcess:
    cmd = ["ip", *(["netns", "exec", ns, "ip"] if ns else []), *args]
    return subprocess.run(cmd, capture_output=True, text=True, timeout=20, check=check)


def skip_reason() -> str | None:
    """Why network namespaces cannot be made here (None: they can)."""
    if shutil.which("ip") is None:
        return "needs iproute2 (the `ip` command) to make network namespaces"
    name = f"zuavchk{os.getpid()}"
    r = subprocess.run(["ip", "netns", "add", name], capture_output=True, text=True,
                       timeout=20)
    if r.returncode != 0:
        return f"cannot make a network namespace (needs root): {r.stderr.strip()}"
    subprocess.run(["ip", "netns", "del", name], capture_output=True, timeout=20)
    return None


class Hosts:
    """Namespaces, the first (``a``) joined to each of the others by a veth pair."""

    def __init__(self, names: Sequence[str] = ("a", "b")) -> None:
        tag = f"{os.getpid() % 100000}x{next(_count)}"
        self.names = list(names)
        hub, others = self.names[0], self.names[1:]
        self.ns = {h: f"zuav{tag}{h}" for h in self.names}
        # Per link k (to the k-th other host): a veth pair, names of 15 chars at most.
        self.links = [(f"zv{tag}{h}{hub}", f"zv{tag}{h}", h) for h in others]
        self.dev = {h: f"zv{tag}{h}" for h in others}
        self.dev[hub] = self.links[0][0]
        self.addr = {h: f"10.18.{k}.2" for k, h in enumerate(others)}
        self.addr[hub] = A_ADDR
        self.hub_addr = {h: f"10.18.{k}.1" for k, h in enumerate(others)}
        """The address of ``a`` on its link to each other host."""
        self.procs: list[subprocess.Popen] = []

    def create(self) -> None:
        hub = self.names[0]
        for h in self.names:
            _ip("netns", "add", self.ns[h])
            _ip("link", "set", "lo", "up", ns=self.ns[h])
        for (hub_dev, dev, h) in self.links:
            _ip("link", "add", hub_dev, "netns", self.ns[hub], "type", "veth",
                "peer", "name", dev, "netns", self.ns[h])
            for ns, d, a in ((self.ns[hub], hub_dev, self.hub_addr[h]),
                             (self.ns[h], dev, self.addr[h])):
                _ip("addr", "add", f"{a}/{_PREFIX}", "dev", d, ns=ns)
                _ip("link", "set", d, "up", ns=ns)

    def start(self, host: str, cmd: Sequence[str], **kw: Any) -> subprocess.Popen:
        """`cmd` in host `host`'s namespace, in a new session (so `close` can end it and
        all it started by its process group)."""
        kw.setdefault("stdin", subprocess.DEVNULL)
        p = subprocess.Popen(["ip", "netns", "exec", self.ns[host], *cmd],
                             start_new_session=True, **kw)
        self.procs.append(p)
        return p

    def cut(self, host: str = "b") -> None:
        """Take `host`'s end of the link down: nothing passes either way."""
        _ip("link", "set", self.dev[host], "down", ns=self.ns[host])

    def heal(self, host: str = "b") -> None:
        _ip("link", "set", self.dev[host], "up", ns=self.ns[host])

    def close(self) -> None:
        for p in self.procs:
            if p.poll() is None:
                try:
                    os.killpg(p.pid, signal.SIGKILL)
                except (ProcessLookupError, PermissionError):
                    pass
            try:
                p.wait(timeout=10)
            except subprocess.TimeoutExpired:
                pass
        for h in self.names:
            _ip("netns", "del", self.ns[h], check=False)


@contextmanager
def hosts(*names: str) -> Iterator[Hosts]:
    """Hosts `names`, the first joined to each of the others by a link; every process
    started on them is ended, and the namespaces are deleted, on the way out."""
    made = Hosts(names)
    try:
        made.create()
        yield made
    finally:
        made.close()


def two_hosts() -> Any:
    """Hosts ``a`` and ``b`` joined by a link (`hosts`)."""
    return hosts("a", "b")
