"""Errors a user can cause and fix: they become one line and exit code 2 at the CLI."""

from __future__ import annotations

from pathlib import Path


class ZuavError(Exception):
    """A problem with the user's input (settings, files, options), not a bug."""


class ConfigError(ZuavError, ValueError):
    """Invalid settings: an unknown key, a wrong type, a value out of range."""


class InputError(ZuavError, ValueError):
    """An unusable input file: a users CSV, a SUMO network, a checkpoint."""


def read_user_text(path: str | Path, what: str, error: type[ZuavError]) -> str:
    """A user's text file, or `error` saying in one line why it cannot be read."""
    p = Path(path)
    try:
        return p.read_text(encoding="utf-8-sig")  # a leading BOM (Excel, Notepad) dropped
    except FileNotFoundError:
        raise error(f"{what} {p} does not exist") from None
    except (OSError, UnicodeDecodeError) as e:
        raise error(f"{what} {p} cannot be read: {e}") from None
