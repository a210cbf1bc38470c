"""`zuav router`: a Zenoh router in Python (a session in "router" mode; no zenohd).

The supervisor, the env and agents started as peers connect to it with gossip on: they
learn each other through it and form direct links, so once they are connected, the
router going away does not stop the run (ZENOH-NOTES); with ``mesh.hub`` the agents
`zuav up` starts are clients of the env, not of it. Processes on other machines join by
connecting to its endpoint; a host with many agents runs a router of its own
(``--connect`` to the run's router and env) whose clients they are (deploy/README.md).
"""

from __future__ import annotations

import zenoh

from zuav.nodes.actor import Node


class RouterNode(Node):
    role = "router"
    needs_identity = False  # it decodes nothing and signs nothing

    def __init__(self, conf: zenoh.Config) -> None:
        super().__init__("", conf)

    def main(self) -> int:
        self.pump()  # until SIGINT / SIGTERM
        return 0
