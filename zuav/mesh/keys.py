"""Every Zenoh key expression of zuav, in one place.

All keys of a run live under ``zuav/<run>/``; two runs on one mesh never see each
other's traffic. Keys are canonical (``/`` separator, no empty chunk, no ``$*``), and
the wildcard patterns below use only ``*`` (one chunk) and, for liveliness, ``**``.

========================================  ===================================  ============
key                                       what                                 direction
========================================  ===================================  ============
``zuav/<run>/uav/<uav>/obs``              one UAV's observation of a tick      env -> agent
``zuav/<run>/uav/<uav>/action``           the UAV's move for that tick         agent -> env
``zuav/<run>/uav/<uav>/stats``            the agent's per-episode statistics   agent -> sup.
``zuav/<run>/uav/<uav>/share``            a MADDPG agent's obs and action      agent -> agents
``zuav/<run>/beacon/<cx>/<cy>/<uav>``     neighbour beacon, keyed by grid cell agent -> agents
``zuav/<run>/world``                      the tick's world state               env -> sup.
``zuav/<run>/episode``                    the episode summary                  env -> sup.
``zuav/<run>/control``                    run lifecycle (stop / done)          any
``zuav/<run>/alive/<role>[/<uav>]/<p>``   liveliness tokens; <p>: the node's   every node
                                          signature (zuav.mesh.identity)
========================================  ===================================  ============

The queryables' keys (``zuav/<run>/config``, ``.../uav/<j>/latest``, ``.../worlds/<e>``
and the others) are one table, `QUERYABLES`, with who answers and who may ask.

Grid cells (range-limited discovery, see ZENOH-NOTES "Range-limited discovery by key"):
an agent publishes its beacon under the cell of its own position and subscribes to the
3 x 3 cells around it, so Zenoh's writer-side filtering keeps each agent's traffic
proportional to its neighbourhood. Cells are ``cell_of(x, y, cell_size)``, the floor of
the position over the cell size, with the cell at least the communication range wide.

Negative cells: positions are never negative, so no beacon is ever *published* in a
negative cell (`cell_of` rejects negative coordinates), but `cells_around` always
returns the full 3 x 3 block, negatives included, so that the neighbourhood arithmetic
has no border cases. A negative cell is written in a key as its plain decimal
(``-1``), which is a valid key chunk; subscribing to it costs nothing (nobody
publishes there). Key chunks that carry numbers are parsed strictly: canonical
decimal only (``0``, ``17``, ``-3``; never ``+3``, ``03``, ``-0`` or `` 3``).
"""

from __future__ import annotations

import re
from typing import Literal, NamedTuple

PREFIX = "zuav"
"""First chunk of every zuav key."""

ROLES = ("env", "supervisor", "agent", "router")
"""Roles that hold a liveliness token; only ``agent`` carries a UAV id."""

Role = Literal["env", "supervisor", "agent", "router"]

_RUN_RE = re.compile(r"[A-Za-z0-9_-]{1,64}")
_NAT_RE = re.compile(r"0|[1-9][0-9]*")
_INT_RE = re.compile(r"0|-?[1-9][0-9]*")


# -- validation --------------------------------------------------------------------

def check_run(run: str) -> str:
    """Return `run` if it is a valid run id (``[A-Za-z0-9_-]{1,64}``), else ValueError."""
    if not isinstance(run, str) or _RUN_RE.fullmatch(run) is None:
        raise ValueError(
            f"invalid run id {run!r}: expected 1 to 64 characters from A-Z a-z 0-9 _ -")
    return run


def is_valid_run(run: object) -> bool:
    """True if `run` is a valid run id."""
    return isinstance(run, str) and _RUN_RE.fullmatch(run) is not None


def _check_nat(n: int, what: str) -> int:
    if type(n) is not int or n < 0:
        raise ValueError(f"invalid {what} {n!r}: expected an int >= 0")
    return n


def _check_uav(uav: int) -> int:
    return _check_nat(uav, "UAV id")


def _check_cell(c: int, name: str) -> int:
    if type(c) is not int:
        raise ValueError(f"invalid cell coordinate {name}={c!r}: expected an int")
    return c


def _base(run: str) -> str:
    return f"{PREFIX}/{check_run(run)}"


# -- per-UAV keys ------------------------------------------------------------------

def obs(run: str, uav: int) -> str:
    """``zuav/<run>/uav/<uav>/obs``: the environment's observation for one agent."""
    return f"{_base(run)}/uav/{_check_uav(uav)}/obs"




def action(run: str, uav: int) -> str:
    """``zuav/<run>/uav/<uav>/action``: one agent's action, to the environment."""
    return f"{_base(run)}/uav/{_check_uav(uav)}/action"


def action_all(run: str) -> str:
    """``zuav/<run>/uav/*/action``: every agent's actions (the environment subscribes)."""
    return f"{_base(run)}/uav/*/action"


def agent_stats(run: str, uav: int) -> str:
    """``zuav/<run>/uav/<uav>/stats``: one agent's per-episode statistics."""
    return f"{_base(run)}/uav/{_check_uav(uav)}/stats"


def agent_stats_all(run: str) -> str:
    """``zuav/<run>/uav/*/stats``: every agent's statistics (the supervisor subscribes)."""
    return f"{_base(run)}/uav/*/stats"


# -- beacons (range-limited discovery) --------------------------------------------

def beacon(run: str, cx: int, cy: int, uav: int) -> str:
    """``zuav/<run>/beacon/<cx>/<cy>/<uav>``: UAV `uav`'s beacon from cell (cx, cy)."""
    return (f"{_base(run)}/beacon/{_check_cell(cx, 'cx')}/{_check_cell(cy, 'cy')}"
            f"/{_check_uav(uav)}")


def beacon_cell(run: str, cx: int, cy: int) -> str:
    """``zuav/<run>/beacon/<cx>/<cy>/*``: every beacon sent from cell (cx, cy)."""
    return f"{_base(run)}/beacon/{_check_cell(cx, 'cx')}/{_check_cell(cy, 'cy')}/*"


def share(run: str, uav: int) -> str:
    """``zuav/<run>/uav/<uav>/share``: the observation and action UAV `uav` shares with
    the whole fleet (centralised-critic approaches: MADDPG)."""
    return f"{_base(run)}/uav/{_check_uav(uav)}/share"


def share_all(run: str) -> str:
    """``zuav/<run>/uav/*/share``: every UAV's share (each such agent subscribes)."""
    return f"{_base(run)}/uav/*/share"


def cell_of(x: float, y: float, cell_size: float) -> tuple[int, int]:
    """The grid cell ``(floor(x / cell_size), floor(y / cell_size))`` of a position.

    `x` and `y` must be finite and >= 0 (positions never leave the area), `cell_size`
    finite and > 0; ValueError otherwise.
    """
    if not cell_size > 0 or cell_size == float("inf"):
        raise ValueError(f"cell_size must be finite and > 0, got {cell_size!r}")
    if not (0 <= x < float("inf") and 0 <= y < float("inf")):
        raise ValueError(f"position ({x!r}, {y!r}) must be finite and non-negative")
    return int(x // cell_size), int(y // cell_size)


def cells_around(cx: int, cy: int) -> list[tuple[int, int]]:
    """The 3 x 3 block of cells centred on (cx, cy), row by row (9 cells, negatives kept)."""
    return [(cx + dx, cy + dy) for dy in (-1, 0, 1) for dx in (-1, 0, 1)]


# -- run-wide keys -----------------------------------------------------------------

def world(run: str) -> str:
    """``zuav/<run>/world``: the environment's world state of each tick."""
    return f"{_base(run)}/world"


def episode(run: str) -> str:
    """``zuav/<run>/episode``: the environment's summary of each episode."""
    return f"{_base(run)}/episode"


def control(run: str) -> str:
    """``zuav/<run>/control``: run lifecycle commands (stop, done)."""
    return f"{_base(run)}/control"


# -- queryables ---------------------------------------------------------------------

class Queryable(NamedTuple):
    """A queryable's key kind: where its key lives, who answers there, who may ask."""

    kind: str
    shape: Literal["run", "uav", "by_uav", "by_episode"]
    """``run``: ``zuav/<run>/<kind>``; ``uav``: ``zuav/<run>/uav/<j>/<kind>``; ``by_uav``:
    ``zuav/<run>/<kind>/<j>``; ``by_episode``: ``zuav/<run>/<kind>/<episode>``."""
    answers: str | tuple[str, ...]
    """Who may answer (`zuav.mesh.identity`: ``uav`` is the key's UAV, ``env``,
    ``supervisor``); a query there is sealed for them alone."""
    asks: str | tuple[str, ...]
    """Who may ask (``uav``: the key's UAV; ``any_uav``: any UAV of the run)."""
    what: str


QUERYABLES: dict[str, Queryable] = {q.kind: q for q in (
    Queryable("latest", "uav", "uav", ("any_uav", "supervisor"),
              "the agent's latest beacon (or share), for a neighbour that missed it"),
    Queryable("state", "uav", "uav", "supervisor",
              "the agent's last snapshot (a checkpoint, `zuav.run.checkpoint`), which the "
              "supervisor collects"),
    Queryable("stats_sent", "uav", "uav", "supervisor",
              "the agent's statistics (`AgentStats`) of its last episodes, one reply each: "
              "the supervisor asks for those its stream lost (`zuav.nodes.stats_ledger`)"),
    Queryable("stored", "uav", "supervisor", "uav",
              "the episode of the UAV's latest stored checkpoint, in decimal (-1 for none): "
              "its agent leaves a run it ended once that is its last snapshot's"),
    Queryable("checkpoint", "by_uav", "supervisor", "uav",
              "the UAV's latest stored checkpoint, which its restarted agent fetches"),
    Queryable("config", "run", "supervisor", ("env", "any_uav"),
              "the run's resolved settings (a node needs only the run id and an endpoint)"),
    Queryable("episodes", "run", "env", "supervisor",
              "every `Episode` the env published, in order: a supervisor that replaced one "
              "that died writes the lines it missed"),
    Queryable("written", "run", "supervisor", "env",
              "how many episode lines the supervisor has written: the env, having ended "
              "the run, waits until that is all of them"),
    Queryable("worlds", "by_episode", "env", "supervisor",
              "the episode's world states the env still holds, in order: a supervisor that "
              "missed one records it from there (`zuav.nodes.world_ledger`)"),
)}
"""Every queryable of zuav, by kind: its key (`query_key`), its parsing (`parse_key`) and
who may answer and ask (`zuav.mesh.identity`) all come from here. Adding a queryable is
an entry here and its handler in the node that answers."""


def query_key(kind: str, run: str, n: int | None = None) -> str:
    """The key of queryable `kind` (`n`: its UAV or episode, for the shapes that have
    one); ValueError for an unknown kind or a missing or invalid `n`."""
    q = QUERYABLES.get(kind)
    if q is None:
        raise ValueError(f"no queryable of kind {kind!r}")
    if q.shape == "run":
        if n is not None:
            raise ValueError(f"a {kind!r} key has no index")
        return f"{_base(run)}/{kind}"
    what = "episode" if q.shape == "by_episode" else "UAV id"
    if n is None:
        raise ValueError(f"a {kind!r} key needs its {what}")
    i = _check_nat(n, what)
    return f"{_base(run)}/uav/{i}/{kind}" if q.shape == "uav" else f"{_base(run)}/{kind}/{i}"


def query_all(kind: str, run: str) -> str:
    """The pattern of every key of queryable `kind` (one queryable answers them all)."""
    q = QUERYABLES[kind]
    if q.shape == "run":
        return f"{_base(run)}/{kind}"
    return f"{_base(run)}/uav/*/{kind}" if q.shape == "uav" else f"{_base(run)}/{kind}/*"


def latest_beacon(run: str, uav: int) -> str:
    return query_key("latest", run, uav)


def agent_state(run: str, uav: int) -> str:
    return query_key("state", run, uav)


def stored(run: str, uav: int) -> str:
    return query_key("stored", run, uav)


def stats_sent(run: str, uav: int) -> str:
    return query_key("stats_sent", run, uav)


def checkpoint(run: str, uav: int) -> str:
    return query_key("checkpoint", run, uav)


def config(run: str) -> str:
    return query_key("config", run)


def episodes(run: str) -> str:
    return query_key("episodes", run)


def worlds(run: str, episode: int) -> str:
    return query_key("worlds", run, episode)


def written(run: str) -> str:
    return query_key("written", run)


# -- liveliness --------------------------------------------------------------------

def alive(run: str, role: Role, uav: int | None = None) -> str:
    """The liveliness token key of one process.

    ``zuav/<run>/alive/env``, ``.../alive/supervisor``, ``.../alive/router`` and
    ``.../alive/agent/<uav>``. `uav` is required for ``agent`` and forbidden otherwise:
    every process owns exactly one token key (two tokens on one key can lose the
    undeclare).
    """
    if role not in ROLES:
        raise ValueError(f"invalid role {role!r}: expected one of {', '.join(ROLES)}")
    if role == "agent":
        if uav is None:
            raise ValueError("role 'agent' needs a UAV id")
        return f"{_base(run)}/alive/agent/{_check_uav(uav)}"
    if uav is not None:
        raise ValueError(f"role {role!r} takes no UAV id, got {uav!r}")
    return f"{_base(run)}/alive/{role}"


def alive_signed(run: str, role: Role, uav: int | None = None) -> str:
    """What to watch for one process's token: ``alive(run, role, uav)/*``. A token's key
    ends in its proof chunk (`zuav.mesh.identity`), so the bare `alive` key matches no
    token at all."""
    return f"{alive(run, role, uav)}/*"


def alive_all(run: str) -> str:
    """``zuav/<run>/alive/**``: every liveliness token of the run."""
    return f"{_base(run)}/alive/**"


# -- parsing -----------------------------------------------------------------------

class ParsedKey(NamedTuple):
    """A concrete zuav key taken apart. Fields that do not apply are None."""

    run: str
    kind: str
    """obs, action, stats, latest, state, share, beacon, checkpoint, world, worlds,
    episode, control, config or alive (or a registered kind)."""
    uav: int | None = None
    cell: tuple[int, int] | None = None
    episode: int | None = None
    """A ``worlds`` key's episode."""
    role: str | None = None
    proof: str | None = None
    """A liveliness key's last chunk: its node's signature (`zuav.mesh.identity`)."""


_UAV_KINDS = {"obs", "action", "stats", "share"}
_RUN_KINDS = {"world", "episode", "control"}
_RESERVED = {"uav", "beacon", "alive"}
_KIND_RE = re.compile(r"[a-z][a-z0-9_]{0,31}")
_PROOF_RE = re.compile(r"[A-Za-z0-9_-]{86}")
"""An Ed25519 signature in unpadded base64url: a liveliness token's proof chunk."""


def register_kind(kind: str, scope: str) -> None:
    """Make `kind` a key kind: ``uav`` scope, ``zuav/<run>/uav/<j>/<kind>``; ``run``
    scope, ``zuav/<run>/<kind>`` (`zuav.mesh.messages.message` calls this for every
    message kind). ValueError for a name that is taken or not a plain lower-case chunk."""
    if scope not in ("uav", "run"):
        raise ValueError(f"invalid key scope {scope!r}: expected uav or run")
    mine, other = (_UAV_KINDS, _RUN_KINDS) if scope == "uav" else (_RUN_KINDS, _UAV_KINDS)
    if _KIND_RE.fullmatch(kind) is None or kind in _RESERVED or kind in other \
            or kind in QUERYABLES:
        raise ValueError(f"invalid or taken key kind {kind!r} ({scope} scope)")
    mine.add(kind)


def message_key(kind: str, run: str, uav: int | None = None) -> str:
    """The key of a registered message kind: ``zuav/<run>/uav/<uav>/<kind>`` for a
    kind of UAV scope, ``zuav/<run>/<kind>`` for one of run scope."""
    if kind in _UAV_KINDS:
        if uav is None:
            raise ValueError(f"a {kind!r} key needs a UAV id")
        return f"{_base(run)}/uav/{_check_uav(uav)}/{kind}"
    if kind in _RUN_KINDS and uav is None:
        return f"{_base(run)}/{kind}"
    raise ValueError(f"no key of kind {kind!r}" + (f" with UAV id {uav!r}" if uav else ""))


def message_all(kind: str, run: str) -> str:
    """The pattern of every key of a registered message kind (``uav/*/<kind>`` for one
    of UAV scope)."""
    if kind in _UAV_KINDS:
        return f"{_base(run)}/uav/*/{kind}"
    if kind in _RUN_KINDS:
        return f"{_base(run)}/{kind}"
    raise ValueError(f"no key of kind {kind!r}")


def _nat(chunk: str, key: str) -> int:
    if _NAT_RE.fullmatch(chunk) is None:
        raise ValueError(f"bad UAV id {chunk!r} in key {key!r}")
    return int(chunk)


def _int(chunk: str, key: str) -> int:
    if _INT_RE.fullmatch(chunk) is None:
        raise ValueError(f"bad cell coordinate {chunk!r} in key {key!r}")
    return int(chunk)


def _shape(kind: str) -> str | None:
    q = QUERYABLES.get(kind)
    return None if q is None else q.shape


def parse_key(key: str) -> ParsedKey:
    """Take a concrete zuav key apart; ValueError for anything that is not one.

    Wildcard patterns (``*``, ``**``) are not concrete keys and are rejected.
    """
    if not isinstance(key, str):
        raise ValueError(f"key must be a str, got {type(key).__name__}")
    parts = key.split("/")
    n = len(parts)
    if n < 3 or parts[0] != PREFIX or not is_valid_run(parts[1]):
        raise ValueError(f"not a zuav key: {key!r}")
    run, what = parts[1], parts[2]
    shape = _shape(what)
    if what == "uav" and n == 5 and (parts[4] in _UAV_KINDS or _shape(parts[4]) == "uav"):
        return ParsedKey(run, parts[4], uav=_nat(parts[3], key))
    if what == "beacon" and n == 6:
        cell = (_int(parts[3], key), _int(parts[4], key))
        return ParsedKey(run, "beacon", uav=_nat(parts[5], key), cell=cell)
    if (what in _RUN_KINDS or shape == "run") and n == 3:
        return ParsedKey(run, what)
    if shape == "by_uav" and n == 4:
        return ParsedKey(run, what, uav=_nat(parts[3], key))
    if shape == "by_episode" and n == 4:
        return ParsedKey(run, what, episode=_nat(parts[3], key))
    if what == "alive":
        proof = None
        if n >= 5 and _PROOF_RE.fullmatch(parts[-1]) is not None:
            proof, n = parts[-1], n - 1
        if n == 4 and parts[3] in ROLES and parts[3] != "agent":
            return ParsedKey(run, "alive", role=parts[3], proof=proof)
        if n == 5 and parts[3] == "agent":
            return ParsedKey(run, "alive", uav=_nat(parts[4], key), role="agent",
                             proof=proof)
    raise ValueError(f"not a zuav key: {key!r}")


def parse_alive(key: str) -> tuple[str, int | None]:
    """``(role, uav)`` of a liveliness key (uav is None except for agents)."""
    p = parse_key(key)
    if p.kind != "alive" or p.role is None:
        raise ValueError(f"not a liveliness key: {key!r}")
    return p.role, p.uav
