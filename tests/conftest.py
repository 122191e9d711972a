"""Shared fixtures: in-process runs of built-in scenarios, cached per session (they are deterministic);
the session's own folders for what the code under test keeps on disk."""

from __future__ import annotations

import functools
import os
import re
import shutil
import sys
import tempfile
from dataclasses import dataclass
from pathlib import Path

import pytest

from fleet.run.inprocess import MemorySink, run_inprocess
from fleet.scenario import Scenario, builtin_text, load_scenario
from fleet.logs.outcome import Summary, summarise


_session_home: Path | None = None


def pytest_configure(config) -> None:
    """What the code under test keeps on disk goes to a folder of the session's own: the compiled
    controllers (vessel_agent/codegen.py), the runs' registrations (fleet/net/discovery.py, where the
    user's tools do not look), whatever a library caches under the XDG folders (matplotlib's font
    list, pip's downloads), Hypothesis's (else ``.hypothesis`` in the working directory) and Dask's
    scratch space. Set in the environment before anything is collected or compiled, so that every
    process the tests start inherits it: the tests write nothing into the user's ``~/.cache`` or
    ``~/.config``, nor into the working tree.

    A ``USV_FLEET_CACHE`` set for the session is kept: a folder of one's own spares later sessions
    the controller's compilation (about 16 s, once per session otherwise)."""
    global _session_home
    _session_home = Path(tempfile.mkdtemp(prefix="usv-fleet-tests-"))
    os.environ.setdefault("USV_FLEET_CACHE", str(_session_home / "usv_fleet_cache"))
    for variable in ("USV_FLEET_RUNTIME", "XDG_CACHE_HOME", "XDG_CONFIG_HOME", "HYPOTHESIS_STORAGE_DIRECTORY",
                     "DASK_TEMPORARY_DIRECTORY"):
        (_session_home / variable.lower()).mkdir()
        os.environ[variable] = str(_session_home / variable.lower())


def pytest_unconfigure(config) -> None:
    if _session_home is not None:
        shutil.rmtree(_session_home, ignore_errors=True)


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
