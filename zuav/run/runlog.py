"""The run directory: what a run leaves behind, written the same way by every runner.

    config.toml          the resolved settings; `zuav sim --config` on it reruns the run
    run.json             run id, status (running / complete / interrupted / failed)
    episodes.jsonl       one JSON line per finished episode (see EpisodeMeter.result)
    learning.jsonl       one JSON line per episode: the agents' learning figures, per UAV
                         and for the fleet (see zuav.run.learning)
    steps.csv.gz         one row per step: episode, tick, users, connected, cdr, bits, energy_j
    trajectory.csv.gz    one row per UAV per tick: episode, tick, uav, x, y, connected,
                         energy_j, bits, battery_j
    policies/            (zuav sim) every agent's trained state, for `zuav eval`
    eval/                (zuav eval) a run directory of the greedy evaluation

A directory whose run.json says anything but "complete" is not a finished run; readers
(`zuav report`, `--resume`) check it. The CSV files are series of gzip members, one
closed at every episode's end (a gzip reader reads them as one stream), so `zcat` reads
everything up to the last finished episode even after a crash, and a writer that
continues a crashed run's directory (`RunDir.adopt`) cuts a torn last member back to its
whole rows before it appends.
"""

from __future__ import annotations

import gzip
import io
import json
import os
import secrets
import time
import zlib
from pathlib import Path
from typing import Any, Protocol

from zuav.config import Settings
from zuav.errors import InputError
from zuav.progress import plural
from zuav.run.files import RunDirGone, write_atomic, write_new

STEPS_HEADER = "episode,tick,users,connected,cdr,bits,energy_j\n"
TRAJECTORY_HEADER = "episode,tick,uav,x,y,connected,energy_j,bits,battery_j\n"
CSV_FILES = ("steps.csv.gz", "trajectory.csv.gz")


class TickRows(Protocol):
    """What the CSV rows of a tick are made of: a world `Tick` and a `WorldState` alike."""

    episode: int
    tick: int
    n_users: int
    uav_xy: Any
    connected: Any
    energy: Any
    bits: Any
    battery: Any


def new_run_id() -> str:
    return time.strftime("%Y%m%d-%H%M%S") + "-" + secrets.token_hex(3)


def default_run_dir(settings: Settings, run_id: str) -> Path:
    return Path("runs") / f"{run_id}-{settings.run.approach}-{settings.scenario.name}"


class GzCsv:
    """A CSV file as a series of gzip members: `end_member` closes the one being written
    (at every episode's end), so a killed writer leaves whole members and at most one torn
    member at the end (`repair_gz` cuts it back to its whole rows)."""

    def __init__(self, path: Path, header: str) -> None:
        self._raw = open(path, "ab")
        self._text: io.TextIOWrapper | None = None
        if self._raw.tell() == 0:
            self.write(header)

    def write(self, text: str) -> None:
        if self._text is None:
            gz = gzip.GzipFile(filename="", mode="wb", fileobj=self._raw, mtime=0)
            self._text = io.TextIOWrapper(gz, encoding="utf-8", newline="")
        self._text.write(text)

    def end_member(self) -> int:
        """Close the member being written (if any); returns the file's size."""
        if self._text is not None:
            self._text.close()  # the gzip trailer; the file itself stays open
            self._text = None
        self._raw.flush()
        return self._raw.tell()

    def close(self) -> None:
        self.end_member()
        self._raw.close()


class RunDir:
    """Writes one run directory. Create it only once the run is known to be startable.

    A context manager: the block's end closes it, and how the block ended is the run's
    status: `complete` when it ran through, `interrupted` on Ctrl-C (KeyboardInterrupt,
    SystemExit), `failed` (with the error) on any other exception. A writer that knows
    better (the supervisor) calls `close` itself; the block's end then changes nothing.
    """

    def __init__(self, path: Path, settings: Settings, run_id: str) -> None:
        self.path = path
        self.run_id = run_id
        self.settings = settings
        self.closed = False
        self._meta: dict[str, Any] = {"run": run_id, "status": "running",
                                      "started": time.time(), "episodes_done": 0}
        self._episodes = open(path / "episodes.jsonl", "a", encoding="utf-8")
        st = os.fstat(self._episodes.fileno())
        self._identity = (st.st_dev, st.st_ino)
        """Which episodes.jsonl this writer holds: the one at its path, unless the run
        directory was removed or replaced meanwhile (`gone`)."""
        self._learning = open(path / "learning.jsonl", "a", encoding="utf-8")
        self._tb = None
        if settings.run.tensorboard:  # optional: scalars beside the run directory's lines
            from zuav.run.tensorboard import TensorBoard

            self._tb = TensorBoard(settings.run.tensorboard)
        self._steps = GzCsv(path / "steps.csv.gz", STEPS_HEADER)
        self._traj = GzCsv(path / "trajectory.csv.gz", TRAJECTORY_HEADER)

    @classmethod
    def create(cls, path: str | Path, settings: Settings, run_id: str) -> RunDir:
        """A new run directory; refuses one that exists and is not empty."""
        p = prepare(path, settings, run_id)
        run = cls(p, settings, run_id)
        run._write_meta()
        return run

    @classmethod
    def open(cls, path: str | Path) -> RunDir:
        """A run directory made by `prepare`, to write into (the supervisor does this);
        a resumed run's directory goes on from its last episode line."""
        p = Path(path)
        settings, meta = read_run(p)
        whole = {n: (p / n).stat().st_size for n in CSV_FILES if (p / n).exists()}
        run = cls(p, settings, meta["run"])
        run._meta.update({k: v for k, v in meta.items() if k not in ("status", "error")})
        run._meta["status"] = "running"
        run._meta["csv_bytes"] = whole  # what is there is whole (a resumed run's, cut)
        run._write_meta()
        return run

    @classmethod
    def adopt(cls, path: str | Path) -> RunDir:
        """The directory of a run still going whose writer (a supervisor) was killed, to
        go on writing it: a torn last episode line is dropped (that episode is written
        again), and the CSV files are cut back to whole members and whole rows."""
        p = Path(path)
        _, meta = read_run(p)
        drop_torn_line(p / "episodes.jsonl")
        drop_torn_line(p / "learning.jsonl")
        sizes = meta.get("csv_bytes") or {}
        for name in CSV_FILES:
            if (p / name).exists():
                repair_gz(p / name, int(sizes.get(name, 0)))
        return cls.open(p)

    @property
    def meta(self) -> dict[str, Any]:
        """run.json as it will be written (read only)."""
        return dict(self._meta)

    def gone(self) -> bool:
        """Whether the run directory was removed or replaced since this writer opened it
        (its episodes.jsonl is no longer the one at its path)."""
        try:
            st = os.stat(self.path / "episodes.jsonl")
        except FileNotFoundError:
            return True
        return (st.st_dev, st.st_ino) != self._identity

    def write_inside(self, path: Path, data: bytes | str) -> None:
        """`write_atomic` of a file of the run directory (run.json, a checkpoint), never
        into a new directory where it was removed: `RunDirGone` instead, also when the
        removal came during the write."""
        if self.gone():
            raise RunDirGone(self.path)
        try:
            folder = self.path
            for part in path.parent.relative_to(self.path).parts:  # never the run's own
                folder = folder / part
                folder.mkdir(exist_ok=True)
            write_atomic(path, data, make_folder=False)
        except FileNotFoundError as e:
            if self.gone():
                raise RunDirGone(self.path) from e
            raise

    def write_checkpoint(self, uav: int, episode: int, data: bytes) -> None:
        """UAV `uav`'s checkpoint of `episode` (`zuav.run.checkpoint.encode`), written
        atomically, then ``latest`` moved to it."""
        path = checkpoint_file(self.path, uav, episode)
        self.write_inside(path, data)
        self.write_inside(path.with_name("latest"), path.name.encode())

    def _write_meta(self) -> None:
        """run.json, at every episode's end and status change."""
        self.write_inside(self.path / "run.json", json.dumps(self._meta, indent=2) + "\n")

    def write_tick(self, state: TickRows) -> None:
        """One tick of the world (a `Tick` in `zuav sim`, the env's `WorldState` in the
        supervisor: the same fields): a steps row (not for the reset tick 0) and a
        trajectory row per UAV."""
        ep, t, n_users = state.episode, state.tick, state.n_users
        uav_xy, connected, energy, bits, battery = (state.uav_xy, state.connected,
                                                    state.energy, state.bits, state.battery)
        if t > 0:
            total = int(connected.sum())
            cdr = repr(total / n_users) if n_users else ""  # no users: no CDR (as episodes)
            self._steps.write(f"{ep},{t},{n_users},{total},{cdr},"
                              f"{float(bits.sum())!r},{float(energy.sum())!r}\n")
        rows = [
            f"{ep},{t},{j},{x!r},{y!r},{c},{e!r},{b!r},{bat!r}\n"
            for j, ((x, y), c, e, b, bat) in enumerate(zip(
                uav_xy.tolist(), connected.tolist(), energy.tolist(), bits.tolist(),
                battery.tolist(), strict=True))
        ]
        self._traj.write("".join(rows))

    def write_episode(self, line: dict[str, Any]) -> None:
        if self.gone():  # nothing more into a directory moved away, nor where it was
            raise RunDirGone(self.path)
        # The CSV members end here: whole, and their sizes in run.json (`adopt` starts
        # looking for a torn member there).
        sizes = {"steps.csv.gz": self._steps.end_member(),
                 "trajectory.csv.gz": self._traj.end_member()}
        self._episodes.write(json.dumps(line) + "\n")
        self._episodes.flush()
        os.fsync(self._episodes.fileno())
        self._meta["episodes_done"] = int(line["episode"]) + 1
        self._meta["csv_bytes"] = sizes
        self._write_meta()
        if self._tb:
            self._tb.episode(line)

    def write_learning(self, line: dict[str, Any]) -> None:
        """An episode's learning record (`zuav.run.learning.learning_line`)."""
        self._learning.write(json.dumps(line) + "\n")
        self._learning.flush()
        if self._tb:
            self._tb.learning(line)

    def note(self, **fields: Any) -> None:
        """Extra facts for run.json (the supervisor's counters), written on close."""
        self._meta.update(fields)

    def update(self, **fields: Any) -> None:
        """Extra facts for run.json, written now (what a successor must find if this
        process is killed: restarts, supervisor restarts)."""
        self._meta.update(fields)
        self._write_meta()

    def next_episode(self) -> int:
        """The episode after the last whole line of episodes.jsonl (0 for none)."""
        lines = read_episodes(self.path)
        return int(lines[-1]["episode"]) + 1 if lines else 0

    def note_resumed(self, first_episode: int, segment: str, **counters: Any) -> None:
        """A resumed run's new part, from `first_episode` on, recorded in `segment`: in
        run.json now, with the supervisor's counters (`counters`)."""
        self.update(**counters, episodes_done=first_episode, resumes=[
            *(self.meta.get("resumes") or []),
            {"time": time.time(), "first_episode": first_episode, "segment": segment}])

    def __enter__(self) -> RunDir:
        return self

    def __exit__(self, exc_type: type[BaseException] | None, exc: BaseException | None,
                 tb: Any) -> None:
        if exc is None:
            self.close("complete")
        elif isinstance(exc, KeyboardInterrupt | SystemExit):
            self.close("interrupted")
        else:
            self.close("failed", f"{type(exc).__name__}: {exc}")

    def close(self, status: str, error: str | None = None) -> None:
        """Write the final status (once: a second close changes nothing)."""
        if self.closed:
            return
        self.closed = True
        self._meta["status"] = status
        self._meta["finished"] = time.time()
        if error:
            self._meta["error"] = error
        else:
            self._meta.pop("error", None)  # a resumed run's earlier failure is over
        for f in (self._steps, self._traj, self._episodes, self._learning):
            f.close()
        if self._tb:
            self._tb.close()
        if not self.gone():  # a removed directory is not made again for its status
            self._write_meta()


def prepare(path: str | Path, settings: Settings, run_id: str, **meta: Any) -> Path:
    """Make a new run directory holding config.toml and run.json ("starting", and the
    `meta` facts: an evaluation's ``start_from``, say)."""
    p = Path(path)
    if p.exists() and (not p.is_dir() or any(p.iterdir())):
        raise InputError(f"run directory {p} already exists and is not empty")
    try:
        p.mkdir(parents=True, exist_ok=True)
    except OSError as e:
        raise InputError(f"cannot create run directory {p}: {e}") from None
    # run.json claims the directory: of two runs started at once on one (empty) folder,
    # only one writes it, and the other stops here, having written nothing.
    try:
        write_new(p / "run.json", json.dumps({"run": run_id, "status": "starting", **meta})
                  + "\n")
    except FileExistsError:
        raise InputError(f"run directory {p} was taken by another run as this one "
                         "started") from None
    write_atomic(p / "config.toml", settings.resolved().to_toml())
    return p


def prepare_mesh_run(path: str | Path, settings: Settings, run_id: str, **meta: Any) -> Path:
    """`prepare`, and every node's credentials (keys/, 0600): a run directory for the
    mesh (`zuav up`, `zuav prepare`, `zuav eval --mesh`); an existing non-empty
    directory is refused (InputError), never reused."""
    from zuav.mesh.identity import make_run_credentials

    p = prepare(path, settings, run_id, **meta)
    make_run_credentials(p, run_id, settings.world.uavs)
    return p


RUNS_DEPTH = 2
"""How deep below a folder `runs_below` looks for run directories: a study's
``ROOT/runs/<name>/`` (`zuav.study`), or a folder of runs such as ``runs/``."""


def is_run_dir(path: Path) -> bool:
    """Whether `path` holds a run's config.toml and run.json."""
    return (path / "config.toml").is_file() and (path / "run.json").is_file()


def runs_below(path: str | Path, depth: int = RUNS_DEPTH) -> list[Path]:
    """The run directories below the folder `path` (not itself), at most `depth` levels
    down, in name order; a run directory's own folders (its eval/) are not looked in."""
    found: list[Path] = []
    level = [Path(path)]
    for _ in range(depth):
        below = []
        for d in level:
            try:
                children = sorted(c for c in d.iterdir() if c.is_dir())
            except OSError:
                continue
            for c in children:
                (found if is_run_dir(c) else below).append(c)
        level = below
    return sorted(found)


def read_run(path: str | Path) -> tuple[Settings, dict[str, Any]]:
    """The settings and run.json of a run directory; InputError if it is not one (the
    message names the run directories below it, if it is a folder of runs)."""
    p = Path(path)
    if not is_run_dir(p):
        why = f"{p} is not a run directory (no config.toml and run.json)"
        below = runs_below(p)
        if below:
            names = ", ".join(str(r) for r in below[:3]) + (", ..." if len(below) > 3 else "")
            why += (f"; it holds {plural(len(below), 'run directory', 'run directories')} "
                    f"({names}): name {'it' if len(below) == 1 else 'one of them'}")
        raise InputError(why)
    try:
        meta = json.loads((p / "run.json").read_text(encoding="utf-8"))
    except (OSError, ValueError) as e:
        raise InputError(f"{p}/run.json cannot be read: {e}") from None
    return Settings.load(p / "config.toml").validate(), meta


def scene_path(run_dir: Path) -> Path:
    """The first unused scene file name of a run directory: scene.mcap, then (a resumed
    run's next part) scene-1.mcap, scene-2.mcap, ..."""
    p, n = run_dir / "scene.mcap", 0
    while p.exists():
        n += 1
        p = run_dir / f"scene-{n}.mcap"
    return p


# -- checkpoints on disk: checkpoints/uav-<j>/ep-<e>.pt, and `latest` naming the newest --

def checkpoint_dir(path: str | Path, uav: int) -> Path:
    """``checkpoints/uav-<uav>/`` of the run directory `path`."""
    return Path(path) / "checkpoints" / f"uav-{uav}"


def checkpoint_file(path: str | Path, uav: int, episode: int) -> Path:
    """``checkpoints/uav-<uav>/ep-<episode>.pt`` of the run directory `path`."""
    return checkpoint_dir(path, uav) / f"ep-{episode}.pt"


def checkpoint_episode(file: Path) -> int:
    """The episode of a checkpoint file (``ep-<e>.pt``)."""
    return int(file.name.removeprefix("ep-").removesuffix(".pt"))


def checkpoint_episodes(path: str | Path, uav: int) -> list[int]:
    """The episodes UAV `uav` has checkpoint files of, ascending."""
    folder = checkpoint_dir(path, uav)
    return sorted(checkpoint_episode(f) for f in folder.glob("ep-*.pt"))


def latest_checkpoint(path: str | Path, uav: int) -> int | None:
    """The episode `latest` names, if that file is there; else None."""
    folder = checkpoint_dir(path, uav)
    try:
        name = (folder / "latest").read_text().strip()
    except OSError:
        return None
    return checkpoint_episode(folder / name) if name and (folder / name).is_file() else None


def drop_torn_line(path: Path) -> None:
    """Cut a JSON-lines file after its last newline (a writer killed mid-line)."""
    if not path.exists():
        return
    data = path.read_bytes()
    if data and not data.endswith(b"\n"):
        with open(path, "r+b") as f:
            f.truncate(data.rfind(b"\n") + 1)
            os.fsync(f.fileno())


def repair_gz(path: Path, start: int = 0) -> None:
    """Cut a `GzCsv` file back to whole gzip members, and a torn last member to its whole
    rows (rewritten as a whole member). Members before byte `start` (the size run.json
    recorded at the last episode's end) are taken as whole and not read."""
    with open(path, "rb") as f:
        data = f.read()
    start = start if 0 <= start <= len(data) else 0
    view = memoryview(data)
    pos = start
    rows = b""
    while pos < len(data):
        d = zlib.decompressobj(wbits=31)  # one gzip member
        out: list[bytes] = []
        i = pos
        try:
            while not d.eof and i < len(data):
                chunk = view[i:i + (1 << 20)]
                out.append(d.decompress(chunk))
                i += len(chunk) - (len(d.unused_data) if d.eof else 0)
        except zlib.error:
            if pos == start > 0:  # `start` is not where a member begins: read it all
                repair_gz(path, 0)
                return
            break  # not gzip from here on: cut it
        if not d.eof:  # the torn member: keep its whole rows
            text = b"".join(out)
            rows = text[:text.rfind(b"\n") + 1]
            break
        pos = i
    if pos == len(data):
        return
    with open(path, "r+b") as f:
        f.truncate(pos)
        f.seek(pos)
        if rows:
            f.write(gzip.compress(rows, mtime=0))
        f.flush()
        os.fsync(f.fileno())


def set_status(path: str | Path, status: str, error: str) -> None:
    """Set run.json's status (and error) of a run no process writes any more."""
    p = Path(path) / "run.json"
    try:
        meta = json.loads(p.read_text(encoding="utf-8"))
    except (OSError, ValueError):
        return
    meta.update(status=status, error=error, finished=time.time())
    write_atomic(p, json.dumps(meta, indent=2) + "\n")


def read_jsonl(p: Path) -> tuple[list[Any], bool]:
    """The records of a run's JSON-lines file, and whether its last line was torn.

    Every line is written whole, newline included, so a last line without its newline
    is a write cut short (power lost, the process killed, the disk full mid-line): it
    is left out, as never written. Any other line that is not JSON is damage, an
    InputError naming the file and the line."""
    text = p.read_text(encoding="utf-8")
    whole, torn = text, False
    if text and not text.endswith("\n"):
        whole, torn = text[:text.rfind("\n") + 1], True
    out = []
    for n, line in enumerate(whole.splitlines(), start=1):
        if not line.strip():
            continue
        try:
            out.append(json.loads(line))
        except ValueError as e:
            raise InputError(f"{p} line {n} is not JSON ({e}): the file is damaged") from None
    return out, torn


def read_episodes(path: str | Path) -> list[dict[str, Any]]:
    """The episodes.jsonl lines of a run directory (without a torn last line:
    `read_jsonl`); none for a `zuav up` run that stopped before its supervisor made the
    file (its run.json is there)."""
    p = Path(path) / "episodes.jsonl"
    if not p.exists():
        if (Path(path) / "run.json").is_file() and (Path(path) / "config.toml").is_file():
            return []
        raise InputError(f"{path} is not a run directory (no episodes.jsonl)")
    return read_jsonl(p)[0]


def read_learning(path: str | Path) -> list[dict[str, Any]]:
    """The learning.jsonl lines of a run directory (none if it has no such file)."""
    p = Path(path) / "learning.jsonl"
    if not p.exists():
        return []
    return read_jsonl(p)[0]
