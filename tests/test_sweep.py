"""``fleet sweep``: override parsing and validation (pure, fast), the worker's rows, the cache, and whole
sweeps on the local pool and on a Dask cluster (slow: they start processes)."""

from __future__ import annotations

import csv
import dataclasses
import json
import math
import os
import re
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from fleet.cli import main
from fleet.brains import fleet_brains
from fleet.logs import read_log
from fleet.run.sweep import SweepError, apply, cache_key, parse_set, parse_values, plan
from fleet.run.sweep_report import median_interval, summarise_groups, wilson
from fleet.run.sweep_runner import (
    ROW_COLUMNS,
    TIMING_COLUMNS,
    code_version,
    run_one,
    run_sweep,
)
from fleet.scenario import builtin_text, parse_scenario
from tests.wire import FLEET, all_gone, descendants, running

FOUR_DRAWN = 'vessel=[{id="A"},{id="B"},{id="C"},{id="D"}]'  # no poses: drawn from [start] by the seed
SHORT_FORMATION = ["--set", "sim.t_max=3.0", "--set", FOUR_DRAWN]
SHORT_DOCKING = ["--set", 'task={kind="fixed_dock"}', "--set", "sim.t_max=130.0"]  # no rehearsal: until docked


def _fleet_cli(monkeypatch, capsys, *args: str) -> tuple[int, str, str]:
    monkeypatch.setattr(sys, "argv", ["fleet", *args])
    monkeypatch.setenv("COLUMNS", "200")
    capsys.readouterr()
    with pytest.raises(SystemExit) as exit_:
        main()
    out, err = capsys.readouterr()
    return exit_.value.code, out, err


@pytest.fixture
def fleet(monkeypatch, capsys):
    return lambda *args: _fleet_cli(monkeypatch, capsys, *args)


def _rows(folder: Path) -> list[dict[str, str]]:
    with (folder / "results.csv").open(newline="") as f:
        return list(csv.DictReader(f))


def _without_timing(rows: list[dict]) -> list[dict]:
    return sorted(({k: v for k, v in r.items() if k not in TIMING_COLUMNS} for r in rows), key=lambda r: r["run"])


# --- parsing and expansion ---------------------------------------------------------------------------

@pytest.mark.parametrize("text, values", [
    ("1,2,3", [1, 2, 3]),
    ("1..5", [1, 2, 3, 4, 5]),
    ("3..1", [3, 2, 1]),
    ("7", [7]),
    ("[0,-0.2]..[0,-0.5]/4", [[0.0, -0.2], [0.0, -0.3], [0.0, -0.4], [0.0, -0.5]]),
    ("0.5..1.0/3", [0.5, 0.75, 1.0]),
    ("1..7/4", [1, 3, 5, 7]),
    ("true,false", [True, False]),
    ('"ipopt","sqp"', ["ipopt", "sqp"]),
    ('"a,b",\'c..d\'', ["a,b", "c..d"]),
    ("[0,4,10,12]", [[0, 4, 10, 12]]),
    ("[[1,2],[3]],[4]", [[[1, 2], [3]], [4]]),
    ('[{id="A"},{id="B"}],1', [[{"id": "A"}, {"id": "B"}], 1]),
    ("1,4..6", [1, 4, 5, 6]),
])
def test_values_parse_and_expand(text, values):
    assert parse_values(text) == values


def test_a_spaced_range_keeps_both_ends_exactly():
    values = parse_values("[0,-4.1,-0.0375]..[0,-8.2,-0.075]/8")
    assert len(values) == 8 and values[0] == [0.0, -4.1, -0.0375] and values[-1] == [0.0, -8.2, -0.075]
    assert [v[1] for v in values] == pytest.approx([-4.1 - 4.1 * i / 7 for i in range(8)], abs=1e-12)


@pytest.mark.parametrize("spec, message", [
    ("docking.max_attempts", "--set 'docking.max_attempts': expected KEY=VALUES"),
    ("=1", "expected KEY=VALUES"),
    ("docking.max attempts=1", "--set docking.max attempts: not a key path"),
    ("sim.t_max=", "--set sim.t_max: empty value"),
    ("seed=1,,2", "--set seed: empty value"),
    ("start.box=[0,4,10,12", "--set start.box: unbalanced brackets"),
    ("start.box=[0,4]]", "--set start.box: unbalanced ']'"),
    ('controller.solver="sqp', "--set controller.solver: unclosed quote"),
    ("controller.solver=sqp", "--set controller.solver: 'sqp' is not a TOML value (a string is quoted"),
    ("sim.t_max=1.0..2.0", "--set sim.t_max: '1.0..2.0': A..B is a range of integers"),
    ("sim.t_max=1..2/1", "N of A..B/N is an integer from 2 to"),
    ("seed=1..100000000", "more than 1000000 values"),
    ("seed=1..2..3", "a range is A..B or A..B/N"),
    ("formation.start=[0]..[0,1]/3", "arrays of numbers of the same length"),
])
def test_a_bad_spec_is_one_line_naming_the_key(spec, message):
    with pytest.raises(SweepError) as exc:
        parse_set(spec)
    assert message in str(exc.value) and "\n" not in str(exc.value)


def test_apply_sets_nested_keys_and_list_items_on_a_copy():
    data = {"docking": {"max_attempts": 3}, "disturbance": [{"value": [0.0, -4.1, -0.0375]}]}
    out = apply(apply(data, "disturbance[0].value", [0.0, -8.2, -0.075]), "brain_params.controller.separation", True)
    assert out == {"docking": {"max_attempts": 3}, "disturbance": [{"value": [0.0, -8.2, -0.075]}],
                   "brain_params": {"controller": {"separation": True}}}
    assert data["disturbance"][0]["value"] == [0.0, -4.1, -0.0375]


@pytest.mark.parametrize("key, message", [
    ("disturbance[1].value", "index 1 is out of range (disturbance has 1 entries)"),
    ("vessel[0].value", "the scenario has no array vessel"),
    ("docking.max_attempts.x", "docking.max_attempts is not a table"),
])
def test_apply_refuses_paths_the_data_lacks(key, message):
    data = {"docking": {"max_attempts": 3}, "disturbance": [{"value": [0.0]}]}
    with pytest.raises(SweepError, match=re.escape(f"--set {key}: {message}")):
        apply(data, key, 1)


# --- validation before anything runs ------------------------------------------------------------------

@pytest.mark.parametrize("sets, message", [
    (["docking.max_atempts=1"], "--set docking.max_atempts: unknown key 'docking.max_atempts'"),
    (["radio.delay_ticks=\"3\""], "--set radio.delay_ticks: radio.delay_ticks: Input should be a valid integer"),
    (["radio.delay_ticks=1,-1"], "--set radio.delay_ticks=-1: radio.delay_ticks: Input should be greater than"),
    (["docking.max_attempts=1,2"], "--set docking.max_attempts=1: the paper's tuning is the paper brain's parameters now "
                                   "(set them in [brain_params], or [vessel.brain_params]): docking.max_attempts → "
                                   "brain_params.docking.max_attempts"),
    (["controller.Np=5,10"], "--set controller.Np=5: the paper's tuning is the paper brain's parameters now"),
    (["disturbance[0].kind=\"current\""], "--set disturbance[0].kind: disturbance 'current': disturbance[0].value: "
                                            "Tuple should have at most 2 items"),
])
def test_every_combination_is_validated_by_the_scenario_rules(sets, message):
    with pytest.raises(SweepError) as exc:
        plan(builtin_text("paper-docking-current"), [parse_set(s) for s in sets], "v")
    assert str(exc.value).startswith(message)


def test_a_combination_valid_together_is_not_blamed_on_its_parts(fleet, tmp_path):
    sets = [parse_set("brain_params.controller.Np=5"), parse_set("brain_params.controller.Nc=4")]
    sc = parse_scenario(plan(builtin_text("paper-formation"), sets, "v")[0].toml)
    assert (fleet_brains(sc)["A"].params.controller.Np, fleet_brains(sc)["A"].params.controller.Nc) == (5, 4)
    code, _, err = fleet("sweep", "paper-formation", "--set", "brain_params.controller.Np=5,10", "--out", str(tmp_path))
    assert code == 2 and err.startswith("error: run 1 (brain_params.controller.Np=5): vessel A: brain 'paper': "
                                        "brain_params.controller: controller.Nc must not exceed controller.Np"), err


def test_the_plan_is_the_product_with_the_first_key_slowest():
    specs = plan(builtin_text("paper-formation"), [parse_set("brain_params.controller.separation=true,false"),
                                                   parse_set("seed=1..3")], "v")
    assert [tuple(s.overrides.values()) for s in specs] == [(a, b) for a in (True, False) for b in (1, 2, 3)]
    assert [parse_scenario(s.toml).seed for s in specs] == [1, 2, 3, 1, 2, 3]
    assert len({s.run for s in specs}) == len({s.key for s in specs}) == 6


@pytest.mark.parametrize("args, message", [
    (["--set", "docking.max_atempts=1"], "--set docking.max_atempts: unknown key 'docking.max_atempts'"),
    (["--set", "sim.t_max=\"60\""], "--set sim.t_max: sim.t_max: Input should be a valid number"),
    (["--set", "sim.t_max=60.0,-1.0"], "--set sim.t_max=-1.0: sim.t_max: Input should be greater than 0"),
    (["--set", "start.box=[0,0,1,1]", "--set", FOUR_DRAWN], "--set start.box, vessel: start.box is too small for 4 vessels"),
    (["--seeds", "1..3", "--set", "seed=4"], "--seeds and --set seed: give the seeds once"),
    (["--seeds", "1-3"], "--seeds '1-3': expected A..B"),
    (["--keep-logs", "some"], "--keep-logs 'some': expected one of none, failed, all"),
    (["--jobs", "0"], "--jobs 0: expected at least 1"),
    (["--scheduler", "localhost"], "--scheduler 'localhost': expected an address like tcp://host:8786"),
])
def test_bad_input_is_exit_2_one_line_and_no_output(fleet, tmp_path, args, message):
    code, _, err = fleet("sweep", "paper-formation", *args, "--out", str(tmp_path / "out"))
    lines = err.strip().splitlines()
    assert code == 2 and len(lines) == 1 and lines[0].startswith("error: " + message), err
    assert not (tmp_path / "out").exists()


# --- cache key, statistics ----------------------------------------------------------------------------

def test_the_cache_key_depends_on_the_scenario_the_overrides_and_the_code():
    base = cache_key("seed = 1\n", {"seed": 1}, "0.1.0+abc")
    assert cache_key("seed = 1\n", {"seed": 1}, "0.1.0+abc") == base
    assert len({base, cache_key("seed = 2\n", {"seed": 1}, "0.1.0+abc"),
                cache_key("seed = 1\n", {"seed": 2}, "0.1.0+abc"),
                cache_key("seed = 1\n", {"seed": 1}, "0.1.0+abd")}) == 4
    assert cache_key("", {"a": 1, "b": [1.5]}, "v") == cache_key("", {"b": [1.5], "a": 1}, "v")
    assert code_version().startswith("0.1.0+")


@pytest.mark.parametrize("k, n, lo, hi", [
    # reference values: statsmodels proportion_confint(k, n, method="wilson")
    (5, 10, 0.2365930905, 0.7634069095),
    (0, 10, 0.0, 0.2775327998),
    (10, 10, 0.7224672002, 1.0),
])
def test_wilson_interval(k, n, lo, hi):
    np_lo, np_hi = wilson(k, n)
    assert (np_lo, np_hi) == pytest.approx((lo, hi), abs=1e-9)


@pytest.mark.parametrize("k, n", [(1, 3), (81, 263), (199, 200)])
def test_wilson_bounds_are_the_roots_of_the_score_test(k, n):
    # p inside the interval  <=>  (k/n - p)^2 <= z^2 p (1 - p) / n
    for p in wilson(k, n):
        assert (k / n - p) ** 2 == pytest.approx(1.959963984540054 ** 2 * p * (1 - p) / n, rel=1e-9)


def test_the_wilson_interval_holds_the_observed_rate():
    for n in range(1, 301):
        for k in (0, n // 3, n):
            lo, hi = wilson(k, n)
            assert 0.0 <= lo <= k / n <= hi <= 1.0, (k, n)


def test_wilson_interval_of_no_runs_is_undefined():
    assert all(math.isnan(x) for x in wilson(0, 0))


def test_median_interval_brackets_the_median_and_is_reproducible():
    values = [1.0, 2.0, 3.0, 4.0, 100.0]
    lo, hi = median_interval(values)
    assert lo <= 3.0 <= hi and median_interval(values) == (lo, hi)
    assert median_interval([2.5]) == (2.5, 2.5)


def test_groups_count_rates_per_value_of_each_key():
    rows = [{"k": v, "ok": ok, "error": err, "collisions": c, "min_distance_m": d, "err_y_mm": None,
             "captured_attempt": None}
            for v, ok, err, c, d in [(1, True, "", 0, 1.2), (1, False, "", 1, 0.4), (2, False, "X: y (a/b.py:1)", None, None)]]
    one, two = summarise_groups(rows, ["k"])
    assert (one.value, one.runs, one.ok, one.ran, one.collision_free) == ("1", 2, 1, 2, 1)
    assert one.success[0] == 0.5 and one.min_distance_median_m == pytest.approx(0.8)
    assert (two.runs, two.ok, two.ran, two.min_distance_median_m) == (1, 0, 0, None)
    assert math.isnan(two.collision_free_rate[0])


# --- the worker --------------------------------------------------------------------------------------

def _spec(name: str, *sets: str):
    return plan(builtin_text(name), [parse_set(s) for s in sets], code_version())


def test_a_run_is_a_plain_row_of_the_outcome():
    spec = _spec("paper-docking-current", "task.attempts=1", "sim.t_max=60.0")[0]
    row = run_one(spec.toml, spec.run)
    assert list(row) == list(ROW_COLUMNS)
    assert (row["ok"], row["error"], row["attempts"], row["captured_attempt"]) == (False, "", 1, None)
    assert row["brains"] == "paper"
    assert row["err_y_mm"] == pytest.approx(52.8, abs=1.0)  # the paper's ≈ 5.3 cm first attempt
    assert json.loads(json.dumps(row)) == row


def test_a_run_that_raises_is_a_row_naming_the_error_and_where():
    row = run_one('name = "cut-short"\n[sim]\nt_max = ', "cut-short")  # a scenario the worker cannot read
    assert list(row) == list(ROW_COLUMNS) and row["ok"] is False and row["attempts"] is None
    assert re.fullmatch(r"ScenarioError: cut-short: not valid TOML: .+ \(fleet/scenario\.py:\d+\)", row["error"])


# --- whole sweeps (processes) ------------------------------------------------------------------------

@pytest.mark.slow
def test_the_local_pool_and_a_dask_cluster_give_the_same_rows(fleet, tmp_path):
    distributed = pytest.importorskip("distributed")
    args = ["sweep", "paper-formation", *SHORT_FORMATION, "--seeds", "1..8", "--set", "brain_params.controller.separation=true,false"]
    code, out, _ = fleet(*args, "--jobs", "2", "--out", str(tmp_path / "pool"))
    assert code == 0 and "by brain_params.controller.separation" in out
    with distributed.LocalCluster(n_workers=2, threads_per_worker=1, processes=True, dashboard_address=None) as cluster:
        code, _, err = fleet(*args, "--scheduler", cluster.scheduler_address, "--out", str(tmp_path / "dask"))
    assert code == 0, err
    pool, dask = _rows(tmp_path / "pool"), _rows(tmp_path / "dask")
    assert len(pool) == 16 and len({r["min_distance_m"] for r in pool}) > 2  # the seeds draw different starts
    assert _without_timing(pool) == _without_timing(dask)
    assert (tmp_path / "pool" / "plots" / "brain_params_controller_separation.png").stat().st_size > 0
    summary = list(csv.DictReader((tmp_path / "pool" / "summary.csv").open()))
    assert [(r["value"], r["runs"]) for r in summary] == [("true", "8"), ("false", "8")]


@pytest.mark.slow
def test_a_sweep_run_again_runs_only_the_runs_it_lacks(tmp_path):
    specs = _spec("paper-formation", "sim.t_max=3.0", FOUR_DRAWN, "seed=1..6")
    first = run_sweep(specs, tmp_path, jobs=2)
    assert (first.executed, first.cached, len(first.rows)) == (6, 0, 6)
    for spec in specs[1:3]:
        (tmp_path / "cache" / f"{spec.key}.json").unlink()
    again = run_sweep(specs, tmp_path, jobs=2)
    assert (again.executed, again.cached) == (2, 4)
    assert _without_timing(again.rows) == _without_timing(first.rows)
    assert (run_sweep(specs, tmp_path, jobs=2).executed, len(again.rows)) == (0, 6)


@pytest.mark.slow
def test_an_interrupted_sweep_keeps_what_finished_and_resumes(tmp_path):
    specs = _spec("paper-formation", "sim.t_max=3.0", FOUR_DRAWN, "seed=1..6")

    def ctrl_c_after_two(done: int, to_run: int, cached: int) -> None:
        if done == 2:
            raise KeyboardInterrupt

    stopped = run_sweep(specs, tmp_path, jobs=1, progress=ctrl_c_after_two)
    assert stopped.interrupted and (stopped.executed, len(stopped.rows)) == (2, 2)
    assert len(list((tmp_path / "cache").glob("*.json"))) == 2
    resumed = run_sweep(specs, tmp_path, jobs=2)
    assert (resumed.executed, resumed.cached, len(resumed.rows)) == (4, 2, 6) and not resumed.interrupted


@pytest.mark.slow
def test_a_failing_run_is_a_row_and_the_others_complete(tmp_path):
    specs = _spec("paper-formation", "sim.t_max=3.0", FOUR_DRAWN, "seed=1..4")
    broken = dataclasses.replace(specs[1], toml=specs[1].toml.replace("t_max = 3.0", "t_max = -3.0"))
    result = run_sweep([specs[0], broken, *specs[2:]], tmp_path, jobs=2)
    errors = [r["error"] for r in result.rows]
    assert (result.executed, len(result.rows)) == (4, 4)
    assert errors[1].startswith("ScenarioError: ") and "sim.t_max" in errors[1]
    assert errors[:1] + errors[2:] == ["", "", ""] and all(r["min_distance_m"] for r in result.rows[2:])
    assert json.loads((tmp_path / "cache" / f"{broken.key}.json").read_text())["row"]["error"] == errors[1]


@pytest.mark.slow
def test_keep_logs_failed_writes_only_the_failed_runs_logs(fleet, tmp_path):
    code, _, err = fleet("sweep", "paper-docking-current", *SHORT_DOCKING, "--set", "brain_params.docking.max_attempts=1,2",
                         "--keep-logs", "failed", "--jobs", "2", "--out", str(tmp_path))
    assert code == 0, err
    once, twice = _rows(tmp_path)
    assert (once["ok"], twice["ok"], twice["captured_attempt"]) == ("False", "True", "2")
    logs = sorted((tmp_path / "logs").iterdir())
    assert [p.name for p in logs] == [f"{once['run']}.mcap"]
    contents = read_log(logs[0])
    assert not contents.truncated and contents.scenario_metadata["run"] == once["run"]
    assert any(m.topic.endswith("/truth") for m in contents.messages)


@pytest.mark.slow
def test_the_command_module_imports_nothing_heavy():
    code = ("import sys, fleet.cli\nprint(' '.join(m for m in ('pandas', 'pyarrow', 'dask', 'distributed', "
            "'matplotlib', 'rich.progress', 'fleet.run.sweep_runner') if m in sys.modules))")
    proc = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120)
    assert proc.returncode == 0 and proc.stdout.split() == [], proc.stderr + proc.stdout


@pytest.mark.slow
def test_kill_9_of_a_sweep_takes_its_pool_workers_with_it(tmp_path):
    """The workers ask for SIGTERM when the sweep dies, however it dies (as fleet run's children do)."""
    sweep = subprocess.Popen([*FLEET, "sweep", "paper-formation", "--set", "sim.t_max=20.0", "--set", FOUR_DRAWN,
                              "--seeds", "1..40", "--jobs", "2", "--out", str(tmp_path)],
                             stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    workers: list[int] = []
    try:
        deadline = time.monotonic() + 120
        while len(workers := [p for p in descendants(sweep.pid) if b"spawn_main" in _cmdline(p)]) < 2:
            assert sweep.poll() is None and time.monotonic() < deadline, "the pool did not start"
            time.sleep(0.05)  # another process's children: nothing to wait on
        sweep.kill()
        sweep.wait()
        print(f"\nkill -9 of the sweep: its {len(workers)} workers exited after {all_gone(workers, 30):.2f} s")
    finally:
        if sweep.poll() is None:
            sweep.kill()
        for pid in (p for p in workers if running(p)):  # whatever failed, nothing is left running
            os.kill(pid, signal.SIGKILL)


@pytest.mark.slow
def test_sigterm_ends_a_sweep_as_ctrl_c_does_keeping_the_finished_rows(tmp_path):
    sweep = subprocess.Popen([*FLEET, "sweep", "paper-formation", "--set", "sim.t_max=10.0", "--set", FOUR_DRAWN,
                              "--seeds", "1..40", "--jobs", "2", "--out", str(tmp_path), "--no-progress"],
                             stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        deadline = time.monotonic() + 120
        while not list((tmp_path / "cache").glob("*.json")):  # the first row written
            assert sweep.poll() is None and time.monotonic() < deadline, "no run finished"
            time.sleep(0.05)  # another process's files: nothing to wait on
        sweep.send_signal(signal.SIGTERM)
        out, err = sweep.communicate(timeout=60)
    finally:
        if sweep.poll() is None:
            sweep.kill()
    kept = len(list((tmp_path / "cache").glob("*.json")))
    assert sweep.returncode == 130, err
    assert f"error: interrupted: {kept} of 40 runs done (cached)" in err and "leaked" not in err and 1 <= kept < 40


def _cmdline(pid: int) -> bytes:
    try:
        with open(f"/proc/{pid}/cmdline", "rb") as f:
            return f.read()
    except OSError:
        return b""
