"""The referee (fleet/task.py, fleet/tasks.py, world/tasks.py): tasks found like brains, judged from
the truth alone, and what a bad task or a task that fails does to a run — in process; the readers of
a real `fleet run` are in tests/test_tasks_fleet.py."""

from __future__ import annotations

import json
import math
from dataclasses import dataclass

import pytest

from fleet.logs.outcome import summarise
from fleet.protocol import Event, decode
from fleet.run.inprocess import MemorySink, run_inprocess
from fleet.scenario import parse_scenario
from fleet.task import Moment, TaskError
from fleet.tasks import task_of
from tests.brains import (BROKEN_TASK, BROKEN_TASK_SCENARIO, DOCK_AT_PORT as DOCK, LIAR, MISSION_OF_LIARS as MISSION,
                          write_module)

def run(text: str, folder=None):
    sc = parse_scenario(text)
    sink = MemorySink()
    result = run_inprocess(sc, sink=sink, beside=folder)
    events = [decode(p, Event) for k, p, _ in sink.messages if k.endswith("/events")]
    return result, summarise(sc, ((k, p) for k, p, _ in sink.messages)), events


# -- finding tasks ------------------------------------------------------------------------------------
def test_the_built_in_tasks_are_registered_and_listed_with_their_parameters(_fleet):
    listed = json.loads(_fleet("tasks", "--json").stdout)
    assert listed["errors"] == []
    tasks = {t["name"]: t for t in listed["tasks"]}
    assert set(tasks) >= {"formation", "fixed_dock", "mission", "station_keeping", "waypoints"}
    assert tasks["waypoints"]["source"] == "entry point usv_fleet.tasks: world.tasks:Waypoints"
    params = {p["name"]: p for p in tasks["station_keeping"]["params"]}
    assert params["pose"]["required"] and params["radius"]["default"] == 0.5 and params["hold"]["default"] == 30.0
    assert "pose (required)" in _fleet("tasks").stdout


def test_a_scenario_without_a_task_table_gets_the_task_its_docking_implies():
    assert task_of(parse_scenario(DOCK.format(brain="paper"))).name == "fixed_dock"
    assert task_of(parse_scenario(MISSION)).name == "mission"


@pytest.mark.parametrize("task, message", [
    ('kind = "nope"', "error: unknown task 'nope': registered are fixed_dock, formation, mission, station_keeping, waypoints"),
    ('kind = "station_keeping"\npose = [1.0, 1.0, 0.0]\nradius = "1"',
     "error: task 'station_keeping': task.radius: Input should be a valid number"),
    ('kind = "station_keeping"', "error: task 'station_keeping': task.pose: Field required"),
    ('kind = "station_keeping"\npose = [1.0, 1.0, 0.0]\nspeed = 1.0', "error: task 'station_keeping': task.speed: unknown parameter"),
    ('kind = "mission"', "error: task 'mission': a mission needs at least two vessels"),
    ('kind = "formation"', "error: task 'formation': a formation needs at least two vessels"),
    ('kind = "waypoints"\npoints = [[3.0, 4.0], [30.0, 40.0]]\nmax_distance = 20.0',
     "error: task 'waypoints': waypoints: point 2 [30, 40] is 50 m from A's start, beyond task.max_distance = 20 m"),
    ('kind = "waypoints"\npoints = [[3.0, 4.0]]\nvessel = "Z"',
     "error: task 'waypoints': waypoints: task.vessel 'Z' is not a vessel of the scenario (A)"),
    ('kind = "absent:Task"', "error: task 'absent:Task': cannot import absent: ModuleNotFoundError"),
])
def test_a_bad_task_is_one_line_exit_2_before_anything_starts(_fleet, tmp_path, task, message):
    (tmp_path / "s.toml").write_text(f'name = "one"\n[task]\n{task}\n[[vessel]]\nid = "A"\npose = [0.0, 0.0, 0.0]\n')
    proc = _fleet("run", "s.toml", "--runs", "runs", cwd=tmp_path)
    assert proc.returncode == 2 and proc.stderr.startswith(message) and proc.stderr.count("\n") == 1, proc.stderr
    assert not (tmp_path / "runs").exists() or not any((tmp_path / "runs").iterdir())


def test_a_task_from_a_module_beside_the_scenario_judges_the_run(tmp_path):
    write_module(tmp_path, "mytask", """
        from fleet.task import Task, TaskParams, Verdict

        class AfterParams(TaskParams):
            seconds: float = 1.0

        class After(Task):
            '''Over once `seconds` have passed; a success.'''
            Params = AfterParams

            def judge(self, now):
                return Verdict(over=now.t >= self.ctx.params.seconds, ok=True)

            def figures(self):
                return {"seconds": self.ctx.params.seconds}
        """)
    result, summary, _ = run('name = "after"\nbrain = "pid"\n[task]\nkind = "mytask:After"\nseconds = 0.6\n'
                             '[[vessel]]\nid = "A"\npose = [0.0, 0.0, 0.0]\n', tmp_path)
    assert (result.reason, result.ticks) == ("goal met", 3)
    assert summary.ok and summary.kind == "mytask:After" and summary.figures == {"seconds": 0.6}


# -- judged from the truth --------------------------------------------------------------------------------
def test_a_brain_that_claims_a_fixed_dock_without_moving_fails(tmp_path):
    write_module(tmp_path, "liar", LIAR)
    result, summary, events = run(DOCK.format(brain="liar:Liar"), tmp_path)
    assert (result.reason, result.mission_ok, result.t) == ("time limit", False, pytest.approx(4.0))
    assert not summary.ok and summary.figures == {"docked": [], "first_docked_s": None}
    assert summary.timeline[0].outcome == "announced docked, not latched"
    assert not any(e.kind in ("latched", "mission_complete") for e in events)


def test_a_fleet_that_claims_a_mission_without_moving_fails_and_forms_no_line(tmp_path):
    write_module(tmp_path, "liar", LIAR)
    result, summary, events = run(MISSION, tmp_path)
    assert (result.reason, result.mission_ok) == ("time limit", False)
    assert not summary.ok and summary.time_to_formation is None
    f = summary.figures
    assert (f["time_to_formation_s"], f["docked"], f["docked_at_s"], f["closest_line_s"]) == (None, [], [], 0.2)
    assert f["closest_line_m"] == pytest.approx(math.hypot(-16.0 - 10.0, -4.0 - 2.0))  # C, unmoved, from its slot
    assert {t.vessel: t.outcome for t in summary.timeline}["B"] == "announced docked, not latched"
    assert [e.kind for e in events if e.kind in ("formation_reached", "mission_complete")] == []


def test_a_task_that_raises_ends_the_run_with_a_task_error_and_a_complete_log(tmp_path):
    write_module(tmp_path, "broken", BROKEN_TASK)
    result, summary, events = run(BROKEN_TASK_SCENARIO, tmp_path)
    assert (result.reason, result.ticks, result.mission_ok) == ("task error", 5, False)
    errors = [e for e in events if e.kind == "task_error"]
    assert [(e.tick, e.detail) for e in errors] == [
        (5, {"task": "broken:Broken", "error": "ZeroDivisionError", "message": "the referee divided by zero"})]
    assert not summary.ok and summary.task_error == "ZeroDivisionError: the referee divided by zero"
    assert events[-1].kind == "run_finished" and events[-1].detail["reason"] == "task error"


# -- the built-in judges, on a truth of our own -------------------------------------------------------------
@dataclass
class Truth:
    state: list
    latched_to: str | None = None
    latch: bool = False
    attempts: int = 0
    attempt_start: float | None = None
    lost: bool = False
    gave_up: bool = False


def judged(text: str, path: list[tuple[float, float, float]]):
    """The task of ``text`` judging a vessel A at each pose of ``path`` in turn (dt 0.2 s)."""
    sc = parse_scenario(text)
    task = task_of(sc).build(sc)
    verdicts = [task.judge(Moment(k + 1, (k + 1) * 0.2, {"A": Truth([x, y, psi, 0.0, 0.0, 0.0])}, ()))
                for k, (x, y, psi) in enumerate(path)]
    return task, verdicts


ONE = 'name = "one"\n[task]\n{task}\n[[vessel]]\nid = "A"\npose = [0.0, 0.0, 0.0]\n'


def test_station_keeping_holds_only_without_leaving_and_gives_its_errors():
    task, verdicts = judged(ONE.format(task='kind = "station_keeping"\npose = [5.0, 0.0, 0.0]\nradius = 0.5\nhold = 1.0'),
                            [(0.0, 0.0, 0.0), (4.7, 0.0, 0.1)] + [(5.0, 0.0, 0.0)] * 3 + [(6.0, 0.0, 0.0)]
                            + [(5.1, 0.0, 0.0)] * 6)
    # arrives at 0.4 s; leaves at 1.2 s, before the hold of 1 s (5 periods); back at 1.4 s, held at 2.4 s
    assert [v.over for v in verdicts] == [False] * 11 + [True] and verdicts[-1].ok
    assert [e.kind for v in verdicts for e in v.events] == ["goal_reached"]
    f = task.figures()
    assert f["time_to_arrive_s"] == pytest.approx(0.4) and f["fraction_inside"] == pytest.approx(10 / 11)
    assert f["max_position_error_m"] == pytest.approx(1.0) and f["max_heading_error_deg"] == pytest.approx(5.729578)


def test_waypoints_passed_in_order_and_a_skipped_one_is_missed():
    pts = 'kind = "waypoints"\npoints = [[4.0, 0.0], [4.0, 4.0], [0.0, 0.0]]\nradius = 1.0'
    # it starts on the last waypoint: that is not a pass; it skips the second
    task, verdicts = judged(ONE.format(task=pts), [(0.0, 0.0, 0.0), (2.0, 0.0, 0.0), (4.0, 0.5, 0.0),
                                                   (2.0, 0.0, 0.0), (0.5, 0.0, 0.0)])
    assert [e.kind for v in verdicts for e in v.events] == ["waypoint_reached", "waypoint_missed", "waypoint_reached"]
    assert verdicts[-1].over and not verdicts[-1].ok
    f = task.figures()
    assert (f["passed"], f["missed"]) == (2, 1)
    assert f["leg_time_s"] == pytest.approx([0.6, 0.4]) and f["cross_track_rms_m"][0] == pytest.approx(
        (0.5 ** 2 / 3) ** 0.5)


def test_a_task_is_the_only_source_of_a_vessels_goal():
    sc = parse_scenario(ONE.format(task='kind = "waypoints"\npoints = [[4.0, 0.0], [4.0, 4.0]]\nradius = 2.0'))
    b = task_of(sc).build(sc).briefing("A")
    assert (b.radius, [(p.x, p.y) for p in b.waypoints]) == (2.0, [(4.0, 0.0), (4.0, 4.0)])
    assert b.waypoints[1].psi == pytest.approx(1.5707963) and b.slot is None and b.port is None


def test_a_formation_of_one_vessel_is_a_task_error():
    with pytest.raises(TaskError, match="a formation needs at least two vessels"):
        task_of(parse_scenario('name = "one"\n[[vessel]]\nid = "A"\npose = [0.0, 0.0, 0.0]\n'))
