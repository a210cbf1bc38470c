"""The agents' zygote (`zuav.nodes.zygote`), on its own: a forked process runs the zuav
command it was given, under that command line, with the descriptors it was given at
their numbers, and its exit code comes back; closing the zygote leaves its children
running."""

from __future__ import annotations

import os
import signal
import sys
import time

import pytest
from meshrun import free_port, wait_for

from zuav.nodes.procgroup import LIFELINE_ENV, command_line, stopped
from zuav.nodes.zygote import Zygote

pytestmark = pytest.mark.slow

ZUAV = [sys.executable, "-m", "zuav"]


@pytest.fixture
def zygote():
    z = Zygote(torch=False)
    yield z
    z.close()


def test_a_forked_command_exits_with_its_own_code(zygote: Zygote, tmp_path) -> None:
    p = zygote.start([*ZUAV, "inspect", str(tmp_path / "no-such-run")])
    assert p.wait(timeout=60) == 2  # a bad run directory: one line, exit code 2


def test_a_forked_node_has_its_command_line_and_its_lifeline(zygote: Zygote) -> None:
    r, w = os.pipe()
    os.environ[LIFELINE_ENV] = str(r)
    try:
        argv = [*ZUAV, "router", "--listen", f"tcp/127.0.0.1:{free_port()}",
                "--lease-ms", "1000"]
        p = zygote.start(argv, fds=(r,))
    finally:
        del os.environ[LIFELINE_ENV]
        os.close(r)
    assert wait_for(lambda: command_line(p.pid) == argv, 60, "its command line")
    # the pipe's read end, at the number its environment names
    assert os.readlink(f"/proc/{p.pid}/fd/{r}") == os.readlink(f"/proc/self/fd/{w}")
    assert p.poll() is None
    os.close(w)  # the launcher gone: it stops by itself
    code = p.wait(timeout=60)
    assert code in (0, 1, -signal.SIGTERM), code


def test_children_outlive_the_zygote(tmp_path) -> None:
    z = Zygote(torch=False)
    argv = [*ZUAV, "router", "--listen", f"tcp/127.0.0.1:{free_port()}", "--lease-ms", "1000"]
    p = z.start(argv)
    wait_for(lambda: command_line(p.pid) == argv, 60, "its command line")
    z.close()
    time.sleep(0.2)
    try:
        assert not stopped(p.pid) and p.poll() is None  # still running, code unknown yet
    finally:
        os.kill(p.pid, signal.SIGKILL)
    wait_for(lambda: p.poll() is not None, 60, "its end")
