"""The sea (fleet/disturbance.py, fleet/disturbances.py, world/disturbances.py): disturbances found like
brains and tasks, each with its own random stream, applied where and when their tables say, and what a
bad or failing disturbance does to a run."""

from __future__ import annotations

import json

import numpy as np
import pytest

from fleet.disturbance import stream
from fleet.disturbances import sea_of
from fleet.logs.outcome import summarise
from fleet.protocol import Event, SeaState, Truth, decode
from fleet.run.inprocess import MemorySink, run_inprocess
from fleet.scenario import ScenarioError, parse_scenario
from tests.brains import write_module
from world.core import World

HEAD = 'name = "sea"\nbrain = "pid"\n[sim]\nt_max = 2.0\n[[vessel]]\nid = "A"\npose = [0.0, 0.0, 0.0]\n'
ONE = HEAD + '[task]\nkind = "station_keeping"\npose = [0.0, 0.0, 0.0]\nhold = 100.0\n'  # held till t_max
TWO = HEAD + '[[vessel]]\nid = "B"\npose = [5.0, 0.0, 1.0]\n'  # a formation
NOISE = '[[disturbance]]\nkind = "sensor_noise"\nvalue = [0.1, 0.1, 0.01]\n'
PUSH = '[[disturbance]]\nkind = "force"\nvalue = [1.0, 0.0, 0.0]\n'


def sensed(text: str, ticks: int = 5) -> list[list[float]]:
    """A's sensed navigation over ``ticks`` periods of a world with every vessel's thrusters off."""
    w = World(parse_scenario(text))
    out = []
    for _ in range(ticks):
        out.append(w.observations()["A"].nav)
        w.step({v: None for v in w.vessels})
    return out


# -- finding disturbances --------------------------------------------------------------------------
def test_the_built_in_disturbances_are_registered_and_listed_with_their_parameters(_fleet):
    listed = json.loads(_fleet("disturbances", "--json").stdout)
    assert listed["errors"] == []
    found = {d["name"]: d for d in listed["disturbances"]}
    assert set(found) >= {"force", "current", "displacement", "sensor_noise", "sensor_bias"}
    assert found["current"]["source"] == "entry point usv_fleet.disturbances: world.disturbances:Current"
    params = {p["name"]: p for p in found["force"]["params"]}
    assert params["value"]["required"] and params["frame"]["default"] == "body"
    assert "value (required)" in _fleet("disturbances").stdout


@pytest.mark.parametrize("table, message", [
    ('kind = "nope"', "error: unknown disturbance 'nope': registered are current, displacement, force, "),
    ('kind = "force"\nvalue = [1.0, 2.0]', "error: disturbance 'force': disturbance[0].value.2: Field required"),
    ('kind = "force"', "error: disturbance 'force': disturbance[0].value: Field required"),
    ('kind = "force"\nvalue = [1.0, 2.0, 3.0]\nframe = "sky"', "error: disturbance 'force': disturbance[0].frame: "),
    ('kind = "sensor_noise"\nvalue = [0.1, -0.1, 0.0]', "error: disturbance 'sensor_noise': disturbance[0].value.1: "
                                                         "Input should be greater than or equal to 0"),
    ('kind = "current"\nvalue = [0.1, 0.0]\nspeed = 1.0', "error: disturbance 'current': disturbance[0].speed: "
                                                         "unknown parameter"),
    ('kind = "current"\nvalue = [0.1, 0.0]\nstart = 5.0\nstop = 2.0', "error: sea.toml: disturbance.0: "
                                                                      "disturbance.stop must be after"),
    ('kind = "absent:Sea"', "error: disturbance 'absent:Sea': cannot import absent: ModuleNotFoundError"),
    ('kind = "idle:Idle"', "error: disturbance 'idle:Idle': Idle defines none of force, displace, sense"),
])
def test_a_bad_disturbance_is_one_line_exit_2_before_anything_starts(_fleet, tmp_path, table, message):
    write_module(tmp_path, "idle", """
        from fleet.disturbance import Disturbance

        class Idle(Disturbance):
            '''Does nothing.'''
        """)
    (tmp_path / "sea.toml").write_text(ONE + f"[[disturbance]]\n{table}\n")
    proc = _fleet("run", "sea.toml", "--runs", "runs", cwd=tmp_path)
    assert proc.returncode == 2 and proc.stderr.startswith(message) and proc.stderr.count("\n") == 1, proc.stderr
    assert not (tmp_path / "runs").exists() or not any((tmp_path / "runs").iterdir())


def test_components_are_named_by_their_kind_unless_named_and_no_name_is_given_twice():
    sc = parse_scenario(ONE + PUSH + '[[disturbance]]\nkind = "current"\nvalue = [0.1, 0.0]\n' + PUSH
                        + '[[disturbance]]\nkind = "force"\nname = "gust"\nvalue = [0.0, 1.0, 0.0]\n')
    assert [d.name for d in sc.disturbance] == ["force", "current", "force-2", "gust"]
    assert sc.disturbance[0].params == {"value": [1.0, 0.0, 0.0]} and sc.disturbance[3].params == {"value": [0.0, 1.0, 0.0]}
    with pytest.raises(ScenarioError, match="disturbance.name 'force' is given to two components"):
        parse_scenario(ONE + PUSH + '[[disturbance]]\nkind = "current"\nname = "force"\nvalue = [0.1, 0.0]\n')


# -- random streams --------------------------------------------------------------------------------
def test_each_component_draws_from_its_own_stream_whatever_else_the_sea_holds():
    alone = sensed(TWO + NOISE)
    assert alone == sensed(TWO + NOISE)  # the same seed, the same sea
    noisy = '[[disturbance]]\nkind = "sensor_noise"\nname = "other"\nvalue = [0.0, 0.0, 0.0]\nvessels = ["B"]\n'
    assert sensed(TWO + PUSH.replace("1.0, 0.0, 0.0", "0.0, 0.0, 0.0") + noisy + NOISE) == alone  # added before it
    assert sensed(TWO + NOISE + noisy) == alone  # added after it
    assert sensed(TWO + NOISE.replace("[[disturbance]]\n", '[[disturbance]]\nname = "n2"\n')) != alone  # its name: another
    assert sensed(TWO.replace('name = "sea"', 'name = "sea"\nseed = 2') + NOISE) != alone


def test_a_stream_is_the_seeds_child_keyed_by_the_components_name():
    a, b = stream(1, "disturbance/waves"), stream(1, "disturbance/waves")
    assert a.random() == b.random() and stream(1, "disturbance/wind").random() != stream(1, "disturbance/waves").random()
    assert stream(2, "disturbance/waves").random() != stream(1, "disturbance/waves").random()


def test_the_relative_sensing_noise_and_the_radios_losses_have_streams_of_their_own():
    lossy = TWO + '[radio]\nloss = 0.5\n[sensing]\nnoise_position = 0.05\n'
    w1, w2 = World(parse_scenario(lossy)), World(parse_scenario(lossy + NOISE))
    for _ in range(5):
        o1, o2 = w1.observations()["B"], w2.observations()["B"]
        assert [(n.dx, n.dy) for n in o1.neighbours] == [(n.dx, n.dy) for n in o2.neighbours]
        assert [e.id for e in o1.inbox] == [e.id for e in o2.inbox]
        for w in (w1, w2):
            w.step({v: None for v in w.vessels})


# -- a disturbance of one's own --------------------------------------------------------------------
PUSHER = """
    import numpy as np
    from fleet.disturbance import Disturbance, DisturbanceParams

    class PushParams(DisturbanceParams):
        newtons: float = 1.0

    class Push(Disturbance):
        '''Pushes every vessel ahead, growing with time.'''

        Params = PushParams

        def force(self, t, states):
            n = len(states)
            return np.column_stack([np.full(n, self.ctx.params.newtons * t), np.zeros(n), np.zeros(n)])
    """


def test_a_disturbance_from_a_module_beside_the_scenario_pushes_where_and_when_its_table_says(tmp_path):
    write_module(tmp_path, "pusher", PUSHER)
    text = TWO + '[[disturbance]]\nkind = "pusher:Push"\nnewtons = 2.0\nvessels = ["B"]\nstart = 0.4\nstop = 1.0\n'
    sink = MemorySink()
    run_inprocess(parse_scenario(text), sink=sink, beside=tmp_path)
    truths = [decode(p, Truth) for k, p, _ in sink.messages if k.endswith("/usv/B/truth")]
    expected = [[2.0 * t.t, 0.0, 0.0] if 0.4 - 1e-9 <= t.t < 1.0 - 1e-9 else [0.0, 0.0, 0.0] for t in truths]
    assert np.allclose([t.tau_d for t in truths], expected, rtol=0, atol=1e-12) and len(truths) >= 10
    unpushed = [decode(p, Truth).tau_d for k, p, _ in sink.messages if k.endswith("/usv/A/truth")]
    assert len(unpushed) == len(truths) and all(tau == [0.0, 0.0, 0.0] for tau in unpushed)
    assert sea_of(parse_scenario(text), tmp_path).record()[0]["name"] == "pusher:Push"


FAILING = """
    from fleet.disturbance import Disturbance

    class Storm(Disturbance):
        '''Fails at t = 1 s.'''

        def force(self, t, states):
            if t >= 1.0:
                raise ZeroDivisionError("the storm divided by zero")
            return None
    """


def test_a_disturbance_that_raises_ends_the_run_with_an_event_and_the_goal_not_met(tmp_path):
    write_module(tmp_path, "storm", FAILING)
    sc = parse_scenario(ONE + '[[disturbance]]\nkind = "storm:Storm"\n')
    sink = MemorySink()
    result = run_inprocess(sc, sink=sink, beside=tmp_path)
    events = [decode(p, Event) for k, p, _ in sink.messages if k.endswith("/events")]
    failed = [e for e in events if e.kind == "disturbance_error"]
    # the period it failed in ends unforced, and the run with it
    assert result.reason == "disturbance error" and not result.mission_ok and result.t == pytest.approx(1.2)
    assert [(e.t, e.detail["disturbance"], e.detail["error"], e.detail["message"]) for e in failed] == [
        (pytest.approx(1.0), "storm_Storm", "ZeroDivisionError", "the storm divided by zero")]
    s = summarise(sc, ((k, p) for k, p, _ in sink.messages))
    assert not s.ok and s.events["disturbance_error"] == 1


def test_a_disturbance_of_the_wrong_shape_is_a_disturbance_error(tmp_path):
    write_module(tmp_path, "wrong", """
        import numpy as np
        from fleet.disturbance import Disturbance

        class Wrong(Disturbance):
            '''Two numbers a vessel.'''

            def force(self, t, states):
                return np.zeros((len(states), 2))
        """)
    w = World(parse_scenario(ONE + '[[disturbance]]\nkind = "wrong:Wrong"\n'), sea=sea_of(
        parse_scenario(ONE + '[[disturbance]]\nkind = "wrong:Wrong"\n'), tmp_path))
    events = w.step({"A": None}).events
    assert [(e.kind, e.detail["message"]) for e in events] == [("disturbance_error", "force returned shape (1, 2), "
                                                                                      "expected (1, 3)")]
    assert w.finished() == (True, False)


def test_a_displacement_in_the_body_frame_is_turned_into_the_world_frame():
    sc = parse_scenario(TWO + '[[disturbance]]\nkind = "displacement"\nframe = "body"\nvalue = [1.0, 0.0, 0.0]\n'
                        'vessels = ["B"]\nstart = 0.2\n')
    w = World(sc)
    w.step({"A": None, "B": None})
    events = w.step({"A": None, "B": None}).events
    moved = [e for e in events if e.kind == "disturbance"]
    assert [(e.vessel, e.detail["kind"], e.detail["name"]) for e in moved] == [("B", "displacement", "displacement")]
    assert moved[0].detail["value"] == pytest.approx([np.cos(1.0), np.sin(1.0), 0.0])
    assert all(e.kind != "disturbance" for e in w.step({"A": None, "B": None}).events)  # once


def test_the_log_holds_each_components_share_and_the_waves_elevation(tmp_path):
    write_module(tmp_path, "pusher", PUSHER)
    text = (TWO + '[[disturbance]]\nkind = "pusher:Push"\nvessels = ["B"]\nstart = 0.4\n' + PUSH
            + '[[disturbance]]\nkind = "waves"\nhs = 0.03\ntp = 1.0\n')
    sink = MemorySink()
    run_inprocess(parse_scenario(text), sink=sink, beside=tmp_path)
    seas = [decode(p, SeaState) for k, p, _ in sink.messages if k.endswith("/sea")]
    truths = {(t.tick, k.split("/")[-2]): t for k, p, _ in sink.messages if k.endswith("/truth")
              for t in [decode(p, Truth)]}
    assert len(seas) == 10 and seas[0].vessels == ["A", "B"]
    for s in seas:
        assert set(s.force) == ({"force", "waves"} if s.t < 0.4 - 1e-9 else {"pusher_Push", "force", "waves"})
        for row, v in enumerate(s.vessels):
            total = [0.0, 0.0, 0.0]
            for name in ("pusher_Push", "force", "waves"):  # in the scenario's order, as the world sums them
                if name in s.force:
                    total = [a + b for a, b in zip(total, s.force[name][row])]
            assert total == truths[(s.tick, v)].tau_d  # the truth's τ_d is the sum of the shares, bit for bit
        assert s.force.get("pusher_Push", [[0.0] * 3])[0] == [0.0, 0.0, 0.0]  # A: not its vessel
        assert len(s.values["waves.elevation"]) == 2 and max(map(abs, s.values["waves.elevation"])) < 0.1
