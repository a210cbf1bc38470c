"""One process per node identity: a node started by hand leaves while another holds it.

Two agents of one UAV (`--uav 2` typed twice, or on two hosts, or a UAV `zuav up` also
runs with `--local-agents`) would each fly it, the env taking whichever action came
first; two envs would each step the world. So a node started by hand (no lifeline from
a `zuav up`: `zuav.nodes.supervisor_asks.by_hand`) first looks, once it has a link, for
its own liveliness token, and refuses to start while it is up (`check`); with no link
yet (its router not reached in time: a loaded machine, a router started later), it
looks again before its first declaration, so it never acts unchecked. What it sees
counts once it sees the supervisor's token too: a view without it is one whose routes
are not all made yet, in which a token that is up can be missing. A token of a
process that has just ended goes within a lease: it is waited for, up to `SOLE_WAIT_S`
(or two leases). The nodes `zuav up` starts are one per identity by construction and
are not checked, so that a token replayed by a process that saw it cannot stop their
restarts.
"""

from __future__ import annotations

import threading
import time
from typing import Any

import zenoh

from zuav.errors import ZuavError

SOLE_WAIT_S = 5.0
"""How long a node started by hand waits for a token of its identity to go before it
refuses to start: a process of it that has just ended loses its token within a lease
(two leases, if longer)."""
SOLE_GET_S = 1.0
"""How long one look for that token waits for the routers' answers."""
SOLE_SYNC_S = 1.5
"""How long it looks for the run's tokens at its start before it leaves the check to
its first declaration (none seen: the routes not made yet, or the run's first node)."""
SOLE_LOOK_S = 0.5
"""How often it looks again while the token is up."""
SOLE_WHOLE_S = 30.0
"""How long its last look waits to see the token that shows its view of the run's
tokens is whole (the supervisor's, for a node that had its settings from it: seeing
none, the routes to the tokens are not made yet, a loaded machine) before it takes no
token seen as none there."""
LINK_LOOK_S = 0.05
"""How often it looks for a first link before it asks."""


def refusal(run: str, role: str, uav: int | None) -> str:
    """The line of a node that leaves because its identity is already in the run."""
    who = f"UAV {uav} of run {run} already has an agent" if uav is not None \
        else f"run {run} already has {'an' if role == 'env' else 'a'} {role}"
    command = f"zuav {role}" + ("" if uav is None else f" --uav {uav}")
    return (f"{who}: its liveliness token is up (`{command}` runs on this host or "
            "another, or the run's `zuav up` runs it); only one may, so this one leaves")


def _lease_s(conf: zenoh.Config) -> float:
    try:
        return float(conf.get_json("transport/link/tx/lease")) / 1000.0
    except (TypeError, ValueError, zenoh.ZError):
        return 1.0


def check(session: Any, conf: zenoh.Config, token_key: str, run_tokens: str,
          stop: threading.Event, why: str, last: bool = False,
          whole_with: str | None = None) -> bool:
    """True once no other process holds `token_key` (the node's token key with its
    proof) as far as the run's tokens (`run_tokens`, ``alive/**``) show; raise
    ZuavError(`why`) if it stays up.

    What the tokens show counts only once the view is whole: a token under `whole_with`
    seen (the supervisor's, which every node but the supervisor has talked to before it
    declares anything), or, with no `whole_with`, any token of the run. A node that has
    just linked may see none, or only some (the routes still being made, on a loaded
    machine), which proves nothing: without a link, or with the view not whole within
    `SOLE_SYNC_S`, False (not known yet: the node looks again before it declares
    anything, `Node.declaring`, with `last`). That last look waits for the view to be
    whole up to `SOLE_WHOLE_S`, and only then takes no token seen as none there (a
    node of a run not started yet)."""
    now = time.monotonic()
    end, sync = now + max(SOLE_WAIT_S, 2 * _lease_s(conf)), now + SOLE_SYNC_S
    patience = now + (SOLE_WHOLE_S if whole_with is not None else 0.0)
    info = session.info
    while not (list(info.routers_zid()) or list(info.peers_zid())):
        if time.monotonic() >= end or stop.wait(LINK_LOOK_S):
            return last  # (the last look: nothing to be seen, nothing to refuse)
    while True:
        seen = {str(r.ok.key_expr) for r in session.liveliness().get(
            run_tokens, timeout=SOLE_GET_S) if r.ok is not None}
        mine = token_key in seen
        whole = any(k.startswith(whole_with) for k in seen) if whole_with else bool(seen)
        t = time.monotonic()
        if not mine:
            if whole:
                return True
            if not last and t >= sync:
                return False
            if last and t >= patience:
                return True  # (nothing more to be seen: none there)
        elif t >= end:
            break
        if stop.wait(SOLE_LOOK_S if mine else LINK_LOOK_S):
            break
    if mine:
        raise ZuavError(why)
    return False
