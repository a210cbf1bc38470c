"""The agent's update thread runs torch with the run's thread count (OpenMP's is per
thread: left at its default, a 4-UAV `zuav up` tick took ten times the CPU)."""

from __future__ import annotations

import ctypes
import os
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

import pytest
import torch

from zuav.nodes.agent import learner_pool


def openmp() -> ctypes.CDLL:
    """The OpenMP runtime torch loaded into this process (not another package's: libsumo
    brings its own libgomp)."""
    torch_lib = Path(torch.__file__).parent
    for line in Path("/proc/self/maps").read_text().splitlines():
        path = Path(line.split()[-1])
        if torch_lib in path.parents and path.name.startswith(("libgomp", "libiomp", "libomp")):
            return ctypes.CDLL(str(path))
    pytest.skip("torch loaded no OpenMP runtime of its own")


@pytest.mark.skipif((os.cpu_count() or 1) < 2, reason="one core: every thread has one")
def test_the_update_thread_uses_the_runs_thread_count() -> None:
    torch.set_num_threads(1)  # as the agent does on its own thread
    omp = openmp()
    with learner_pool(lambda: 1) as pool:
        assert pool.submit(omp.omp_get_max_threads).result() == 1
    # What the pool's initializer corrects: a plain new thread keeps OpenMP's default.
    with ThreadPoolExecutor(1) as plain:
        assert plain.submit(omp.omp_get_max_threads).result() > 1
