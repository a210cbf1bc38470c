"""Who may send and who receives on each key: the sender rules of the message kinds
(``@message(..., sender=..., to=...)`` in `zuav.mesh.messages`) and of the queryables
(`zuav.mesh.keys.QUERYABLES`), read by `zuav.mesh.identity` as it seals and checks."""

from __future__ import annotations

from zuav.mesh import keys
from zuav.mesh.credentials import ENV, SUPERVISOR, Roster

__all__ = ["Rule", "query_answerer", "query_askers", "sender_rule"]


def query_answerer(kind: str) -> str | tuple[str, ...] | None:
    """Who may answer on a queryable's keys (`zuav.mesh.keys.QUERYABLES`): also whom a
    query there is sealed for; None for a kind that is no queryable."""
    q = keys.QUERYABLES.get(kind)
    return None if q is None else q.answers


def query_askers(kind: str) -> str | tuple[str, ...] | None:
    """Who may ask on a queryable's keys (``uav``: the UAV in the key; ``any_uav``: any
    UAV of the run); None (a query there is refused) for any other kind."""
    q = keys.QUERYABLES.get(kind)
    return None if q is None else q.asks


Rule = tuple[str | tuple[str, ...] | None, int | None]
"""Who may send on a key (a sender rule) and the UAV id in the key."""


def _allowed(rule: str | tuple[str, ...], signer: int, uav: int | None) -> bool:
    for r in (rule,) if isinstance(rule, str) else rule:
        if (r == "uav" and uav is not None and signer == uav) or (
                r == "any_uav" and signer not in (ENV, SUPERVISOR)) or (
                r == "env" and signer == ENV) or (r == "supervisor" and signer == SUPERVISOR):
            return True
    return False


def _uav_may_send(rule: str | tuple[str, ...] | None) -> bool:
    return rule is not None and bool({"uav", "any_uav"} & set(
        (rule,) if isinstance(rule, str) else rule))


def sender_rule(kind: str) -> str | tuple[str, ...] | None:
    """Who may send on keys of this kind (a message kind or a queryable's)."""
    from zuav.mesh.messages import KINDS

    cls = KINDS.get(kind)
    if cls is not None:
        return cls.SENDER  # type: ignore[attr-defined,no-any-return]
    return query_answerer(kind)


def _resolve(to: str | tuple[str, ...], uav: int | None, roster: Roster) -> list[int]:
    """The codes a receiver rule names (``uav``: the key's UAV; ``uavs``: every UAV;
    ``all``: every node; ``env``, ``supervisor``)."""
    out: list[int] = []
    for r in (to,) if isinstance(to, str) else to:
        if r == "uav" and uav is not None:
            out.append(uav)
        elif r == "uavs":
            out.extend(range(len(roster.uavs)))
        elif r == "all":
            out.extend(roster.codes())
        elif r == "env":
            out.append(ENV)
        elif r == "supervisor":
            out.append(SUPERVISOR)
    return list(dict.fromkeys(out))
