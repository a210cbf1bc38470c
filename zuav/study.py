"""A study: many runs, each a few `zuav` commands into its own directory, executed by a
local process pool (the default) or by a Ray cluster, resumable, with bounded retries
and its progress in study.json.

    specs = [RunSpec("clusters-dacemad-s0", (("sim", "--out", "{out}", ...),
                                             ("eval", "{out}", "--episodes", "3")),
                     outputs=(".", "eval"), cost=5000)]
    run_study(specs, Path("results/quick"), Executor(jobs=2))        # local pool
    run_study(specs, Path("results/paper"), Executor(ray="auto"))    # a Ray cluster

What a study is made of (the runs, their settings) is the caller's (scripts/reproduce.py,
scripts/ablation.py); this module only executes. Layout under the study's directory ROOT:

    ROOT/runs/<name>/        a run directory (`zuav sim --out`), and whatever else the
                             run's commands write into it (`zuav eval` writes eval/)
    ROOT/runs/<name>.log     the commands' output, attempt after attempt
    ROOT/study.json          the study's progress: every run's status and attempts,
                             done / running / failed counts and the ETA

(`run_study` takes other names for runs/ and study.json.) A run is done when every
`outputs` directory under its run directory holds a run.json (or the spec's `marker`
file) that says "complete"; such a run is kept when the study starts again (a killed
study reruns only the rest). A run that is not done goes on where it stopped when its
`zuav sim` run directory is there (`zuav sim --resume`: killed with the study, or its
process killed; the outputs it had not completed are made again), and is started over
from an empty directory otherwise (a run written on a Ray worker and not sent back).
A run whose commands fail, or whose process or Ray worker dies, is tried again up to
`retries` more times, and each attempt's error is kept in study.json.

On Ray every run is one task asking for one CPU and `memory_mb` of memory; `zuav sim`
runs torch on one thread. Run directories are written where the study's directory is,
which must then be on a filesystem the workers share (`files="shared"`), or each run is
written on its worker in a temporary directory and sent back to the driver as a tar
archive (`files="collect"`). Ray is imported only when it is asked for (`zuav[cluster]`).

Length: over 400 lines because the two executors (a local pool, Ray tasks) and the
study's bookkeeping (retries, kept runs, study.json, the ETA) are one job, the run of a
study, tested together; the study's contents stay in the scripts.
"""

from __future__ import annotations

import contextlib
import ctypes
import io
import json
import os
import shutil
import signal
import socket
import subprocess
import tarfile
import tempfile
import threading
import time
from collections import deque
from collections.abc import Callable, Sequence
from concurrent.futures import FIRST_COMPLETED, ThreadPoolExecutor
from concurrent.futures import wait as futures_wait
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from zuav import spawn
from zuav.progress import duration
from zuav.run.files import write_atomic

STUDY_FILE = "study.json"
LOG_MARK = "\n--- the run's log, from its worker ---\n"
FILES = ("shared", "collect")


@dataclass(frozen=True)
class RunSpec:
    """One run of a study: `commands` are `zuav` argument lists, run in order, in which
    "{out}" stands for the run's directory; `outputs` are the directories (relative to
    it) whose `marker` file (run.json of a run; trace.json of a recorded trace) must say
    complete; `cost` weighs the run in the ETA (e.g. its steps); `memory_mb` is what a
    Ray task asks for."""

    name: str
    commands: tuple[tuple[str, ...], ...]
    outputs: tuple[str, ...] = (".",)
    cost: float = 1.0
    memory_mb: int = 1024
    marker: str = "run.json"


class RunFailed(RuntimeError):
    """A run's command exited with an error (or the run did not complete)."""


def complete(path: Path, marker: str = "run.json") -> bool:
    try:
        return json.loads((path / marker).read_text()).get("status") == "complete"
    except (OSError, ValueError, AttributeError):
        return False


def is_done(spec: RunSpec, run: Path) -> bool:
    return all(complete(run / o, spec.marker) for o in spec.outputs)


def stopped_sim(path: Path) -> bool:
    """Whether `path` holds a `zuav sim` run that stopped short (run.json, not complete;
    not a `zuav up` run): `zuav sim --resume` goes on with it."""
    try:
        status = json.loads((path / "run.json").read_text()).get("status")
    except (OSError, ValueError, AttributeError):
        return False
    return status != "complete" and not (path / "keys").is_dir()


def clear_for_rerun(spec: RunSpec, run: Path) -> None:
    """Before a run not done runs again: a `zuav sim` run directory that stopped short is
    kept, to be resumed (`resumed`), and so is a complete one, with every other output of
    the run that is complete; the others are removed. Anything else starts over from an
    empty directory."""
    if not (stopped_sim(run) or complete(run)):
        shutil.rmtree(run, ignore_errors=True)
        return
    for o in spec.outputs:
        if o != "." and not complete(run / o, spec.marker):
            shutil.rmtree(run / o, ignore_errors=True)


def resumed(argv: list[str]) -> list[str] | None:
    """A run's command as it goes on after an attempt that stopped: a `zuav sim` whose
    --out holds a stopped run goes on with `zuav sim --resume` (its --quiet kept), one
    whose run is complete is not run again ([]); None: run it as it is."""
    if not argv or argv[0] != "sim" or "--out" not in argv[:-1]:
        return None
    out = Path(argv[argv.index("--out") + 1])
    if complete(out):
        return []
    if stopped_sim(out):
        return ["sim", "--resume", str(out), *(["--quiet"] if "--quiet" in argv else [])]
    return None


# --- executing one run (in the driver's pool, or in a Ray worker) -------------------------

def _die_with_parent() -> None:
    """In the child, before exec: SIGKILL when the process that started it dies, so that
    a killed pool, driver or Ray worker leaves no `zuav sim` writing into a run directory
    that a retry starts over (Linux; elsewhere nothing)."""
    with contextlib.suppress(Exception):
        ctypes.CDLL(None, use_errno=True).prctl(1, signal.SIGKILL)  # PR_SET_PDEATHSIG


def execute(spec: RunSpec, out: Path, log: Path,
            started: Callable[[subprocess.Popen[bytes]], None] | None = None) -> dict[str, Any]:
    """Runs the spec's commands into `out` (which must not exist, be empty, or hold what
    an earlier attempt left, `clear_for_rerun`: a stopped `zuav sim` is resumed, a
    complete one not run again, `resumed`), their output appended to `log`; RunFailed
    when one fails. Returns where and how long."""
    t0 = time.monotonic()
    cpu = 0.0
    # One thread for every numeric library, as `zuav sim` sets torch's: runs side by side
    # on a core each, and the same numbers whichever executor ran them.
    env = spawn.environment(dict(os.environ, OMP_NUM_THREADS="1", MKL_NUM_THREADS="1",
                                 OPENBLAS_NUM_THREADS="1"))
    for args in spec.commands:
        argv = [a.replace("{out}", str(out)) for a in args]
        again = resumed(argv)
        if again == []:
            continue  # done by an earlier attempt
        argv = again or argv
        with log.open("a") as f:
            f.write(f"$ zuav {' '.join(argv)}\n")
            f.flush()
            p = subprocess.Popen(spawn.command(*argv), stdout=f,
                                 stderr=subprocess.STDOUT, stdin=subprocess.DEVNULL,
                                 env=env, preexec_fn=_die_with_parent)
            if started is not None:
                started(p)
            # wait4, not wait: the child's own CPU time (the pool's threads share one
            # process, whose RUSAGE_CHILDREN would mix the runs).
            _, status, usage = os.wait4(p.pid, 0)
            rc = p.returncode = os.waitstatus_to_exitcode(status)
            cpu += usage.ru_utime + usage.ru_stime
        if rc != 0:
            raise RunFailed(f"zuav {argv[0]} exited with {rc}: {_tail(log)}")
    if not is_done(spec, out):
        raise RunFailed(f"the commands ended but {', '.join(spec.outputs)} under {out} "
                        "is not complete")
    return {"host": socket.gethostname(), "seconds": round(time.monotonic() - t0, 1),
            "cpu_s": round(cpu, 1)}


def _tail(log: Path) -> str:
    try:
        lines = [x for x in log.read_text(errors="replace").splitlines() if x.strip()]
    except OSError:
        return f"see {log}"
    return (lines[-1][:300] if lines else "no output") + f" (see {log})"


def _ray_task(spec: RunSpec, out: str | None) -> dict[str, Any]:
    """A Ray task: the run into `out` (a shared filesystem), or into a temporary
    directory that comes back as a tar archive (out None)."""
    if out is not None:
        run = Path(out)
        return execute(spec, run, run.with_name(run.name + ".log"))
    with tempfile.TemporaryDirectory(prefix="zuav-study-") as tmp:
        run = Path(tmp) / spec.name
        log = Path(tmp) / f"{spec.name}.log"
        try:
            info = execute(spec, run, log)
        except RunFailed as e:
            raise RunFailed(f"{e}{LOG_MARK}{log.read_text(errors='replace')}") from None
        buf = io.BytesIO()
        with tarfile.open(fileobj=buf, mode="w:gz") as tar:
            tar.add(run, arcname=spec.name)
        return {**info, "archive": buf.getvalue(), "log": log.read_text(errors="replace")}


# --- executors ---------------------------------------------------------------------------

@dataclass
class Executor:
    """Where the runs go: `jobs` at a time in a local process pool (ray None), or to the
    Ray cluster at `ray` ("auto", or an address such as 10.0.0.1:6379), at most `jobs`
    at once there too (0: as many as the cluster has CPUs)."""

    jobs: int = 0
    ray: str | None = None
    files: str = "shared"
    _pool: ThreadPoolExecutor | None = field(default=None, repr=False)
    _task: Any = field(default=None, repr=False)
    _procs: dict[str, subprocess.Popen[bytes]] = field(default_factory=dict, repr=False)
    _lock: threading.Lock = field(default_factory=threading.Lock, repr=False)

    def __post_init__(self) -> None:
        if self.files not in FILES:
            raise ValueError(f"files must be one of {', '.join(FILES)}")

    @property
    def kind(self) -> str:
        return "local" if self.ray is None else "ray"

    def start(self) -> None:
        if self.ray is None:
            self.jobs = self.jobs or os.cpu_count() or 1
            self._pool = ThreadPoolExecutor(max_workers=self.jobs)
            return
        import ray  # the zuav[cluster] extra

        ray.init(address=self.ray, log_to_driver=False, include_dashboard=False,
                 configure_logging=False)

    def slots(self) -> int:
        if self.ray is None:
            return self.jobs
        import ray

        cpus = int(ray.cluster_resources().get("CPU", 1))  # grows with an autoscaler
        return max(1, min(cpus, self.jobs) if self.jobs else cpus)

    def describe(self) -> str:
        if self.ray is None:
            return f"local pool of {self.jobs}"
        return f"Ray cluster {self.ray} ({self.slots()} CPUs, files {self.files})"

    def submit(self, spec: RunSpec, run: Path) -> Any:
        if self.ray is None:
            assert self._pool is not None

            def started(p: subprocess.Popen[bytes]) -> None:
                with self._lock:
                    self._procs[spec.name] = p

            return self._pool.submit(execute, spec, run, run.with_name(run.name + ".log"),
                                     started)
        import ray

        if self._task is None:
            self._task = ray.remote(_ray_task)
        task = self._task.options(
            num_cpus=1, memory=spec.memory_mb * 2**20,
            # Retries are the study's (so that study.json can say what happened).
            max_retries=0, retry_exceptions=False, name=f"zuav-run:{spec.name}")
        return task.remote(spec, str(run.resolve()) if self.files == "shared" else None)

    def wait(self, handles: list[Any], timeout: float) -> list[Any]:
        if self.ray is None:
            done, _ = futures_wait(handles, timeout=timeout, return_when=FIRST_COMPLETED)
            return list(done)
        import ray

        ready, _ = ray.wait(handles, num_returns=1, timeout=timeout, fetch_local=False)
        return list(ready)

    def result(self, handle: Any) -> dict[str, Any]:
        """The run's info; any exception means the attempt failed."""
        if self.ray is None:
            return handle.result()
        import ray

        try:
            return ray.get(handle)
        except ray.exceptions.RayTaskError as e:
            cause = e.as_instanceof_cause() if hasattr(e, "as_instanceof_cause") else e
            raise RunFailed(str(getattr(cause, "args", [cause])[0]).strip()) from None
        except ray.exceptions.RayError as e:  # a dead worker or node, a cancelled task
            raise RunFailed(f"{type(e).__name__}: {str(e).strip().splitlines()[0]}") from None

    def cancel(self, handles: list[Any]) -> None:
        if self.ray is None:
            for h in handles:
                h.cancel()
            with self._lock:  # (their threads wait4 on them: no poll here)
                for p in self._procs.values():
                    if p.returncode is None:
                        with contextlib.suppress(ProcessLookupError):
                            os.kill(p.pid, signal.SIGINT)  # zuav sim: interrupted
            return
        import ray

        for h in handles:
            with contextlib.suppress(Exception):
                ray.cancel(h, force=True)

    def stop(self) -> None:
        if self._pool is not None:
            self._pool.shutdown(wait=True, cancel_futures=True)
            self._pool = None
        if self.ray is not None:
            import ray

            ray.shutdown()


# --- the study ---------------------------------------------------------------------------

def _unpack(archive: bytes, runs: Path, name: str) -> None:
    shutil.rmtree(runs / name, ignore_errors=True)
    with tarfile.open(fileobj=io.BytesIO(archive), mode="r:gz") as tar:
        members = [m for m in tar.getmembers()
                   if m.name == name or m.name.startswith(name + "/")]
        tar.extractall(runs, members=members, filter="data")


class Study:
    """The study's state, as study.json says it."""

    def __init__(self, specs: Sequence[RunSpec], root: Path, executor: Executor,
                 retries: int, runs_dir: str = "runs", study_file: str = STUDY_FILE) -> None:
        names = [s.name for s in specs]
        if len(set(names)) != len(names):
            raise ValueError("run names must be unique in a study")
        self.specs = {s.name: s for s in specs}
        self.root = root
        self.runs = root / runs_dir
        self.file = root / study_file
        self.executor = executor
        self.retries = retries
        self.t0 = time.time()
        self.state: dict[str, dict[str, Any]] = {
            s.name: {"status": "pending", "attempts": 0, "errors": []} for s in specs}
        self.done_cost = 0.0  # cost of the runs finished in this session
        self.done_secs = 0.0
        self.status = "running"

    def counts(self) -> dict[str, int]:
        c = {k: 0 for k in ("done", "kept", "running", "pending", "failed")}
        for r in self.state.values():
            c[r["status"]] += 1
        return c

    def eta(self) -> float | None:
        """Seconds left: the cost left over the rate this session's runs have shown,
        spread over the executor's slots."""
        if self.done_cost <= 0:
            return None
        left = sum(self.specs[n].cost for n, r in self.state.items()
                   if r["status"] in ("pending", "running"))
        per_cost = self.done_secs / self.done_cost
        return left * per_cost / max(1, self.executor.slots())

    def line(self) -> str:
        c = self.counts()
        eta = self.eta()
        return (f"{c['done'] + c['kept']}/{len(self.state)} done, {c['running']} running, "
                f"{c['failed']} failed, ETA {duration(eta) if eta is not None else '?'}")

    def write(self) -> None:
        eta = self.eta()
        cpu = sum(r.get("cpu_s") or 0 for r in self.state.values()
                  if r["status"] in ("done", "kept"))
        doc = {"status": self.status, "executor": self.executor.kind,
               "where": self.executor.ray or "local", "files": self.executor.files,
               "retries": self.retries, "started": self.t0, "updated": time.time(),
               "counts": self.counts(), "eta_s": None if eta is None else round(eta),
               "core_hours": round(cpu / 3600, 3),
               "runs": self.state}
        write_atomic(self.file, json.dumps(doc, indent=1) + "\n")


def run_study(specs: Sequence[RunSpec], root: Path, executor: Executor, *, retries: int = 2,
              fresh: bool = False, say: Callable[[str], None] | None = None,
              heartbeat: float = 60.0, runs_dir: str = "runs",
              study_file: str = STUDY_FILE) -> Study:
    """Executes the runs not done yet; returns the study (its `counts()["failed"]` is the
    number of runs that failed `retries` + 1 times). Ctrl-C stops the runs in flight,
    records the study as interrupted, and raises KeyboardInterrupt. The runs go into
    ROOT/`runs_dir`/, the progress into ROOT/`study_file` (a study in two phases, such as
    traces recorded before the runs that replay them, gives each its own)."""
    say = say or (lambda m: print(m, flush=True))
    study = Study(specs, root, executor, retries, runs_dir, study_file)
    queue: deque[RunSpec] = deque()
    try:  # a kept run keeps what the last study file said of it (attempts, CPU time)
        before = read_study(root, study_file).get("runs", {})
    except (OSError, ValueError, AttributeError):
        before = {}
    for spec in specs:
        if not fresh and is_done(spec, study.runs / spec.name):
            old = before.get(spec.name)
            if isinstance(old, dict):
                study.state[spec.name].update(old)
            study.state[spec.name]["status"] = "kept"
        else:
            queue.append(spec)
    executor.start()  # first: a cluster that cannot be joined leaves nothing written
    inflight: dict[Any, tuple[RunSpec, float]] = {}
    try:
        study.runs.mkdir(parents=True, exist_ok=True)
        c = study.counts()
        say(f"{len(specs)} runs ({c['kept']} done before, kept), {len(queue)} to run on "
            f"{executor.describe()}; progress in {study.file}")
        study.write()
        last_say = time.monotonic()
        while queue or inflight:
            while queue and len(inflight) < executor.slots():
                spec = queue.popleft()
                run = study.runs / spec.name
                clear_for_rerun(spec, run)  # not done: go on, or start it over
                st = study.state[spec.name]
                st.update(status="running", attempts=st["attempts"] + 1)
                with run.with_name(run.name + ".log").open("a") as f:
                    f.write(f"# attempt {st['attempts']} ({time.strftime('%F %T')})\n")
                inflight[executor.submit(spec, run)] = (spec, time.monotonic())
            study.write()
            ready = executor.wait(list(inflight), timeout=min(heartbeat, 30.0))
            for h in ready:
                spec, t_start = inflight.pop(h)
                st = study.state[spec.name]
                log = study.runs / f"{spec.name}.log"
                try:
                    info = executor.result(h)
                    if "log" in info:  # collected: the worker's log, after the driver's
                        with log.open("a") as f:
                            f.write(info.pop("log"))
                    archive = info.pop("archive", None)
                    if archive is not None:
                        _unpack(archive, study.runs, spec.name)
                    if not is_done(spec, study.runs / spec.name):
                        raise RunFailed(
                            f"finished on {info.get('host')}, but its {spec.marker} is not "
                            f"complete under {study.runs / spec.name}: is the study's "
                            "directory on a filesystem the workers share? (else --ray-collect)")
                except Exception as e:  # noqa: BLE001 - every failure is an attempt's
                    msg = str(e) or type(e).__name__
                    if LOG_MARK in msg:
                        msg, worker_log = msg.split(LOG_MARK, 1)
                        with log.open("a") as f:
                            f.write(worker_log)
                    st["errors"].append({"attempt": st["attempts"], "error": msg[:2000]})
                    if st["attempts"] <= retries:
                        st["status"] = "pending"
                        queue.appendleft(spec)
                        say(f"[{study.line()}] {spec.name}: attempt {st['attempts']} "
                            f"failed, retrying: {msg.splitlines()[0][:200]}")
                    else:
                        st["status"] = "failed"
                        say(f"[{study.line()}] {spec.name}: FAILED after {st['attempts']} "
                            f"attempts: {msg.splitlines()[0][:200]}")
                    continue
                secs = time.monotonic() - t_start
                st.update(status="done", seconds=round(secs, 1), cpu_s=info.get("cpu_s"),
                          host=info.get("host"))
                study.done_cost += spec.cost
                study.done_secs += secs
                say(f"[{study.line()}] {spec.name}: {secs:.0f} s"
                    + (f" on {info['host']}" if executor.kind == "ray" else ""))
                last_say = time.monotonic()
            if not ready and time.monotonic() - last_say >= heartbeat:
                say(f"[{study.line()}] running: "
                    + ", ".join(sorted(s.name for s, _ in inflight.values())))
                last_say = time.monotonic()
        study.status = "failed" if study.counts()["failed"] else "complete"
        study.write()
        return study
    except KeyboardInterrupt:
        executor.cancel(list(inflight))
        for spec, _ in inflight.values():
            study.state[spec.name]["status"] = "pending"
        study.status = "interrupted"
        study.write()
        raise
    finally:
        executor.stop()


def read_study(root: Path, study_file: str = STUDY_FILE) -> dict[str, Any]:
    return json.loads((root / study_file).read_text())


# --- the options every study script shares ------------------------------------------------

def add_arguments(p: Any) -> None:
    """The execution options (an argparse parser): how, not what, a study runs."""
    g = p.add_argument_group("execution")
    g.add_argument("--jobs", type=int, default=0,
                   help="runs at once (default: the cores; with --ray: the cluster's CPUs)")
    g.add_argument("--ray", metavar="ADDRESS", default=None,
                   help="run every run as a Ray task on the cluster at ADDRESS (host:port, "
                        "or 'auto' for the one `ray start` started here); needs zuav[cluster]")
    g.add_argument("--ray-collect", action="store_true",
                   help="with --ray: the workers do not share --out's filesystem; each run "
                        "is written on its worker and sent back to this machine")
    g.add_argument("--retries", type=int, default=2,
                   help="times a failed run is tried again (default 2)")
    g.add_argument("--memory", type=int, default=1536, metavar="MB",
                   help="memory a run asks of Ray (default 1536 MB)")
    g.add_argument("--fresh", action="store_true",
                   help="rerun runs already complete (default: keep them)")


def executor_from_args(p: Any, a: Any) -> Executor:
    """The executor the options ask for; p.error (exit 2) on a bad combination."""
    if a.jobs < 0 or a.retries < 0 or a.memory <= 0:
        p.error("--jobs and --retries must be >= 0 and --memory > 0")
    if a.ray_collect and a.ray is None:
        p.error("--ray-collect needs --ray")
    if a.ray is not None:
        import importlib.util

        if importlib.util.find_spec("ray") is None:
            p.error("--ray needs Ray: pip install 'zuav[cluster]'")
    return Executor(jobs=a.jobs, ray=a.ray, files="collect" if a.ray_collect else "shared")
