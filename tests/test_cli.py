"""The `fleet` command itself: help, scenario list, and one-line errors that launch nothing.

The command's entry point runs in this process (nothing here gets as far as starting a process).
"""

from __future__ import annotations

import io
import json
import re
from types import SimpleNamespace

import pytest

from fleet.scenario import builtin_names


VERBS = ["scenarios", "run", "world", "agent", "ps", "brains", "schema", "secure", "sweep", "tasks", "disturbances",
         "sensors", "view", "bag", "topic"]


def rows(text: str) -> list[str]:
    """The first word of every row of a table or a help panel (``│ name  …``), in order."""
    return [m.group(1) for m in re.finditer(r"^[│┃] (\S+)", text, re.M)]


def commands(help_text: str) -> list[str]:
    """The commands a ``--help`` lists, from its Commands panel."""
    return rows(help_text.partition("─ Commands ─")[2])


def test_help_lists_every_verb_each_once_in_its_order(_fleet):
    assert commands(_fleet("--help").stdout) == VERBS
    assert commands(_fleet("bag", "--help").stdout) == ["info", "play", "plot", "export"]
    assert commands(_fleet("topic", "--help").stdout) == ["list", "echo", "hz"]


def test_scenarios_lists_the_built_ins(_fleet):
    names = builtin_names()
    assert len(names) >= 10 and rows(_fleet("scenarios").stdout) == ["name", *names]


@pytest.mark.parametrize("toml, message", [
    ('name = "x"\n[docking.capture]\nsize = 1\n[[vessel]]\nid = "A"\npose = [0, 1, 0]\n',
     "unknown key 'docking.capture.size'"),
    ('name = "x"\n[sim]\nt_max = "300"\n[[vessel]]\nid = "A"\npose = [0, 1, 0]\n', "sim.t_max: "),
    ('name = "x"\n[brain_params.controller]\nNp = 0\n[[vessel]]\nid = "A"\npose = [0, 1, 0]\n'
     '[[vessel]]\nid = "B"\npose = [3, 1, 0]\n', "brain_params.controller.Np: "),
    ('name = "x"\n[controller]\nNp = 0\n[[vessel]]\nid = "A"\npose = [0, 1, 0]\n',
     "controller.Np → brain_params.controller.Np"),
])
def test_a_bad_scenario_is_one_line_exit_2_and_launches_nothing(_fleet, tmp_path, toml, message):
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
def test_wrong_arguments_are_one_line_and_exit_2(_fleet, args, message):
    proc = _fleet(*args)
    assert proc.returncode == 2
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1 and message in lines[0], proc.stderr


def test_an_existing_log_is_never_overwritten(_fleet, tmp_path):
    (tmp_path / "taken.mcap").write_bytes(b"an earlier run")
    proc = _fleet("run", "paper-docking-mismatch", "--runs", str(tmp_path), "--run", "taken")
    assert proc.returncode == 2 and "exists" in proc.stderr
    assert (tmp_path / "taken.mcap").read_bytes() == b"an earlier run"


@pytest.mark.parametrize("verb", [("world", "paper-mission"), ("agent", "paper-mission", "A"), ("run",),
                                  ("ps",), ("topic", "list"), ("secure", "paper-mission", "--endpoint",
                                                                 "tcp/127.0.0.1:7447")])
@pytest.mark.parametrize("run", ["a/*", "**", "", "a b", "x" * 97])
def test_every_verb_that_takes_a_run_id_checks_it(_fleet, tmp_path, verb, run):
    extra = ("--out", str(tmp_path)) if verb[0] == "secure" else ()
    proc = _fleet(*verb, "--run", run, *extra, cwd=tmp_path)
    assert proc.returncode == 2, proc.stderr
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1 and "run id" in lines[0], proc.stderr


@pytest.mark.parametrize("content, message", [
    (b"\x89PNG\r\n\x1a\n\x00\xff\xfe", "not a UTF-8 text file"),
    (b'name = "x"\nseed = -1\n[[vessel]]\nid = "A"\n[[vessel]]\nid = "B"\n', "seed:"),
    (b'name = "x"\n[model]\nm11 = 1e-300\n[[vessel]]\nid = "A"\n[[vessel]]\nid = "B"\n', "model.m11:"),
    (b'name = "x"\n[model]\nm33 = 0.001\n[[vessel]]\nid = "A"\n[[vessel]]\nid = "B"\n', "too stiff"),
    (b'name = "x"\n[[vessel]]\nid = "dock"\n[[vessel]]\nid = "B"\n', "reserved for the fixed dock"),
])
def test_hostile_scenario_files_are_one_line_and_exit_2(_fleet, tmp_path, content, message):
    path = tmp_path / "bad.toml"
    path.write_bytes(content)
    proc = _fleet("run", str(path), "--runs", str(tmp_path / "runs"))
    assert proc.returncode == 2
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1 and message in lines[0], proc.stderr


def test_more_vessels_than_the_limit_are_refused_naming_the_limit_that_applied(_fleet, tmp_path, monkeypatch):
    from fleet.run import launch

    text = 'name = "big"\n' + "".join(f'[[vessel]]\nid = "V{i}"\n' for i in range(6))
    (tmp_path / "big.toml").write_text(text.replace('name = "big"\n', 'name = "big"\n[start]\nbox = [0, 0, 40, 40]\n'))
    given = _fleet("run", str(tmp_path / "big.toml"), "--max-vessels", "4", "--runs", str(tmp_path / "runs"))
    assert given.returncode == 2 and given.stderr.count("\n") == 1
    assert "big has 6 vessels, more than --max-vessels 4" in given.stderr and "machine" not in given.stderr
    monkeypatch.setattr(launch, "vessel_cap", lambda: 5)
    measured = _fleet("run", str(tmp_path / "big.toml"), "--runs", str(tmp_path / "runs"))
    assert measured.returncode == 2
    assert "more than the 5 processes this machine's free memory holds (--max-vessels to change)" in measured.stderr
    assert not (tmp_path / "runs").exists()


@pytest.mark.parametrize("value", ["-1", "0"])
def test_a_max_vessels_below_one_is_refused(_fleet, tmp_path, value):
    proc = _fleet("run", "paper-formation", "--max-vessels", value, "--runs", str(tmp_path / "runs"))
    assert proc.returncode == 2 and proc.stderr.count("\n") == 1, proc.stderr
    assert "Invalid value for '--max-vessels': Input should be greater than or equal to 1" in proc.stderr
    assert not (tmp_path / "runs").exists()


def test_an_unwritable_log_folder_is_refused_before_anything_starts(_fleet, tmp_path):
    (tmp_path / "file").write_text("not a folder")
    proc = _fleet("run", "paper-docking-mismatch", "--runs", str(tmp_path / "file" / "runs"))
    assert proc.returncode == 2 and "--runs" in proc.stderr and len(proc.stderr.strip().splitlines()) == 1


def test_a_busy_port_is_refused_before_anything_starts(_fleet, tmp_path):
    import socket

    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        s.listen()
        port = s.getsockname()[1]
        proc = _fleet("run", "paper-docking-mismatch", "--port", str(port), "--runs", str(tmp_path / "runs"))
    assert proc.returncode == 2 and f"--port {port}: another process is listening" in proc.stderr


def test_minted_run_ids_are_unique_within_the_same_millisecond():
    from fleet.protocol import mint_run_id

    ids = {mint_run_id("paper-mission") for _ in range(200)}
    assert len(ids) == 200
    assert all(re.fullmatch(r"paper-mission-\d{8}-\d{6}-\d{3}-[0-9a-f]{8}", i) for i in ids)


def test_a_long_scenario_name_still_mints_a_valid_run_id():
    from fleet.protocol import RUN_NAME_CUT, check_run_id, mint_run_id
    from fleet.scenario import builtin_text, parse_scenario

    sc = parse_scenario(builtin_text("paper-formation").replace('name = "paper-formation"', f'name = "{"n" * 90}"'))
    minted = check_run_id(mint_run_id(sc.name))
    assert re.fullmatch(rf"n{{{RUN_NAME_CUT}}}-\d{{8}}-\d{{6}}-\d{{3}}-[0-9a-f]{{8}}", minted)
    assert mint_run_id(sc.name, "0123456789ab") == "n" * RUN_NAME_CUT + "-0123456789ab"  # a sweep's


@pytest.mark.parametrize("verb", ["run", "world"])
@pytest.mark.parametrize("option, message", [
    (("--exclude", "**/a*"), "--exclude: not a valid key expression: '**/a*'"),
    (("--exclude", "/viz/**", "--exclude", "fleet//status"), "--exclude: not a valid key expression: 'fleet//status'"),
    (("--exclude", "/"), "--exclude: not a valid key expression: '/'"),
    (("--compression", "bogus"), "--compression 'bogus': expected one of zstd, lz4, none"),
])
def test_bad_recording_options_are_one_line_exit_2_and_launch_nothing(_fleet, tmp_path, verb, option, message):
    where = ("--runs", str(tmp_path / "runs")) if verb == "run" else ("--out", str(tmp_path / "runs" / "w.mcap"))
    proc = _fleet(verb, "paper-docking-mismatch", *where, *option, cwd=tmp_path)
    assert proc.returncode == 2
    lines = proc.stderr.strip().splitlines()
    assert lines == [f"error: {message}"], proc.stderr
    assert not (tmp_path / "runs").exists()


def test_the_launcher_passes_the_recording_options_and_overrides_to_the_world_and_the_scenario_to_the_agents(
        monkeypatch, tmp_path):
    from fleet.run import launch
    from fleet.run.loading import load

    spawned: list[list[str]] = []
    forked: list = []

    def spawn(args: list[str], stdout=None) -> SimpleNamespace:
        spawned.append(args)
        return SimpleNamespace(stdout=io.StringIO("tcp/127.0.0.1:7451\n"))  # a world says where it listens

    monkeypatch.setattr(launch.Fleet, "_spawn", staticmethod(spawn))
    monkeypatch.setattr(launch, "AgentProcess", forked.append)
    loaded = load("paper-formation", sets=("sim.t_max=1.0",), external=frozenset({"B"}))
    launch.Fleet(launch.Launch("paper-formation", loaded, "r", tmp_path / "r.mcap", None,
                               exclude=("/viz/**", "-odd/**"), compression="lz4", viz_hz=2.5))
    [world] = spawned
    assert world[world.index("--compression") + 1] == "lz4"
    assert [a for a in world if a.startswith("--viz-hz")] == ["--viz-hz=2.5"]
    assert [a for a in world if a.startswith("--exclude")] == ["--exclude=/viz/**", "--exclude=-odd/**"]
    assert [a for a in world if a.startswith(("--set", "--external"))] == ["--set=sim.t_max=1.0", "--external=B"]
    # B is the user's; the others connect where the world listens, with the scenario as overridden
    assert [(s.vessel, s.run, s.settings.connect) for s in forked] == [(v, "r", ("tcp/127.0.0.1:7451",))
                                                                         for v in "ACD"]
    assert {s.scenario_text for s in forked} == {loaded.text} and "t_max = 1.0" in loaded.text


def test_the_exit_status_the_summary_and_its_json_agree_when_the_world_fails_after_the_goal(_fleet, tmp_path,
                                                                                             monkeypatch):
    """A log that says the goal was met, from a world that then exited with status 1: `ok` is false
    in the table and the JSON alike, and the exit status 1."""
    import fleet.cli
    from fleet.run import launch
    from fleet.protocol import Keys
    from fleet.run.inprocess import MemorySink, run_inprocess
    from fleet.scenario import parse_scenario
    from tests.conftest import short_scenario
    from world.recorder import Recorder

    toml = short_scenario("paper-formation", 21.0)  # the line forms at 19.8 s: the goal is met
    scenario = tmp_path / "line.toml"
    scenario.write_text(toml)
    sc, good = parse_scenario(toml, "line"), MemorySink()
    assert run_inprocess(sc, "good", good).mission_ok

    def supervise(spec, show_progress, say, started=lambda endpoint: None) -> launch.FleetEnding:
        with Recorder(spec.out, spec.run, toml, sc.sim.dt_control) as recorder:  # the good run's log, as spec.run's
            for key, payload, t in good.messages:
                recorder.record(Keys(spec.run).moved(key), payload, t)
        return launch.FleetEnding(1, "world exited with status 1")

    monkeypatch.setattr(launch, "supervise", supervise)
    monkeypatch.setattr(fleet.cli, "_prepare_brains", lambda loaded, err: None)
    as_json = _fleet("run", str(scenario), "--json", "--runs", str(tmp_path), "--run", "failed-after")
    table = _fleet("run", str(scenario), "--runs", str(tmp_path), "--run", "failed-again")
    assert as_json.returncode == table.returncode == 1
    assert json.loads(as_json.stdout)["ok"] is False and json.loads(as_json.stdout)["ended_by"] == (
        "world exited with status 1")
    assert "goal not met" in table.stdout and "goal met" not in table.stdout.replace("goal not met", "")


def test_a_controller_cache_that_cannot_be_used_anywhere_is_one_line_and_launches_nothing(_fleet, tmp_path,
                                                                                          monkeypatch):
    import os
    import tempfile

    from vessel_agent import codegen

    monkeypatch.setattr(tempfile, "tempdir", str(tmp_path))
    (tmp_path / f"usv-fleet-cache-{os.getuid()}").mkdir(mode=0o777)
    (tmp_path / f"usv-fleet-cache-{os.getuid()}").chmod(0o777)  # the fallback is not private either
    monkeypatch.setenv("USV_FLEET_CACHE", "/proc/1/cache")
    codegen._usable.cache_clear()
    try:
        result = _fleet("run", "paper-docking-mismatch", "--runs", str(tmp_path / "runs"), "--run", "nocache")
    finally:
        codegen._usable.cache_clear()
    assert result.returncode == 1 and result.stderr.count("\n") == 1, result.stderr
    assert result.stderr.startswith("error: the controller cache /proc/1/cache cannot be used")
    assert not (tmp_path / "runs" / "nocache.mcap").exists()
