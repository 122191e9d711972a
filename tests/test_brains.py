"""The brain interface (fleet/brain.py, fleet/brains.py): finding brains, their parameters, the checks
of every decision, and what a failing brain does to a run (in process; the multi-process cases are in
tests/test_brains_fleet.py)."""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pytest

from fleet.brain import BrainError, BrainEvent, Decision, checked_messages, neighbours_B, neighbours_W
from fleet.brains import describe, find, fleet_brains, registered
from fleet.logs.outcome import summarise
from fleet.model import VesselParams, allocate, body_force
from fleet.protocol import Event, Neighbour, Obs, Status, decode
from fleet.run.inprocess import MemorySink, run_inprocess
from fleet.scenario import parse_scenario
from fleet.tasks import task_of
from tests.brains import FAILING, write_module

DOCK = """
name = "dock"
{brain}
[sim]
t_max = {t_max}
[docking]
port = [2.0, 0.0, 0.0]
[[vessel]]
id = "A"
pose = [0.0, 1.0, 0.0]
"""


def dock_scenario(brain: str = "", t_max: float = 5.0):
    return parse_scenario(DOCK.format(brain=brain, t_max=t_max))


def obs(tick: int = 0, neighbours=(), latched_to=None) -> Obs:
    return Obs(tick=tick, t=tick * 0.2, nav=[1.0, 2.0, math.pi / 2, 0.0, 0.0, 0.0],
               neighbours=[Neighbour(id=i, dx=dx, dy=dy, dpsi=p) for i, dx, dy, p in neighbours],
               inbox=[], latched_to=latched_to)


# -- finding brains ------------------------------------------------------------------------------------
def test_the_built_in_brains_are_registered_as_any_package_registers_its_own():
    assert {"paper", "pid", "consensus"} <= set(registered())
    pid = describe(find("pid"))
    assert pid["package"] == "usv-fleet" and pid["source"].endswith("vessel_agent.pid:PidBrain")
    assert {p["name"]: p["default"] for p in pid["params"]}["kp"] == 0.8
    # the rest of its configuration is the scenario's own tables
    paper = {p["name"]: p["default"] for p in describe(find("paper"))["params"]}
    assert list(paper) == ["controller", "formation", "docking", "route_speed"] and paper["route_speed"] == 0.5
    assert paper["controller"]["Np"] == 10 and paper["formation"]["k"] == 0.07 and paper["docking"]["duration"] == 40.0


def test_a_brain_module_beside_the_scenario_is_found(tmp_path):
    write_module(tmp_path, "beside_brain", """
        from fleet.brain import Brain, Decision

        class Idle(Brain):
            '''Thrusters off.'''
            def step(self, obs):
                return Decision(thrust=(0.0, 0.0, 0.0, 0.0))
        """)
    found = find("beside_brain:Idle", tmp_path)
    assert found.summary == "Thrusters off." and found.source.startswith("module ")
    assert str(tmp_path) not in __import__("sys").path  # the folder is looked in, not left on the path


@pytest.mark.parametrize("module, name, message", [
    (None, "nope", "unknown brain 'nope': registered are consensus, paper, pid, policy"),
    ("raises", "raises:B", "brain 'raises:B': cannot import raises: ZeroDivisionError: division by zero"),
    ("fine", "fine:missing", "brain 'fine:missing': module fine has no missing"),
    ("fine", "fine:function", "brain 'fine:function': <function function at"),
    ("fine", "fine:NoStep", "brain 'fine:NoStep': NoStep does not define step"),
])
def test_a_brain_that_cannot_be_found_is_one_line_naming_it(tmp_path, module, name, message):
    write_module(tmp_path, "raises", "1 / 0\n")
    write_module(tmp_path, "fine", """
        from fleet.brain import Brain

        def function(ctx):
            pass

        class NoStep(Brain):
            pass
        """)
    with pytest.raises(BrainError) as err:
        find(name, tmp_path)
    assert str(err.value).startswith(message) and "\n" not in str(err.value)


# -- what a brain is told ----------------------------------------------------------------------------------
def _reachable(root):
    """Every object reachable from ``root`` through attributes, fields, items, keys and values."""
    seen, stack = set(), [root]
    while stack:
        obj = stack.pop()
        if id(obj) in seen:
            continue
        seen.add(id(obj))
        yield obj
        if isinstance(obj, (str, bytes, int, float, bool, type(None))):
            continue
        if isinstance(obj, dict):
            stack += [*obj.keys(), *obj.values()]
        elif isinstance(obj, (list, tuple, set, frozenset)):
            stack += list(obj)
        elif hasattr(type(obj), "model_fields"):  # a pydantic model
            stack += [getattr(obj, f) for f in type(obj).model_fields]
        elif hasattr(obj, "__dataclass_fields__"):
            stack += [getattr(obj, f) for f in obj.__dataclass_fields__]
        else:
            stack += list(vars(obj).values()) if hasattr(obj, "__dict__") else []


@pytest.mark.parametrize("name", ["paper-mission", "paper-docking-combined"])
def test_a_brain_is_told_only_what_its_vessel_may_know(name):
    from fleet.run.loading import load
    from fleet.scenario import DisturbanceTable, ModelConfig, Scenario, SimConfig, VesselConfig

    sc = load(name, sets=("vessel[0].prediction_model={Xu=0.1}",)).scenario
    true_model = sc.model.params()
    for vessel, brain in fleet_brains(sc).items():
        ctx = brain.context(sc, vessel)
        found = list(_reachable(ctx))
        assert ctx.model.Xu == (0.1 if vessel == sc.ids[0] else true_model.Xu)
        assert not [o for o in found if isinstance(o, (Scenario, ModelConfig, SimConfig, VesselConfig, DisturbanceTable))]
        if vessel == sc.ids[0]:
            assert not [o for o in found if isinstance(o, VesselParams) and o == true_model]
        others = {tuple(v.pose) for v in sc.vessel if v.id != vessel} | {tuple(v.pose[:2]) for v in sc.vessel if v.id != vessel}
        assert not [o for o in found if isinstance(o, tuple) and tuple(o) in others]
        values = {tuple(d.params["value"]) for d in sc.disturbance}
        assert not [o for o in found if isinstance(o, tuple) and tuple(o) in values]
        assert ctx.fleet == tuple(sc.ids) and ctx.briefing == task_of(sc).build(sc).briefing(vessel)


# -- parameters -----------------------------------------------------------------------------------------
def test_the_fleet_brain_params_apply_to_its_vessels_and_a_vessel_table_overrides_them():
    sc = parse_scenario("""
name = "mixed"
brain = "pid"
[brain_params]
kp = 0.5
ki = 0.0
[[vessel]]
id = "A"
[[vessel]]
id = "B"
brain_params = { kp = 0.9 }
[[vessel]]
id = "C"
brain = "consensus"
brain_params = { k_c = 0.3 }
""")
    assert [sc.brain_of(v) for v in sc.ids] == [
        ("pid", {"kp": 0.5, "ki": 0.0}), ("pid", {"kp": 0.9, "ki": 0.0}), ("consensus", {"k_c": 0.3})]
    brains = fleet_brains(sc)
    assert (brains["A"].params.kp, brains["B"].params.kp, brains["B"].params.ki) == (0.5, 0.9, 0.0)
    record = brains["C"].record()
    assert record == {"name": "consensus", "source": "entry point usv_fleet.brains: "
                      "vessel_agent.consensus:ConsensusBrain", "package": "usv-fleet",
                      "version": brains["C"].found.version, "params": record["params"]}
    assert record["params"]["k_c"] == 0.3 and record["params"]["controller"]["Np"] == 10


@pytest.mark.parametrize("params, message", [
    ('kp = "1"', "vessel A: brain 'pid': brain_params.kp: Input should be a valid number"),
    ("kp = -1.0", "vessel A: brain 'pid': brain_params.kp: Input should be greater than 0"),
    ("gain = 1.0", "vessel A: brain 'pid': brain_params.gain: unknown parameter"),
])
def test_a_bad_parameter_is_one_line_naming_the_vessel_the_brain_and_the_field(params, message):
    sc = dock_scenario(f'brain = "pid"\n[brain_params]\n{params}')
    with pytest.raises(BrainError, match=f"^{message}"):
        fleet_brains(sc)


# -- the parts ------------------------------------------------------------------------------------------
@pytest.mark.parametrize("tau", [(2.0, 1.0, 0.3), (0.0, 0.0, -0.4), (-3.0, 2.5, 0.0), (1.0, -1.0, 1.0)])
def test_the_thrust_allocation_inverts_eq_7_8_within_saturation(tau):
    p = VesselParams()
    thrust, saturated = allocate(tau, p)
    assert not saturated
    np.testing.assert_allclose(body_force(thrust, p), tau, atol=1e-12)


def test_a_wrench_beyond_the_thrusters_is_scaled_down_keeping_its_direction():
    p = VesselParams()
    thrust, saturated = allocate((30.0, 4.0, 1.0), p)
    assert saturated and max(abs(f) for f in thrust) == pytest.approx(p.thrust_max)
    got, want = np.array(body_force(thrust, p)), np.array([30.0, 4.0, 1.0])
    np.testing.assert_allclose(got / np.linalg.norm(got), want / np.linalg.norm(want), atol=1e-12)


def test_neighbours_in_either_frame():
    o = obs(neighbours=[("B", 2.0, 0.0, 0.1)])  # 2 m ahead of a vessel at (1, 2) heading north
    assert neighbours_B(o)["B"] == (2.0, 0.0, 0.1)
    x, y, psi = neighbours_W(o)["B"]
    assert (x, y, psi) == pytest.approx((1.0, 4.0, math.pi / 2 + 0.1))


# -- the shell's checks of a decision --------------------------------------------------------------------
def test_a_decision_becomes_the_command_status_and_events_it_says():
    cmd, status, events = checked_messages(
        Decision(thrust=np.array([1.0, 2.0, 3.0, -4.0]), phase="docking", attempt=2, ref=(1.0, 2.0, 0.5),
                 pred=np.zeros((3, 6)), cost=4.5, solve_ms=0.25, formation_error=0.1,
                 events=[BrainEvent("attempt_started", {"attempt": 2})]),
        obs(tick=7), "A", thrust_max=6.0, measured_ms=9.0)
    assert (cmd.tick, cmd.thrust, cmd.phase, cmd.attempt) == (7, [1.0, 2.0, 3.0, -4.0], "docking", 2)
    assert (status.ref, status.pred, status.cost, status.solve_ms, status.saturated) == (
        [1.0, 2.0, 0.5], [[0.0, 0.0]] * 3, 4.5, 0.25, 0)
    assert [(e.kind, e.vessel, e.tick, e.detail) for e in events] == [("attempt_started", "A", 7, {"attempt": 2})]


def test_a_minimal_decision_logs_where_the_vessel_is_and_the_measured_time():
    _, status, events = checked_messages(Decision(thrust=[0.0] * 4), obs(), "A", 6.0, measured_ms=1.5)
    assert (status.ref, status.pred, status.solve_ms, status.phase, status.formation_error) == (
        [1.0, 2.0, math.pi / 2], [], 1.5, "forming", None)
    assert events == []


def test_thrusts_beyond_the_bound_are_saturated_and_counted():
    cmd, status, _ = checked_messages(Decision(thrust=[7.0, -9.0, 1.0, 6.0]), obs(), "A", 6.0, 0.0)
    assert cmd.thrust == [6.0, -6.0, 1.0, 6.0] and status.saturated == 2


@pytest.mark.parametrize("decision, message", [
    ([0.0] * 4, "step returned list, not a Decision"),
    (Decision(thrust=[0.0] * 3), r"thrust has shape \(3,\), expected \(4,\)"),
    (Decision(thrust=[0.0, math.nan, 0.0, 0.0]), r"thrust is not finite: \[0.0, nan, 0.0, 0.0\]"),
    (Decision(thrust=["a"] * 4), "thrust is not four numbers"),
    (Decision(thrust=[0.0] * 4, phase="sailing"), "decision.phase: Input should be 'forming'"),
    (Decision(thrust=[0.0] * 4, cost=math.inf), "decision.cost: Input should be a finite number"),
    (Decision(thrust=[0.0] * 4, announce={"Mode": 1}), "decision.announce: key 'Mode' is not snake_case"),
    (Decision(thrust=[0.0] * 4, announce={"m": {"n": 1}}), "decision.announce: m is not a bool, an int64"),
    (Decision(thrust=[0.0] * 4, events=[BrainEvent("latched")]), "decision.events: a brain reports only"),
])
def test_a_decision_that_cannot_be_sent_is_a_brain_error(decision, message):
    with pytest.raises(BrainError, match=f"^{message}"):
        checked_messages(decision, obs(), "A", 6.0, 0.0)


# -- a failing brain in a run ------------------------------------------------------------------------------
@pytest.mark.parametrize("how, error, message", [
    ("raise", "RuntimeError", "lost its mind at tick 3"),
    ("nan", "BrainError", "thrust is not finite: [nan, 0.0, 0.0, 0.0]"),
])
def test_a_brain_that_fails_stops_its_agent_and_its_vessel_drifts(tmp_path, capsys, how, error, message):
    write_module(tmp_path, "failing", FAILING)
    sc = dock_scenario(f'brain = "failing:Failing"\n[brain_params]\nhow = "{how}"')
    sink = MemorySink()
    result = run_inprocess(sc, sink=sink, beside=tmp_path)
    assert result.lost == ["A"] and not result.mission_ok
    events = [decode(p, Event) for k, p, _ in sink.messages if k.endswith("/events")]
    failed = [e for e in events if e.kind == "brain_error"]
    assert [(e.vessel, e.tick, e.detail) for e in failed] == [
        ("A", 3, {"brain": "failing:Failing", "error": error, "message": message})]
    assert [e.tick for e in events if e.kind == "vessel_lost"] == [3]
    assert sum(k.endswith("/cmd") for k, _, _ in sink.messages) == 3  # ticks 0–2: nothing sent from tick 3 on
    statuses = [decode(p, Status) for k, p, _ in sink.messages if k.endswith("/status")]
    assert [s.saturated for s in statuses] == [1, 1, 1]  # 7.5 N asked, 6 N applied
    summary = summarise(sc, ((k, p) for k, p, _ in sink.messages))
    assert not summary.ok and summary.brains == {"A": "failing:Failing"}
    assert [(f.vessel, f.brain, f.tick, f.error, f.message) for f in summary.brain_errors] == [
        ("A", "failing:Failing", 3, error, message)]
    assert "Traceback" in capsys.readouterr().err  # the traceback goes to the agent's stderr



# -- the command line ------------------------------------------------------------------------------------
@pytest.mark.parametrize("setting, message", [
    ('--set=brain="nope"', "error: unknown brain 'nope': registered are consensus, paper, pid, policy"),
    ('--set=brain="bad_brains:Forgetful"', "error: vessel A: brain 'bad_brains:Forgetful': Forgetful.__init__ must call "
                                     "super().__init__(ctx)"),
    ('--set=brain="bad_brains:Broken"', "error: brain bad_brains:Broken of vessel A cannot be built: ValueError: no dock"),
    ('--set=brain="gone:Brain"', "error: brain 'gone:Brain': cannot import gone: ModuleNotFoundError"),
    ('--set=brain="bad_brains:function"', "error: brain 'bad_brains:function': <function function at"),
    ('--set=brain_params={kp="1"}', "error: vessel A: brain 'pid': brain_params.kp: Input should be a valid number"),
])
def test_a_bad_brain_is_one_line_exit_2_before_anything_starts(_fleet, tmp_path, setting, message):
    write_module(tmp_path, "bad_brains", """
        from fleet.brain import Brain

        def function(ctx):
            pass

        class Forgetful(Brain):
            def __init__(self, ctx):
                self.gain = 1.0

            def step(self, obs):
                pass

        class Broken(Brain):
            def __init__(self, ctx):
                raise ValueError("no dock")

            def step(self, obs):
                pass
        """)
    (tmp_path / "s.toml").write_text(DOCK.format(brain='brain = "pid"', t_max=5.0))
    proc = _fleet("run", "s.toml", setting, "--runs", "runs", cwd=tmp_path)
    assert proc.returncode == 2 and proc.stderr.startswith(message) and proc.stderr.count("\n") == 1
    assert not (tmp_path / "runs").exists() or not any((tmp_path / "runs").iterdir())


def test_fleet_brains_lists_every_brain_with_its_parameters(_fleet):
    listed = json.loads(_fleet("brains", "--json").stdout)
    assert {b["name"] for b in listed["brains"]} >= {"paper", "pid", "consensus", "policy"} and listed["errors"] == []
    table = _fleet("brains").stdout
    assert "k_c = 0.6" in table and "kp = 0.8" in table


def test_the_json_schemas_in_docs_are_those_of_the_messages(_fleet, tmp_path):
    assert _fleet("schema", "--out", str(tmp_path)).returncode == 0
    docs = Path(__file__).resolve().parents[1] / "docs" / "schema"
    written = sorted(p.name for p in tmp_path.iterdir())
    assert written == sorted(p.name for p in docs.iterdir()) and "fleet.Obs.json" in written
    for name in written:
        assert json.loads((docs / name).read_text()) == json.loads((tmp_path / name).read_text()), name


# -- the built-in baselines -----------------------------------------------------------------------------------
@pytest.mark.slow  # two to three in-process runs of a minute or more simulated
@pytest.mark.parametrize("brain", ["pid", "consensus"])
def test_the_baselines_form_the_paper_line_without_a_collision(brain):
    from fleet.run.loading import load

    sc = load("paper-formation", sets=(f'brain="{brain}"',)).scenario
    sink = MemorySink()
    result = run_inprocess(sc, sink=sink)
    summary = summarise(sc, ((k, p) for k, p, _ in sink.messages))
    assert result.reason == "goal met" and summary.ok and summary.time_to_formation is not None
    assert summary.collisions == 0 and summary.brains == dict.fromkeys("ABCD", brain)


@pytest.mark.slow
def test_pid_docks_in_the_mismatch_case():
    from fleet.run.loading import load

    sc = load("paper-docking-mismatch", sets=('brain="pid"',)).scenario
    sink = MemorySink()
    run_inprocess(sc, sink=sink)
    summary = summarise(sc, ((k, p) for k, p, _ in sink.messages))
    assert summary.ok and any(a.captured for a in summary.attempts)
