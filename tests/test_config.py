"""Settings: MODEL.md's defaults, TOML round trips, strict loading, --set, validation."""

from __future__ import annotations

import dataclasses
import tomllib
from pathlib import Path

import pytest

from zuav.config import Settings
from zuav.errors import ConfigError


def test_defaults_match_model_md() -> None:
    s = Settings()
    assert s.radio.tx_power_dbm == 20.0
    assert s.radio.beta == pytest.approx(1.4248e-4)
    assert s.radio.alpha == 2.0
    assert s.radio.noise_dbm == -130.0
    assert s.radio.sinr_threshold_db == 5.0
    assert s.radio.bandwidth_hz == 1e6
    assert s.world.altitude == 120.0
    assert (s.world.width, s.world.height) == (3000.0, 3000.0)
    assert s.world.uavs == 10
    assert s.world.step_size == 20.0
    assert s.world.dt == 1.0
    assert s.run.episodes == 250 and s.run.steps == 1500
    assert s.run.approach == "dacemad"
    assert s.neighbours.k == 6
    assert s.neighbours.comm_range == 1000.0
    assert s.agent.lr == 1e-4
    assert s.agent.gamma == 0.95
    assert s.agent.buffer_size == 10000
    assert s.agent.batch_size == 1024
    assert s.agent.target_update == 1000
    assert (s.agent.eps_start, s.agent.eps_end) == (1.0, 0.01)
    assert s.agent.hidden == [128, 64]  # with 27 inputs and 5 actions: 27 -> 128 -> 64 -> 5
    assert (s.energy.k0, s.energy.k1, s.energy.k2) == (79.85, 88.63, 0.018)
    assert (s.energy.u_tip, s.energy.v0) == (120.0, 4.03)
    assert (s.energy.battery_mah, s.energy.battery_volts) == (16000.0, 22.2)
    assert s.scenario.users == 1000
    s.validate()  # the defaults are valid


def test_default_takeoff_is_seeded_and_inside() -> None:
    pos = Settings().takeoff_positions()
    assert pos.shape == (10, 2)
    assert ((pos >= 300.0) & (pos <= 2700.0)).all()  # the inner 80 % of 3000 m
    assert pos.tolist() == Settings().takeoff_positions().tolist()
    resolved = Settings().resolved()
    assert resolved.world.takeoff == pos.tolist()
    assert Settings().world.takeoff == []  # resolving does not change the original


def test_lists_are_not_shared_between_instances() -> None:
    a, b = Settings(), Settings()
    a.agent.hidden.append(7)
    assert b.agent.hidden == [128, 64]


def changed() -> Settings:
    s = Settings()
    s.run.episodes = 3
    s.run.learn = False
    s.run.approach = "hover"
    s.world.uavs = 2
    s.world.takeoff = [[10.5, 20.0], [3000.0, 0.0]]
    s.radio.beta = 1.234e-5
    s.agent.hidden = [32, 16, 8]
    s.agent.lr = 3e-4
    s.scenario.name = "file"
    s.scenario.users_file = "some dir/users \"x\".csv"
    return s


@pytest.mark.parametrize("comments", [True, False])
def test_toml_round_trip(tmp_path: Path, comments: bool) -> None:
    s = changed()
    p = tmp_path / "c.toml"
    p.write_text(s.to_toml(comments=comments), encoding="utf-8")
    loaded = Settings.load(p)
    assert loaded == s
    assert loaded.agent.lr == 3e-4 and isinstance(loaded.world.width, float)
    assert tomllib.loads(s.to_toml(comments=comments)) == s.to_dict()


def test_toml_comments_carry_the_help_text() -> None:
    text = Settings().to_toml()
    assert "# transmit power P of every UAV, dBm" in text
    assert "[agent]" in text and "[radio]" in text


def test_partial_file_overrides_only_its_keys(tmp_path: Path) -> None:
    p = tmp_path / "c.toml"
    p.write_text("[run]\nepisodes = 7\n[world]\nwidth = 1000\n", encoding="utf-8")
    s = Settings.load(p)
    assert s.run.episodes == 7
    assert s.world.width == 1000.0 and isinstance(s.world.width, float)  # int for float is ok
    assert s.world.height == 3000.0
    assert dataclasses.replace(s.agent) == Settings().agent


def load_error(tmp_path: Path, text: str) -> str:
    p = tmp_path / "bad.toml"
    p.write_text(text, encoding="utf-8")
    with pytest.raises(ConfigError) as e:
        Settings.load(p)
    return str(e.value)


def test_unknown_section(tmp_path: Path) -> None:
    msg = load_error(tmp_path, "[wrld]\nuavs = 3\n")
    assert "[wrld]" in msg and "bad.toml" in msg


def test_unknown_key(tmp_path: Path) -> None:
    msg = load_error(tmp_path, "[world]\nuav = 3\n")
    assert "world.uav" in msg and "bad.toml" in msg


def test_top_level_key_is_not_a_section(tmp_path: Path) -> None:
    msg = load_error(tmp_path, "uavs = 3\n")
    assert "uavs" in msg


@pytest.mark.parametrize("value, kind", [('"3"', "str"), ("true", "bool"), ("2.5", "float")])
def test_wrong_type_for_int(tmp_path: Path, value: str, kind: str) -> None:
    msg = load_error(tmp_path, f"[world]\nuavs = {value}\n")
    assert "world.uavs" in msg and "int" in msg and kind in msg


@pytest.mark.parametrize("section, key, value", [
    ("world", "width", '"wide"'),     # str for float
    ("world", "width", "false"),      # bool for float
    ("run", "learn", "1"),            # int for bool
    ("run", "approach", "3"),         # int for str
    ("agent", "hidden", "128"),       # int for list
])
def test_wrong_types(tmp_path: Path, section: str, key: str, value: str) -> None:
    msg = load_error(tmp_path, f"[{section}]\n{key} = {value}\n")
    assert f"{section}.{key}" in msg


def test_malformed_toml(tmp_path: Path) -> None:
    msg = load_error(tmp_path, "[run\nepisodes = 3\n")
    assert "bad.toml" in msg and "TOML" in msg


def test_a_config_saved_with_a_byte_order_mark_loads(tmp_path: Path) -> None:
    p = tmp_path / "bom.toml"
    p.write_bytes(b"\xef\xbb\xbf[run]\r\nepisodes = 3\r\n")
    assert Settings.load(p).run.episodes == 3


@pytest.mark.parametrize("encoding", ["utf-16", "utf-16-be"])
def test_a_config_saved_as_utf_16_loads(tmp_path: Path, encoding: str) -> None:
    # Windows PowerShell's `>` and Notepad's "Unicode": UTF-16 with a byte order mark.
    p = tmp_path / "u16.toml"
    text = "[run]\r\nepisodes = 3\r\n"
    p.write_bytes(text.encode(encoding) if encoding == "utf-16"
                  else b"\xfe\xff" + text.encode(encoding))
    assert Settings.load(p).run.episodes == 3


def test_a_config_that_is_not_text_is_one_line(tmp_path: Path) -> None:
    p = tmp_path / "image.toml"
    p.write_bytes(b"\x89PNG\r\n\x1a\n")
    with pytest.raises(ConfigError) as e:
        Settings.load(p)
    assert str(e.value) == (f"config file {p} is not text in UTF-8 (nor UTF-16 with its "
                            "byte order mark): byte 0 is 0x89")


def test_missing_file(tmp_path: Path) -> None:
    with pytest.raises(ConfigError, match="nope.toml"):
        Settings.load(tmp_path / "nope.toml")


def test_load_over_a_base(tmp_path: Path) -> None:
    p = tmp_path / "c.toml"
    p.write_text("[run]\nseed = 4\n", encoding="utf-8")
    base = Settings()
    base.run.episodes = 9
    s = Settings.load(p, base=base)
    assert (s.run.seed, s.run.episodes) == (4, 9)
    assert base.run.seed == 0  # the base is not modified


def test_set_override_syntax() -> None:
    s = Settings()
    assert s.with_override("agent.lr=3e-4").agent.lr == 3e-4
    assert s.with_override("run.approach=hover").run.approach == "hover"  # bare string
    assert s.with_override("run.approach='random'").run.approach == "random"
    assert s.with_override("world.takeoff=[[1, 2], [3, 4]]").world.takeoff == [[1, 2], [3, 4]]
    assert s.with_override("run.learn=false").run.learn is False
    assert s.with_override(" world.uavs = 4").world.uavs == 4
    assert s.with_override("scenario.users_file=a=b.csv").scenario.users_file == "a=b.csv"
    assert s.run.approach == "dacemad" and s.agent.lr == 1e-4  # the original is unchanged


@pytest.mark.parametrize("assignment, named", [
    ("agent.lr", "agent.lr"),            # no '='
    ("lr=3", "lr=3"),                    # no section
    ("agent.nope=1", "agent.nope"),      # unknown key
    ("agnt.lr=1", "agnt"),               # unknown section
    ("run.episodes=abc", "run.episodes"),  # a bare string for an int
    ("run.episodes=2.0", "run.episodes"),  # a float for an int
])
def test_set_override_errors(assignment: str, named: str) -> None:
    with pytest.raises(ConfigError) as e:
        Settings().with_override(assignment)
    assert named in str(e.value)


def validate_error(**changes: object) -> str:
    s = Settings()
    for dotted, value in changes.items():
        section, key = dotted.split("__")
        setattr(getattr(s, section), key, value)
    with pytest.raises(ConfigError) as e:
        s.validate()
    return str(e.value)


def test_validate_takeoff_outside_the_area() -> None:
    msg = validate_error(world__uavs=2, world__takeoff=[[100.0, 100.0], [3000.1, 5.0]])
    assert "world.takeoff" in msg and "UAV 1" in msg and "outside" in msg
    msg = validate_error(world__uavs=1, world__takeoff=[[-1.0, 0.0]])
    assert "world.takeoff" in msg


def test_validate_takeoff_on_the_border_is_inside() -> None:
    s = Settings()
    s.world.uavs = 2
    s.world.takeoff = [[0.0, 0.0], [3000.0, 3000.0]]
    s.validate()


def test_validate_takeoff_count_and_shape() -> None:
    msg = validate_error(world__uavs=3, world__takeoff=[[1.0, 1.0], [2.0, 2.0]])
    assert "world.takeoff" in msg and "2 positions for 3 UAVs" in msg
    msg = validate_error(world__uavs=1, world__takeoff=[[1.0, "a"]])
    assert "world.takeoff" in msg
    msg = validate_error(world__uavs=1, world__takeoff=[[1.0, 2.0, 3.0]])
    assert "world.takeoff" in msg


@pytest.mark.parametrize("key, value", [
    ("world__uavs", 0), ("world__uavs", -3), ("run__episodes", 0), ("run__steps", -1),
    ("run__seed", -1), ("scenario__users", 0), ("neighbours__k", -1),
    ("neighbours__timeout_ticks", 0), ("agent__batch_size", 0), ("agent__target_update", 0),
    ("world__width", -5.0), ("world__dt", 0.0), ("world__step_size", -1.0),
    ("agent__lr", 0.0), ("agent__gamma", 1.5), ("agent__eps_end", 1.1),
    ("agent__hidden", []), ("agent__hidden", [64, 0]), ("run__approach", "maddpg-x"),
    ("maddpg__tau", 0.0), ("maddpg__critic_hidden", []), ("maddpg__noise_start", -0.1),
    ("radio__coverage_radius", -1.0),
    ("scenario__name", "nowhere"), ("neighbours__comm_range", 0.0),
    ("radio__beta", float("nan")),
])
def test_validate_rejects(key: str, value: object) -> None:
    msg = validate_error(**{key: value})
    assert key.replace("__", ".") in msg or (key == "agent__eps_end" and "eps" in msg)


def test_validate_buffer_must_hold_a_batch() -> None:
    msg = validate_error(agent__batch_size=64, agent__buffer_size=32)
    assert "agent.buffer_size" in msg


def test_validate_file_scenario_needs_a_file() -> None:
    msg = validate_error(scenario__name="file")
    assert "scenario.users_file" in msg


def test_chaos_spec_sets_the_chaos_settings_and_rejects_nonsense() -> None:
    s = Settings().with_chaos("kill:agent:0.01, stop:agent:0.02:1.5,drop:beacon:0.2,seed:9")
    assert (s.chaos.kill_agent, s.chaos.stop_agent, s.chaos.stop_seconds,
            s.chaos.drop_beacon, s.chaos.seed) == (0.01, 0.02, 1.5, 0.2, 9)
    assert Settings().chaos.kill_agent == 0.0  # the base is not changed
    for bad in ("kill:env:0.1", "kill:agent:x", "drop:beacon", "explode"):
        with pytest.raises(ConfigError, match="--chaos"):
            Settings().with_chaos(bad)
    with pytest.raises(ConfigError, match="chaos.drop_beacon"):
        Settings().with_chaos("drop:beacon:1.5").validate()


def test_every_field_rule_is_checked_and_names_its_key() -> None:
    # A field's own rule (`_f`: ge, gt, le, choices) is checked by the one pass of
    # `validate`, for every field that has one: a value that breaks it names the key.
    import dataclasses

    from zuav.config import _sections

    broken = 0
    for sec in _sections():
        for f in dataclasses.fields(getattr(Settings(), sec.name)):
            m = f.metadata
            if "choices" in m:
                bad: object = "no-such-" + f.name
            elif "ge" in m or "gt" in m:
                lo = m["ge"] if "ge" in m else m["gt"]
                bad = type(f.default)(lo - 1) if "ge" in m else type(f.default)(lo)
            elif "le" in m:
                bad = type(f.default)(m["le"] + 1)
            else:
                continue
            s = Settings()
            setattr(getattr(s, sec.name), f.name, bad)
            with pytest.raises(ConfigError) as e:
                s.validate()
            assert str(e.value).startswith(f"{sec.name}.{f.name} "), (f.name, str(e.value))
            broken += 1
    assert broken >= 50
