"""`zuav up --resume`: where a stopped or killed run goes on, and its files cut to there.

A run continues from the last episode every UAV has a checkpoint of (with the default
``mesh.checkpoint_every = 1``, one after every episode: normally its last finished
episode). The episode lines and CSV rows after it are cut (so the resumed run appends
without a repeat; those episodes are run again, exactly as an uninterrupted run runs
them), and the agents restore those checkpoints. With no checkpoint of every UAV, the
run starts again from its first episode, in the same directory.

Nothing is lost if the resume fails: before it writes, the directory's files are kept
in ``.resume-backup/`` (hard links of the large files, which are only ever replaced or
appended to after a replace, copies of the rest), and a resumed run that ends short of
complete with fewer finished episodes than it found, or having finished none, is put
back as it was found (`Resume.finish`; a later `--resume` does it if the resuming
launcher itself was killed). A run still going
(a process of it on this machine) is refused before anything is read or written.
Beside `zuav.run.runlog`, which writes the directory.
"""

from __future__ import annotations

import gzip
import json
import os
import shutil
from dataclasses import dataclass
from pathlib import Path

from zuav.config import Settings
from zuav.errors import InputError
from zuav.run.files import write_atomic
from zuav.run.runlog import (
    CSV_FILES,
    checkpoint_episodes,
    checkpoint_file,
    read_episodes,
    read_learning,
    read_run,
)

BACKUP = ".resume-backup"
"""The folder of a run directory holding the files as a resume found them."""
LINKED = (".gz", ".mcap", ".pt")
"""Files kept by a hard link (never written in place: replaced, or new); others are copied."""


def resume_point(path: str | Path, uavs: int, upto: int | None = None) -> int:
    """The last episode (up to `upto`) every UAV has a checkpoint of
    (``checkpoints/uav-<j>/ep-<e>.pt``), or -1 if there is none: where `zuav up
    --resume` continues from."""
    common: set[int] | None = None
    for j in range(uavs):
        eps = set(checkpoint_episodes(path, j))
        common = eps if common is None else common & eps
    if common and upto is not None:
        common = {e for e in common if e <= upto}
    return max(common) if common else -1


def prune_checkpoints(path: str | Path, uavs: int, keep: int) -> None:
    """Per UAV, remove all but its newest `keep` checkpoints, and never the newest episode
    every UAV has one of: that is where a resume continues from, whichever UAV fell
    behind."""
    common = resume_point(path, uavs)
    for j in range(uavs):
        for old in checkpoint_episodes(path, j)[:-keep]:
            if old != common:
                checkpoint_file(path, j, old).unlink(missing_ok=True)


def truncate_to(path: str | Path, last_episode: int) -> None:
    """Keep only episodes up to `last_episode` in episodes.jsonl, learning.jsonl and the
    CSV files, so that a resumed run appends without a repeat. A CSV cut short by a crash is read up
    to where it is whole."""
    p = Path(path)
    lines = [x for x in read_episodes(p) if x["episode"] <= last_episode]
    write_atomic(p / "episodes.jsonl", "".join(json.dumps(x) + "\n" for x in lines))
    if (p / "learning.jsonl").exists():  # read, never cut in place (the backup's link)
        kept = [x for x in read_learning(p) if x["episode"] <= last_episode]
        write_atomic(p / "learning.jsonl", "".join(json.dumps(x) + "\n" for x in kept))
    for name in CSV_FILES:
        f = p / name
        if not f.exists():
            continue
        kept = []
        with gzip.open(f, "rt", encoding="utf-8", newline="") as src:
            try:
                for row in src:
                    head = row.split(",", 1)[0]
                    if not head.isdigit() or int(head) <= last_episode:
                        kept.append(row)
            except (EOFError, OSError):
                pass
        if kept and not kept[-1].endswith("\n"):
            kept.pop()  # a row cut in half
        write_atomic(f, gzip.compress("".join(kept).encode("utf-8"), mtime=0))


def _files(root: Path, skip: str | None = None) -> list[Path]:
    """Every file under `root` (relative paths), leaving out the folder `skip`."""
    return sorted(f.relative_to(root) for f in root.rglob("*")
                  if f.is_file() and (skip is None or f.relative_to(root).parts[0] != skip))


def keep_backup(path: Path) -> None:
    """Keep every file of the run directory `path` in ``BACKUP`` (made anew)."""
    backup = path / BACKUP
    tmp = path / (BACKUP + ".tmp")
    shutil.rmtree(tmp, ignore_errors=True)
    try:
        for rel in _files(path, skip=BACKUP):
            if rel.parts[0] == tmp.name:
                continue
            src, dst = path / rel, tmp / rel
            dst.parent.mkdir(parents=True, exist_ok=True)
            if rel.name.endswith(LINKED):
                try:
                    os.link(src, dst)
                    continue
                except OSError:  # a file system without hard links: a copy
                    pass
            shutil.copy2(src, dst)
    except BaseException:  # a full disk: no half backup left behind
        shutil.rmtree(tmp, ignore_errors=True)
        raise
    shutil.rmtree(backup, ignore_errors=True)
    os.replace(tmp, backup)


def restore_backup(path: Path) -> None:
    """Put the run directory `path` back as ``BACKUP`` holds it: the files made since
    are removed, the others put back; then the backup is gone."""
    backup = path / BACKUP
    kept = set(_files(backup))
    for rel in _files(path, skip=BACKUP):
        if rel not in kept and rel.parts[0] != BACKUP + ".tmp":
            (path / rel).unlink()
    for rel in sorted(kept):
        (path / rel).parent.mkdir(parents=True, exist_ok=True)
        os.replace(backup / rel, path / rel)
    shutil.rmtree(backup, ignore_errors=True)


def _episode_count(path: Path) -> int:
    try:
        return len(read_episodes(path))
    except (InputError, ValueError):
        return 0


def again_command(meta: dict) -> str:
    """The command that evaluates again the run an evaluation's run.json (`meta`) is of
    (`zuav eval` writes `evaluates` and `policies`: the evaluated run's policies/)."""
    policies = meta.get("policies")
    run = str(Path(policies).parent) if policies else "RUN_DIR"
    return f"zuav eval {run}" + (" --mesh" if meta.get("start_from") else "")


@dataclass(frozen=True)
class Resume:
    """How a stopped or killed run goes on: read and checked (`plan`), nothing written
    until `apply`; `finish` after the resumed run."""

    path: Path
    settings: Settings
    run_id: str
    first_episode: int
    """The episode the run goes on from (the one after its last common checkpoint)."""
    found: int
    """The finished episodes the run directory held (those of an earlier resume that
    failed with its launcher killed, if that left fewer)."""
    restore_first: bool = False
    """An earlier resume was killed having finished fewer episodes than it found: its
    backup is put back before this one starts."""

    @classmethod
    def plan(cls, path: str | Path) -> Resume:
        """InputError if `path` is not a run directory, its run is complete, or a
        process of it still runs on this machine."""
        from zuav.inspect import run_pids
        from zuav.progress import plural

        p = Path(path)
        settings, meta = read_run(p)
        if meta.get("evaluates"):
            raise InputError(f"{p} is an evaluation of run {meta['evaluates']}: an "
                             f"evaluation is made again, not resumed: {again_command(meta)}")
        if meta.get("status") == "complete":
            raise InputError(f"{p}: the run is complete; there is nothing to resume")
        pids = run_pids(meta.get("run"), p)
        if pids:
            raise InputError(
                f"{p}: the run is still going ({plural(len(pids), 'process', 'processes')} "
                f"of it on this machine: pids {', '.join(map(str, pids[:6]))}"
                f"{', ...' if len(pids) > 6 else ''}); --resume continues only a run that "
                "has stopped: nothing was touched")
        backup = p / BACKUP
        restore = backup.is_dir() and _episode_count(backup) >= _episode_count(p)
        source = backup if restore else p
        done = read_episodes(source)
        # Never past the episode lines written: a checkpoint of an episode whose line
        # was lost (its supervisor frozen) would skip that line for good.
        last = max((int(x["episode"]) for x in done), default=-1)
        point = resume_point(source, settings.world.uavs, upto=last)
        return cls(p, settings, meta["run"], point + 1, len(done), restore)

    @property
    def mesh(self) -> bool:
        """Whether `zuav up` ran it (its nodes' credentials, keys/), not `zuav sim`."""
        return (self.path / "keys").is_dir()

    def line(self) -> str:
        """Where the resumed run starts, and what it keeps and runs again."""
        from zuav.progress import plural

        rerun = (f"; {plural(self.rerun, 'finished episode')} after the last checkpoint "
                 "of every UAV run again" if self.rerun else "")
        return (f"resuming at episode {self.first_episode + 1} (counted from 1), keeping "
                f"{plural(self.first_episode, 'finished episode')}{rerun}")

    def undone_line(self) -> str:
        """What `finish` did when it put the run directory back."""
        return (f"the resume ended with fewer finished episodes than the {self.found} it "
                "found, or none of its own: the run directory is back as it found it")

    @property
    def rerun(self) -> int:
        """The finished episodes the resumed run runs again (their lines are cut)."""
        return self.found - self.first_episode

    def apply(self) -> None:
        """Keep the run directory in ``BACKUP``, then cut its files back to the episodes
        before `first_episode`."""
        if self.restore_first:
            restore_backup(self.path)
        keep_backup(self.path)
        truncate_to(self.path, self.first_episode - 1)

    def finish(self) -> bool:
        """After the resumed run: if it ended not complete with fewer finished episodes
        than it found, or having finished none, put the run directory back as it was
        found (True); else drop the backup (it ran again every episode it had cut, which
        an uninterrupted run would have run alike, and its part's records stay)."""
        _, meta = read_run(self.path)
        done = _episode_count(self.path)
        if meta.get("status") != "complete" and (done < self.found
                                                 or done == self.first_episode):
            restore_backup(self.path)
            return True
        shutil.rmtree(self.path / BACKUP, ignore_errors=True)
        return False
