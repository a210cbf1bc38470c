"""Greedy DQN agents without torch (issue #15): the numpy network is torch's to the bit,
greedy runs fly the same episodes either way, and a `zuav up --greedy` agent process
never imports torch."""

from __future__ import annotations

import json
import subprocess
import sys
import textwrap
from pathlib import Path

import numpy as np
import pytest
from conftest import make_settings
from meshrun import records, sim

from zuav import sim as reference
from zuav.agents import make_agent
from zuav.agents.greedy import GreedyQ
from zuav.agents.learner import DoubleDQN
from zuav.model.world import ACTIONS


@pytest.mark.parametrize("hidden", [[32, 16], [128, 64], [7]])
def test_a_fresh_greedy_network_is_torchs_initial_network(hidden: list[int]) -> None:
    s = make_settings(agent__hidden=hidden)
    for uav in range(3):
        seed = [s.run.seed + 11 * uav, uav, 0xD0]
        torch_net = DoubleDQN(27, len(ACTIONS), s.agent, seed=seed)
        numpy_net = GreedyQ(27, len(ACTIONS), s.agent, seed=seed)
        mods = list(torch_net.online)[0::2]
        assert len(mods) == len(numpy_net.online) == len(hidden) + 1
        for (w, b), m in zip(numpy_net.online, mods, strict=True):
            assert np.array_equal(w, m.weight.detach().numpy()), (hidden, uav)
            assert np.array_equal(b, m.bias.detach().numpy()), (hidden, uav)
        x = np.random.default_rng(uav).uniform(-1, 2, (300, 27)).astype(np.float32)
        assert [numpy_net.greedy(v) for v in x] == [torch_net.greedy(v) for v in x]


@pytest.mark.parametrize("greedy_net", ["online", "target"])
def test_greedy_runs_fly_the_same_episodes_with_the_torch_learner(greedy_net: str) -> None:
    s = make_settings(run__learn=False, run__episodes=2, run__steps=12,
                      agent__greedy_net=greedy_net)
    numpy_agents = [make_agent(s, j) for j in range(s.world.uavs)]
    assert all(isinstance(a.learner, GreedyQ) for a in numpy_agents)
    torch_agents = [make_agent(s, j) for j in range(s.world.uavs)]
    for a in torch_agents:  # the learner a greedy agent had before #15
        a.learner = DoubleDQN(a.obs_dim, len(ACTIONS), s.agent, seed=[s.run.seed, a.uav, 0xD0])
    got = reference.run(s, agents=numpy_agents)
    assert got == reference.run(s, agents=torch_agents)
    assert len(got) == 2


BLOCK_TORCH = textwrap.dedent("""
    import sys

    class NoTorch:
        def find_spec(self, name, path=None, target=None):
            if name == "torch" or name.startswith("torch."):
                raise ImportError("torch is blocked in this test")

    sys.meta_path.insert(0, NoTorch())
""")
NO_TORCH = textwrap.dedent("""
    import sys
    from zuav.run import checkpoint
    from zuav.evaluate import eval_settings
    from zuav.run.policies import load_policies
    from zuav.run.runlog import read_run

    settings, _ = read_run(sys.argv[1])
    agents = load_policies(sys.argv[1], eval_settings(settings, 1))
    data = checkpoint.encode(agents[0].get_state(), run="r", uav=0, episode=0,
                             approach=settings.run.approach)
    header, state = checkpoint.decode(data, source="snapshot", run="r", uav=0)
    x = [float(i) / 27 for i in range(27)]
    print(" ".join(str(a.learner.greedy(x)) for a in agents), checkpoint.digest(state),
          "torch" in sys.modules)
""")


def test_trained_policies_load_and_fly_without_torch(tmp_path: Path) -> None:
    """A trained run's policies, loaded, flown and checkpointed in a process that never
    imports torch: the same actions and weights as with torch."""
    from zuav.evaluate import eval_settings
    from zuav.run import checkpoint
    from zuav.run.policies import load_policies

    args = ["--uavs", "3", "--episodes", "2", "--steps", "12", "--scenario", "clusters",
            "--set", "world.width=1000.0", "--set", "world.height=1000.0",
            "--set", "agent.batch_size=8", "--set", "agent.hidden=[16]"]
    sim(tmp_path / "run", *args)
    # torch is blocked in the child: an import of it fails loudly instead of loading.
    code = BLOCK_TORCH + NO_TORCH
    r = subprocess.run([sys.executable, "-c", code, str(tmp_path / "run")],
                       capture_output=True, text=True, timeout=120)
    assert r.returncode == 0, r.stderr[-2000:]
    *actions, crc, loaded = r.stdout.split()
    assert loaded == "False"
    from zuav.run.runlog import read_run

    settings, _ = read_run(tmp_path / "run")
    trained = load_policies(tmp_path / "run", settings)  # torch learners, learning on
    assert any(a.learner.updates > 0 for a in trained)
    x = np.array([i / 27 for i in range(27)], dtype=np.float32)
    assert actions == [str(a.learner.greedy(x)) for a in trained]
    assert int(crc) == checkpoint.digest(trained[0].get_state())
    greedy = load_policies(tmp_path / "run", eval_settings(settings, 1))
    assert int(crc) == checkpoint.digest(greedy[0].get_state())


GREEDY = ["--uavs", "3", "--episodes", "2", "--steps", "10", "--greedy", "--scenario",
          "clusters", "--set", "world.width=1200.0", "--set", "world.height=1200.0",
          "--set", "scenario.users=150", "--set", "agent.hidden=[32, 16]"]


@pytest.mark.slow
def test_a_greedy_fleet_over_the_mesh_never_imports_torch(tmp_path: Path, up_runs) -> None:
    run = up_runs(tmp_path / "up", *GREEDY)
    rc, _, err = run.wait(timeout=240)
    assert rc == 0, err[-3000:]
    assert run.members() == [], "processes left behind"
    stats = records(tmp_path / "up" / "recording.mcap", "/stats")
    assert sorted((s["uav"], s["episode"]) for s in stats) == \
        [(u, e) for u in range(3) for e in range(2)]
    # Each agent process says whether torch is in it: the supervisor started them all
    # with --no-torch, and nothing in them imported it.
    assert [s["stats"]["torch_loaded"] for s in stats] == [0] * 6, stats[0]
    # The same episodes as the reference runner (whose greedy network test 2 ties to the
    # torch learner's), byte for byte.
    sim(tmp_path / "sim", *GREEDY)
    assert (tmp_path / "up" / "episodes.jsonl").read_bytes() == \
        (tmp_path / "sim" / "episodes.jsonl").read_bytes()
    assert json.loads((tmp_path / "up" / "run.json").read_text())["status"] == "complete"


REFUSE = textwrap.dedent("""
    import sys
    import zenoh
    from zuav.errors import ZuavError
    from zuav.nodes.agent import AgentNode
    from conftest import make_settings

    node = AgentNode("r", 0, zenoh.Config(), settings=make_settings(run__learn=True))
    try:
        node.on_start()
    except ZuavError as e:
        print(e)
    print("torch" in sys.modules)
""")


def test_an_agent_without_torch_refuses_a_run_that_needs_it() -> None:
    """`zuav agent --no-torch` in a learning run: one clear error, before torch (or the
    learner) is imported after the session opened (that hung, #15)."""
    code = BLOCK_TORCH + REFUSE
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                       timeout=120, cwd=Path(__file__).parent)
    assert r.returncode == 0, r.stderr[-2000:]
    message, loaded = r.stdout.strip().splitlines()
    assert "need torch" in message and "without --no-torch" in message, message
    assert loaded == "False"


def test_which_agents_are_started_without_torch() -> None:
    from zuav.nodes.children import agent_torch
    from zuav.registry import APPROACHES

    def flag(approach: str, learn: bool) -> list[str]:
        return agent_torch(make_settings(run__approach=approach, run__learn=learn))

    assert [flag(a, False) for a in ("dacemad", "cmad", "mad", "hover", "random")] == \
        [["--no-torch"]] * 5
    assert flag("dacemad", True) == flag("maddpg", False) == flag("maddpg", True) == []
    assert flag("hover", True) == ["--no-torch"]  # it never learns
    assert APPROACHES["maddpg"].needs_torch(False)
