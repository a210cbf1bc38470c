"""The trained policies of a run: every agent's state, saved at the end of `zuav sim`
(and of `zuav up`, from the agents' last checkpoints).

    RUN_DIR/policies/manifest.json    schema, run id, approach, UAVs, one file per UAV
    RUN_DIR/policies/uav-<j>.state    UAV j's `Agent.get_state()`

A DQN agent's state is its learner (online and target networks, optimizer, replay buffer,
generator state, counters) and its bests (C_j*, x*, y*, C_o*); an agent that keeps
nothing (hover) saves an empty dict. A policy file is a `zuav.run.statefile` (a msgpack
header and the state, arrays as raw little-endian bytes): it is read without torch (a
greedy agent flies it with numpy, `zuav.agents.greedy`) and reading it never runs code
from the file.

Policies of schema 1 (``uav-<j>.pt``, ``torch.save`` archives of plain data, zuav before
schema 2) still load where torch is installed, through ``torch.load(weights_only=True)``;
without torch they are refused in one line that says so.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

from zuav.agents import Agent, make_agent
from zuav.config import Settings
from zuav.errors import InputError
from zuav.run import statefile
from zuav.run.files import write_atomic

SCHEMA_VERSION = 2
READS = (1, 2)
"""Manifest schemas `read_manifest` reads: 1 (torch.save files, need torch) and 2."""
DIRNAME = "policies"
MANIFEST = "manifest.json"
WHAT = "zuav policy file"


def policy_file(j: int) -> str:
    return f"uav-{j}.state"


def save_policies(run_dir: str | Path, agents: list[Agent], run_id: str = "") -> Path:
    """Write every agent's state and the manifest under RUN_DIR/policies; its path.

    `run_id` defaults to the one in RUN_DIR/run.json.
    """
    if not agents:
        raise ValueError("no agents to save")
    for j, agent in enumerate(agents):
        if agent.uav != j:
            raise ValueError(f"agent {j} flies UAV {agent.uav}: agents must be in UAV order")
    return save_states(run_dir, agents[0].settings.run.approach,
                       [a.get_state() for a in agents], run_id)


def save_states(run_dir: str | Path, approach: str, states: list[dict[str, Any]],
                run_id: str = "") -> Path:
    """Write UAV j's state `states[j]` and the manifest under RUN_DIR/policies."""
    run_dir = Path(run_dir)
    if not run_id:
        try:
            run_id = json.loads((run_dir / "run.json").read_text(encoding="utf-8"))["run"]
        except (OSError, ValueError, KeyError):
            run_id = ""
    out = run_dir / DIRNAME
    files = []
    for j, state in enumerate(states):
        name = policy_file(j)
        header = {"schema": SCHEMA_VERSION, "run": run_id, "uav": j, "approach": approach}
        write_atomic(out / name, statefile.pack(header, state))
        files.append(name)
    manifest = {"schema": SCHEMA_VERSION, "run": run_id, "approach": approach,
                "uavs": len(states), "files": files}
    write_atomic(out / MANIFEST, json.dumps(manifest, indent=2) + "\n")
    return out


def read_manifest(run_dir: str | Path) -> dict[str, Any]:
    """RUN_DIR/policies/manifest.json, checked; InputError if missing or malformed."""
    p = Path(run_dir) / DIRNAME / MANIFEST
    if not p.is_file():
        why = ""
        try:
            meta = json.loads((Path(run_dir) / "run.json").read_text(encoding="utf-8"))
            status, done = meta.get("status"), meta.get("episodes_done")
            if status in ("interrupted", "failed", "running"):
                after = f" after {done} episode{'s' if done != 1 else ''}" if done else ""
                why = f": it is {status}{after}, and `zuav up --resume {run_dir}` finishes it"
        except (OSError, ValueError, AttributeError):
            pass
        raise InputError(f"{run_dir} has no trained policies ({DIRNAME}/{MANIFEST}); "
                         "they are saved at the end of a completed `zuav sim` or `zuav up` "
                         f"run{why}")
    try:
        m = json.loads(p.read_text(encoding="utf-8"))
    except (OSError, ValueError) as e:
        raise InputError(f"{p} cannot be read: {e}") from None
    if not isinstance(m, dict):
        raise InputError(f"{p}: malformed manifest (not a JSON object)")
    if m.get("schema") not in READS:
        raise InputError(f"{p}: unknown policy schema {m.get('schema')!r} "
                         f"(this zuav reads schemas {', '.join(map(str, READS))})")
    files = m.get("files")
    if (not isinstance(m.get("uavs"), int) or not isinstance(files, list)
            or len(files) != m["uavs"] or not isinstance(m.get("approach"), str)):
        raise InputError(f"{p}: malformed manifest (needs approach, uavs and one file per UAV)")
    return m


def check_manifest(run_dir: str | Path, settings: Settings) -> dict[str, Any]:
    """RUN_DIR's manifest (`read_manifest`), whose approach and fleet size must be the
    settings'; InputError (one line) otherwise."""
    m = read_manifest(run_dir)
    if m["approach"] != settings.run.approach:
        raise InputError(f"{run_dir}: the policies are {m['approach']!r}, the settings ask "
                         f"for {settings.run.approach!r}")
    if m["uavs"] != settings.world.uavs:
        raise InputError(f"{run_dir}: {m['uavs']} saved policies for {settings.world.uavs} UAVs")
    return m


def load_policies(run_dir: str | Path, settings: Settings) -> list[Agent]:
    """One agent per UAV for `settings`, each continued from its saved state.

    The settings decide how the agents run (e.g. ``run.learn = False`` for a greedy
    evaluation); their approach and fleet size must match the saved policies.
    """
    m = check_manifest(run_dir, settings)
    agents = []
    for j, name in enumerate(m["files"]):
        p = Path(run_dir) / DIRNAME / str(name)
        state = read_policy(p, m["schema"])
        agent = make_agent(settings, j)
        if state:
            try:
                agent.set_state(state)
            except (KeyError, ValueError, RuntimeError, TypeError) as e:
                first = str(e).strip().splitlines()[0] if str(e).strip() else type(e).__name__
                raise InputError(f"{p} does not fit the run's settings: {first}") from None
        agents.append(agent)
    return agents


def read_policy(p: Path, schema: int = SCHEMA_VERSION) -> dict[str, Any]:
    """One UAV's saved state; InputError if the file is missing or not a policy file
    (of schema 1, a torch.save archive, only where torch is installed)."""
    try:
        data = p.read_bytes()
    except FileNotFoundError:
        raise InputError(f"{p} is missing") from None
    except OSError as e:
        raise InputError(f"{p} cannot be read: {e.strerror}") from None
    if schema == 1 or statefile.is_torch_archive(data):
        if schema != 1 or not statefile.is_torch_archive(data):
            raise InputError(f"{p} is not a zuav policy file of the manifest's schema {schema}")
        state = statefile.from_torch_plain(statefile.load_torch_archive(data, str(p), WHAT))
    else:
        header, state = statefile.unpack(data, str(p), WHAT)
        if header.get("schema") != SCHEMA_VERSION:
            raise InputError(f"{p} has policy schema {header.get('schema')!r}; this zuav "
                             f"reads schemas {', '.join(map(str, READS))}")
    if not isinstance(state, dict):
        raise InputError(f"{p} is not a zuav policy file (not a dict)")
    return state
