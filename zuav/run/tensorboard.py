"""`--tensorboard DIR`: a run's per-episode figures as TensorBoard scalars.

Written by whatever writes the run directory (`RunDir`), so `zuav sim` and `zuav up`
give the same scalars: at step = the episode counted from 1 (as the progress lines and
the paper count them), ``episode/<metric>`` (CDR over the steps and at the last step,
EE, energy, bits, users) from each episodes.jsonl line and ``fleet/<figure>`` and
``uav<j>/<figure>`` from each learning.jsonl line. tensorboardX writes the event files
(an optional dependency: ``pip install 'zuav[tensorboard]'``); `tensorboard --logdir
DIR` shows them. The event file is made with the first scalar: a run that fails before
its first episode leaves none.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from pathlib import Path
from typing import Any

from zuav.errors import ConfigError

EPISODE_SCALARS = ("cdr", "cdr_last", "ee_bits_per_joule", "energy_j", "bits", "users_mean")


def available() -> bool:
    try:
        import tensorboardX  # noqa: F401
    except ImportError:
        return False
    return True


def check(directory: str) -> None:
    """ConfigError naming run.tensorboard if its scalars cannot be written."""
    if directory and not available():
        raise ConfigError("run.tensorboard needs tensorboardX: pip install 'zuav[tensorboard]'")


class TensorBoard:
    """An event file in `directory`, one scalar per figure per episode."""

    def __init__(self, directory: str | Path) -> None:
        check(str(directory))
        self.directory = str(directory)
        self._writer: Any = None  # made with the first scalar (no empty event files)

    def _scalar(self, tag: str, value: Any, step: int) -> None:
        if isinstance(value, int | float) and not isinstance(value, bool) \
                and math.isfinite(value):
            if self._writer is None:
                from tensorboardX import SummaryWriter

                self._writer = SummaryWriter(logdir=self.directory, flush_secs=10)
            self._writer.add_scalar(tag, float(value), global_step=step)

    def episode(self, line: Mapping[str, Any]) -> None:
        step = int(line["episode"]) + 1
        for k in EPISODE_SCALARS:
            self._scalar(f"episode/{k}", line.get(k), step)

    def learning(self, line: Mapping[str, Any]) -> None:
        step = int(line["episode"]) + 1
        for k, v in line["fleet"].items():
            self._scalar(f"fleet/{k}", v, step)
        for u in line["uavs"]:
            for k, v in u.items():
                if k != "uav":
                    self._scalar(f"uav{u['uav']}/{k}", v, step)
        if self._writer is not None:
            self._writer.flush()

    def close(self) -> None:
        if self._writer is not None:
            self._writer.close()
