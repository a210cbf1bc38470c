"""The one atomic file writer: a crash at any point leaves the old file or the new one.

Checkpoints, `latest`, run.json, config.toml and a resumed run's cut files are all
written here. The temporary file's name (`temp_name`) lives here too, so whoever cleans
up after a crash (the supervisor, over a checkpoint folder) finds them without loading
what the files hold (torch, for checkpoints). No imports beyond the standard library.
"""

from __future__ import annotations

import os
from pathlib import Path

TEMP_GLOB = ".*.tmp"
"""What `temp_name` names match in a folder: the leftovers of writes a crash cut short."""


def temp_name(path: Path) -> Path:
    """The temporary file `write_atomic` writes `path` to before the rename."""
    return path.with_name(f".{path.name}.tmp")


def write_atomic(path: Path, data: bytes | str, make_folder: bool = True) -> None:
    """Write `data` (text as UTF-8) to `path` so that a crash at any point leaves either
    the old file or the new one, never a torn one: a temporary file, fsync, rename, fsync
    the folder. The folder is made if it is not there, unless not `make_folder`."""
    path = Path(path)
    if make_folder:
        path.parent.mkdir(parents=True, exist_ok=True)
    tmp = temp_name(path)
    try:
        with open(tmp, "wb") as f:
            f.write(data.encode("utf-8") if isinstance(data, str) else data)
            f.flush()
            os.fsync(f.fileno())
        os.replace(tmp, path)
    except OSError as e:
        tmp.unlink(missing_ok=True)  # a full disk or a refused write leaves no temp file
        if e.filename is None:  # a refused write() names no file: name the one it was for
            raise OSError(e.errno, e.strerror, str(path)) from e
        raise
    fd = os.open(path.parent, os.O_RDONLY)
    try:
        os.fsync(fd)
    finally:
        os.close(fd)


def write_new(path: Path, data: bytes | str) -> None:
    """Write a new file at `path` as `write_atomic` does, but only if none is there:
    FileExistsError if one is (another writer got there first), and that one is left as
    it was. The whole file appears at once (a hard link of a temporary file, which never
    replaces); on a file system without hard links, an exclusive create instead."""
    path = Path(path)
    body = data.encode("utf-8") if isinstance(data, str) else data
    tmp = path.with_name(f".{path.name}.{os.getpid()}.tmp")  # two writers: two names
    try:
        with open(tmp, "wb") as f:
            f.write(body)
            f.flush()
            os.fsync(f.fileno())
        try:
            os.link(tmp, path)
        except FileExistsError:
            raise
        except OSError:  # no hard links here (FAT, some network file systems)
            fd = os.open(path, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o666)
            with os.fdopen(fd, "wb") as f:
                f.write(body)
                f.flush()
                os.fsync(f.fileno())
    except FileExistsError:
        raise
    except OSError as e:
        if e.filename is None:
            raise OSError(e.errno, e.strerror, str(path)) from e
        raise
    finally:
        tmp.unlink(missing_ok=True)
    fd = os.open(path.parent, os.O_RDONLY)
    try:
        os.fsync(fd)
    finally:
        os.close(fd)


def remove_torn_temps(folder: Path) -> list[Path]:
    """Remove the temporary files of writes a crash cut short (they were never a whole
    file); returns what was removed."""
    gone = sorted(Path(folder).glob(TEMP_GLOB))
    for tmp in gone:
        tmp.unlink(missing_ok=True)
    return gone


class RunDirGone(OSError):
    """The run directory a writer holds open was removed, or replaced by another, while
    the run was going: what it writes goes nowhere a user can find, so the run stops."""

    def __init__(self, path: str | Path) -> None:
        import errno

        super().__init__(errno.ENOENT, "the run directory was removed or replaced while the "
                         "run was going; the run stops", str(path))


def is_storage_error(e: BaseException) -> bool:
    """A write the disk or the file system refused (full, read-only, no permission, I/O),
    or a run directory gone (`RunDirGone`): an error a restart cannot cure."""
    import errno

    return isinstance(e, RunDirGone) or isinstance(e, OSError) and e.errno in {
        errno.ENOSPC, errno.EDQUOT, errno.EACCES, errno.EPERM, errno.EROFS, errno.EIO,
        errno.EFBIG}


def describe_os_error(e: OSError, where: str | Path = "?") -> str:
    """One line naming the path (`where` if the error names none) and the errno:
    `PATH: No space left on device (ENOSPC)`."""
    import errno

    name = errno.errorcode.get(e.errno or 0, str(e.errno))
    where = e.filename if e.filename is not None else where
    return f"{where}: {e.strerror or e} ({name})"
