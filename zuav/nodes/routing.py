"""The supervisor's parts, and typed messages to the parts that declared them.

A `Part` declares what it handles (`handles()`: a dict from message class to handler),
the queryables it answers (`answers(run)`: key -> handler) and what it does when its
time comes (`due()`, called at every round of the supervisor's main loop). `route`
merges the declarations in the parts' order; `subscribe_routes` makes one subscription
per kind (every key of the kind), decodes each sample once and hands the message to
each handler in turn. What a handler returns is None, a refusal or events: a string
refuses the message, counted as a drop of that reason (`zuav.mesh.codec.DropCounter`;
the handlers after it still see it); a list holds typed events for the node (the world
states and episode lines a ledger releases, in order), each `deliver`ed to the node's
handler of its type. `due()` returns events the same way. Parts never call the node.
"""

from __future__ import annotations

from collections.abc import Callable, Iterable, Mapping
from typing import Any

from zuav.mesh import keys

Events = list[Any] | None
"""What a part's handler or `due` returns for the node: typed events (the world states
and episode lines a ledger releases, in order), each delivered by its type."""
Handle = Callable[[Any], str | Events]
Handles = Mapping[type, Handle]
"""What a part handles: message class -> handler."""


class Part:
    """A job of the supervisor; each declaration is empty unless the part has one."""

    def handles(self) -> Handles:
        return {}

    def answers(self, run: str) -> dict[str, Callable[[Any], None]]:
        return {}

    def due(self) -> Events:
        """Called at every round of the main loop (about every 0.25 s, and between
        messages): what the part does when its time comes (ask again, flush, give up);
        the events that releases."""
        return None

    def _emit(self, event: Any) -> None:
        """Release `event`: the call under way returns it (`_released`)."""
        self.__dict__.setdefault("_out", []).append(event)

    def _released(self) -> list[Any]:
        """The events released since the last call, in order (and none kept)."""
        return self.__dict__.pop("_out", [])


def route(declared: Iterable[Handles]) -> dict[type, list[Handle]]:
    """The handlers of each message class, in the order of the declarations."""
    table: dict[type, list[Handle]] = {}
    for handles in declared:
        for cls, handle in handles.items():
            table.setdefault(cls, []).append(handle)
    return table


def deliver(events: Mapping[type, Callable[[Any], None]], out: Any) -> None:
    """Hand each event of `out` (a list, or None) to the handler of its type."""
    for event in out or ():
        events[type(event)](event)


def handing(node: Any, cls: type, handlers: list[Handle],
            events: Mapping[type, Callable[[Any], None]]) -> Callable[[Any], None]:
    """A sample handler: the sample decoded once as a `cls` message (a bad one dropped
    and counted by `node.decode`), then handed to each of `handlers`; what one returns
    is a refusal (a string: counted) or events (`deliver`ed through `events`)."""
    def on_sample(sample: Any) -> None:
        msg = node.decode(sample, cls)
        if msg is None:
            return
        for handle in handlers:
            out = handle(msg)
            if isinstance(out, str):
                node.drops.drop(cls.KIND, out, str(sample.key_expr))
            else:
                deliver(events, out)
    return on_sample


def subscribe_routes(node: Any, table: dict[type, list[Handle]],
                     events: Mapping[type, Callable[[Any], None]]) -> None:
    """One subscription of `node` per message class of `table`, on every key of its
    kind (`zuav.mesh.keys.message_all`); the events its handlers return go through
    `events` (event class -> the node's handler)."""
    for cls, handlers in table.items():
        node.subscribe(keys.message_all(cls.KIND, node.run),
                       handing(node, cls, handlers, events))
