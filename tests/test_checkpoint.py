"""Checkpoints: a complete round trip, and every way a file can be wrong is refused
with one clear line (never loaded, never run)."""

from __future__ import annotations

import io
import os
import pickle
from pathlib import Path

import numpy as np
import pytest
import torch
from conftest import make_settings

from zuav.agents import make_agent
from zuav.agents.base import LocalObs
from zuav.errors import InputError
from zuav.run import checkpoint, statefile


def trained_agent(uav: int = 1):
    s = make_settings()
    a = make_agent(s, uav)
    a.begin_episode(0)
    for t in range(30):  # fill the buffer past a batch (8) and make updates
        obs = LocalObs(0, t, uav, 100.0 + t, 50.0, 120.0, t % 5, 170.0, 40, 1e6)
        a.beacon(obs)
        a.act(obs)
        a.learn()
    return s, a


def test_round_trip_restores_everything_the_learner_needs() -> None:
    s, a = trained_agent()
    data = checkpoint.encode(a.get_state(), run="r1", uav=1, episode=4, approach="dacemad")
    header, state = checkpoint.decode(data, source="test", run="r1", uav=1)
    assert header == {"schema": 2, "run": "r1", "uav": 1, "episode": 4, "approach": "dacemad"}
    assert data.startswith(statefile.MAGIC)
    b = make_agent(s, 1)
    b.set_state(state)
    assert checkpoint.digest(b.get_state()) == checkpoint.digest(a.get_state())
    assert b.learner.updates == a.learner.updates > 0
    assert len(b.learner.buffer) == len(a.learner.buffer) == 29  # 30 ticks, 29 transitions
    assert (b.bests.connected, b.bests.x) == (a.bests.connected, a.bests.x)
    # The same generator state and weights: the same next actions and updates.
    x = np.linspace(0, 1, a.obs_dim, dtype=np.float32)
    assert [a.learner.act(x, 0.5) for _ in range(20)] == [b.learner.act(x, 0.5) for _ in range(20)]
    assert a.learner.update() == b.learner.update()


@pytest.mark.parametrize("run,uav,match", [("other", 1, "belongs to run 'r1'"),
                                           ("r1", 2, "UAV 1's, not UAV 2's")])
def test_a_foreign_checkpoint_is_refused(run: str, uav: int, match: str) -> None:
    _, a = trained_agent()
    data = checkpoint.encode(a.get_state(), run="r1", uav=1, episode=0, approach="dacemad")
    with pytest.raises(InputError, match=match):
        checkpoint.decode(data, source="f", run=run, uav=uav)


def test_another_schema_version_is_refused() -> None:
    buf = io.BytesIO()
    torch.save({"header": {"schema": 99, "run": "r1", "uav": 1, "episode": 0},
                "state": {}}, buf)
    with pytest.raises(InputError, match="schema 99"):
        checkpoint.decode(buf.getvalue(), source="f", run="r1", uav=1)
    data = statefile.pack({"schema": 3, "run": "r1", "uav": 1, "episode": 0}, {})
    with pytest.raises(InputError, match="schema 3; this zuav reads schemas 1, 2"):
        checkpoint.decode(data, source="f", run="r1", uav=1)


def legacy_plain(value):
    """How zuav wrote a state before schema 2 (torch.save of this tree)."""
    if isinstance(value, np.ndarray):
        return {"__ndarray__": torch.from_numpy(value.copy())}
    if isinstance(value, torch.Tensor):
        return value.detach().clone()
    if isinstance(value, dict):
        return {k: legacy_plain(v) for k, v in value.items()}
    if isinstance(value, list | tuple):
        return type(value)(legacy_plain(v) for v in value)
    return value.item() if isinstance(value, np.generic) else value


def legacy_checkpoint(state, **header) -> bytes:
    buf = io.BytesIO()
    torch.save({"header": {"schema": 1, **header}, "state": legacy_plain(state)}, buf)
    return buf.getvalue()


def test_a_schema_1_checkpoint_still_loads_and_resumes_alike() -> None:
    s, a = trained_agent()
    old = legacy_checkpoint(a.get_state(), run="r1", uav=1, episode=4, approach="dacemad")
    header, state = checkpoint.decode(old, source="old", run="r1", uav=1)
    assert header["schema"] == 1 and header["episode"] == 4
    b, c = make_agent(s, 1), make_agent(s, 1)
    b.set_state(state)
    c.set_state(checkpoint.decode(checkpoint.encode(a.get_state(), run="r1", uav=1, episode=4,
                                                    approach="dacemad"), source="new")[1])
    assert checkpoint.digest(b.get_state()) == checkpoint.digest(c.get_state()) \
        == checkpoint.digest(a.get_state())
    assert b.learner.update() == c.learner.update() == a.learner.update()
    assert len(b.learner.buffer) == len(c.learner.buffer) == 29


def test_a_schema_1_checkpoint_without_torch_is_refused_in_one_line(monkeypatch) -> None:
    _, a = trained_agent()
    old = legacy_checkpoint(a.get_state(), run="r1", uav=1, episode=4, approach="dacemad")
    monkeypatch.setitem(__import__("sys").modules, "torch", None)  # import torch fails
    with pytest.raises(InputError) as e:
        checkpoint.decode(old, source="ep-4.pt", run="r1", uav=1)
    msg = str(e.value)
    assert "\n" not in msg and "ep-4.pt is a schema-1 zuav checkpoint" in msg
    assert "needs torch" in msg


def test_state_file_round_trip_keeps_types_bit_for_bit() -> None:
    rng = np.random.default_rng(3)
    state = {"a": rng.standard_normal((3, 4)).astype(np.float32), "i": np.arange(5),
             "t": torch.tensor([1.5, -2.0]), "s": torch.tensor(7.0), "big": 2**100,
             "neg": -(2**70), "tup": (1, "x", None), 4: [True, 2.5, b"raw"],
             "bool": np.array([True, False]), "u8": np.arange(3, dtype=np.uint8)}
    header, back = statefile.unpack(statefile.pack({"h": 1}, state), "f", "thing")
    assert header == {"h": 1}
    assert back["a"].dtype == np.float32 and np.array_equal(back["a"], state["a"])
    assert back["a"].flags.writeable and back["i"].dtype == np.int64
    assert isinstance(back["t"], np.ndarray) and back["t"].tolist() == [1.5, -2.0]
    assert back["s"].shape == () and float(back["s"]) == 7.0
    assert back["big"] == 2**100 and back["neg"] == -(2**70)
    assert back["tup"] == (1, "x", None) and back[4] == [True, 2.5, b"raw"]
    assert back["bool"].tolist() == [True, False] and back["u8"].dtype == np.uint8


@pytest.mark.parametrize("entry", [{"__ndarray__": ["|O", [1], b"12345678"]},
                                   {"__ndarray__": ["<f4", [3], b"1234"]},
                                   {"__ndarray__": "x"}, {"__int__": "12a"}])
def test_a_malformed_array_or_tag_is_refused(entry) -> None:
    import msgpack

    data = statefile.MAGIC + msgpack.packb({"header": {"schema": 2, "run": "r1", "uav": 1},
                                            "state": {"w": entry}}, use_bin_type=True)
    with pytest.raises(InputError, match="is not a zuav checkpoint"):
        checkpoint.decode(data, source="f", run="r1", uav=1)


class Boom:
    def __reduce__(self):
        return (os.system, ("echo pwned > /tmp/zuav-checkpoint-pwned",))


@pytest.mark.parametrize("data", [b"", b"garbage" * 10, pickle.dumps(Boom()),
                                  b"PK\x03\x04" + b"\0" * 40, statefile.MAGIC + b"\xc1",
                                  statefile.MAGIC + b"\x93\x01\x02\x03",
                                  statefile.MAGIC + pickle.dumps(Boom())])
def test_corrupt_or_unsafe_bytes_are_refused_and_never_run(data: bytes) -> None:
    Path("/tmp/zuav-checkpoint-pwned").unlink(missing_ok=True)
    with pytest.raises(InputError, match="is not a zuav checkpoint"):
        checkpoint.decode(data, source="ckpt.pt", run="r1", uav=1)
    assert not Path("/tmp/zuav-checkpoint-pwned").exists()


def test_a_crash_during_a_write_leaves_the_previous_file(tmp_path: Path, monkeypatch) -> None:
    path = tmp_path / "uav-0" / "latest"
    checkpoint.write_atomic(path, b"old")

    def crash(*a, **k):
        raise KeyboardInterrupt  # the process dies between writing and renaming

    monkeypatch.setattr(os, "replace", crash)
    with pytest.raises(KeyboardInterrupt):
        checkpoint.write_atomic(path, b"new")
    assert path.read_bytes() == b"old"


def test_a_refused_write_names_the_file_it_was_for(tmp_path: Path, monkeypatch) -> None:
    # write() and fsync() on a full disk raise an OSError that names no file: the error
    # that leaves write_atomic names the file it was writing, and leaves no temp file.
    import errno

    def full(fd):
        raise OSError(errno.ENOSPC, "No space left on device")

    monkeypatch.setattr(os, "fsync", full)
    path = tmp_path / "uav-0" / "ep-0.pt"
    with pytest.raises(OSError) as e:
        checkpoint.write_atomic(path, b"new")
    assert e.value.errno == errno.ENOSPC and e.value.filename == str(path)
    assert list(path.parent.iterdir()) == []


def test_schema_1_policies_still_load(tmp_path: Path) -> None:
    """A run directory saved before schema 2 (uav-<j>.pt, torch.save) evaluates alike."""
    import json

    from zuav.evaluate import eval_settings
    from zuav.run import policies
    from zuav.run.runlog import RunDir

    s, a = trained_agent(uav=0)
    s.world.uavs = 1
    s.world.takeoff = []
    s = s.validate()
    run = RunDir.create(tmp_path / "run", s, "r1")
    run.close("complete")
    states = [a.get_state()]
    new = policies.save_states(tmp_path / "run", s.run.approach, states, "r1")
    old = tmp_path / "old"
    (old / "policies").mkdir(parents=True)
    (old / "run.json").write_bytes((tmp_path / "run" / "run.json").read_bytes())
    buf = io.BytesIO()
    torch.save(legacy_plain(states[0]), buf)
    (old / "policies" / "uav-0.pt").write_bytes(buf.getvalue())
    manifest = json.loads((new / "manifest.json").read_text())
    (old / "policies" / "manifest.json").write_text(json.dumps(
        {**manifest, "schema": 1, "files": ["uav-0.pt"]}))
    greedy = eval_settings(s, 1)
    x = np.random.default_rng(2).uniform(0, 1, (50, a.obs_dim)).astype(np.float32)
    [b] = policies.load_policies(old, greedy)
    [c] = policies.load_policies(tmp_path / "run", greedy)
    assert [b.learner.greedy(v) for v in x] == [c.learner.greedy(v) for v in x] \
        == [a.learner.greedy(v) for v in x]
    assert checkpoint.digest(b.get_state()) == checkpoint.digest(a.get_state())
