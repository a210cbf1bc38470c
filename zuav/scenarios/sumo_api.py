"""SUMO itself, for `zuav.scenarios.sumo_users`: libsumo (or traci to a SUMO process when
libsumo cannot be imported), the sumo binary, and SUMO's messages on stderr as one line."""

from __future__ import annotations

import contextlib
import os
import shutil
import tempfile
from pathlib import Path
from types import ModuleType
from typing import Any

from zuav.errors import InputError

# -- SUMO itself ------------------------------------------------------------------------

def _sumo_api() -> ModuleType:
    """The libsumo module (traci if libsumo cannot be imported); InputError if neither."""
    if not os.environ.get("SUMO_HOME"):
        with contextlib.suppress(ImportError):
            import sumo  # the eclipse-sumo wheel: binaries and data files

            os.environ["SUMO_HOME"] = sumo.SUMO_HOME
    try:
        import libsumo

        return libsumo
    except ImportError:
        pass
    try:
        import traci

        return traci
    except ImportError:
        raise InputError(
            "the SUMO scenarios need SUMO: pip install libsumo eclipse-sumo "
            "(or choose a static scenario)") from None


def _is_libsumo(api: ModuleType) -> bool:
    return api.__name__.split(".")[0] == "libsumo"


def _constants(api: ModuleType) -> Any:
    return api if _is_libsumo(api) else api.constants


def _sumo_binary() -> str:
    """The sumo program traci runs (libsumo ignores it): eclipse-sumo's, SUMO_HOME's, PATH's."""
    homes = [os.environ.get("SUMO_HOME", "")]
    with contextlib.suppress(ImportError):
        import sumo

        homes.insert(0, sumo.SUMO_HOME)
    for home in filter(None, homes):
        path = Path(home) / "bin" / "sumo"
        if path.exists():
            return str(path)
    return shutil.which("sumo") or "sumo"


class _StderrCapture:
    """Collects what SUMO's C++ code prints on file descriptor 2 while it loads files."""

    text = ""

    def __enter__(self) -> _StderrCapture:
        self._file = tempfile.TemporaryFile()
        with contextlib.suppress(Exception):
            import sys

            sys.stderr.flush()
        self._saved = os.dup(2)
        os.dup2(self._file.fileno(), 2)
        return self

    def __exit__(self, *exc: object) -> None:
        os.dup2(self._saved, 2)
        os.close(self._saved)
        self._file.seek(0)
        self.text = self._file.read().decode("utf-8", errors="replace")
        self._file.close()


def _sumo_message(captured: str, exc: BaseException) -> str:
    """SUMO's own error text as one line (its printed errors first, else the exception)."""
    errors = [chunk for chunk in captured.split("Error: ")[1:] if chunk.strip()]
    text = " ".join(errors) if errors else str(exc)
    text = " ".join(text.split())
    if not text or text == "Process Error":
        text = "SUMO gave no reason"
    return text


def _close_quietly(api: ModuleType) -> None:
    with contextlib.suppress(Exception):
        api.close()
