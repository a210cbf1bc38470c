"""What a supervisor that takes over a run found and did, on the record.

run.json counts ``supervisor_restarts`` and keeps one ``adoptions`` entry per takeover:
its recording segment and first tick, the episode lines written before it and those
fetched from the env, the agents adopted and lost, the checkpoints found on disk and
the torn writes removed. The recording gets a ``supervisor_restarted`` fault. The first
tick and the lines fetched are known only later: the entry is completed as the run
directory closes (`close`).
"""

from __future__ import annotations

import time
from typing import Any

from zuav.nodes.faults import FaultLog
from zuav.nodes.routing import deliver
from zuav.run.runlog import RunDir

ADOPT_WAIT_S = 5.0
"""How long a supervisor that takes over waits for the tokens of what it adopted."""
FIRST_TICK_WAIT_S = 2.0
"""How long a supervisor that takes over waits for its first world state."""


class Adoption:
    """One takeover's run.json entry (`entry`)."""

    def __init__(self, *, segment: str, first_tick: tuple[int, int] | None,
                 lines_before: int, fetched: list[int], adopted: list[int], lost: list[int],
                 checkpoints: dict[int, int], torn: list[str]) -> None:
        self.entry: dict[str, Any] = {
            "time": time.time(), "segment": segment,
            "first_tick": list(first_tick) if first_tick else None,
            "episodes_written_before": lines_before, "episodes_fetched": list(fetched),
            "agents_adopted": adopted, "agents_lost": lost,
            "checkpoints": {str(j): e for j, e in sorted(checkpoints.items())},
            "torn_writes_removed": torn}

    def record(self, rundir: RunDir, faults: FaultLog) -> None:
        """Count the restart in run.json and record it as a fault."""
        e, meta = self.entry, rundir.meta
        rundir.update(supervisor_restarts=int(meta.get("supervisor_restarts", 0)) + 1,
                      adoptions=[*(meta.get("adoptions") or []), e])
        faults.on_fault(
            "supervisor_restarted", -1,
            f"adopted the env and agents {e['agents_adopted']}; recording from "
            f"{e['first_tick']} in {e['segment']}; episode lines fetched from "
            f"the env: {e['episodes_fetched']}; checkpoints on disk: {e['checkpoints']}"
            + (f"; torn writes removed: {e['torn_writes_removed']}"
               if e["torn_writes_removed"] else ""))

    def close(self, first_tick: tuple[int, int] | None, fetched: list[int]) -> None:
        """What was known only later (the entry is run.json's own, written on close)."""
        self.entry["first_tick"] = list(first_tick) if first_tick else None
        self.entry["episodes_fetched"] = list(fetched)


def take_over(sup: Any) -> Adoption:
    """The takeover's sequence, run by a supervisor that adopts a run
    (`zuav.nodes.supervisor.SupervisorNode`): the tokens of what runs, the episode lines
    published while no supervisor ran (from the env), the checkpoints the dead one was
    collecting, the agents that died meanwhile; then the restart, on the record."""
    s = sup.settings
    ours = set(sup.children.agents)
    sup.pump(lambda: ("env", None) in sup.members and ours <= sup.members.agents(),
             timeout=ADOPT_WAIT_S)
    deliver(sup.events, sup.ledger.fetch(force=True))
    # The checkpoints of the last checkpoint episode written, where they are missing
    # (the dead supervisor was collecting them).
    last = max((e for e in range(sup.ledger.done) if s.is_checkpoint_episode(e)),
               default=None)
    if last is not None:
        sup.store.collect(last, {j for j in sup.members.live(last)
                                 if sup.store.latest.get(j, -1) < last})
    if not sup.end.lines_in:  # (else the env stayed for its lines: no more ticks)
        sup.pump(lambda: sup.first_tick is not None, timeout=FIRST_TICK_WAIT_S)
        sup.children.replace_lost()  # (after the run, its agents left on `done`)
    adoption = Adoption(
        segment=sup.recorder.path.name, first_tick=sup.first_tick,
        lines_before=sup.first_episode, fetched=sup.ledger.fetched,
        adopted=sup.children.adopted_agents(), lost=list(sup.children.lost),
        checkpoints=sup.store.latest, torn=list(sup.store.torn_removed))
    adoption.record(sup.rundir, sup.faults)
    return adoption
