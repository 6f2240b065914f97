"""The command line: clear output, clear errors, never a traceback."""

from __future__ import annotations

import json
import subprocess
import sys

import pytest


def mentalist(*args: str, timeout: float = 300) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "tui.cli", *args], capture_output=True, text=True, timeout=timeout)


def test_worlds_lists_waypoints():
    out = mentalist("worlds")
    assert out.returncode == 0
    assert "bookstore" in out.stdout and "small_house" in out.stdout
    assert "wellness" in out.stdout and "front_door" in out.stdout
    data = json.loads(mentalist("worlds", "--json").stdout)
    assert {w["world"] for w in data} >= {"bookstore", "small_house"}


def test_goto_reports_as_json():
    out = mentalist("goto", "small_house", "table", "--seed", "2", "--json")
    assert out.returncode == 0, out.stderr
    r = json.loads(out.stdout)
    assert r["status"] == "SUCCEEDED"
    assert r["sim_time"] > 0 and r["wall_time"] > 0 and r["real_time_factor"] > 1
    assert r["position_error"] < 0.25 and r["recoveries"] == 0
    assert {"truth", "belief", "odometry", "path_length"} <= set(r)


@pytest.mark.parametrize(
    ("args", "message"),
    [
        (("goto", "moon", "bed"), "unknown world 'moon'"),
        (("goto", "bookstore", "bed"), "unknown waypoint 'bed' in bookstore"),
        (("goto", "bookstore", "cash", "--seed", "x"), "invalid int value"),
    ],
)
def test_bad_arguments_get_one_clear_line(args, message):
    out = mentalist(*args)
    assert out.returncode == 2
    assert message in out.stderr
    assert "Traceback" not in out.stderr
