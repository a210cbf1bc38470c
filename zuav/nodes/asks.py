"""What the supervisor asks of the mesh for its parts: an agent's snapshot (for the
`CheckpointStore`), the statistics of its last episodes (the `StatsLedger`), the env's
episode lines (the `EpisodeLedger`) and the world states of an episode it still holds
(the `WorldLedger`). Each is a query with a timeout; the
replies come to the node's thread like any message."""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

from zuav.mesh import codec, keys
from zuav.mesh.messages import AgentStats, Episode, WorldState

STATE_QUERY_S = 5.0
"""Timeout of one query for an agent's snapshot."""
EPISODES_QUERY_S = 2.0
"""Timeout of the query for the env's episode lines."""
STATS_QUERY_S = 2.0
"""Timeout of a query for an agent's statistics of its last episodes."""
WORLDS_QUERY_S = 2.0
"""Timeout of a query for the world states of an episode the env still holds."""


class Asks:
    """The queries, over the node's `get`, `fetch`, `reply_body` and `reply_message`."""

    def __init__(self, run: str, get: Callable[..., Any], fetch: Callable[..., list[Any]],
                 reply_body: Callable[[Any, str, str], bytes | None],
                 reply_message: Callable[[Any, str, type], Any | None],
                 drops: codec.DropCounter) -> None:
        self.run, self.get, self.fetch, self.reply_body, self.reply_message, self.drops = (
            run, get, fetch, reply_body, reply_message, drops)

    def state(self, j: int, on_state: Callable[[str, bytes], None]) -> None:
        """Ask agent j for its snapshot: `on_state(key, data)` with its reply (UAV j's
        own, signed)."""
        key = keys.agent_state(self.run, j)

        def on_reply(reply: Any) -> None:
            data = self.reply_body(reply, key, "state")
            if data is not None:
                on_state(key, data)
        self.get(key, on_reply, timeout=STATE_QUERY_S)

    def stats(self, j: int, on_stats: Callable[[AgentStats], None]) -> None:
        """Ask agent j for its statistics of its last episodes: `on_stats` with each
        (UAV j's own, signed, fitting the run; one of another UAV or run is dropped and
        counted)."""
        key = keys.stats_sent(self.run, j)

        def on_reply(reply: Any) -> None:
            st = self.reply_message(reply, key, AgentStats)
            if st is None:
                return
            if st.uav != j:
                self.drops.drop(AgentStats.KIND, "id_mismatch", key)
                return
            on_stats(st)
        self.get(key, on_reply, timeout=STATS_QUERY_S)

    def episodes(self) -> list[Episode]:
        """Every episode line the env published (one reply per line, all on one key)."""
        return self.fetch(keys.episodes(self.run), Episode, timeout=EPISODES_QUERY_S)

    def worlds(self, episode: int) -> list[WorldState]:
        """The world states of `episode` the env still holds (those of another episode
        are dropped, and counted)."""
        key = keys.worlds(self.run, episode)
        got = self.fetch(key, WorldState, timeout=WORLDS_QUERY_S)
        for w in got:
            if w.episode != episode:
                self.drops.drop(WorldState.KIND, "wrong_episode", key)
        return [w for w in got if w.episode == episode]
