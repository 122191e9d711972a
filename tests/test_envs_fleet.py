"""Train in process, deploy in the fleet: an episode of the environment driven by a policy has the
truth of a real `fleet run` whose vessels run that policy as their brain ``policy``; a recorded episode
is a log that `fleet bag info` reads."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

import fleet.envs
from fleet.net.transport import free_port
from fleet.run.loading import load
from tests.brains import POLICIES, drive
from tests.logs import log_messages, truths
from tests.wire import FLEET
from vessel_agent.policy import load_policy

pytestmark = pytest.mark.slow  # real fleets of processes


@pytest.mark.parametrize("scenario, controlled, policy, sets", [
    ("paper-docking-mismatch", ["A"], "to_port", ("sim.t_max=60.0",)),  # it latches: the run's goal is met
    ("paper-formation", ["B"], "to_slot", ("sim.t_max=8.0",)),  # A, C and D on the paper's brain
])
def test_an_episode_has_the_truth_of_the_fleet_run_with_the_policy_as_brain(tmp_path, monkeypatch, scenario,
                                                                            controlled, policy, sets):
    (tmp_path / "envpolicies.py").write_text(POLICIES)
    monkeypatch.syspath_prepend(str(tmp_path))
    env = fleet.envs.parallel_env(scenario, controlled, action="wrench", overrides=sets,
                                  record=str(tmp_path / "episode.mcap"))
    steps = drive(env, load_policy(f"envpolicies:{policy}"), seed=1)
    ids = load(scenario).scenario.ids
    brain = [f'--set=vessel[{ids.index(v)}].brain="policy"' for v in controlled]
    params = [f'--set=vessel[{ids.index(v)}].brain_params={{policy="envpolicies:{policy}", action="wrench"}}'
              for v in controlled]
    proc = subprocess.run([*FLEET, "run", scenario, *(f"--set={s}" for s in sets), *brain, *params, "--json",
                           "--port", str(free_port()), "--runs", str(tmp_path / "runs")],
                          capture_output=True, text=True, timeout=300, cwd=tmp_path,
                          env={**os.environ, "PYTHONPATH": str(tmp_path)})
    summary = json.loads(proc.stdout)
    assert summary["brains"] == {v: "policy" if v in controlled else "paper" for v in ids}
    assert truths(log_messages(Path(summary["log"]))) == truths(log_messages(tmp_path / "episode.mcap"))
    assert steps[-1][2][controlled[0]] == summary["ok"] == (scenario == "paper-docking-mismatch")
    info = json.loads(subprocess.run([*FLEET, "bag", "info", "--json", str(tmp_path / "episode.mcap")],
                                     capture_output=True, text=True, timeout=120).stdout)
    assert info["brains"][controlled[0]]["name"] == "env" and not info["truncated"]
    assert info["events"].get("latched", 0) == (1 if summary["ok"] else 0)


def test_the_training_example_writes_a_policy_that_runs_in_the_fleet(tmp_path):
    proc = subprocess.run([sys.executable, "examples/train_docking.py", "--out", str(tmp_path), "--iterations", "1",
                           "--population", "4", "--elite", "2"], capture_output=True, text=True, timeout=300,
                          cwd=Path(__file__).resolve().parents[1])
    assert proc.returncode == 0, proc.stderr
    assert "the episode's truth bit for bit: yes" in proc.stdout
    assert {"docking_policy.py", "learning.csv", "learning.png", "episode.mcap"} <= {p.name for p in tmp_path.iterdir()}


def test_the_training_example_counts_captures_on_held_out_seeds_against_another_policy(tmp_path):
    (tmp_path / "idle.py").write_text("import numpy as np\n\ndef act(observation):\n    return np.zeros(3)\n")
    proc = subprocess.run([sys.executable, "examples/train_docking.py", "--env", "usv_fleet/Docking-Waves-v0",
                           "--out", str(tmp_path / "out"), "--iterations", "1", "--population", "3", "--elite", "2",
                           "--episodes", "2", "--held-out", "2", "--against", str(tmp_path / "idle.py")],
                          capture_output=True, text=True, timeout=300, cwd=Path(__file__).resolve().parents[1])
    assert proc.returncode == 0, proc.stderr
    seeds = "on usv_fleet/Docking-Waves-v0 seeds 1000000..1000001"
    assert "held out: trained: captures" in proc.stdout and f"held out: {tmp_path / 'idle.py'}: captures 0/2 {seeds}" \
        in proc.stdout  # a vessel that never thrusts never docks
    assert "(docks 0/2)" in proc.stdout and "the episode's truth bit for bit: yes" in proc.stdout
    assert 'kind = "current"' in (tmp_path / "out" / "episode.toml").read_text()  # the scenario as its seed drew it
