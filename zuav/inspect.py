"""`zuav inspect RUN_DIR`: what a run directory holds, in a few lines.

Episodes done (of those asked for), ticks recorded per episode (from the MCAP
recording's world states, all segments, or from steps.csv.gz for `zuav sim` runs) and
which ticks of the finished episodes the recording lacks (those of a window with no
supervisor) or a resumed run recorded again (replaced), the agents, restarts over
every part of the run (of agents and of the supervisor; and the checkpoints restarted
agents loaded) and other faults,
missed and late actions, dropped bad messages, the latest checkpoint of every UAV and
whether the trained policies are there. A `zuav sim` run (one process) has no restarts
or messages to tell of: its summary says it ran in one process, and how often it was
resumed.
"""

from __future__ import annotations

import csv
import gzip
import os
from collections import Counter
from pathlib import Path
from typing import Any

from zuav.errors import InputError
from zuav.nodes.procgroup import command_line
from zuav.progress import ordinal, plural
from zuav.run.recording import read_messages, segments, tick_report
from zuav.run.resume import again_command, resume_point
from zuav.run.runlog import latest_checkpoint, read_episodes, read_jsonl, read_run


def _ticks_from_recordings(files: list[Path]) -> tuple[dict[str, Any],
                                                        list[dict[str, Any]]]:
    """`recording.tick_report` of every segment (distinct ticks; those a resumed run
    recorded again, replaced), and the faults."""
    faults: list[dict[str, Any]] = []
    try:
        report = tick_report(files)
        for f in files:
            faults += [d for _, _, d in read_messages(f, ["/fault"])]
    except Exception as e:  # noqa: BLE001 - a damaged segment
        raise InputError(f"a recording segment of {files[0].parent} cannot be read as "
                         f"MCAP: {e}") from None
    return report, faults


def _ranges(ticks: list[int]) -> str:
    """``1-4, 9`` for [1, 2, 3, 4, 9] (sorted)."""
    spans: list[list[int]] = []
    for t in ticks:
        if spans and t == spans[-1][1] + 1:
            spans[-1][1] = t
        else:
            spans.append([t, t])
    return ", ".join(f"{a}-{b}" if b > a else f"{a}" for a, b in spans)


def _ticks_from_steps(path: Path) -> Counter[int]:
    ticks: Counter[int] = Counter()
    p = path / "steps.csv.gz"
    if p.exists():
        with gzip.open(p, "rt", encoding="utf-8", newline="") as f:
            try:
                for row in csv.DictReader(f):
                    ticks[int(row["episode"])] += 1
            except (EOFError, OSError):
                pass  # a crash cut the last gzip member short: what came before counts
    return ticks


def _ancestors() -> set[int]:
    """This process and those it runs under (a wrapper naming the run: `timeout 60 zuav
    up --resume DIR`)."""
    out, pid = set(), os.getpid()
    while pid > 1 and pid not in out:
        out.add(pid)
        try:
            stat = Path(f"/proc/{pid}/stat").read_text()
            pid = int(stat[stat.rindex(")") + 2:].split()[1])
        except (OSError, ValueError, IndexError):
            break
    return out


def _is_zuav(args: list[str]) -> bool:
    """`python -m zuav ...` or the `zuav` script (`.venv/bin/zuav ...`)."""
    return any(a == "zuav" or a.endswith("/zuav") for a in args[:3])


def run_pids(run_id: str | None, path: Path) -> list[int]:
    """The zuav processes of this run on this machine, this one and its parents left
    out: a `--run ID` among their arguments (the env, an agent), or the run directory
    (the supervisor's `--run-dir`, a launcher's `--out` or `--resume`), however they
    named it (relative to their own working directory). From /proc."""
    target = path.resolve()
    mine = _ancestors()
    found = []
    for cmdline in Path("/proc").glob("[0-9]*/cmdline"):
        pid = int(cmdline.parent.name)
        if pid in mine:
            continue
        args = command_line(pid)
        if args is None:
            continue
        if not _is_zuav(args):
            continue
        if run_id is not None and str(run_id) in args:
            found.append(pid)
            continue
        try:
            cwd = Path(os.readlink(cmdline.parent / "cwd"))
        except OSError:
            cwd = None
        for a in args[1:]:
            a = a.split("=", 1)[1] if a.startswith("--") and "=" in a else a
            if not a or a.startswith("-"):
                continue
            try:
                here = Path(a) if Path(a).is_absolute() or cwd is None else cwd / a
                if here.resolve() == target:
                    found.append(pid)
                    break
            except (OSError, ValueError):
                continue
    return sorted(found)


def run_alive(run_id: str | None, path: Path) -> bool:
    """Whether a zuav process of this run runs on this machine (`run_pids`)."""
    return bool(run_pids(run_id, path))


def summarize(run_dir: str | Path) -> dict[str, Any]:
    path = Path(run_dir)
    settings, meta = read_run(path)
    lines = read_episodes(path)
    torn = (path / "episodes.jsonl").exists() and read_jsonl(path / "episodes.jsonl")[1]
    recordings = segments(path)
    missing: dict[int, list[int]] = {}
    replaced: dict[str, dict[int, list[int]]] = {}
    if recordings:
        report, faults = _ticks_from_recordings(recordings)
        seen = report["ticks"]
        for name, got in report["replaced"].items():
            by_episode: dict[int, list[int]] = {}
            for e, t in sorted(got):
                by_episode.setdefault(e, []).append(t)
            replaced[name] = by_episode
        ticks = Counter(e for e, _ in seen)
        for x in lines:  # the finished episodes' ticks that no segment holds
            e = int(x["episode"])
            # An episode the goal ended early (goal.end_episode) has fewer steps.
            n = int(x.get("steps", settings.run.steps))
            every = settings.mesh.record_every  # the ticks the recording is to hold
            gone = [t for t in range(1, n + 1)
                    if every > 0 and t % every == 0 and (e, t) not in seen]
            if gone:
                missing[e] = gone
    else:
        ticks, faults = _ticks_from_steps(path), []
    latest = {j: e for j in range(settings.world.uavs)
              if (e := latest_checkpoint(path, j)) is not None}
    return {
        "run": meta.get("run"), "status": meta.get("status"), "path": str(path),
        "alive": (alive := run_pids(meta.get("run"), path)),
        "gone": meta.get("status") in ("running", "starting") and not alive,
        "mesh": (path / "keys").is_dir(),
        "evaluates": meta.get("evaluates"),
        "again": again_command(meta) if meta.get("evaluates") else None,
        "resume_keeps": resume_point(path, settings.world.uavs,
                                     upto=max((int(x["episode"]) for x in lines),
                                              default=-1)) + 1,
        "approach": settings.run.approach, "scenario": settings.scenario.name,
        "uavs": settings.world.uavs, "episodes_asked": settings.run.episodes,
        "steps": settings.run.steps, "episodes_done": len(lines), "torn_line": torn,
        "steps_of": {int(x["episode"]): int(x.get("steps", settings.run.steps))
                     for x in lines},
        "ticks_per_episode": dict(sorted(ticks.items())),
        "record_every": settings.mesh.record_every if recordings else 1,
        "recording_segments": [p.name for p in recordings],
        "missed_actions": sum(int(x.get("missed_actions", 0)) for x in lines),
        "deaths": sum(int(x.get("agent_deaths", 0)) for x in lines),
        "late_actions": sum(int(x.get("late_actions", 0)) for x in lines),
        "deadline_ticks": sum(int(x.get("deadline_ticks", 0)) for x in lines),
        "bad_messages_env": sum(int(x.get("bad_messages", 0)) for x in lines),
        "bad_messages_supervisor": sum((meta.get("bad_messages") or {}).values()),
        "misrouted_supervisor": sum((meta.get("misrouted") or {}).values()),
        "ticks_missing": missing,
        "ticks_replaced": replaced,
        "supervisor_restarts": int(meta.get("supervisor_restarts", 0)),
        "restarts": {int(k): v for k, v in (meta.get("restarts") or {}).items()},
        "given_up": meta.get("given_up") or [],
        "given_up_before_resume": meta.get("given_up_before_resume") or [],
        "resumes": len(meta.get("resumes") or []),
        "loaded": _loaded(meta),
        "faults": Counter(f["kind"] for f in faults),
        "checkpoints": latest,
        "policies": (path / "policies" / "manifest.json").exists(),
        "last": lines[-1] if lines else None,
        "error": meta.get("error"),
    }


def _loaded(meta: dict[str, Any]) -> dict[int, list[int]]:
    """Per UAV, the checkpoint episodes its restarted agents loaded (run.json
    ``restored``: what each said it loaded, in its first statistics; an ask for a
    checkpoint is no restore)."""
    out: dict[int, list[int]] = {}
    for r in meta.get("restored") or []:
        out.setdefault(int(r["uav"]), []).append(int(r["episode"]))
    return dict(sorted(out.items()))


def format_summary(s: dict[str, Any]) -> str:
    # A `zuav sim` run is one process: no restarts, deaths or messages to tell of.
    mesh = s.get("mesh", True)
    steps = s["steps"]
    per_ep = s["ticks_per_episode"]
    every = s.get("record_every", 1)

    def expected(e: int) -> int:  # the ticks an episode's recording holds
        n = s.get("steps_of", {}).get(e, steps)
        return n // every if every else 0

    # Episodes are counted from 1 here, as the progress lines count them.
    short = {e + 1: n for e, n in per_ep.items() if n != expected(e)}
    alive = s.get("alive") or []
    if s.get("gone"):
        state = " (but no process of it is left on this machine: it died)"
    elif alive and s["status"] in ("running", "starting"):
        state = (f" ({plural(len(alive), 'process', 'processes')} of it running on this "
                 f"machine: pids {', '.join(map(str, alive[:6]))}"
                 f"{', ...' if len(alive) > 6 else ''})")
    else:
        state = ""
    out = [
        f"run {s['run']}: {s['status']}{state}"
        + f", {s['approach']} on {s['scenario']}, {plural(s['uavs'], 'UAV')}"
        + ("" if mesh else ", in one process")
        + (f"\nerror: {s['error']}" if s.get("error") else ""),
        f"episodes: {s['episodes_done']} of {s['episodes_asked']} done"
        + ("; episodes.jsonl ends in a torn line (a write cut short: the process killed, "
           "power lost, the disk full), left out" if s.get("torn_line") else ""),
        f"ticks recorded: {sum(per_ep.values())} in {plural(len(per_ep), 'episode')}"
        + (f", every episode all {steps}" if per_ep and not short and every == 1 else "")
        + (f", every {ordinal(every)} tick of each (mesh.record_every)" if per_ep and not short
           and every > 1 else "")
        + (f"; short or over: {short}" if short else ""),
    ]
    for name, by_episode in sorted(s.get("ticks_replaced", {}).items()):
        out.append(f"ticks replaced (recorded again by a later segment, the run resumed): "
                   f"{sum(map(len, by_episode.values()))} of {name} ("
                   + "; ".join(f"episode {e + 1}: {_ranges(t)}"
                               for e, t in by_episode.items())
                   + ")")
    if s["recording_segments"]:
        out.append(f"recording: {', '.join(s['recording_segments'])}")
    if s["ticks_missing"]:
        gone = s["ticks_missing"]
        out.append(f"ticks missing from the recording: {sum(map(len, gone.values()))} ("
                   + "; ".join(f"episode {e + 1}: {_ranges(t)}"
                               for e, t in sorted(gone.items()))
                   + ")")
    if s["supervisor_restarts"]:
        out.append(f"supervisor restarts: {s['supervisor_restarts']}")
    restarts, loaded = s["restarts"], s.get("loaded", {})
    if mesh:
        out.append("restarts: " + (", ".join(f"UAV {j} x{n}" for j, n in restarts.items())
                                   if restarts else "none")
            + (f" over {s['resumes'] + 1} parts (resumed {s['resumes']}x)" if s.get("resumes")
               else "")
            + (f"; given up: UAVs {s['given_up']}" if s["given_up"] else "")
            + (f"; given up before a resume: UAVs {s['given_up_before_resume']}"
               if s.get("given_up_before_resume") else ""))
    elif s.get("resumes"):
        out.append(f"resumed {s['resumes']}x ({s['resumes'] + 1} parts)")
    if loaded:
        out.append("checkpoints loaded (by restarted or resumed agents): " + "; ".join(
            f"UAV {j}: episode{'s' if len(eps) > 1 else ''} "
            + ", ".join("none (afresh)" if e < 0 else str(e + 1) for e in eps)
            for j, eps in loaded.items()))
    if s["faults"]:
        out.append("faults: " + ", ".join(f"{k} {n}" for k, n in sorted(s["faults"].items())))
    if mesh or s["deaths"] or s["missed_actions"] or s["late_actions"] or s["deadline_ticks"]:
        out.append(f"agent deaths: {s['deaths']}, missed actions: {s['missed_actions']}, "
                   f"late actions: {s['late_actions']}, steps closed by the deadline: "
                   f"{s['deadline_ticks']}")
    if mesh:
        out.append(f"bad messages dropped: {s['bad_messages_env']} by the env, "
                   f"{s['bad_messages_supervisor']} by the supervisor")
    if s["misrouted_supervisor"]:
        out.append(f"messages Zenoh delivered to the supervisor under another key than "
                   f"their own (while links were made again): {s['misrouted_supervisor']},"
                   " dropped as lost")
    if s["checkpoints"]:
        eps = sorted({e + 1 for e in s["checkpoints"].values()})
        out.append(f"checkpoints: {len(s['checkpoints'])} UAVs, latest after episode"
                   f"{'s' if len(eps) > 1 else ''} {', '.join(map(str, eps))}")
    out.append("policies: " + ("saved" if s["policies"] else "none"))
    if s["last"]:
        x = s["last"]
        out.append(f"last episode ({int(x['episode']) + 1}): CDR {x['cdr']:.3f}, "
                   f"EE {x['ee_bits_per_joule']:.4g} bits/J, "
                   f"energy {x['energy_j'] / 1e3:.1f} kJ")
    advice = how_to_continue(s)
    if advice:
        out.append(advice)
    return "\n".join(out)


def how_to_continue(s: dict[str, Any]) -> str | None:
    """For a run that stopped short of its end (no process of it left): the command
    that continues it, and what that keeps and runs again; for a live or complete run,
    nothing."""
    if s["status"] == "complete" or s.get("alive"):
        return None
    path = s.get("path", "RUN_DIR")
    if s.get("evaluates"):  # an evaluation is made again, not resumed
        return f"to evaluate again: {s['again']} (a new evaluation beside this one)"
    runner = "up" if s.get("mesh") else "sim"
    done, keeps = s["episodes_done"], min(s.get("resume_keeps", 0), s["episodes_done"])
    if keeps >= s["episodes_asked"]:  # all ran, and are kept, but not as they should
        return (f"to run it again: zuav {runner} --config {path}/config.toml --out NEW_DIR "
                "(the same episodes)")
    rerun = done - keeps
    kept = f"episodes 1-{keeps}" if keeps > 1 else "episode 1" if keeps else "no episode"
    again = f", runs {plural(rerun, 'finished episode')} again" if rerun else ""
    rest = (f", then episodes {done + 1}-{s['episodes_asked']}"
            if done + 1 < s["episodes_asked"] else
            f", then episode {done + 1}" if done < s["episodes_asked"] else "")
    return f"to continue it: zuav {runner} --resume {path} (keeps {kept}{again}{rest})"
