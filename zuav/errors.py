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
    import codecs

    p = Path(path)
    try:
        data = p.read_bytes()
        if data.startswith((codecs.BOM_UTF16_LE, codecs.BOM_UTF16_BE)):
            # Excel's "Unicode text", Windows PowerShell's `>`: UTF-16 with its BOM
            return data.decode("utf-16")
        return data.decode("utf-8-sig")  # a leading BOM (Excel, Notepad) dropped
    except FileNotFoundError:
        raise error(f"{what} {p} does not exist") from None
    except IsADirectoryError:
        raise error(f"{what} {p} is a directory") from None
    except OSError as e:
        raise error(f"{what} {p} cannot be read: {e.strerror or e}") from None
    except UnicodeDecodeError as e:
        raise error(f"{what} {p} is not text in UTF-8 (nor UTF-16 with its byte order "
                    f"mark): byte {e.start} is 0x{e.object[e.start]:02x}") from None
