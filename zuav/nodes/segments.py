"""The supervisor's account of the recording's segments: which ticks each one holds.

Every supervisor writes a segment of its own (``recording.mcap``, then
``recording-1.mcap``, ... for a resumed or adopted run). run.json's ``segments`` lists
per segment the ticks it holds, as spans (`recording.TickSpans`); a segment whose
supervisor closed it is listed whole, one whose supervisor was killed is counted from
its file, on a thread (about 0.14 ms a tick), when the next supervisor starts.
``ticks_recorded`` is then the distinct ticks over every segment, and
``ticks_replaced`` those of earlier segments that a later one recorded again (an episode
a resume ran again).
"""

from __future__ import annotations

import logging
import threading
from pathlib import Path
from typing import Any

from zuav.run.recording import TickSpans, overlap_report, segments, world_ticks

log = logging.getLogger("zuav.supervisor")


class SegmentBook:
    """The ticks of every segment of a run directory's recording, ours (`ours`) included."""

    def __init__(self, run_dir: Path, meta: dict[str, Any], every: int, ours: Path) -> None:
        self.run_dir, self.every, self.ours = run_dir, every, ours
        self.spans = TickSpans(every)
        """The ticks our segment holds."""
        self.earlier: dict[str, Any] = {  # those their supervisor closed are whole
            n: d for n, d in (meta.get("segments") or {}).items() if d.get("closed")}
        """Per earlier segment the ticks it holds (`count_earlier`)."""

    def count_earlier(self) -> None:
        """Count, on a thread, the ticks of the earlier segments run.json does not list
        (their supervisor was killed) from their files."""
        files = [f for f in segments(self.run_dir)
                 if f != self.ours and f.name not in self.earlier]

        def count() -> None:
            for f in files:
                try:
                    self.earlier[f.name] = TickSpans.of(world_ticks(f), self.every).as_json()
                except Exception as e:  # noqa: BLE001 - a damaged segment: not counted
                    log.warning("cannot count the ticks of %s: %s", f, e)

        if files:
            threading.Thread(target=count, name="count-segments", daemon=True).start()

    def add(self, episode: int, tick: int) -> None:
        """A tick our segment holds."""
        self.spans.add(episode, tick)

    def now(self, closed: bool = False) -> dict[str, Any]:
        """run.json `segments`: every segment counted so far, ours included (`closed`
        once it is finished: before, a successor counts it again from its file)."""
        return {**self.earlier, self.ours.name: {**self.spans.as_json(), "closed": closed}}

    def report(self, closed: bool) -> dict[str, Any]:
        """run.json's `ticks_recorded`: the distinct ticks of every recording segment,
        `ticks_replaced`, those of earlier segments that a later one recorded again (a
        resumed episode), `segments` (per segment its ticks) and, if any, the segments
        not counted (a damaged one, or one still being read when the run stopped)."""
        known = self.now(closed=closed)
        names = [f.name for f in segments(self.run_dir)]
        counted = overlap_report([(n, TickSpans.from_json(known[n]).ticks())
                                  for n in names if n in known])
        out: dict[str, Any] = {
            "ticks_recorded": len(counted["ticks"]),
            "ticks_replaced": sum(map(len, counted["replaced"].values())),
            "segments": known}
        uncounted = [n for n in names if n not in known]
        if uncounted:
            out["segments_uncounted"] = uncounted
        return out
