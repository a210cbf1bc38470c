"""A node's lifecycle, in process: on_start, main, on_stop in that order on every exit
path, messages through the inbox on the node's thread, a stop request that ends `main`,
and everything released. Synchronised by events with bounded waits."""

from __future__ import annotations

import signal
import subprocess
import sys
import textwrap
import threading
from typing import Any

import pytest

from zuav.errors import ZuavError
from zuav.mesh import identity, keys
from zuav.mesh.codec import encode
from zuav.mesh.messages import Control
from zuav.mesh.session import make_config
from zuav.nodes.actor import Node

WAIT_S = 30.0
CREDENTIALS = identity.generate("lifecycle", 2)


class Probe(Node):
    role = "probe"
    principal = "supervisor"  # whose credentials it holds: it receives the env's Control

    def __init__(self, fail: bool = False) -> None:
        super().__init__("lifecycle", make_config(
            "peer", listen=["tcp/127.0.0.1:0"], connect=[], scouting_delay_ms=0))
        self.creds = identity.generate("lifecycle", 2)  # its own: a node refuses copies
        self.identity = self.creds["supervisor"]
        self.fail = fail
        self.calls: list[str] = []
        self.received: list[Control] = []
        self.handled_on: set[str] = set()
        self.in_main = threading.Event()

    def on_start(self) -> None:
        self.calls.append("start")
        assert self.session is not None  # the env's publisher, on our session
        self.pub = self.session.declare_publisher(keys.control(self.run))
        self.env_seal = self.creds["env"].sealer(keys.control(self.run))
        self.subscribe(keys.control(self.run), self.on_control)
        self.subscribe(keys.world(self.run), lambda s: None)

    def on_control(self, sample: Any) -> None:
        self.handled_on.add(threading.current_thread().name)
        c = self.decode(sample, Control)
        if c is not None:
            self.received.append(c)

    def main(self) -> int:
        self.calls.append("main")
        self.pub.put(self.env_seal(b"not msgpack"))  # dropped and counted, never handled
        self.pub.put(self.env_seal(encode(Control(run=self.run, command="done", episode=4))))
        assert self.pump(lambda: bool(self.received), timeout=WAIT_S)
        self.in_main.set()
        if self.fail:
            raise RuntimeError("boom")
        self.pump()  # until a stop is requested
        return 130 if self.stop_requested.is_set() else 0

    def on_stop(self) -> None:
        self.calls.append("stop")

    def on_failure(self, exc: BaseException) -> None:
        self.calls.append(f"failure:{type(exc).__name__}")


def _stop_when_in_main(node: Probe) -> threading.Thread:
    def stop() -> None:
        if node.in_main.wait(WAIT_S):
            node.request_stop("test")
    t = threading.Thread(target=stop, daemon=True)
    t.start()
    return t


def test_a_node_runs_start_main_stop_and_releases_everything() -> None:
    node = Probe()
    before = signal.getsignal(signal.SIGINT)
    stopper = _stop_when_in_main(node)
    assert node.serve() == 130  # main ended by the stop request
    stopper.join(WAIT_S)
    assert node.calls == ["start", "main", "stop"]
    assert node.received == [Control(run="lifecycle", command="done", episode=4)]
    assert node.handled_on == {threading.current_thread().name}  # the node's own thread
    assert node.drops.count("control", "not_msgpack") == 1
    assert node.session is None and node._handles == []
    assert signal.getsignal(signal.SIGINT) is before


def test_a_failing_main_is_seen_then_stopped_and_closed() -> None:
    node = Probe(fail=True)
    with pytest.raises(RuntimeError, match="boom"):
        node.serve()
    assert node.calls == ["start", "main", "failure:RuntimeError", "stop"]
    assert node.session is None and node._handles == []


def test_an_inbox_item_goes_to_the_handler_named_with_it_in_arrival_order() -> None:
    node = Probe()  # no session is needed for the inbox
    got: list[tuple[str, int]] = []
    handed_from = threading.Thread(target=lambda: [node.later(lambda x: got.append(("a", x)))(1),
                                                   node.later(lambda x: got.append(("b", x)))(2)])
    handed_from.start()
    handed_from.join(WAIT_S)
    assert node.pump(lambda: len(got) == 2, timeout=WAIT_S)
    assert got == [("a", 1), ("b", 2)]
    node.request_stop("test")
    node.later(lambda x: got.append(("late", x)))(3)
    assert node.pump(timeout=WAIT_S) is False and got == [("a", 1), ("b", 2)]


def test_a_node_without_its_own_credentials_does_not_start() -> None:
    node = Probe()
    node.identity = None
    with pytest.raises(ZuavError, match="no credentials"):
        node.serve()
    node.identity = CREDENTIALS["uav/1"]
    with pytest.raises(ZuavError, match="uav/1's of run 'lifecycle', not supervisor's"):
        node.serve()
    assert node.session is None and node.calls == []


def test_a_node_whose_session_is_still_closing_leaves_at_once_with_its_code() -> None:
    """A session that did not close within the bound (a hundred peers) is left to die
    with the process: the node exits with its own code, its output flushed, instead of
    the interpreter's shutdown tearing Zenoh's threads down under it (SIGABRT)."""
    code = textwrap.dedent("""
        import atexit, sys
        from zuav.cli import served

        class Slow:
            role = "supervisor"
            closed_cleanly = False
            def serve(self):
                print("served", flush=False)
                return 3

        atexit.register(lambda: print("atexit ran"))  # os._exit skips it
        sys.exit(served(Slow()))
    """)
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                       timeout=60)
    assert r.returncode == 3 and r.stdout == "served\n", (r.returncode, r.stdout, r.stderr)
    code_clean = code.replace("closed_cleanly = False", "closed_cleanly = True")
    r = subprocess.run([sys.executable, "-c", code_clean], capture_output=True, text=True,
                       timeout=60)
    assert r.returncode == 3 and r.stdout == "served\natexit ran\n", r.stdout
