"""scripts/reproduce.py at its smoke scale: trains, evaluates, reports, and resumes."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pytest

SCRIPT = Path(__file__).resolve().parents[1] / "scripts" / "reproduce.py"

pytestmark = pytest.mark.slow


def reproduce(out: Path, *args: str) -> subprocess.CompletedProcess[str]:
    return subprocess.run(
        [sys.executable, str(SCRIPT), "--scale", "smoke", "--out", str(out),
         "--scenarios", "clusters", "--approaches", "dacemad,maddpg", "--jobs", "2", *args],
        capture_output=True, text=True, timeout=600)


def test_reproduce_trains_evaluates_reports_and_resumes(tmp_path: Path) -> None:
    out = tmp_path / "repro"
    r = reproduce(out)
    assert r.returncode == 0, r.stdout + r.stderr
    for name in ("clusters-dacemad-s0", "clusters-maddpg-s0"):
        run = out / "runs" / name
        assert json.loads((run / "run.json").read_text())["status"] == "complete"
        assert len((run / "episodes.jsonl").read_text().splitlines()) == 2
        assert len((run / "eval" / "episodes.jsonl").read_text().splitlines()) == 1
    table = (out / "report" / "report.md").read_text()
    assert "| DACEMAD-DDQN | clusters |" in table and "| MADDPG | clusters |" in table
    assert (out / "report" / "clusters" / "cdr_episodes.png").stat().st_size > 1000
    assert json.loads((out / "scale.json").read_text())["episodes"] == 2
    # A second call keeps the complete runs (resumable), and reports again.
    before = (out / "runs" / "clusters-dacemad-s0" / "episodes.jsonl").stat().st_mtime_ns
    r = reproduce(out)
    assert r.returncode == 0, r.stdout + r.stderr
    assert (out / "runs" / "clusters-dacemad-s0" / "episodes.jsonl").stat().st_mtime_ns == before


def test_reproduce_refuses_an_unknown_approach(tmp_path: Path) -> None:
    r = subprocess.run([sys.executable, str(SCRIPT), "--approaches", "dqn", "--out",
                        str(tmp_path)], capture_output=True, text=True, timeout=60)
    assert r.returncode == 2 and "unknown approach dqn" in r.stderr
    assert not (tmp_path / "runs").exists()
