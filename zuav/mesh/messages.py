"""The messages that travel over the zuav mesh, one frozen dataclass per kind.

Every class has a class attribute ``KIND`` (the ``"k"`` entry on the wire and the last
chunk of its key) and every message carries ``"v" = SCHEMA_VERSION``. Each field
declares its wire rule once, where it is declared (``x: float = nonneg()``): its type
and range, which `zuav.mesh.codec` derives its encoder and its strict decoder from.
Adding a field is one line here (plus its docstring); a rule that spans fields is the
class's ``check`` method (raise `FieldError`). Scalars are plain Python ``int``,
``float``, ``bool`` and ``str``; arrays are numpy arrays (decoded arrays are read-only
views of the payload). The constructors check nothing, so they stay cheap for senders,
and take keyword arguments only (``kw_only``): a field added mid-class breaks a call
that relied on the order instead of shifting its values into the next fields.

The kinds form one registry, `KINDS`, filled by the `message` decorator: a kind
registered there (by zuav or by a plugin module, `run.plugins`) gets its key
(`zuav.mesh.keys.message_key`), its codec, and, with ``record=True``, its channel in
the run's recording.

Bump `SCHEMA_VERSION` on any change of a field's name, type, unit or meaning; a
receiver rejects any other version (``wrong_version``).

The rules themselves (`nat`, `nonneg`, `array`...) are `zuav.mesh.fields`; this module
is the whole protocol's message set, every field with its rule and its docstring: the
one place to read what travels.
"""

from __future__ import annotations

from dataclasses import dataclass, fields
from typing import Any, ClassVar

import numpy as np

from zuav.mesh import keys
from zuav.mesh.fields import (  # noqa: F401 - the rules, re-exported for the kinds' modules
    F4,
    F8,
    I2,
    I8,
    FieldError,
    Wire,
    array,
    boolean,
    choice,
    flat_map,
    integer,
    nat,
    natlist,
    nonneg,
    positive,
    real,
    run_id,
    text,
    wire_rules,
)

SCHEMA_VERSION = 8
"""Version of every message schema in this module (the ``"v"`` entry on the wire).
4: every payload is signed by its sender (`zuav.mesh.identity`). 5: the world state
carries the actions the env applied (`WorldState.moves`, ``actions``, ``goals``), so
that the supervisor records them without receiving every agent's action."""

SENDERS = ("uav", "env", "supervisor")
"""Who may send a kind: ``uav`` is the UAV whose id is in the key (`message`)."""

CONTROL_COMMANDS = ("stop", "done")
"""Values of `Control.command`."""

Scalar = int | float | str | bool | None


# -- the registry of kinds -------------------------------------------------------------

KINDS: dict[str, type] = {}
"""Every message class by kind, zuav's and the plugins'."""


RECEIVERS = ("uav", "uavs", "env", "supervisor", "all")
AUTHS = ("signature", "mac")


def message(scope: str, *, sender: str | tuple[str, ...], record: bool = False,
            to: str | tuple[str, ...] = "all", auth: str = "signature") -> Any:
    """Class decorator: register a message kind (its class has ``KIND``).

    scope:   where its key lives: ``uav`` (``zuav/<run>/uav/<j>/<kind>``, the message has
             a ``uav`` field that must equal j), ``run`` (``zuav/<run>/<kind>``) or
             ``cell`` (beacons, ``zuav/<run>/beacon/<cx>/<cy>/<j>``).
    sender:  who may publish it: ``uav`` (only the UAV of the key: a uav or cell scope),
             ``env``, ``supervisor``, or a tuple of those. Receivers refuse a message
             signed by anyone else (`zuav.mesh.identity`).
    record:  the supervisor records every message of the kind (``/<kind>`` channel).
    to:      whom a message is sealed for (`zuav.mesh.identity`): ``uav`` (the UAV of
             the key), ``uavs`` (every UAV), ``env``, ``supervisor``, ``all`` (every
             node), or a tuple of those; the sender itself never. A node not named
             refuses the message unread (``not_addressed``).
    auth:    ``signature`` (Ed25519, checked after the receiver's tag) or ``mac`` (the
             receiver's tag alone: a kind only UAVs send, sent every tick).
    Every field must carry a wire rule; a second class of a kind is refused.
    """
    senders = (sender,) if isinstance(sender, str) else tuple(sender)
    if not senders or any(s not in SENDERS for s in senders) or (
            "uav" in senders and scope == "run"):
        raise ValueError(f"invalid sender {sender!r}: one or more of {', '.join(SENDERS)} "
                         "(uav only for a uav or cell scope)")
    receivers = (to,) if isinstance(to, str) else tuple(to)
    if not receivers or any(r not in RECEIVERS for r in receivers) or (
            "uav" in receivers and scope == "run"):
        raise ValueError(f"invalid receivers {to!r}: one or more of {', '.join(RECEIVERS)} "
                         "(uav only for a uav or cell scope)")
    if auth not in AUTHS or (auth == "mac" and senders != ("uav",)):
        raise ValueError(f"invalid auth {auth!r}: signature, or mac for a kind only its "
                         "UAV sends")

    def register(cls: type) -> type:
        kind = cls.KIND  # type: ignore[attr-defined]
        if kind in KINDS and KINDS[kind] is not cls:
            raise ValueError(f"message kind {kind!r} is already registered")
        names = [f.name for f in fields(cls)]
        missing = [f.name for f in fields(cls) if "wire" not in f.metadata]
        if missing:
            raise TypeError(f"{cls.__name__}: fields without a wire rule: {missing}")
        if "run" not in names or (scope in ("uav", "cell")) != ("uav" in names):
            raise TypeError(f"{cls.__name__}: needs a run field, and a uav field exactly "
                            "when its scope is uav or cell")
        if scope != "cell":
            keys.register_kind(kind, scope)
        cls.SCOPE = scope  # type: ignore[attr-defined]
        cls.RECORD = record  # type: ignore[attr-defined]
        cls.SENDER = sender  # type: ignore[attr-defined]
        cls.TO = to  # type: ignore[attr-defined]
        cls.AUTH = auth  # type: ignore[attr-defined]
        KINDS[kind] = cls
        return cls
    return register


def recorded_kinds() -> list[type]:
    """The classes whose messages the supervisor records, in registration order."""
    return [c for c in KINDS.values() if c.RECORD]  # type: ignore[attr-defined]


# -- zuav's kinds ----------------------------------------------------------------------

@dataclass(frozen=True, slots=True, kw_only=True)
class UavTick:
    """The first fields of a message about one UAV at one tick (Obs, Action, Beacon,
    Share): not a kind of its own."""

    run: str = run_id()
    """Run id."""
    episode: int = nat()
    """Episode index, >= 0."""
    tick: int = nat()
    """Tick index within the episode, >= 0 (an Action's: the tick it answers)."""
    uav: int = nat()
    """The UAV's id (the receiver of an Obs, else the sender), >= 0; equals the UAV id
    in the key."""


@message("uav", sender="env", to="uav")
@dataclass(frozen=True, slots=True, kw_only=True)
class Obs(UavTick):
    """What the environment tells agent `uav` at the start of tick `tick` (env -> agent)."""

    KIND: ClassVar[str] = "obs"

    x: float = nonneg()
    """UAV position east, metres (finite, >= 0: positions stay in the area)."""
    y: float = nonneg()
    """UAV position north, metres (finite, >= 0)."""
    h: float = nonneg()
    """UAV altitude, metres (finite, >= 0)."""
    connected: int = nat()
    """C_j: users this UAV serves at this tick, >= 0."""
    energy: float = nonneg()
    """e_j: propulsion energy used in the last step, joules, >= 0."""
    users: int = nat()
    """Users present in the world at this tick, >= 0."""
    battery: float = nonneg()
    """Energy left in the battery, joules, >= 0."""
    last: bool = boolean()
    """The episode's last tick: report only, no action wanted."""
    terminal: bool = boolean()
    """The battery is empty: a terminal state, the UAV can no longer serve."""
    deadline_ms: float = positive()
    """How long the environment waits for this tick's action, milliseconds, > 0."""
    expect: list[int] = natlist()
    """Lockstep barrier: the live UAVs within communication range whose beacons of this
    tick the agent waits for (distinct ids). Ids only: positions, scores and energies
    still come from the neighbours' own beacons."""
    covered: int = nat(0)
    """Users within the coverage radius of this UAV by distance alone, >= 0 (what
    MADDPG's reward reads; see zuav.model.coverage)."""
    fairness: float = nonneg(0.0, hi=1.0)
    """Jain's index of the users' coverage so far in the episode, in [0, 1]."""
    live: list[int] = natlist()
    """Every live UAV but the receiver (distinct ids): whose `Share` of this tick an agent
    of a centralised-critic approach waits for; empty unless the run's approach shares
    (`Approach.shares`: the list grows with the fleet)."""
    again: int = nat(0)
    """How many times the env sent this tick's Obs before, >= 0 (0: the first time). An
    Obs again after a stall of the env's: an agent that answered the tick sends the same
    action again (the first may have been lost with a link); one that did not acts."""


@message("uav", sender="uav", record=True, to="env", auth="mac")
@dataclass(frozen=True, slots=True, kw_only=True)
class Action(UavTick):
    """Agent `uav`'s move for tick `tick` (agent -> env). Recorded: the supervisor
    writes the actions the env applied, from the next `WorldState` (it does not
    subscribe to the actions themselves)."""

    KIND: ClassVar[str] = "action"

    dx: float = real()
    """Horizontal move east, metres (finite); |(dx, dy)| <= the step size."""
    dy: float = real()
    """Horizontal move north, metres (finite)."""
    action: int = integer(-1, 4)
    """The discrete action index 0..4, or -1 for a continuous action."""
    goal: bool = boolean(False)
    """The UAV reached its goal at this tick (`zuav.agents.goal`): the env ends the episode
    once every UAV has (``goal.end_episode``)."""


@message("cell", sender="uav", to="uavs", auth="mac")
@dataclass(frozen=True, slots=True, kw_only=True)
class Beacon(UavTick):
    """A UAV's neighbour beacon (agent -> agents in the 3 x 3 cells around)."""

    KIND: ClassVar[str] = "beacon"

    x: float = nonneg()
    """Sender position east, metres (finite, >= 0: it selects the key's cell)."""
    y: float = nonneg()
    """Sender position north, metres (finite, >= 0)."""
    connected: int = nat()
    """C_z: users the sender serves, >= 0."""
    energy: float = nonneg()
    """e_z: the sender's propulsion energy in its last step, joules, >= 0."""
    neighbourhood: int = nat()
    """C_o of the sender: connected users of it and its neighbours, >= 0."""


@message("uav", sender="uav", to="uavs")
@dataclass(frozen=True, slots=True, eq=False, kw_only=True)
class Share(UavTick):
    """What a UAV of a centralised-critic approach (MADDPG) tells the whole fleet each
    tick (agent -> agents of the run). Equality compares arrays element-wise."""

    KIND: ClassVar[str] = "share"

    obs: np.ndarray = array(F4)
    """The sender's own observation vector, float32 (d,), finite."""
    action: np.ndarray = array(F4, length=2, lo=-1.0, hi=1.0)
    """The action it took at the previous tick, float32 (2,), in [-1, 1]."""
    target: np.ndarray = array(F4, length=2, lo=-1.0, hi=1.0)
    """Its target policy's action for `obs`, float32 (2,), in [-1, 1]."""

    def __eq__(self, other: object) -> bool:
        if not isinstance(other, Share):
            return NotImplemented
        return (self.run, self.episode, self.tick, self.uav) == (
            other.run, other.episode, other.tick, other.uav) and all(
            np.array_equal(getattr(self, n), getattr(other, n))
            for n in ("obs", "action", "target"))

    __hash__ = None  # type: ignore[assignment]


@message("run", sender="env", record=True, to="supervisor")
@dataclass(frozen=True, slots=True, eq=False, kw_only=True)
class WorldState:
    """The world after one tick, for the supervisor (env -> supervisor).

    ``n`` is the number of UAVs (rows of `uav_xy`), ``m`` the number of users sent.
    Equality compares arrays element-wise and by dtype.
    """

    KIND: ClassVar[str] = "world"

    run: str = run_id()
    """Run id."""
    episode: int = nat()
    """Episode index, >= 0."""
    tick: int = nat()
    """Tick index, >= 0."""
    uav_xy: np.ndarray = array(F8, cols=2, nonneg=True)
    """UAV positions, metres, float64 (n, 2), finite, >= 0."""
    connected: np.ndarray = array(I8, nonneg=True)
    """C_j of every UAV, int64 (n,), >= 0."""
    energy: np.ndarray = array(F8, nonneg=True)
    """Propulsion energy of every UAV in this step, joules, float64 (n,), >= 0."""
    bits: np.ndarray = array(F8, nonneg=True)
    """Bits served by every UAV in this step, float64 (n,), >= 0."""
    battery: np.ndarray = array(F8, nonneg=True)
    """Energy left in every UAV's battery, joules, float64 (n,), >= 0."""
    users: int = nat()
    """Users present in the world, >= 0."""
    connected_total: int = nat()
    """Connected users over the fleet, >= 0."""
    missed: list[int] = natlist()
    """UAVs whose action was late or missing (they hovered): distinct ids in [0, n)."""
    user_ids: np.ndarray | None = array(I8, optional=True)
    """Ids of the users, int64 (m,); None when the users did not move."""
    user_xy: np.ndarray | None = array(F8 + F4, cols=2, optional=True)
    """User positions, metres, float32 or float64 (m, 2), finite (not range-checked:
    SUMO coordinates may lie outside the area); None with `user_ids`."""
    moves: np.ndarray | None = array(F8, cols=2, optional=True)
    """The move (dx, dy) of every UAV's action the env applied in this step, metres,
    float64 (n, 2), finite; (0, 0) for the `missed`. None at an episode's first state
    (tick 0: no step before it)."""
    actions: np.ndarray | None = array(I8, optional=True, lo=-1, hi=4)
    """The discrete action index of those actions (`Action.action`), int64 (n,) in
    -1..4 (-1: continuous, or missed); None with `moves`."""
    goals: list[int] = natlist()
    """UAVs whose applied action said they reached their goal (`Action.goal`): distinct
    ids in [0, n)."""
    serving: np.ndarray | None = array(I2, optional=True, lo=-1)
    """The UAV serving each user present (`zuav.model.world.Tick.serving`: the radio's
    association), -1 for none, int16 (users,); None from an env that does not send it.
    So the scene shows who serves whom without computing the radio again."""
    previous: int = integer(lo=-1, default=-1)
    """The tick of the world state this env published before this one: ``tick - 1``, or
    at tick 0 the previous episode's last tick; -1 for the env's first (a new env, or
    one restarted within the run). A receiver knows by it that it missed one
    (`zuav.nodes.world_ledger`)."""

    @property
    def n_users(self) -> int:
        """`users`, under the name a world `Tick` gives it (the run directory's rows are
        written from either: `zuav.run.runlog.TickRows`)."""
        return self.users

    def check(self) -> None:
        """Cross-field rules: every per-UAV array has n rows, and so on."""
        n = self.uav_xy.shape[0]
        for name in ("connected", "energy", "bits", "battery"):
            if getattr(self, name).shape[0] != n:
                raise FieldError(name, f"length differs from uav_xy ({n})")
        missed = self.missed
        if len(set(missed)) != len(missed) or any(j >= n for j in missed):
            raise FieldError("missed", "ids must be distinct and < n")
        if (self.user_ids is None) != (self.user_xy is None):
            raise FieldError("user_xy", "user_ids and user_xy go together")
        if self.user_ids is not None and self.user_xy is not None \
                and self.user_ids.shape[0] != self.user_xy.shape[0]:
            raise FieldError("user_xy", "length differs from user_ids")
        if (self.moves is None) != (self.actions is None):
            raise FieldError("moves" if self.moves is None else "actions",
                             "moves and actions go together")
        for name in ("moves", "actions"):
            a = getattr(self, name)
            if a is not None and a.shape[0] != n:
                raise FieldError(name, f"length differs from uav_xy ({n})")
        goals = self.goals
        if len(set(goals)) != len(goals) or any(j >= n for j in goals):
            raise FieldError("goals", "ids must be distinct and < n")
        serving = self.serving
        if serving is not None and (serving.shape[0] != self.users or (
                serving.size and serving.max() >= n)):
            raise FieldError("serving", "one UAV id < n (or -1) per user present")
        if self.tick > 0 and self.previous not in (-1, self.tick - 1):
            raise FieldError("previous", "after tick 0, -1 or the tick before")

    def __eq__(self, other: object) -> bool:
        if not isinstance(other, WorldState):
            return NotImplemented
        for f in fields(self):
            a, b = getattr(self, f.name), getattr(other, f.name)
            if isinstance(a, np.ndarray) or isinstance(b, np.ndarray):
                if not (isinstance(a, np.ndarray) and isinstance(b, np.ndarray)
                        and a.dtype == b.dtype and np.array_equal(a, b)):
                    return False
            elif a != b:
                return False
        return True

    __hash__ = None  # type: ignore[assignment]  # holds arrays: unhashable


@message("run", sender="env", record=True, to="supervisor")
@dataclass(frozen=True, slots=True, kw_only=True)
class Episode:
    """The summary of one finished episode (env -> supervisor)."""

    KIND: ClassVar[str] = "episode"

    run: str = run_id()
    """Run id."""
    episode: int = nat()
    """Episode index, >= 0."""
    metrics: dict[str, Scalar] = flat_map("metrics")
    """The episodes.jsonl line: flat, str keys; values int, float (finite), str, bool
    or None."""


@message("uav", sender="uav", record=True, to="supervisor")
@dataclass(frozen=True, slots=True, kw_only=True)
class AgentStats:
    """One agent's statistics of one episode (agent -> supervisor)."""

    KIND: ClassVar[str] = "stats"

    run: str = run_id()
    """Run id."""
    uav: int = nat()
    """The sending UAV's id, >= 0; equals the UAV id in the key."""
    episode: int = nat()
    """Episode index, >= 0."""
    stats: dict[str, int | float] = flat_map("stats")
    """Flat, str keys; values int or finite float (no bool): e.g. loss, epsilon,
    bytes sent and received."""


@message("run", sender="env", record=True, to=("uavs", "supervisor"))
@dataclass(frozen=True, slots=True, kw_only=True)
class Control:
    """The end of the run, said by the env, which owns the world and its clock (env ->
    everyone). The supervisor ends processes with signals; it commands nothing on the
    mesh, so its credentials may not send this."""

    KIND: ClassVar[str] = "control"

    run: str = run_id()
    """Run id."""
    command: str = choice(CONTROL_COMMANDS)
    """``stop`` (the run failed: `reason`) or ``done`` (`episode` was the last)."""
    episode: int = integer(lo=-1, default=-1)
    """Episode the command refers to, or -1 for none."""
    reason: str = text("")
    """Free text for logs (why the run stopped)."""


@message("run", sender="supervisor", to="env")
@dataclass(frozen=True, slots=True, kw_only=True)
class Starting:
    """The agents a supervisor started that have not joined yet but whose processes
    still make progress (their CPU time moves), said by that supervisor every few
    seconds while the run waits to start (supervisor -> env): the env waits for them
    as long as they do, not only `mesh.start_timeout_s`."""

    KIND: ClassVar[str] = "starting"

    run: str = run_id()
    """Run id."""
    uavs: list[int] = natlist()
    """The UAVs whose agents are still starting."""
    waited_s: float = nonneg(0.0)
    """How long the supervisor has waited for them, seconds."""
