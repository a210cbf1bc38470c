"""The zuav mesh: how the processes of a run talk over Zenoh.

One module each, with no model logic (nothing here imports `zuav.model` or
`zuav.agents`):

- `zuav.mesh.keys`: every key expression, namespaced ``zuav/<run>/...``, the grid
  cells of range-limited beacon discovery, and the parsers of concrete keys.
- `zuav.mesh.messages`: one frozen dataclass per message kind (`Obs`, `Action`,
  `Beacon`, `Share`, `WorldState`, `Episode`, `AgentStats`, `Control`), `SCHEMA_VERSION`.
- `zuav.mesh.codec`: msgpack `encode` / validating `decode` (any fault is a
  `BadMessage` with a stable reason slug) and the `DropCounter` of rejected messages.
- `zuav.mesh.identity`: per-node Ed25519 credentials, the signed payload, who may send
  on each key (`Identity.seal` / `Identity.open`), liveliness token proofs.
- `zuav.mesh.session`: the one `zenoh.Config` builder (`make_config`), a close bounded
  by a timeout (`close_session`) and endpoint validation (`check_endpoint`,
  `parse_endpoint`).

A process opens its session with ``zenoh.open(make_config(...))`` and uses the zenoh
API directly: `zuav.nodes.actor.Node` shows how (subscribers, liveliness watchers and
queryables whose callbacks only queue what arrives for the node's own thread, but for
`subscribe_direct`; DROP publishers; a liveliness token declared last, meaning ready;
`close_session` at the end).
"""
