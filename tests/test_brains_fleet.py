"""Brains where a user meets them: real `fleet run`s with a user's brain module, a brain that fails, a
brain installed from a package, the README's example as written, and a foreign agent (zenoh + msgpack,
no import of this project) through --external."""

from __future__ import annotations

import json
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

from fleet.net.transport import free_port
from fleet.run.inprocess import MemorySink, run_inprocess
from fleet.run.loading import load
from fleet.net import discovery
from fleet.protocol import Cmd, Obs, decode
from tests.brains import FAILING, readme_blocks, write_module
from tests.logs import log_messages, truths
from tests.wire import FLEET

pytestmark = pytest.mark.slow  # real fleets of processes

ROOT = Path(__file__).resolve().parents[1]


def fleet(*args: str, cwd: Path, env: dict | None = None, timeout: float = 300) -> subprocess.CompletedProcess:
    return subprocess.run([*FLEET, *args], cwd=cwd, capture_output=True, text=True, timeout=timeout, env=env)


def test_the_readme_brain_runs_as_written_in_an_empty_folder(tmp_path):
    brain, scenario = readme_blocks("## Write your own brain")
    assert len(brain.splitlines()) <= 40
    (tmp_path / "mybrain.py").write_text(brain)
    (tmp_path / "mybrain.toml").write_text(scenario)
    proc = fleet("run", "mybrain.toml", "--json", "--port", str(free_port()), cwd=tmp_path)
    assert proc.returncode == 0, proc.stderr
    summary = json.loads(proc.stdout)
    assert summary["ok"] and summary["brains"] == {"A": "mybrain:GoTo"} and summary["attempts"][0]["captured"]
    info = json.loads(fleet("bag", "info", "--json", summary["log"], cwd=tmp_path).stdout)
    assert info["brains"]["A"]["name"] == "mybrain:GoTo"
    assert info["brains"]["A"]["source"] == f"module {tmp_path / 'mybrain.py'}"
    assert info["brains"]["A"]["params"]["kp"] == 1.5


def test_a_brain_that_prints_leaves_json_as_json_and_a_module_in_the_working_folder_is_not_imported(tmp_path):
    # modules beside the user named like the standard library's or Zenoh's: no process of the run imports them
    for name in ("inspect", "threading", "zenoh"):
        (tmp_path / f"{name}.py").write_text(f"raise RuntimeError('{name}.py of the working folder was imported')\n")
    write_module(tmp_path, "chatty", """
        from fleet.brain import Brain, Decision

        class Chatty(Brain):
            '''Prints at every tick; thrusters off.'''

            def step(self, obs):
                print(f"tick {obs.tick}: NaN Infinity {{")
                return Decision(thrust=[0.0] * 4)
        """)
    (tmp_path / "s.toml").write_text('name = "chatty"\nbrain = "chatty:Chatty"\n[sim]\nt_max = 2.0\n'
                                     '[docking]\nport = [2.0, 0.0, 0.0]\n[[vessel]]\nid = "A"\npose = [0.0, 1.0, 0.0]\n')
    console_script = Path(sys.executable).with_name("fleet")  # as a user runs it: no folder put first on the path
    proc = subprocess.run([str(console_script), "run", "s.toml", "--json", "--port", str(free_port())], cwd=tmp_path,
                          capture_output=True, text=True, timeout=300)
    assert proc.returncode == 1, proc.stderr  # not docked
    summary = json.loads(proc.stdout, parse_constant=lambda name: pytest.fail(f"{name} in --json"))
    assert summary["ok"] is False and summary["figures"]["docked"] == []
    assert "tick 9: NaN Infinity {" in proc.stderr and "working folder" not in proc.stderr


def test_a_brain_that_fails_is_named_in_the_summary_and_the_run_fails(tmp_path):
    write_module(tmp_path, "failing", FAILING)
    # A on the paper's brain, B on the failing one; long enough for B to be started again and rejoin
    (tmp_path / "s.toml").write_text(
        'name = "failing"\n[sim]\nt_max = 1500.0\n[[vessel]]\nid = "A"\npose = [0.0, 2.0, 0.0]\n'
        '[[vessel]]\nid = "B"\npose = [10.0, 2.0, 0.0]\nbrain = "failing:Failing"\n')
    proc = fleet("run", "s.toml", "--json", "--respawn", "1", "--port", str(free_port()), "--runs", "runs",
                 cwd=tmp_path)
    assert proc.returncode == 1
    summary = json.loads(proc.stdout)
    assert not summary["ok"] and summary["brains"] == {"A": "paper", "B": "failing:Failing"}
    assert [(f["vessel"], f["brain"], f["tick"], f["error"], f["message"]) for f in summary["brain_errors"]] == [
        ("B", "failing:Failing", 3, "RuntimeError", "lost its mind at tick 3")]
    assert "RuntimeError: lost its mind at tick 3" in proc.stderr  # the traceback, on the agent's stderr
    assert "agent B exited with status 1: its vessel drifts, starting it again" in proc.stderr
    assert "agents started again: B ×1" in proc.stderr
    info = json.loads(fleet("bag", "info", "--json", summary["log"], cwd=tmp_path).stdout)
    # the agent started again joins later than tick 3, so its brain goes on to the end
    assert (info["events"]["brain_error"], info["events"]["vessel_lost"], info["events"]["vessel_rejoined"]) == (1, 1, 1)
    text = fleet("run", "s.toml", "--port", str(free_port()), "--runs", "runs", "--no-progress", cwd=tmp_path)
    assert text.returncode == 1
    assert "brain failing:Failing of vessel B failed at t = 0.6 s (tick 3): RuntimeError: lost its mind" in text.stdout


def test_a_brain_installed_from_a_package_is_found_through_its_entry_point(tmp_path):
    site, package = tmp_path / "site", tmp_path / "station-brain"
    shutil.copytree(ROOT / "examples" / "station-brain", package)  # pip builds in the tree it is given
    pip = subprocess.run([sys.executable, "-m", "pip", "install", "--quiet", "--no-deps", "--target", str(site),
                          str(package)], capture_output=True, text=True, timeout=300)
    assert pip.returncode == 0, pip.stderr
    env = {**__import__("os").environ, "PYTHONPATH": str(site)}
    listed = json.loads(fleet("brains", "--json", cwd=tmp_path, env=env).stdout)
    station = next(b for b in listed["brains"] if b["name"] == "station")
    assert (station["package"], station["version"]) == ("usv-fleet-station", "0.1.0")
    proc = fleet("run", "paper-docking-mismatch", "--set", 'brain="station"', "--json", "--port", str(free_port()),
                 "--runs", "runs", cwd=tmp_path, env=env)
    assert proc.returncode == 0, proc.stderr
    assert json.loads(proc.stdout)["brains"] == {"A": "station"}


def test_a_foreign_agent_through_external_completes_the_run_as_the_same_law_in_python_does(tmp_path):
    port = free_port()
    launcher = subprocess.Popen([*FLEET, "run", "paper-docking-mismatch", "--external", "A", "--run", "foreign",
                                 "--port", str(port), "--runs", "runs", "--json"], cwd=tmp_path,
                                stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    credentials = discovery.credentials_dir("foreign") / "vessel-A.json5"  # the launcher makes them, prints where
    agent = subprocess.run([sys.executable, str(ROOT / "examples" / "foreign_agent.py"), "--connect",
                            f"tcp/127.0.0.1:{port}", "--run", "foreign", "--vessel", "A", "--goal", "2", "0", "0",
                            "--zenoh-config", str(credentials)], capture_output=True, text=True, timeout=300)
    out, err = launcher.communicate(timeout=300)
    assert agent.returncode == 0, agent.stderr
    assert launcher.returncode == 0, err
    assert "vessel A is external" in err and "fleet/foreign/usv/A/obs" in err
    assert f"its Zenoh configuration {credentials}" in err
    assert not credentials.exists()  # removed with the run
    summary = json.loads(out)
    assert summary["ok"] and summary["brains"] == {"A": "external"}
    # the same PD law as the README's brain, run in process: the same truth, bit for bit
    brain, _ = readme_blocks("## Write your own brain")
    (tmp_path / "mybrain.py").write_text(brain)
    (tmp_path / "dock.toml").write_text((ROOT / "fleet" / "scenarios" / "paper-docking-mismatch.toml").read_text())
    loaded = load(str(tmp_path / "dock.toml"), sets=('brain="mybrain:GoTo"',))
    sink = MemorySink()
    run_inprocess(loaded.scenario, sink=sink, beside=loaded.beside)
    python_truths = [(k.split("/", 2)[2], p) for k, p, _ in sink.messages if k.endswith("/truth")]
    assert truths(log_messages(tmp_path / "runs" / "foreign.mcap")) == python_truths


GOSSIP = """
    from fleet.brain import Brain, Decision, inbox

    class Gossip(Brain):
        '''Thrusters off; announces its tick and echoes the tick it last heard from the other.'''

        def step(self, obs):
            heard = [e.announce["tick"] for e in inbox(obs).values() if "tick" in e.announce]
            return Decision(thrust=[0.0] * 4, announce={"tick": obs.tick, "echo": heard[0] if heard else -1,
                                                        "who": self.ctx.vessel, "where": list(obs.nav[:2])})
    """


def test_a_brains_own_announcement_reaches_its_neighbours_over_the_radio(tmp_path):
    write_module(tmp_path, "gossip", GOSSIP)
    (tmp_path / "s.toml").write_text(
        'name = "gossip"\nbrain = "gossip:Gossip"\n[sim]\nt_max = 10.0\n'
        '[task]\nkind = "station_keeping"\npose = [0.0, 2.0, 0.0]\nhold = 1.0\n'
        '[[vessel]]\nid = "A"\npose = [0.0, 2.0, 0.0]\n[[vessel]]\nid = "B"\npose = [5.0, 2.0, 0.0]\n')
    proc = fleet("run", "s.toml", "--json", "--port", str(free_port()), "--runs", "runs", cwd=tmp_path)
    assert proc.returncode == 0, proc.stderr
    summary = json.loads(proc.stdout)
    assert summary["ok"] and summary["bad_messages"] == 0
    messages = log_messages(tmp_path / summary["log"])
    cmds = [decode(p, Cmd) for k, p in messages if k.endswith("/usv/A/cmd")]
    heard = [e for k, p in messages if k.endswith("/usv/A/obs") for e in decode(p, Obs).inbox]
    assert len(cmds) >= round(summary["duration"] / 0.2) and cmds[0].announce["echo"] == -1  # none heard at tick 0
    assert [c.announce["echo"] for c in cmds[1:]] == [c.tick - 1 for c in cmds[1:]]  # B's, a period old
    assert [e.announce["tick"] for e in heard] == [e.tick for e in heard] and len(heard) == len(cmds) - 1
    assert {e.announce["who"] for e in heard} == {"B"} and heard[0].announce["where"] == [5.0, 2.0]
