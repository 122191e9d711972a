"""The `fleet` command itself: help, scenario list, and one-line errors that launch nothing."""

from __future__ import annotations

import subprocess
import sys

import pytest

from fleet.scenario import builtin_names

FLEET = [sys.executable, "-m", "fleet"]


def _fleet(*args: str, cwd=None) -> subprocess.CompletedProcess[str]:
    return subprocess.run([*FLEET, *args], capture_output=True, text=True, timeout=60, cwd=cwd,
                          env={"COLUMNS": "200", "PATH": "/usr/bin:/bin"})


def test_help_lists_every_verb():
    out = _fleet("--help").stdout
    for verb in ("run", "scenarios", "world", "agent", "topic", "ps", "bag"):
        assert verb in out


def test_scenarios_lists_the_built_ins():
    out = _fleet("scenarios").stdout
    assert all(name in out for name in builtin_names())


@pytest.mark.parametrize("toml, message", [
    ('name = "x"\n[docking.capture]\nsize = 1\n[[vessel]]\nid = "A"\npose = [0, 1, 0]\n',
     "unknown key 'docking.capture.size'"),
    ('name = "x"\n[sim]\nt_max = "300"\n[[vessel]]\nid = "A"\npose = [0, 1, 0]\n', "sim.t_max: "),
    ('name = "x"\n[controller]\nNp = 0\n[[vessel]]\nid = "A"\npose = [0, 1, 0]\n', "controller.Np: "),
])
def test_a_bad_scenario_is_one_line_exit_2_and_launches_nothing(tmp_path, toml, message):
    path = tmp_path / "bad.toml"
    path.write_text(toml)
    proc = _fleet("run", str(path), "--runs", str(tmp_path / "runs"), cwd=tmp_path)
    assert proc.returncode == 2
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1 and message in lines[0]
    assert not (tmp_path / "runs").exists()


@pytest.mark.parametrize("args, message", [
    (("run", "no-such-scenario"), "no scenario 'no-such-scenario'"),
    (("run", "paper-mission", "--solver", "simplex"), "--solver 'simplex'"),
    (("run", "paper-mission", "--port", "70000"), "not a TCP port"),
    (("agent", "paper-mission", "Z"), "vessel 'Z' is not in scenario paper-mission"),
    (("run", "--bogus"), "No such option"),
    (("bag", "info", "/no/such.mcap"), "no such file"),
])
def test_wrong_arguments_are_one_line_and_exit_2(args, message):
    proc = _fleet(*args)
    assert proc.returncode == 2
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1 and message in lines[0], proc.stderr


def test_an_existing_log_is_never_overwritten(tmp_path):
    (tmp_path / "taken.mcap").write_bytes(b"an earlier run")
    proc = _fleet("run", "paper-docking-mismatch", "--runs", str(tmp_path), "--run", "taken")
    assert proc.returncode == 2 and "exists" in proc.stderr
    assert (tmp_path / "taken.mcap").read_bytes() == b"an earlier run"
