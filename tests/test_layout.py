"""The layout's import rule (docs/design.md, "Layout"), checked in fresh interpreters.

The root of ``fleet/`` is the contract: importing it must not pull in Zenoh, plotting, the world or
the vessel agent. The processes of a fleet must not import plotting or the CLI's tables. A test file imports no other
test file: what several share is a module of its own (tests/wire.py, tests/logs.py, tests/brains.py).
"""

from __future__ import annotations

import ast
import subprocess
import sys
from pathlib import Path

import pytest

from fleet.run.forkserver import PRELOAD

pytestmark = pytest.mark.slow  # each check starts a fresh interpreter

CONTRACT = ["fleet", "fleet.protocol", "fleet.scenario", "fleet.model", "fleet.geometry", "fleet.drawing", "fleet.bus",
            "fleet.brain", "fleet.brains"]
FORBIDDEN_IN_CONTRACT = ["zenoh", "matplotlib", "world", "vessel_agent", "casadi", "mcap", "rich", "typer"]


def _imported_after(modules: list[str], watched: list[str]) -> list[str]:
    code = (f"import sys, importlib\nfor m in {modules!r}: importlib.import_module(m)\n"
            f"print(' '.join(w for w in {watched!r} if w in sys.modules))")
    proc = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120)
    assert proc.returncode == 0, proc.stderr
    return proc.stdout.split()


def test_the_contract_imports_nothing_but_itself():
    assert _imported_after(CONTRACT, FORBIDDEN_IN_CONTRACT) == []


def test_the_contract_scenarios_load_without_the_rest():
    assert _imported_after(["fleet.scenario"], FORBIDDEN_IN_CONTRACT) == []


@pytest.mark.parametrize("process", [
    # what `fleet agent` imports on its way to running one vessel
    ["fleet.cli", "vessel_agent.process"],
    # what the fork server of `fleet run` imports before it forks the agents
    PRELOAD,
    # what `fleet world` imports
    ["fleet.cli", "world.process"],
])
def test_fleet_processes_import_no_plotting_and_no_tables(process):
    assert _imported_after(process, ["matplotlib", "rich.table", "fleet.logs.plot"]) == []


def test_the_fleets_processes_and_the_policy_brain_need_no_learning_library():
    """The environments' extra is optional: a fleet, its brain `policy` included, runs without it."""
    assert _imported_after(PRELOAD + ["world.process"], ["gymnasium", "pettingzoo", "fleet.envs"]) == []


def test_the_environments_never_import_the_command_line():
    assert _imported_after(["fleet.envs"], ["fleet.cli"]) == []


def test_the_log_readers_do_not_need_zenoh():
    assert _imported_after(["fleet.logs", "fleet.logs.outcome"], ["zenoh", "world", "vessel_agent"]) == []


def test_running_fleets_never_imports_the_command_line():
    """The launcher hands each agent a spec: nothing under fleet/run goes back up to fleet/cli."""
    modules = ["fleet.run.launch", "fleet.run.forkserver", "fleet.run.inprocess", "fleet.run.loading",
               "fleet.run.sweep", "fleet.run.sweep_runner", "fleet.run.studies"]
    assert _imported_after(modules, ["fleet.cli"]) == []


def test_a_brain_imports_only_the_contract():
    """A user's brain module needs nothing of the processes: no Zenoh, no world, no CasADi."""
    assert _imported_after(["fleet.brain", "fleet.model"], ["zenoh", "world", "vessel_agent", "casadi"]) == []


def test_no_test_file_imports_another():
    imports = {}
    for path in sorted(Path(__file__).parent.glob("*.py")):
        for node in ast.walk(ast.parse(path.read_text())):
            names = ([node.module or ""] if isinstance(node, ast.ImportFrom)
                     else [a.name for a in node.names] if isinstance(node, ast.Import) else [])
            imports.update({f"{path.name}:{node.lineno}": n for n in names
                            if n.split(".")[-1].startswith("test_") and n.split(".")[0] in ("tests", n)})
    assert imports == {}
