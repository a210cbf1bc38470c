"""A new user's first hour (issue 17): what a run says on stderr, the learning record,
TensorBoard scalars, --help, --threads and the input that used to be ignored."""

from __future__ import annotations

import io
import json
import os
import struct
import subprocess
import sys
from collections.abc import Callable
from pathlib import Path

import pytest
from click.testing import CliRunner
from conftest import make_settings

from zuav import limits
from zuav.cli import cli
from zuav.config import Settings
from zuav.nodes.launcher import free_port
from zuav.progress import Bar, Progress
from zuav.run.learning import Collector, learning_line

SMALL = ["--uavs", "2", "--episodes", "2", "--steps", "6", "--seed", "3",
         "--scenario", "clusters", "--set", "scenario.users=30",
         "--set", "world.width=800", "--set", "world.height=800",
         "--set", "agent.batch_size=4", "--set", "agent.buffer_size=50",
         "--set", "agent.hidden=[16]", "--set", "agent.target_update=5"]


def invoke(*args: str):
    return CliRunner().invoke(cli, list(args))


def jsonl(path: Path) -> list[dict]:
    return [json.loads(x) for x in path.read_text().splitlines()]


@pytest.fixture(scope="module")
def sim_run(tmp_path_factory: pytest.TempPathFactory):
    out = tmp_path_factory.mktemp("sim") / "run"
    r = invoke("sim", "--out", str(out), *SMALL)
    assert r.exit_code == 0, r.output
    return out, r


# -- what zuav sim says (stderr is not a terminal here: plain lines) -------------------

def test_sim_says_what_runs_and_each_episode_in_plain_lines(sim_run) -> None:
    out, r = sim_run
    err = r.stderr
    assert "loading torch" in err
    assert "2 UAVs, dacemad, clusters, 2 episodes x 6 steps, training" in err
    assert "Ctrl-C stops it" in err
    episodes = jsonl(out / "episodes.jsonl")
    learning = jsonl(out / "learning.jsonl")
    plain = [x for x in err.splitlines() if x.startswith("episode ")]
    assert len(plain) == 2  # one line per episode, no bar
    for k, (line, learn) in enumerate(zip(episodes, learning, strict=True)):
        # episode k's own figures, named by its own number
        assert plain[k].startswith(f"episode {k + 1}/2: CDR {line['cdr']:.3f}")
        assert f"epsilon {learn['fleet']['epsilon']:.4g}" in plain[k]
        assert f"reward {learn['fleet']['reward_sum']:.4g}" in plain[k]
    assert "training  [" not in err  # no bar in a log
    # the summary: the last episode's CDR, the same as the last plain line's
    assert f"2 episodes, last CDR {episodes[-1]['cdr']:.3f}" in r.stdout


def test_learning_jsonl_per_uav_and_fleet(sim_run) -> None:
    out, _ = sim_run
    lines = jsonl(out / "learning.jsonl")
    assert [x["episode"] for x in lines] == [0, 1]
    for x in lines:
        assert [u["uav"] for u in x["uavs"]] == [0, 1]
        for u in x["uavs"]:
            assert {"reward_sum", "loss_mean", "epsilon", "updates"} <= set(u)
        assert x["fleet"]["epsilon"] == pytest.approx(
            sum(u["epsilon"] for u in x["uavs"]) / 2)
    # learning happened from the 4th transition on, and epsilon decays to eps_end
    assert all(u["updates"] > 0 for u in lines[1]["uavs"])
    assert lines[0]["fleet"]["epsilon"] == 1.0
    assert lines[1]["fleet"]["epsilon"] == pytest.approx(0.01)


def test_one_episode_is_not_one_episodes(tmp_path: Path) -> None:
    r = invoke("sim", "--out", str(tmp_path / "r"), "--quiet", *SMALL, "--episodes", "1")
    assert r.exit_code == 0, r.output
    assert ": 1 episode, last CDR" in r.stdout


# -- the bar on a terminal -----------------------------------------------------------

class Tty(io.StringIO):
    def isatty(self) -> bool:
        return True


def feed(bar: Bar, episodes: range, steps: int, every: int = 2) -> list[dict]:
    """What sim.run tells a progress display; returns the episode lines."""
    lines, done, last = [], 0, None
    for e in episodes:
        for t in range(1, steps + 1):
            done += 1
            if done % every == 0:
                bar(Progress(e, t, done, last))
        last = {"episode": e, "cdr": 0.1 * (e + 1), "ee_bits_per_joule": 1000.0 * (e + 1)}
        lines.append(last)
        bar(Progress(e, steps, done, last, learning_line(e, {0: {"epsilon": 0.5}})))
    return lines


def test_final_bar_shows_the_last_episodes_figures() -> None:
    s = make_settings(run__episodes=2, run__steps=5)
    f = Tty()
    with Bar(s, file=f) as bar:
        feed(bar, range(2), 5, every=1)
    last = f.getvalue().split("\r")[-1]
    assert "100%" in last
    assert "ep 2/2 done: CDR 0.200" in last  # episode 2's CDR, not episode 1's
    assert "epsilon 0.5" in last


def test_bar_shows_the_finished_episode_by_its_number() -> None:
    s = make_settings(run__episodes=3, run__steps=4)
    f = Tty()
    with Bar(s, file=f) as bar:
        feed(bar, range(2), 4)
        bar(Progress(2, 2, 10, {"episode": 1, "cdr": 0.2, "ee_bits_per_joule": 2000.0}))
        drawn = f.getvalue().split("\r")[-1]
    assert "ep 3/3" in drawn and "ep 2: CDR 0.200" in drawn


def test_resumed_bar_ends_at_100_percent() -> None:
    s = make_settings(run__episodes=10, run__steps=5)
    f = Tty()
    with Bar(s, file=f, first_episode=8) as bar:
        feed(bar, range(8, 10), 5, every=1)
    assert "100%" in f.getvalue().split("\r")[-1]


def test_the_first_estimate_says_what_it_was_measured_on() -> None:
    # Learning begins at the 8th tick (agent.batch_size), in episode 2 of 5 ticks: the
    # estimate is made from the ticks since, on this machine, and says so.
    s = make_settings(run__episodes=6, run__steps=5, agent__batch_size=8)
    f = io.StringIO()
    with Bar(s, file=f) as bar:
        feed(bar, range(6), 5, every=1)
    [msg] = [x for x in f.getvalue().splitlines() if x.startswith("about ")]
    assert msg.endswith("more from now (measured on this machine, as loaded as it is now, "
                        "over episodes 2-3, from where learning began)"), msg


def test_no_bar_is_drawn_before_the_first_tick() -> None:
    f = Tty()
    with Bar(make_settings(), file=f):
        pass
    assert f.getvalue() == ""


def test_plain_line_waits_for_the_learning_figures() -> None:
    # zuav up: an episode's line and its learning record come separately, either first
    s = make_settings(run__episodes=3, run__steps=4)
    f = io.StringIO()
    bar = Bar(s, file=f)
    with bar:
        bar(Progress(0, 4, 4, {"episode": 0, "cdr": 0.5, "ee_bits_per_joule": 10.0}))
        assert f.getvalue() == ""
        bar.learning(learning_line(0, {0: {"epsilon": 0.9}}))
        bar.learning(learning_line(1, {0: {"epsilon": 0.8}}))
        bar(Progress(1, 4, 8, {"episode": 1, "cdr": 0.25, "ee_bits_per_joule": 10.0}))
        bar(Progress(2, 4, 12, {"episode": 2, "cdr": 0.125, "ee_bits_per_joule": 10.0}))
    bar.finish()
    lines = f.getvalue().splitlines()
    assert [x.split(":")[0] for x in lines] == ["episode 1/3", "episode 2/3", "episode 3/3"]
    assert "epsilon 0.9" in lines[0] and "epsilon 0.8" in lines[1]
    assert "CDR 0.125" in lines[2]


def test_collector_writes_in_order_once_and_flushes_partial_records() -> None:
    got: list[dict] = []
    c = Collector(3, got.append)
    c.add(0, 1, {"epsilon": 1.0})
    c.add(0, 0, {"epsilon": 1.0})
    assert got == []
    c.add(1, 0, {"epsilon": 0.5})
    c.add(1, 1, {"epsilon": 0.5})
    c.add(1, 2, {"epsilon": 0.5})  # episode 1 complete: 0 goes out first, short of UAV 2
    assert [x["episode"] for x in got] == [0, 1]
    assert [u["uav"] for u in got[0]["uavs"]] == [0, 1]
    c.add(0, 2, {"epsilon": 1.0})  # too late: written already
    c.absent.add(2)  # given up
    c.add(2, 0, {"epsilon": 0.1})
    c.add(2, 1, {"epsilon": 0.1})
    assert [x["episode"] for x in got] == [0, 1, 2]
    c.add(3, 0, {})
    c.flush()
    assert [x["episode"] for x in got] == [0, 1, 2, 3]


def test_learning_line_keeps_only_the_learners_figures() -> None:
    line = learning_line(4, {1: {"epsilon": 0.5, "bytes_sent": 10, "loss_mean": 2.0},
                             0: {"epsilon": 0.25, "stale_obs": 1}})
    assert line == {"episode": 4, "fleet": {"loss_mean": 2.0, "epsilon": 0.375},
                    "uavs": [{"uav": 0, "epsilon": 0.25},
                             {"uav": 1, "loss_mean": 2.0, "epsilon": 0.5}]}


# -- --tensorboard -------------------------------------------------------------------

def read_scalars(directory: Path) -> dict[str, list[tuple[int, float]]]:
    """Every scalar of the event files in `directory`, read back with the protobuf
    messages tensorboardX ships (a TFRecord: length, crc, data, crc)."""
    from tensorboardX.proto.event_pb2 import Event

    out: dict[str, list[tuple[int, float]]] = {}
    files = sorted(directory.glob("events.out.tfevents.*"))
    assert files, f"no event file in {directory}"
    for f in files:
        data = f.read_bytes()
        pos = 0
        while pos < len(data):
            (n,) = struct.unpack("<Q", data[pos:pos + 8])
            ev = Event.FromString(data[pos + 12:pos + 12 + n])
            pos += 12 + n + 4
            for v in ev.summary.value:
                out.setdefault(v.tag, []).append((ev.step, v.simple_value))
    return out


def test_tensorboard_scalars_read_back(tmp_path: Path) -> None:
    tb = tmp_path / "tb"
    r = invoke("sim", "--out", str(tmp_path / "r"), "--quiet", *SMALL,
               "--tensorboard", str(tb))
    assert r.exit_code == 0, r.output
    scalars = read_scalars(tb)
    episodes = jsonl(tmp_path / "r" / "episodes.jsonl")
    learning = jsonl(tmp_path / "r" / "learning.jsonl")
    assert [s for s, _ in scalars["episode/cdr"]] == [1, 2]  # counted from 1, as printed
    for (_, v), line in zip(scalars["episode/cdr"], episodes, strict=True):
        assert v == pytest.approx(line["cdr"], rel=1e-6)
    for (_, v), line in zip(scalars["episode/cdr_last"], episodes, strict=True):
        assert v == pytest.approx(line["cdr_last"], rel=1e-6)
    assert [v for _, v in scalars["fleet/epsilon"]] == pytest.approx(
        [x["fleet"]["epsilon"] for x in learning])
    assert [v for _, v in scalars["uav1/reward_sum"]] == pytest.approx(
        [x["uavs"][1]["reward_sum"] for x in learning], rel=1e-6)
    assert Settings.load(tmp_path / "r" / "config.toml").run.tensorboard == str(tb)


def test_a_run_failing_before_its_first_episode_leaves_no_event_file(tmp_path: Path) -> None:
    from zuav.config import Settings as S
    from zuav.run.runlog import RunDir

    s = S()
    s.run.tensorboard = str(tmp_path / "tb")
    with pytest.raises(RuntimeError), RunDir.create(tmp_path / "r", s.validate(), "r1"):
        raise RuntimeError("failed at start")
    assert not list((tmp_path / "tb").glob("events.out.tfevents.*"))


def test_tensorboard_without_tensorboardx_is_one_line(monkeypatch, tmp_path: Path) -> None:
    import zuav.run.tensorboard

    monkeypatch.setattr(zuav.run.tensorboard, "available", lambda: False)
    r = invoke("sim", "--out", str(tmp_path / "r"), *SMALL, "--tensorboard", str(tmp_path))
    assert r.exit_code == 2
    assert r.stderr.strip() == ("zuav: error: run.tensorboard needs tensorboardX: "
                                "pip install 'zuav[tensorboard]'")
    assert not (tmp_path / "r").exists()


@pytest.mark.parametrize("option", ["--port", "--env-port"])
def test_a_taken_port_is_one_line_before_anything_starts(tmp_path: Path, option: str) -> None:
    # Another program listens on the port (on every address): before, the launcher took
    # its answer for the router's, the router failed to bind, and the run went on
    # without it, exit code 0.
    import socket

    with socket.socket() as taken:
        taken.bind(("0.0.0.0", 0))
        taken.listen()
        port = taken.getsockname()[1]
        r = invoke("up", "--out", str(tmp_path / "r"), *SMALL, option, str(port))
    assert r.exit_code == 2
    assert r.stderr.strip() == (f"zuav: error: {option} {port}: another process listens "
                                f"there (127.0.0.1); give another, or leave {option} out "
                                "for a free one")
    assert not (tmp_path / "r").exists()


# -- --threads -----------------------------------------------------------------------

def test_threads_are_a_setting_recorded_in_config_toml(tmp_path: Path) -> None:
    import torch

    before = torch.get_num_threads()
    try:
        r = invoke("sim", "--out", str(tmp_path / "r"), "--quiet", *SMALL, "--threads", "2")
        assert r.exit_code == 0, r.output
        assert torch.get_num_threads() == 2
    finally:
        torch.set_num_threads(before)
    assert Settings.load(tmp_path / "r" / "config.toml").run.threads == 2
    assert Settings().run.threads == 1
    r = invoke("config", "--threads", "0")
    assert r.exit_code == 2 and "--threads" in r.stderr


# -- --help --------------------------------------------------------------------------

def test_help_lists_the_users_commands_first_and_the_node_commands_apart() -> None:
    out = invoke("--help").output
    commands = out[out.index("Commands:"):]
    nodes = out.index("Node commands")
    for name in ("up", "sim", "eval", "report", "inspect", "config"):
        assert out.index(f"  {name} ") < nodes
    for name in ("agent", "env", "router", "supervisor"):
        assert out.index(f"  {name} ") > nodes
    assert commands.index("  up ") < commands.index("  sim ")
    assert "  zygote " not in out  # the supervisor starts it, never a user


@pytest.mark.parametrize("option, default", [
    ("--uavs", "10"), ("--episodes", "250"), ("--steps", "1500"), ("--approach", "dacemad"),
    ("--scenario", "city"), ("--seed", "0"), ("--threads", "1")])
def test_help_shows_each_options_default(option: str, default: str) -> None:
    for command in ("sim", "up"):
        out = " ".join(invoke(command, "--help").output.split())
        start = out.index(option + " ", out.index("Options:"))
        assert f"[default: {default}]" in out[start:out.index(" --", start + 2)]


def test_eval_error_comes_without_a_bar(sim_run, tmp_path: Path) -> None:
    import shutil

    r = invoke("eval", str(tmp_path / "missing"))
    assert r.exit_code == 2
    assert r.stderr.startswith("zuav: error:") and len(r.stderr.splitlines()) == 1
    run = tmp_path / "run"
    shutil.copytree(sim_run[0], run)
    shutil.rmtree(run / "policies")
    r = invoke("eval", str(run), "--episodes", "1")
    assert r.exit_code == 2
    assert r.stderr.splitlines() == [r.stderr.strip()]  # the error alone, no bar before it
    assert "`zuav sim` or `zuav up`" in r.stderr


# -- input that used to be ignored or misreported -------------------------------------

def test_sumo_routes_without_a_network_is_an_error(tmp_path: Path) -> None:
    routes = tmp_path / "r.rou.xml"
    routes.write_text("<routes/>")
    r = invoke("sim", "--out", str(tmp_path / "r"), "--sumo-routes", str(routes))
    assert r.exit_code == 2
    assert "--sumo-routes" in r.stderr and "--sumo-net" in r.stderr
    assert len(r.stderr.splitlines()) == 1 and not (tmp_path / "r").exists()


@pytest.mark.parametrize("key", ["width", "height"])
def test_area_with_the_city_is_an_error(tmp_path: Path, key: str) -> None:
    r = invoke("sim", "--out", str(tmp_path / "r"), "--set", f"world.{key}=-5")
    assert r.exit_code == 2
    assert r.stderr.startswith(f"zuav: error: world.{key} is the scenario's own area")
    assert not (tmp_path / "r").exists()


def test_a_city_runs_config_toml_still_loads(tmp_path: Path) -> None:
    # the area a run wrote (the network's) is accepted back
    r = invoke("config", "--no-comments")
    assert r.exit_code == 0
    (tmp_path / "c.toml").write_text(r.output)
    assert invoke("config", "--config", str(tmp_path / "c.toml")).exit_code == 0


# -- the report: identical curves, the UAV colours ------------------------------------

@pytest.fixture(scope="module")
def twin_runs(tmp_path_factory: pytest.TempPathFactory) -> list[Path]:
    """Two runs of the same seed and settings (identical curves) and one other."""
    base = tmp_path_factory.mktemp("twins")
    out = []
    for name, seed in (("a", "3"), ("b", "3"), ("c", "4")):
        r = invoke("sim", "--out", str(base / name), "--quiet", *SMALL, "--seed", seed)
        assert r.exit_code == 0, r.output
        out.append(base / name)
    return out


def captured(monkeypatch) -> list:
    from zuav.report import figures as report_figures

    figures: list = []
    monkeypatch.setattr(report_figures, "_save", lambda fig, path: figures.append(fig) or path)
    return figures


def test_report_tells_identical_curves_apart(twin_runs, monkeypatch, tmp_path) -> None:
    from zuav import report

    runs, left_out = report.load_runs(twin_runs)
    assert left_out == []
    assert report.identical_to(runs, "cdr") == [None, 0, None]
    figures = captured(monkeypatch)
    report.curve_figure(runs, "cdr", tmp_path / "cdr.png")
    ax = figures[0].axes[0]
    labels = [t.get_text() for t in ax.get_legend().get_texts()]
    assert labels[1] == f"{runs[1].label} (the same as {runs[0].label})"
    bold = [ln for ln in ax.get_lines() if ln.get_label() in labels]
    assert bold[0].get_linestyle() != bold[1].get_linestyle()  # not hidden behind it
    assert bold[2].get_linestyle() == bold[0].get_linestyle()


def test_trajectory_figure_has_a_legend_of_the_uav_colours(twin_runs, monkeypatch,
                                                           tmp_path) -> None:
    from zuav import report

    run = report.load_run(twin_runs[0])
    figures = captured(monkeypatch)
    report.trajectory_figure(run, [1, 2], tmp_path / "t.png")
    (legend,) = figures[0].legends
    assert [t.get_text() for t in legend.get_texts()] == ["UAV 0", "UAV 1"]
    colours = report._colours(2)
    assert [h.get_color() for h in legend.legend_handles] == colours


def test_reproduce_help_describes_every_option_and_its_default() -> None:
    import subprocess
    import sys

    script = Path(__file__).resolve().parents[1] / "scripts" / "reproduce.py"
    out = subprocess.run([sys.executable, str(script), "--help"], capture_output=True,
                         text=True, timeout=120, check=True).stdout
    text = " ".join(out.split())
    assert "Scales (`--scale`):" in out
    for option in ("--scale", "--out", "--seeds", "--approaches", "--scenarios", "--jobs",
                   "--fresh"):
        start = text.index(option + " ", text.index("options:"))
        assert "(default: " in text[start:text.find(" --", start + 2)], option


def test_last_learning_figures_after_the_bar_closed_go_below_it() -> None:
    # zuav up: the last episode's learning record comes after the bar is done
    s = make_settings(run__episodes=1, run__steps=4)
    f = Tty()
    bar = Bar(s, file=f)
    with bar:
        bar(Progress(0, 4, 4, {"episode": 0, "cdr": 0.5, "ee_bits_per_joule": 10.0}))
    drawn = f.getvalue()
    assert drawn.endswith("\n")
    bar.learning(learning_line(0, {0: {"epsilon": 0.9}}))
    bar.finish()
    assert f.getvalue() == drawn + "ep 1/1: epsilon 0.9\n"


def test_a_resumed_run_keeps_the_learning_lines_up_to_its_resume_point(sim_run,
                                                                        tmp_path) -> None:
    import shutil

    from zuav.run.resume import truncate_to
    from zuav.run.runlog import read_learning

    run = tmp_path / "run"
    shutil.copytree(sim_run[0], run)
    with open(run / "learning.jsonl", "a") as f:
        f.write('{"episode": 2, "fle')  # a writer killed mid-line
    truncate_to(run, 0)
    assert [x["episode"] for x in read_learning(run)] == [0]
    assert [x["episode"] for x in jsonl(run / "episodes.jsonl")] == [0]


def test_joining_says_each_agent_count_once(capsys) -> None:
    from zuav.progress import Joining

    join = Joining(make_settings(world__uavs=2, scenario__name="city"))
    members: set = set()
    for m in [("env", None), ("agent", 0), ("agent", 1)]:
        members.add(m)
        join(m[0], members)
    members.discard(("agent", 1))
    members.add(("agent", 1))  # a restarted agent: no second "2/2"
    join("agent", members)
    assert capsys.readouterr().err.splitlines() == [
        "the env joined; SUMO warms up 600 s of traffic before each episode's first tick",
        "agents joined: 1/2", "agents joined: 2/2"]


def test_ctrl_c_before_a_run_starts_is_130_in_one_line(monkeypatch, tmp_path) -> None:
    import zuav.scenarios

    def interrupted(settings):
        raise KeyboardInterrupt

    monkeypatch.setattr(zuav.scenarios, "build_user_source", interrupted)
    r = invoke("sim", "--out", str(tmp_path / "r"), *SMALL)
    assert r.exit_code == 130
    assert r.stderr.endswith("zuav: interrupted\n") and "Aborted" not in r.stderr
    assert not (tmp_path / "r").exists()


# -- a script beside a clone ---------------------------------------------------------

def test_a_script_beside_a_clone_named_zuav_works(tmp_path: Path) -> None:
    # `import zuav` from a script whose folder holds the clone (named zuav, no
    # __init__.py at its root) finds that folder as a namespace package before a
    # setuptools editable install's finder; zuav's modules then failed with "cannot
    # import name '__version__' from 'zuav' (unknown location)".
    import subprocess
    import sys

    from setuptools.command.editable_wheel import _finder_template

    repo = Path(__file__).resolve().parents[1]
    (tmp_path / "site").mkdir()
    (tmp_path / "site" / "zuav_test_finder.py").write_text(
        _finder_template("zuav_test_finder", {"zuav": str(repo / "zuav")}, {}))
    beside = tmp_path / "work"
    beside.mkdir()
    (beside / "zuav").symlink_to(repo, target_is_directory=True)
    (beside / "mine.py").write_text(
        "from zuav.run.recording import Recorder\n"
        "from zuav.cli import cli\n"
        "from zuav.version import __version__\n"
        "print('ok', __version__, Recorder.__module__)\n")
    boot = ("import runpy, sys\n"
            "sys.meta_path[:] = [f for f in sys.meta_path\n"
            "                    if 'zuav' not in getattr(f, '__module__', '')]\n"
            f"sys.path[:0] = [{str(beside)!r}, {str(tmp_path / 'site')!r}]\n"
            "import zuav_test_finder; zuav_test_finder.install()\n"
            f"runpy.run_path({str(beside / 'mine.py')!r}, run_name='__main__')\n")
    env = {k: v for k, v in os.environ.items() if k != "PYTHONPATH"}
    r = subprocess.run([sys.executable, "-c", boot], cwd=beside, env=env,
                       capture_output=True, text=True, timeout=120)
    assert r.returncode == 0, r.stderr[-2000:]
    assert r.stdout.split()[:2] == ["ok", "0.1.0"]


def test_a_zuav_folder_in_the_working_directory_does_not_run_as_the_children(
        tmp_path: Path) -> None:
    # `python -m zuav` puts the working directory first on the path: started in a
    # folder that holds a `zuav` package (an older checkout, say), every process of the
    # run was that folder's code ("the router exited with code 3 before listening").
    other = tmp_path / "zuav"
    other.mkdir()
    (other / "__init__.py").write_text("")
    (other / "__main__.py").write_text("print('the other zuav')\nraise SystemExit(3)\n")
    env = {k: v for k, v in os.environ.items() if k not in ("PYTHONPATH", "PYTHONSAFEPATH")}
    r = subprocess.run([sys.executable, "-P", "-m", "zuav", "up", "--out", "r",
                        "--port", str(free_port()), "--quiet", "--uavs", "2", "--greedy",
                        "--episodes", "1", "--steps", "3", "--scenario", "clusters"],
                       cwd=tmp_path, env=env, capture_output=True, text=True, timeout=300)
    assert r.returncode == 0, r.stderr[-3000:]
    assert "the other zuav" not in r.stdout + r.stderr
    assert json.loads((tmp_path / "r" / "run.json").read_text())["status"] == "complete"


def test_a_child_runs_the_checkout_its_parent_runs(monkeypatch, tmp_path: Path) -> None:
    # A checkout run as `python -m zuav` (not the installed zuav): its children import
    # that checkout, put first on their path, and never the working directory's.
    from zuav import spawn

    monkeypatch.setattr(spawn, "_home", lambda: tmp_path)
    env = spawn.environment({"PYTHONPATH": f"/elsewhere{os.pathsep}{tmp_path}", "X": "1"})
    assert env["PYTHONSAFEPATH"] == "1" and env["X"] == "1"
    assert env["PYTHONPATH"].split(os.pathsep) == [str(tmp_path), "/elsewhere"]
    import site
    monkeypatch.setattr(spawn, "_home", lambda: Path(site.getsitepackages()[0]).resolve())
    assert "PYTHONPATH" not in spawn.environment({})


# -- the limits on open files (`ulimit -n`) and threads (`ulimit -u`) -----------------

def _limited(soft: int, hard: int | None = None) -> Callable[[], None]:
    import resource

    def apply() -> None:
        _, h = resource.getrlimit(resource.RLIMIT_NOFILE)
        resource.setrlimit(resource.RLIMIT_NOFILE, (soft, h if hard is None else hard))
    return apply


def test_a_fleet_the_open_file_limit_cannot_hold_is_one_line(tmp_path: Path) -> None:
    # The env holds a link per agent: 60 agents need some 85 open files there. Before,
    # under `ulimit -n 64` the env failed with a traceback in an import, and the run
    # directory was left behind, failed.
    r = subprocess.run([sys.executable, "-m", "zuav", "up", "--out", str(tmp_path / "r"),
                        "--uavs", "60", "--greedy", "--episodes", "1", "--steps", "2"],
                       capture_output=True, text=True, preexec_fn=_limited(64, 64),
                       timeout=120)
    assert r.returncode == 2
    assert r.stderr.strip() == (
        "zuav: error: 60 agents need about 124 open files in the env (a link to each), "
        "and this shell allows 64 (`ulimit -n`; hard limit 64): raise the limit, or run "
        "some of the agents on another host (deploy/README.md)")
    assert not (tmp_path / "r").exists()


def test_a_low_soft_open_file_limit_is_raised_and_the_run_goes(tmp_path: Path) -> None:
    # A shell's soft limit of 24 files, the hard one above it: before, even a run of two
    # agents failed (the supervisor, on its next file). Each zuav process raises its own
    # soft limit, as far as the hard one.
    import resource

    _, hard = resource.getrlimit(resource.RLIMIT_NOFILE)
    if hard != resource.RLIM_INFINITY and hard < 256:
        pytest.skip(f"the hard open-file limit here is {hard}")
    raised = subprocess.run([sys.executable, "-c", "import resource, zuav.limits as l; "
                             "l.raise_limits(); "
                             "print(resource.getrlimit(resource.RLIMIT_NOFILE)[0])"],
                            capture_output=True, text=True, preexec_fn=_limited(24),
                            timeout=60, check=True)
    assert int(raised.stdout) == min(hard, limits.OPEN_FILES_CAP)
    r = subprocess.run([sys.executable, "-m", "zuav", "up", "--out", str(tmp_path / "r"),
                        "--port", str(free_port()), "--quiet", "--uavs", "2", "--greedy",
                        "--episodes", "1", "--steps", "3", "--scenario", "clusters"],
                       capture_output=True, text=True, preexec_fn=_limited(24), timeout=300)
    assert r.returncode == 0, r.stderr[-3000:]
    assert json.loads((tmp_path / "r" / "run.json").read_text())["status"] == "complete"


def _address_space(soft: int, hard: int | None = None) -> Callable[[], None]:
    import resource

    def apply() -> None:
        _, h = resource.getrlimit(resource.RLIMIT_AS)
        resource.setrlimit(resource.RLIMIT_AS, (soft, h if hard is None else hard))
    return apply


@pytest.mark.parametrize("command", ["up", "sim"])
def test_an_address_space_limit_below_a_runs_process_is_one_line(tmp_path: Path,
                                                                  command: str) -> None:
    # `ulimit -v 800000` (a shared login node's habit): before, the env aborted in Zenoh
    # ("memory allocation of 1 bytes failed") and the run failed on "exit code -6", or
    # `zuav sim`'s recorder failed with pages of allocation errors.
    limit = 800_000 * 1024
    r = subprocess.run([sys.executable, "-m", "zuav", command, "--out", str(tmp_path / "r"),
                        "--uavs", "2", "--greedy", "--episodes", "1", "--steps", "3",
                        "--scenario", "clusters"],
                       capture_output=True, text=True, timeout=120,
                       preexec_fn=_address_space(limit, limit))
    assert r.returncode == 2, r.stderr[-2000:]
    assert r.stderr.strip() == (
        "zuav: error: a run's process reserves up to about 1.4 GiB of virtual memory "
        "(torch, Zenoh's and the recorder's threads), and this shell allows 781 MiB a "
        "process (`ulimit -v`; hard limit 800000 KiB): raise it to 2.0 GiB or more "
        "(`ulimit -v unlimited`)")
    assert not (tmp_path / "r").exists()


def test_a_low_soft_address_space_limit_is_raised_and_the_run_goes(tmp_path: Path) -> None:
    # The same soft limit under a higher hard one: before, the env aborted all the same.
    import resource

    if resource.getrlimit(resource.RLIMIT_AS)[1] != resource.RLIM_INFINITY:
        pytest.skip("the hard address-space limit here is not unlimited")
    r = subprocess.run([sys.executable, "-m", "zuav", "up", "--out", str(tmp_path / "r"),
                        "--port", str(free_port()), "--quiet", "--uavs", "2", "--greedy",
                        "--episodes", "1", "--steps", "3", "--scenario", "clusters"],
                       capture_output=True, text=True, timeout=300,
                       preexec_fn=_address_space(800_000 * 1024))
    assert r.returncode == 0, r.stderr[-3000:]
    assert json.loads((tmp_path / "r" / "run.json").read_text())["status"] == "complete"


def test_a_fleet_past_the_users_thread_limit_is_one_line(monkeypatch, tmp_path: Path) -> None:
    # As a user other than root under `ulimit -u 150`, ten agents (about 200 threads in
    # all) made Zenoh's runtime panic ("OS can't spawn worker thread") in every process,
    # a page of tracebacks. Root is not held to the limit, so it is faked here.
    import resource

    real = resource.getrlimit

    def getrlimit(which: int) -> tuple[int, int]:
        return (250, 250) if which == resource.RLIMIT_NPROC else real(which)

    monkeypatch.setattr(limits.resource, "getrlimit", getrlimit)
    monkeypatch.setattr(limits.resource, "setrlimit", lambda *a: None)
    monkeypatch.setattr(limits, "_exempt", lambda: False)
    monkeypatch.setattr(limits, "_tasks_of_this_user", lambda: 4)
    r = invoke("up", "--out", str(tmp_path / "r"), *SMALL, "--uavs", "10")
    assert r.exit_code == 2
    assert r.stderr.strip() == (
        "zuav: error: 10 agents and the run's other processes need about 260 threads, and "
        "this user may start 246 more (`ulimit -u` 250, hard limit 250, counts threads; 4 "
        "held now): raise the limit, or run some of the agents on another host "
        "(deploy/README.md)")
    assert not (tmp_path / "r").exists()
    # The agents that run here are what counts: with 8 of the 10 on another host, the
    # same limit holds this host's 2.
    assert limits.check_fleet(10, local=2) is None


def test_a_fleet_larger_than_this_hosts_memory_is_one_line(tmp_path: Path) -> None:
    # Without a check, such a fleet brought the OOM killer, which ended processes of the
    # run one after another while the supervisor restarted them. No host here has the
    # 62 GiB that 1000 learning agents need (read from /proc/meminfo itself).
    if (limits.available_memory() or 0) > limits.memory_needed(1000):
        pytest.skip("this host has the memory of 1000 agents")
    r = subprocess.run([sys.executable, "-m", "zuav", "up", "--out", str(tmp_path / "r"),
                        "--uavs", "1000", "--episodes", "1", "--steps", "2"],
                       capture_output=True, text=True, timeout=120)
    assert r.returncode == 2, r.stderr[-2000:]
    assert r.stderr.count("\n") == 1
    assert r.stderr.startswith("zuav: error: 1000 agents and the run's other processes need "
                               "about 63.0 GiB of memory on this host (about 64 MiB an agent)")
    assert "some of the agents on another host" in r.stderr
    assert not (tmp_path / "r").exists()


def test_a_containers_memory_limit_counts_for_the_fleet(monkeypatch, tmp_path: Path) -> None:
    # `docker run --memory 2g`: the host's MemAvailable is not what the run may take.
    group = tmp_path / "cg" / "docker" / "abc"
    group.mkdir(parents=True)
    (group / "memory.max").write_text(f"{2 << 30}\n")
    (group / "memory.current").write_text(f"{512 << 20}\n")
    (tmp_path / "cg" / "docker" / "memory.max").write_text("max\n")  # no limit above
    (tmp_path / "cg" / "docker" / "memory.current").write_text("1\n")
    (tmp_path / "self").write_text("0::/docker/abc\n")
    monkeypatch.setattr(limits, "CGROUPS", str(tmp_path / "cg"))
    monkeypatch.setattr(limits, "OWN_CGROUP", str(tmp_path / "self"))
    assert limits.available_memory() == (2 << 30) - (512 << 20)
    assert limits.check_fleet(16, torch=False) is None  # 0.8 GiB
    line = limits.check_fleet(20)
    assert line is not None and "about 1.8 GiB" in line and "it has 1.5 GiB available" in line
    v1 = tmp_path / "cg" / "memory" / "job"
    v1.mkdir(parents=True)
    (v1 / "memory.limit_in_bytes").write_text(f"{1 << 30}\n")
    (v1 / "memory.usage_in_bytes").write_text("0\n")
    (tmp_path / "self").write_text("4:memory:/job\n0::/\n")
    assert limits.available_memory() == 1 << 30


def test_the_threads_this_user_holds_are_counted() -> None:
    import threading

    before = limits._tasks_of_this_user()
    gate = threading.Event()
    extra = [threading.Thread(target=gate.wait) for _ in range(20)]
    for t in extra:
        t.start()
    try:
        assert limits._tasks_of_this_user() >= before + 20
    finally:
        gate.set()
        for t in extra:
            t.join()
