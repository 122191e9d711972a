"""The referee where a user meets it: real `fleet run`s whose judgement every reader gives alike — the
summary, --json, the exit status, `fleet bag info` and the sweep rows — for a brain that claims
success without achieving it, a task that fails, the task tutorial's task as written, and the two built-in
tasks VRX's first two are, completed by `paper` and `pid`."""

from __future__ import annotations

import csv
import json
import re
import subprocess
from pathlib import Path

import pytest

from fleet.net.transport import free_port
from fleet.run.inprocess import MemorySink, run_inprocess
from fleet.run.loading import load
from fleet.logs.outcome import summarise
from tests.brains import (BROKEN_TASK, BROKEN_TASK_SCENARIO, DOCK_AT_PORT as DOCK, LIAR, MISSION_OF_LIARS as MISSION,
                          page_blocks, write_module)
from tests.wire import FLEET

pytestmark = pytest.mark.slow  # real fleets of processes



def fleet(*args: str, cwd: Path, timeout: float = 300) -> subprocess.CompletedProcess:
    return subprocess.run([*FLEET, *args], cwd=cwd, capture_output=True, text=True, timeout=timeout)


def readers(folder: Path, scenario: str) -> dict:
    """One scenario's judgement as each reader gives it: the text summary, --json, bag info, a sweep row."""
    text = fleet("run", scenario, "--port", str(free_port()), "--runs", "runs", "--no-progress", cwd=folder)
    js = fleet("run", scenario, "--json", "--port", str(free_port()), "--runs", "runs", cwd=folder)
    summary = json.loads(js.stdout)
    info = json.loads(fleet("bag", "info", "--json", summary["log"], cwd=folder).stdout)
    sweep = fleet("sweep", scenario, "--out", "sweep", "--jobs", "1", "--no-progress", cwd=folder)
    assert sweep.returncode == 0, sweep.stderr
    with (folder / "sweep" / "results.csv").open() as f:
        (row,) = list(csv.DictReader(f))
    headline = re.search(r"— (goal met|goal not met)", text.stdout)
    return {"text": (text.returncode, headline and headline.group(1)), "json": (js.returncode, summary),
            "info": info, "row": row}


@pytest.mark.parametrize("scenario", [DOCK.format(brain="liar:Liar"), MISSION])
def test_a_brain_that_claims_success_without_moving_fails_in_every_reader(tmp_path, scenario):
    write_module(tmp_path, "liar", LIAR)
    (tmp_path / "s.toml").write_text(scenario)
    r = readers(tmp_path, "s.toml")
    code, summary = r["json"]
    assert r["text"] == (1, "goal not met") and code == 1
    assert summary["ok"] is False and summary["figures"]["docked"] == []
    assert all(t["outcome"] == "announced docked, not latched" for t in summary["timeline"]
               if t["vessel"] in ("A" if "port" in scenario else "BC"))
    assert (r["info"]["goal_met"], r["info"]["figures"]["docked"], r["info"]["mission_complete"]) == (False, [], False)
    assert "latched" not in r["info"]["events"]
    assert (r["row"]["ok"], r["row"]["task"]) == ("False", summary["kind"]) and r["row"]["figures"].startswith("{")


def test_a_task_that_raises_ends_the_run_with_exit_1_and_a_complete_log(tmp_path):
    write_module(tmp_path, "broken", BROKEN_TASK)
    (tmp_path / "s.toml").write_text(BROKEN_TASK_SCENARIO)
    proc = fleet("run", "s.toml", "--json", "--port", str(free_port()), "--runs", "runs", cwd=tmp_path)
    assert proc.returncode == 1, proc.stderr
    summary = json.loads(proc.stdout)
    assert not summary["ok"] and summary["task_error"] == "ZeroDivisionError: the referee divided by zero"
    info = json.loads(fleet("bag", "info", "--json", summary["log"], cwd=tmp_path).stdout)
    assert not info["truncated"] and info["events"]["task_error"] == 1 and info["goal_met"] is False


def test_the_tutorials_task_runs_as_written_in_an_empty_folder(tmp_path):
    task, scenario = page_blocks("docs/tutorials/task.md", "## A task and its scenario")
    (tmp_path / "reach.py").write_text(task)
    (tmp_path / "reach.toml").write_text(scenario)
    proc = fleet("run", "reach.toml", "--json", "--port", str(free_port()), cwd=tmp_path)
    assert proc.returncode == 0, proc.stderr
    summary = json.loads(proc.stdout)
    assert summary["ok"] and summary["kind"] == "reach:Reach" and summary["figures"]["reached_s"] > 5.0
    info = json.loads(fleet("bag", "info", "--json", summary["log"], cwd=tmp_path).stdout)
    assert (info["task"], info["goal_met"], info["figures"]) == ("reach:Reach", True, summary["figures"])
    assert info["task_record"] == {"name": "reach:Reach", "source": f"module {tmp_path / 'reach.py'}", "package": None,
                                   "version": None, "params": {"point": [8.0, 3.0], "radius": 1.0, "speed": 0.05}}
    text = fleet("bag", "info", summary["log"], cwd=tmp_path).stdout
    assert f"reach:Reach (module {tmp_path / 'reach.py'}): goal met" in text


@pytest.mark.parametrize("brain", ["paper", "pid"])
@pytest.mark.parametrize("scenario", ["station-keeping", "waypoints"])
def test_paper_and_pid_complete_the_station_keeping_and_waypoints_tasks(scenario, brain):
    sc = load(scenario, sets=(f'brain="{brain}"',)).scenario
    sink = MemorySink()
    result = run_inprocess(sc, sink=sink)
    summary = summarise(sc, ((k, p) for k, p, _ in sink.messages))
    assert result.reason == "goal met" and summary.ok and summary.collisions == 0
    f = summary.figures
    if scenario == "station-keeping":
        assert f["fraction_inside"] == 1.0 and f["max_position_error_m"] <= 0.5 and f["time_to_arrive_s"] < 60
    else:
        assert (f["passed"], f["missed"], len(f["leg_time_s"])) == (4, 0, 4) and max(f["cross_track_rms_m"]) < 1.0
