"""A stall of this process (it did not run: SIGSTOP, a suspended VM) is seen, and a
node's timeouts count only the time it ran (`zuav.nodes.stall`).

The stall is made by holding the GIL: with the switch interval longer than the hold,
the watch's thread cannot run, as in a stopped process."""

from __future__ import annotations

import sys
import threading
import time

from zuav.nodes.stall import StallWatch


def hold_the_gil(seconds: float) -> None:
    before = sys.getswitchinterval()
    sys.setswitchinterval(seconds * 4)
    try:
        end = time.monotonic() + seconds
        while time.monotonic() < end:
            pass
    finally:
        sys.setswitchinterval(before)


def wait_until(cond, timeout: float = 10.0) -> bool:
    end = time.monotonic() + timeout
    while time.monotonic() < end:
        if cond():
            return True
        time.sleep(0.01)
    return False


def test_a_stall_is_seen_and_counted() -> None:
    w = StallWatch(look_s=0.02, stall_s=0.2)
    try:
        assert wait_until(lambda: w.looked > 0)
        assert not w.within(10.0) and w.stalled == 0.0
        hold_the_gil(0.8)
        assert w.within(1.0)  # under way (the watch has not looked yet) or just counted
        assert wait_until(lambda: w.stalled >= 0.5), w.stalled
        assert w.within(5.0) and not w.under_way()
    finally:
        w.close()


def test_a_busy_thread_that_yields_is_no_stall() -> None:
    w = StallWatch(look_s=0.02, stall_s=0.2)
    try:
        end = time.monotonic() + 0.6
        while time.monotonic() < end:  # busy, but the switch interval lets it run
            pass
        time.sleep(0.05)
        assert w.stalled == 0.0 and not w.within(10.0)
    finally:
        w.close()


def test_a_pump_timeout_counts_only_the_time_the_node_ran() -> None:
    from zuav.nodes.actor import Node

    node = Node("r1", conf=None)  # type: ignore[arg-type]  # no session: the pump alone
    node.stalls.close()
    node.stalls = StallWatch(look_s=0.02, stall_s=0.2)
    came = threading.Event()
    try:
        # A message comes 0.3 s after a 1.5 s stall: a pump with a 1 s timeout must
        # still take it, though 1.8 s went by (it waited 0.3 s of them).
        def later() -> None:
            hold_the_gil(1.5)
            time.sleep(0.3)
            node.inbox.put((lambda _: came.set(), None))

        threading.Thread(target=later, daemon=True).start()
        assert node.pump(came.is_set, timeout=1.0)
    finally:
        node.stalls.close()


class Ago:
    """A `StallWatch` whose last stall ended `ago` seconds back (None: none yet)."""

    def __init__(self, ago: float | None = None) -> None:
        self.ago = ago

    def within(self, seconds: float) -> bool:
        return self.ago is not None and self.ago < seconds


def test_a_token_lost_while_relinking_is_a_link_until_it_is_back_or_the_bound() -> None:
    from zuav.nodes.stall import Relinks

    watch = Ago()
    r = Relinks(lambda: watch, lambda: 8.0, max_s=60.0)
    assert not r.token(3, put=False)  # no stall of ours: a peer gone
    assert r.since({3}) is None
    watch.ago = 0.5  # woken from a stall: the links are being made again
    assert r.token(3, put=False) and r.token(4, put=False)
    assert r.since({3, 5}) == float("inf")  # 3 is not back: waited for
    assert r.since({5}) is None  # 5's token never went: waited for as ever
    r.token(3, put=True)
    back = r.since({3})
    assert back is not None and back <= time.monotonic()
    watch.ago = 20.0  # past the window, 4 still not back: relinking, up to the bound
    assert r.active() and r.settle() == set()
    watch.ago = 61.0
    assert not r.active() and r.settle() == {4}  # gone after all
    assert r.since({3}) is None and not r.active()
