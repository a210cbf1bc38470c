"""`zuav router`: a Zenoh router in Python (a session in "router" mode; no zenohd).

The processes of a run connect to it as peers with gossip on: they learn each other
through it and form a full mesh of direct links, so once they are connected, the
router going away does not stop the run (ZENOH-NOTES). Processes on other machines
join by connecting to its endpoint.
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
