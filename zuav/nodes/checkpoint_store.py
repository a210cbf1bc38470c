"""The supervisor's checkpoint store: collects the agents' snapshots, keeps them on disk
(``checkpoints/uav-<j>/ep-<e>.pt`` and ``latest``), serves a restarted agent its latest,
records what agents say they restored, and saves the run's policies at the end.

Checking a snapshot (`zuav.run.checkpoint`) needs no torch: checkpoints of schema 2 are
msgpack and raw arrays. (Until schema 2 it imported torch, on a thread of its own.)
Clean-up of the temporary files of a write a crash cut short uses `zuav.run.files`' naming.
"""

from __future__ import annotations

import logging
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

from zuav.errors import ZuavError
from zuav.mesh import codec, keys
from zuav.mesh.messages import AgentStats
from zuav.nodes.faults import FaultLog
from zuav.nodes.routing import Part
from zuav.run import checkpoint
from zuav.run.files import RunDirGone, remove_torn_temps
from zuav.run.resume import prune_checkpoints
from zuav.run.runlog import (
    RunDir,
    checkpoint_dir,
    checkpoint_episodes,
    checkpoint_file,
    latest_checkpoint,
)

log = logging.getLogger("zuav.supervisor")

COLLECT_GIVE_UP_S = 30.0
"""How long the store asks an agent for a checkpoint before it records it as missed."""
ASK_AGAIN_S = 0.25
"""How soon an agent whose snapshot has not come (or is older) is asked again."""


class CheckpointStore(Part):
    """Per UAV the episode of its latest stored checkpoint, and the snapshots awaited."""

    def __init__(self, rundir: RunDir, faults: FaultLog, drops: codec.DropCounter,
                 ask: Callable[[int], None], first_episode: int = 0,
                 from_disk: bool = False,
                 awaited: Callable[[int], int | None] = lambda j: None) -> None:
        self.run, self.run_dir, self.settings = rundir.run_id, rundir.path, rundir.settings
        self.faults, self.drops, self._ask = faults, drops, ask
        """Send UAV j's agent a state query (its reply goes to `on_state_reply`)."""
        self.awaited = awaited
        """The first episode whose statistics of UAV j are still asked for, or None
        (`StatsLedger.first_awaited`)."""
        self.rundir = rundir
        self.collecting: dict[int, tuple[int, float, float, int]] = {}
        """Per UAV: the episode being collected, when to ask again, when to give up, and
        the episode it has been owed since (an earlier collection it overtook)."""
        uavs = range(self.settings.world.uavs)
        self.asks: dict[int, int] = {}
        """Per UAV, the checkpoint asks answered (by anyone holding its key)."""
        self.torn_removed: list[str] = []
        """The temporary files of writes a crash cut short that `stored` removed (their
        paths in the run folder): a supervisor that adopts a run names them."""
        # A resumed run continues from the checkpoints of the episode before its first.
        self.latest: dict[int, int] = (
            self.stored() if from_disk
            else {} if first_episode == 0 else dict.fromkeys(uavs, first_episode - 1))

    def path(self, j: int, episode: int) -> Path:
        return checkpoint_file(self.run_dir, j, episode)

    def stored(self) -> dict[int, int]:
        """Per UAV, the episode of its latest whole checkpoint file (`latest` names it;
        failing that, the newest ep-*.pt). Temporary files of a write a crash cut short
        are removed: they were never a checkpoint."""
        found = {}
        for j in range(self.settings.world.uavs):
            self.torn_removed += [str(p.relative_to(self.run_dir)) for p in
                                  remove_torn_temps(checkpoint_dir(self.run_dir, j))]
            latest = latest_checkpoint(self.run_dir, j)
            eps = checkpoint_episodes(self.run_dir, j)
            if latest is not None or eps:
                found[j] = latest if latest is not None else eps[-1]
        return found

    # -- collecting --------------------------------------------------------------------
    def collect(self, episode: int, agents: set[int]) -> None:
        """Ask every agent of `agents` for its snapshot of `episode` or a later one (and
        again until it comes)."""
        now = time.monotonic()
        for j in agents:
            before = self.collecting.get(j)
            if before is not None and before[0] < episode:
                # Still not in when the next one is due (its reply held up by a dead
                # router, say): the new collection takes over, a snapshot of this episode
                # or a later one will do, and the clock of the first goes on. No fault
                # yet: a late reply is still stored, and a newer snapshot supersedes it
                # (as keep_checkpoints would prune it). A fault is a UAV left with
                # nothing as new for COLLECT_GIVE_UP_S (due).
                self.collecting[j] = (episode, now, before[2], before[3])
            else:
                self.collecting[j] = (episode, now, now + COLLECT_GIVE_UP_S, episode)
        self.due()

    def due(self) -> None:
        """Ask the agents whose snapshot is due again; give up on those past their time."""
        now = time.monotonic()
        for j, (episode, when, give_up, since) in list(self.collecting.items()):
            if now >= give_up:
                self.missed(j, f"within {COLLECT_GIVE_UP_S:g} s")
            elif now >= when:
                self.collecting[j] = (episode, now + ASK_AGAIN_S, give_up, since)
                self._ask(j)

    def missed(self, j: int, why: str) -> None:
        """Give up collecting UAV j's snapshot: a `checkpoint_missed` fault (its latest
        stored checkpoint stays older than the episode asked for)."""
        episode, _, _, since = self.collecting.pop(j)
        owed = f" (owed since episode {since}'s)" if since != episode else ""
        self.faults.on_fault("checkpoint_missed", j, f"no snapshot of episode {episode} or "
                                                     f"later {why}{owed}; the latest stored "
                                                     f"is of episode {self.latest.get(j, -1)}")

    def give_up_all(self, why: str) -> None:
        """The run ends: every snapshot still awaited is missed."""
        for j in sorted(self.collecting):
            self.missed(j, why)

    def on_state_reply(self, key: str, data: bytes) -> None:
        """An agent's snapshot (`data`, its signature checked, from `key`): checked,
        stored, `latest` moved, old ones pruned."""
        try:
            j = keys.parse_key(key).uav
            header, _ = checkpoint.decode(data, source=key, run=self.run, uav=j)
        except (ValueError, ZuavError) as e:
            self.drops.drop("state", "bad_checkpoint", key)
            log.warning("%s", e)
            return
        assert j is not None
        wanted = self.collecting.get(j)
        episode = int(header["episode"])
        if wanted is not None and episode >= wanted[0]:
            # A later one (the agent went on while no supervisor ran) will do as well.
            del self.collecting[j]
        elif episode <= self.latest.get(j, -1) or not self.settings.is_checkpoint_episode(
                episode):
            return  # an older snapshot (asked again shortly), or one we hold already
        # else a late reply to a collection given up or overtaken: newer than what is
        # stored, so a restart loads it rather than an older one.
        self.rundir.write_checkpoint(j, episode, data)
        self.latest[j] = episode
        self.prune()

    def prune(self) -> None:
        """Per UAV, the newest `mesh.keep_checkpoints` and the newest common one are kept
        (`prune_checkpoints`): a UAV killed and not yet back, given up on, or its
        snapshot still under way, does not lose the resume point."""
        prune_checkpoints(self.run_dir, self.settings.world.uavs,
                          self.settings.mesh.keep_checkpoints)

    # -- serving -----------------------------------------------------------------------
    def on_checkpoint_query(self, query: Any, j: int) -> None:
        """UAV j's latest stored checkpoint; in a run that starts from trained policies
        (run.json ``start_from``, `zuav eval --mesh`), its policy until it has one; else
        an empty reply."""
        episode = self.latest.get(j)
        start_from = self.rundir.meta.get("start_from")
        if episode is not None:
            data = self.path(j, episode).read_bytes()
        elif start_from:
            data = self.policy_checkpoint(Path(start_from), j)
        else:
            data = b""
        query.reply(query.key_expr, data)
        # An ask is not a restore: whoever holds UAV j's key may ask, restarted or not.
        # Counted only (run.json `checkpoint_asks`, written with the run's end); what
        # was restored is the agent's own word (`on_restored`).
        self.asks[j] = self.asks.get(j, 0) + 1

    def on_stored_query(self, query: Any) -> None:
        """The episode of the asking UAV's latest stored checkpoint, in decimal (-1 for
        none): its agent leaves a run it ended once that is its last snapshot's. While
        its statistics of an episode are still asked for, at most the episode before
        that one: the agent stays to answer."""
        key = str(query.key_expr)
        try:
            j = keys.parse_key(key).uav
        except ValueError:
            self.drops.drop("stored", "bad_key", key)
            return
        if j is None or j >= self.settings.world.uavs:
            self.drops.drop("stored", "unknown_uav", key)
            return
        held = self.latest.get(j, -1)
        waiting = self.awaited(j)
        if waiting is not None:
            held = min(held, waiting - 1)
        query.reply(query.key_expr, str(held).encode())

    def asks_report(self, meta: dict[str, Any]) -> dict[str, Any]:
        """run.json `checkpoint_asks`: per UAV, the checkpoint asks answered over the
        run's parts (`meta`'s, and ours; asks, not restores: `restored` says what was
        loaded)."""
        total = {int(j): int(n) for j, n in (meta.get("checkpoint_asks") or {}).items()}
        for j, n in self.asks.items():
            total[j] = total.get(j, 0) + n
        return {"checkpoint_asks": {str(j): n for j, n in sorted(total.items())}} \
            if total else {}

    def answers(self, run: str) -> dict[str, Any]:
        """The queryables it answers: ``stored`` (every UAV's), each UAV's checkpoint."""
        return {keys.query_all("stored", run): self.on_stored_query,
                **{keys.checkpoint(run, j): (lambda q, j=j: self.on_checkpoint_query(q, j))
                   for j in range(self.settings.world.uavs)}}

    def on_stats(self, st: AgentStats) -> None:
        """An agent's statistics: its first since it started says what it restored."""
        if "restored_episode" in st.stats:
            digest = st.stats.get("restored_digest")
            self.on_restored(st.uav, int(st.stats["restored_episode"]),
                             None if digest is None else int(digest))

    def on_restored(self, j: int, episode: int, digest: int | None) -> None:
        """UAV j's agent says (its first statistics since it started with --restore)
        that it loaded the checkpoint of `episode` (-1 and a digest: its policy, in a
        run from trained policies; -1 and none: nothing, it started afresh): run.json
        `restored`, at once (a successor supervisor must find it)."""
        entry: dict[str, Any] = {"uav": j, "episode": episode}
        if digest is not None:
            entry["digest"] = digest
            if episode < 0:
                entry["policy"] = True
        entry["time"] = time.time()
        self.rundir.update(restored=[*(self.rundir.meta.get("restored") or []), entry])

    def policy_checkpoint(self, policies: Path, j: int) -> bytes:
        """UAV j's saved policy (`zuav.run.policies`) as a checkpoint of this run, of
        episode -1 (before the first): what an evaluation's agents start from."""
        from zuav.run.policies import read_manifest, read_policy

        m = read_manifest(policies.parent)
        state = read_policy(policies / str(m["files"][j]), m["schema"])
        return checkpoint.encode(state, run=self.run, uav=j, episode=-1,
                                 approach=self.settings.run.approach)

    def save_policies(self) -> list[int]:
        """The last checkpoint of every UAV as the run's policies (for `zuav eval`); the
        UAVs without one (then nothing is saved, and each is a `checkpoint_missed`
        fault: its agent left before any supervisor took its last snapshot)."""
        from zuav.run.policies import save_states

        s = self.settings
        last = s.run.episodes - 1
        lacking = [j for j in range(s.world.uavs) if self.latest.get(j) != last]
        if lacking:
            awaited = set(self.collecting)
            self.give_up_all("before the run ended")
            for j in lacking:
                if j not in awaited:
                    self.faults.on_fault(
                        "checkpoint_missed", j,
                        f"no snapshot of the last episode ({last}) reached a supervisor "
                        f"before its agent left; the latest stored is of episode "
                        f"{self.latest.get(j, -1)}")
            log.warning("policies not saved: UAVs %s have no checkpoint of the last "
                        "episode", lacking)
            return lacking
        if self.rundir.gone():
            raise RunDirGone(self.run_dir)
        states = [checkpoint.decode(self.path(j, last).read_bytes(), source=f"uav {j}")[1]
                  for j in range(s.world.uavs)]
        save_states(self.run_dir, s.run.approach, states, self.run)
        return []
