"""How a zuav process starts another: ``python -m zuav ...`` with this interpreter, and
an environment in which that child runs this process's zuav, whatever folder it is
started in.

``python -m`` puts the working directory first on the child's `sys.path`, so a `zuav`
folder or a ``zuav.py`` there (an older checkout, a user's own script) would run in
place of the zuav that started it. `environment` sets PYTHONSAFEPATH (Python 3.11: the
working directory is not put on the path) and, when this zuav is not an installed
package (a checkout run as ``python -m zuav``), puts its folder first on PYTHONPATH.
"""

from __future__ import annotations

import os
import site
import sys
from collections.abc import Mapping
from pathlib import Path

import zuav


def command(*args: str) -> list[str]:
    """The command line of a zuav child: ``python -m zuav ARGS``."""
    return [sys.executable, "-m", "zuav", *args]


def _home() -> Path:
    """The folder this process's zuav package was imported from."""
    return Path(zuav.__file__).resolve().parent.parent


def _installed(folder: Path) -> bool:
    sites = [*site.getsitepackages(), site.getusersitepackages()]
    return any(folder == Path(s).resolve() for s in sites if s)


def environment(base: Mapping[str, str] | None = None) -> dict[str, str]:
    """`base` (default: this process's environment) for a child started by `command`:
    it imports the zuav this process runs, not one in its working directory."""
    env = dict(os.environ if base is None else base)
    env["PYTHONSAFEPATH"] = "1"
    home = _home()
    if not _installed(home):
        rest = [p for p in env.get("PYTHONPATH", "").split(os.pathsep)
                if p and Path(p).resolve() != home]
        env["PYTHONPATH"] = os.pathsep.join([str(home), *rest])
    return env
