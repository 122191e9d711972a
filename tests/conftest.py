"""Shared fixtures: in-process runs of built-in scenarios, cached per session (they are deterministic)."""

from __future__ import annotations

import functools
import re
import sys
from dataclasses import dataclass

import pytest

from fleet.run.inprocess import MemorySink, run_inprocess
from fleet.scenario import Scenario, builtin_text, load_scenario
from fleet.logs.outcome import Summary, summarise


@pytest.fixture(autouse=True, scope="session")
def _own_runtime_dir(tmp_path_factory):
    """The runs of the tests register where the user's tools do not look (fleet/net/discovery.py)."""
    mp = pytest.MonkeyPatch()
    mp.setenv("USV_FLEET_RUNTIME", str(tmp_path_factory.mktemp("runtime")))
    yield
    mp.undo()


@functools.cache
def _run(name: str) -> tuple[Scenario, tuple[tuple[str, bytes, int], ...]]:
    sc = load_scenario(name)
    sink = MemorySink()
    run_inprocess(sc, sink=sink)
    return sc, tuple(sink.messages)


@pytest.fixture(scope="session")
def inprocess_run():
    """name → (scenario, messages as (key, payload, log_time_ns))."""
    return _run


def short_scenario(name: str, t_max: float) -> str:
    """A built-in scenario's TOML with a shorter ``sim.t_max``."""
    text, n = re.subn(r"(?m)^t_max = [0-9.]+$", f"t_max = {t_max}", builtin_text(name))
    assert n == 1, name
    return text


def summary_of(sc: Scenario, messages) -> Summary:
    return summarise(sc, ((k, p) for k, p, _ in messages))


@dataclass
class Result:
    returncode: int
    stdout: str
    stderr: str


@pytest.fixture
def _fleet(capsys, monkeypatch):
    """The ``fleet`` command run in this process: ``_fleet(*args, cwd=None) -> Result``."""
    from fleet.cli import main

    def invoke(*args: str, cwd=None) -> Result:
        monkeypatch.setattr(sys, "argv", ["fleet", *args])
        monkeypatch.setenv("COLUMNS", "200")
        if cwd is not None:
            monkeypatch.chdir(cwd)
        capsys.readouterr()
        with pytest.raises(SystemExit) as exit_:
            main()
        out, err = capsys.readouterr()
        return Result(exit_.value.code, out, err)

    return invoke
