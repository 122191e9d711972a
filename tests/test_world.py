"""Unit tests of the world (world.core, world.physics, world.disturbances): sensing, radio, disturbances,
latching, contacts and determinism, on small scenarios written inline."""

from __future__ import annotations

import math
import threading

import msgpack
import numpy as np
import pytest

from fleet.geometry import Pose, relative
from fleet.model import VesselParams, steady_surge_speed, world_to_body
from fleet.protocol import FIXED_DOCK, Cmd, Event, FixedDock, Obs, Truth, decode, encode
from fleet.scenario import parse_scenario
from world.core import World
from world.physics import Member, integrate, integrate_unit, member_state, member_wrench_R, unit_params

P = VesselParams()


def scenario(poses: dict[str, tuple[float, float, float]], extra: str = "", disturbances: str = ""):
    """A scenario with one vessel per pose (line order as given); ``extra`` tables go before the vessels."""
    text = f'name = "t"\n{extra}\n'
    for i, (x, y, psi) in poses.items():
        text += f'[[vessel]]\nid = "{i}"\npose = [{x!r}, {y!r}, {psi!r}]\n'
    return parse_scenario(text + disturbances)


def dock_scenario(pose=(0.0, 1.0, 0.0), extra: str = "", disturbances: str = ""):
    """One vessel and a fixed dock at (2, 0, 0)."""
    return scenario({"A": pose}, "[docking]\nport = [2.0, 0.0, 0.0]\n" + extra, disturbances)


def cmd(tick: int, phase: str = "forming", attempt: int = 0, thrust=(0.0, 0.0, 0.0, 0.0), docked_to=None,
        latch: bool | None = None) -> Cmd:
    """A command; its latch armed as the paper's brain arms it (docking, docked) unless given."""
    latch = phase in ("docking", "docked") if latch is None else latch
    return Cmd(tick=tick, thrust=list(thrust), phase=phase, attempt=attempt, docked_to=docked_to, latch=latch)


def step(w: World, cmds: dict[str, Cmd | None]) -> tuple[dict[str, Obs], dict[str, Truth], list[Event]]:
    """One tick as the shell runs it: the observations of tick n, then World.step with the commands."""
    obs = w.observations()
    result = w.step(cmds)
    return obs, result.truths, result.events


def test_getters_change_nothing():
    w = World(scenario({"A": (0.0, 0.0, 0.0), "B": (3.0, 0.0, 0.0)}, "[sensing]\nnoise_position = 0.1",
                       '[[disturbance]]\nkind = "displacement"\nvalue = [1.0, 0.0, 0.0]\n'))
    first = (w.observations(), w.clock(), w.finished())
    assert (w.observations(), w.clock(), w.finished()) == first  # the noise is drawn once per tick
    assert w.tick == 0 and w.vessels["A"].state[0] == 0.0  # the displacement fires in step, not in a getter
    _, truth, events = step(w, {})
    assert truth["A"].state[0] == 1.0 and "disturbance" in kinds(events) and w.tick == 1


def kinds(events: list[Event]) -> list[str]:
    return [e.kind for e in events]


# --- sensing ----------------------------------------------------------------------------------------

def test_neighbours_are_in_the_receivers_body_frame():
    # A heads north (π/2); B lies 3 m north of it in W, so straight ahead of A, heading east
    w = World(scenario({"A": (1.0, 1.0, math.pi / 2), "B": (1.0, 4.0, 0.0), "C": (0.0, 1.0, math.pi)}))
    obs = w.observations()
    seen = {n.id: (n.dx, n.dy, n.dpsi) for n in obs["A"].neighbours}
    np.testing.assert_allclose(seen["B"], (3.0, 0.0, -math.pi / 2), atol=1e-12)
    np.testing.assert_allclose(seen["C"], (0.0, 1.0, math.pi / 2), atol=1e-12)  # 1 m west = to port
    seen_by_B = {n.id: (n.dx, n.dy, n.dpsi) for n in obs["B"].neighbours}
    np.testing.assert_allclose(seen_by_B["A"], (0.0, -3.0, math.pi / 2), atol=1e-12)  # south = starboard


@pytest.mark.parametrize("sensing_range, seen", [(5.0, {"B"}), (7.0, {"B", "C"}), (2.0, set())])
def test_sensing_range_excludes_far_vessels(sensing_range, seen):
    w = World(scenario({"A": (0.0, 0.0, 0.0), "B": (3.0, 0.0, 0.0), "C": (0.0, -6.0, 0.0)},
                       f"[sensing]\nrange = {sensing_range}"))
    assert {n.id for n in w.observations()["A"].neighbours} == seen


def test_nav_is_the_true_state_without_sensor_disturbances():
    w = World(scenario({"A": (1.0, 2.0, 0.5), "B": (5.0, 2.0, 0.0)}))
    assert w.observations()["A"].nav == [1.0, 2.0, 0.5, 0.0, 0.0, 0.0]


def test_sensor_bias_shifts_nav_only():
    w = World(scenario({"A": (1.0, 2.0, 3.1), "B": (5.0, 2.0, 0.0)}, disturbances=(
        '[[disturbance]]\nkind = "sensor_bias"\nvalue = [0.1, -0.2, 0.1]\nvessels = ["A"]\n')))
    obs = w.observations()
    np.testing.assert_allclose(obs["A"].nav, [1.1, 1.8, 3.2 - 2 * math.pi, 0.0, 0.0, 0.0], atol=1e-12)  # wrapped
    assert obs["B"].nav == [5.0, 2.0, 0.0, 0.0, 0.0, 0.0]
    _, truth, _ = step(w, {})
    assert truth["A"].state[:3] == [1.0, 2.0, 3.1]  # the truth is not biased


# --- radio ------------------------------------------------------------------------------------------

@pytest.mark.parametrize("delay", [0, 1, 3, 7])
def test_radio_delay_ticks_delays_inbox_entries_exactly(delay):
    w = World(scenario({"A": (0.0, 0.0, 0.0), "B": (4.0, 0.0, 0.0)}, f"[radio]\ndelay_ticks = {delay}"))
    first_seen = None
    for tick in range(delay + 4):
        obs, _, _ = step(w, {"A": cmd(tick, "formed")} if tick == 0 else {})
        inbox = {e.id: e for e in obs["B"].inbox}
        if "A" in inbox and first_seen is None:
            first_seen = tick
            assert inbox["A"].tick == 0 and inbox["A"].phase == "formed"
        assert obs["A"].inbox == []  # a vessel does not hear itself
    # sent with the command at tick 0: in the observation of tick 1 without delay
    assert first_seen == 1 + delay


@pytest.mark.parametrize("loss, low, high", [(0.0, 300, 300), (0.9, 10, 60)])
def test_radio_loss_drops_announcements(loss, low, high):
    w = World(scenario({"A": (0.0, 0.0, 0.0), "B": (4.0, 0.0, 0.0)}, f"seed = 11\n[radio]\nloss = {loss}"))
    delivered = 0
    for tick in range(300):
        step(w, {"A": cmd(tick, "formed")})
        entry = w.observations()["B"].inbox
        delivered += bool(entry) and entry[0].tick == tick
    assert low <= delivered <= high  # 0.9: binomial(300, 0.1), mean 30, sd 5.2


def test_radio_range():
    w = World(scenario({"A": (0.0, 0.0, 0.0), "B": (4.0, 0.0, 0.0), "C": (1.0, 0.0, 0.0)}, "[radio]\nrange = 2.0"))
    step(w, {"A": cmd(0, "formed")})
    obs = w.observations()
    assert obs["B"].inbox == []
    assert [e.id for e in obs["C"].inbox] == ["A"]


# --- disturbances -----------------------------------------------------------------------------------

@pytest.mark.parametrize(
    "frame, psi, value, tau_d",
    [
        ("body", math.pi / 2, (1.0, 0.0, 0.5), (1.0, 0.0, 0.5)),
        ("world", 0.0, (1.0, 0.0, 0.5), (1.0, 0.0, 0.5)),
        ("world", math.pi / 2, (1.0, 0.0, 0.5), (0.0, -1.0, 0.5)),  # east is to starboard when heading north
        ("world", math.pi / 2, (0.0, 2.0, 0.0), (2.0, 0.0, 0.0)),
        ("world", math.pi, (1.0, -3.0, 0.0), (-1.0, 3.0, 0.0)),
    ],
)
def test_force_disturbance_frames(frame, psi, value, tau_d):
    w = World(scenario({"A": (0.0, 0.0, psi), "B": (5.0, 0.0, 0.0)}, disturbances=(
        f'[[disturbance]]\nkind = "force"\nframe = "{frame}"\nvalue = {list(value)}\nvessels = ["A"]\n')))
    _, truth, _ = step(w, {})
    np.testing.assert_allclose(truth["A"].tau_d, tau_d, atol=1e-12)
    assert truth["B"].tau_d == [0.0, 0.0, 0.0]  # only the vessels named


@pytest.mark.parametrize("psi", [0.0, math.pi / 2, -2.0])
def test_current_pushes_with_damping_times_current_velocity(psi):
    u_c, v_c = 0.2, -0.1  # m/s in W
    w = World(scenario({"A": (0.0, 0.0, psi), "B": (5.0, 0.0, 0.0)},
                       disturbances=f'[[disturbance]]\nkind = "current"\nvalue = [{u_c}, {v_c}]\n'))
    _, truth, _ = step(w, {})
    nu_c = world_to_body(u_c, v_c, psi)
    np.testing.assert_allclose(truth["A"].tau_d, [P.Xu * nu_c[0], P.Yv * nu_c[1], 0.0], atol=1e-12)


def test_current_along_the_hull_carries_the_vessel_at_the_current_speed():
    w = World(scenario({"A": (0.0, 0.0, 0.0), "B": (0.0, 50.0, 0.0)},
                       disturbances='[[disturbance]]\nkind = "current"\nvalue = [0.3, 0.0]\n'))
    for _ in range(150):  # 30 s ≈ 14 surge time constants
        _, truth, _ = step(w, {})
    np.testing.assert_allclose(w.vessels["A"].state[3:], [0.3, 0.0, 0.0], atol=1e-6)


def test_disturbance_time_window():
    w = World(scenario({"A": (0.0, 0.0, 0.0), "B": (5.0, 0.0, 0.0)}, disturbances=(
        '[[disturbance]]\nkind = "force"\nvalue = [1.0, 0.0, 0.0]\nstart = 0.9\nstop = 1.9\n')))
    active = [step(w, {})[1]["A"].tau_d[0] != 0.0 for _ in range(15)]
    # dt = 0.2 s: active for t in [0.9, 1.9), ticks 5 … 9
    assert [k for k, a in enumerate(active) if a] == [5, 6, 7, 8, 9]


def test_attempt_limited_displacement_fires_once_per_attempt_at_its_start_time():
    sc = dock_scenario(disturbances=(
        '[[disturbance]]\nkind = "displacement"\nframe = "world"\nvalue = [0.0, 0.1, 0.0]\nstart = 0.9\nattempt = 2\n'))
    w = World(sc)
    # the latch armed at ticks 0, 10 and 30 (disarmed the tick before): attempts 1, 2 and 3 start there
    armed = [True] * 9 + [False] + [True] * 19 + [False] + [True] * 20
    fired, ys = [], []
    for tick, latch in enumerate(armed):
        _, truth, events = step(w, {"A": cmd(tick, "docking", latch=latch)})
        fired += [tick for e in events if e.kind == "disturbance"]
        ys.append(truth["A"].state[1])
    # 0.9 s after each attempt's start is its 5th tick
    assert fired == [15, 35]
    np.testing.assert_allclose(ys[14], 1.0, atol=1e-12)
    np.testing.assert_allclose(ys[15], 1.1, atol=1e-12)
    np.testing.assert_allclose(ys[34], 1.1, atol=1e-12)
    np.testing.assert_allclose(ys[35], 1.2, atol=1e-12)
    np.testing.assert_allclose(ys[-1], 1.2, atol=1e-12)


def test_displacement_without_attempt_fires_once_at_its_start():
    # timed from t = 0 (no `attempt`): "added once to the true pose at start"
    sc = scenario({"A": (0.0, 0.0, 0.0), "B": (3.0, 0.0, 0.0)}, '[docking]\norder = ["B"]', (
        '[[disturbance]]\nkind = "displacement"\nvalue = [0.0, 0.1, 0.0]\nstart = 0.5\nvessels = ["B"]\n'))
    w = World(sc)
    plan = [("formed", 0)] * 10 + [("approach", 0)] * 10 + [("docking", 1)] * 10 + [("returning", 1)] * 5 \
        + [("docking", 2)] * 5
    fired = []
    for tick, (phase, attempt) in enumerate(plan):
        _, truth, events = step(w, {"B": cmd(tick, phase, attempt)})
        fired += [tick for e in events if e.kind == "disturbance"]
    assert fired == [3]  # t = 0.6 s, the first tick at or after 0.5 s
    np.testing.assert_allclose(truth["B"].state[1], 0.1, atol=1e-12)


def test_body_frame_displacement_is_rotated_into_the_world():
    w = World(scenario({"A": (0.0, 0.0, math.pi / 2), "B": (5.0, 0.0, 0.0)}, disturbances=(
        '[[disturbance]]\nkind = "displacement"\nframe = "body"\nvalue = [0.1, 0.0, 0.2]\nvessels = ["A"]\n')))
    _, truth, events = step(w, {})
    np.testing.assert_allclose(truth["A"].state[:3], [0.0, 0.1, math.pi / 2 + 0.2], atol=1e-12)
    assert kinds(events) == ["disturbance"]
    assert step(w, {})[2] == []  # once only


# --- latching ---------------------------------------------------------------------------------------

@pytest.mark.parametrize(
    "pose, latches",
    [
        ((2.0, 0.0, 0.0), True),  # exactly at the port
        ((2.015, 0.0, 0.0), True),  # within the 2 cm envelope
        ((2.05, 0.0, 0.0), False),  # 5 cm off
        ((2.0, -0.05, 0.0), False),
        ((2.0, 0.0, math.radians(1.5)), True),  # within 2°
        ((2.0, 0.0, math.radians(5.0)), False),  # 5° off
        ((2.0, 0.0, math.radians(-5.0)), False),
        ((2.0, 0.0, 2 * math.pi), True),  # the same heading, one turn on
    ],
)
def test_latching_onto_a_fixed_port(pose, latches):
    w = World(dock_scenario(pose))
    _, _, events = step(w, {"A": cmd(0, "docking", 1)})
    assert ("latched" in kinds(events)) is latches
    _, truth, _ = step(w, {})
    assert truth["A"].latched_to == (FIXED_DOCK if latches else None)
    if latches:
        assert events[0].vessel == "A" and events[0].detail["to"] == "dock"
        assert truth["A"].state == [2.0, 0.0, 0.0, 0.0, 0.0, 0.0]  # moored at the port
        assert w.observations()["A"].latched_to == "dock"


def test_the_fixed_dock_is_a_value_of_its_own_and_dock_on_the_wire():
    w = World(dock_scenario((2.0, 0.0, 0.0)))
    step(w, {"A": cmd(0, "docking", 1)})
    assert isinstance(w.vessels["A"].latched_to, FixedDock)  # what the world holds: not a vessel id
    _, truth, _ = step(w, {})
    payload = encode(truth["A"])
    assert msgpack.unpackb(payload)["latched_to"] == "dock"  # the wire stays readable
    assert decode(payload, Truth).latched_to == FIXED_DOCK


@pytest.mark.parametrize("u, latches", [(0.03, True), (0.2, False)])
def test_latching_needs_a_low_speed(u, latches):
    # a wide position envelope, so that only the speed decides
    w = World(dock_scenario((2.0, 0.0, 0.0), "[docking.capture]\nposition = 0.5"))
    w.vessels["A"].state[3] = u
    _, _, events = step(w, {"A": cmd(0, "docking", 1)})
    assert ("latched" in kinds(events)) is latches


@pytest.mark.parametrize("phase", ["approach", "returning", "formed"])
def test_no_latching_outside_the_docking_phase(phase):
    w = World(dock_scenario((2.0, 0.0, 0.0)))
    _, _, events = step(w, {"A": cmd(0, phase, 1)})
    assert "latched" not in kinds(events)
    assert w.vessels["A"].latched_to is None


def test_fixed_dock_releases_the_vessel_when_it_returns():
    w = World(dock_scenario((2.0, 0.0, 0.0)))
    step(w, {"A": cmd(0, "docking", 1)})
    assert w.vessels["A"].latched_to == FIXED_DOCK
    step(w, {"A": cmd(1, "returning", 1, thrust=(-2.0, -2.0, 0.0, 0.0))})
    assert w.vessels["A"].latched_to is None
    assert w.vessels["A"].state[0] < 2.0  # free to move again


def mission_pair(host_psi: float = 0.3, disturbances: str = ""):
    """A (the anchor, first in line) and B exactly at the port on A's bow (B's host A lies behind it)."""
    port_H = (0.9, 0.0)  # host_port (−0.9, 0, 0) mirrored for a host behind
    c, s = math.cos(host_psi), math.sin(host_psi)
    b = (c * port_H[0] - s * port_H[1], s * port_H[0] + c * port_H[1], host_psi)
    return scenario({"A": (0.0, 0.0, host_psi), "B": b}, '[docking]\norder = ["B"]', disturbances)


def test_mission_latch_makes_a_rigid_unit():
    w = World(mission_pair(disturbances=(
        '[[disturbance]]\nkind = "force"\nframe = "world"\nvalue = [0.0, 1.5, 0.0]\nvessels = ["B"]\nstart = 0.2\n')))
    _, _, events = step(w, {"B": cmd(0, "docking", 1)})
    assert kinds(events) == ["latched"] and events[0].detail["to"] == "A"
    offset = relative(Pose(*w.vessels["A"].state[:3]), Pose(*w.vessels["B"].state[:3]))
    start = list(w.vessels["A"].state)
    for tick in range(1, 40):
        _, truth, events = step(w, {"A": cmd(tick, "formed", thrust=(3.0, -1.0, 2.0, 0.0)),
                                    "B": cmd(tick, "docking", 1, thrust=(1.0, 2.0, -1.0, 1.0))})
        assert "collision" not in kinds(events) and "near_miss" not in kinds(events)
        assert truth["B"].latched_to == "A"
        rel = relative(Pose(*w.vessels["A"].state[:3]), Pose(*w.vessels["B"].state[:3]))
        np.testing.assert_allclose(rel, offset, atol=1e-9)
    # it did move and turn, as one
    assert math.hypot(w.vessels["A"].state[0] - start[0], w.vessels["A"].state[1] - start[1]) > 0.5
    assert abs(w.vessels["A"].state[2] - start[2]) > 0.02
    # B's velocity is the unit's: ν_A + r × offset, rotated into B
    np.testing.assert_allclose(w.vessels["B"].state, member_state(w.vessels["A"].state, Member("B", Pose(*offset))), atol=1e-12)


def test_rotating_displacement_keeps_a_latched_unit_rigid():
    w = World(mission_pair(0.0, (
        '[[disturbance]]\nkind = "displacement"\nvalue = [0.0, 0.0, 0.1]\nstart = 0.3\nvessels = ["B"]\n')))
    for tick in range(4):
        _, truth, events = step(w, {"B": cmd(tick, "docking", 1)})
        if tick >= 1:  # latched at the end of tick 0; the displacement comes at tick 2
            rel = relative(Pose(*truth["A"].state[:3]), Pose(*truth["B"].state[:3]))
            np.testing.assert_allclose(rel, (0.9, 0.0, 0.0), atol=1e-9)


def test_mission_latch_needs_a_slow_relative_speed():
    w = World(mission_pair(0.0))
    w.vessels["A"].state[3] = w.vessels["B"].state[3] = 0.3  # both moving together: relative speed 0
    _, _, events = step(w, {"B": cmd(0, "docking", 1)})
    assert kinds(events) == ["latched"]
    w = World(mission_pair(0.0))
    w.vessels["B"].state[4] = 0.1  # B drifting sideways at 0.1 m/s relative to A
    _, _, events = step(w, {"B": cmd(0, "docking", 1)})
    assert "latched" not in kinds(events)


# --- contacts ---------------------------------------------------------------------------------------

@pytest.mark.parametrize(
    "b_pose, expected",
    [
        ((0.3, 0.0, 0.0), ["collision", "near_miss"]),  # hulls overlap
        ((0.5, 0.2, 1.0), ["collision", "near_miss"]),
        ((0.0, 0.6, 0.0), ["near_miss"]),  # side by side, 0.6 m apart (hulls 0.45 m wide)
        ((0.95, 0.0, 0.0), ["near_miss"]),  # bow to stern, 5 cm gap
        ((1.2, 0.0, 0.0), []),  # beyond the 1 m safe distance
    ],
)
def test_collision_and_near_miss_events(b_pose, expected):
    w = World(scenario({"A": (0.0, 0.0, 0.0), "B": b_pose}))
    _, _, events = step(w, {})
    assert kinds(events) == expected
    assert all(e.vessel == "A" and e.detail["other"] == "B" for e in events)
    assert step(w, {})[2] == []  # reported once, on entry


def test_no_near_miss_for_the_docking_pair():
    poses = {"A": (0.0, 0.0, 0.0), "B": (0.95, 0.0, 0.0)}
    assert kinds(step(World(scenario(poses, '[docking]\norder = ["B"]')), {})[2]) == []
    assert kinds(step(World(scenario(poses, '[docking]\norder = ["B"]\n[formation]\nsafe_distance = 1.0')),
                      {})[2]) == []
    # the same geometry between two vessels that do not dock onto each other is a near miss
    assert kinds(step(World(scenario(poses)), {})[2]) == ["near_miss"]


def test_formation_reached_event():
    w = World(scenario({"A": (0.0, 2.0, 0.0), "B": (10.0, 2.05, 0.0)}))
    _, _, events = step(w, {})
    assert kinds(events) == ["formation_reached"]
    assert step(w, {})[2] == []


# --- determinism ------------------------------------------------------------------------------------

NOISY = ("seed = 4\n[sensing]\nnoise_position = 0.05\nnoise_heading = 0.01\n[radio]\nloss = 0.5\ndelay_ticks = 2",
         '[[disturbance]]\nkind = "sensor_noise"\nvalue = [0.02, 0.02, 0.01]\n'
         '[[disturbance]]\nkind = "force"\nframe = "world"\nvalue = [0.3, -0.2, 0.01]\nstart = 1.0\n')


def run_noisy(seed_line: str = "seed = 4"):
    extra = NOISY[0].replace("seed = 4", seed_line)
    w = World(scenario({"A": (0.0, 0.0, 0.0), "B": (3.0, 1.0, 0.5), "C": (6.0, -1.0, -0.5)}, extra, NOISY[1]))
    trace = []
    for tick in range(30):
        thrust = (math.sin(tick / 5), math.cos(tick / 7), 0.5, -0.5)
        obs, truth, events = step(w, {i: cmd(tick, "forming", thrust=thrust) for i in ("A", "B", "C")})
        trace.append((obs, truth, events))
    return trace


def test_same_scenario_and_commands_give_identical_runs():
    a, b = run_noisy(), run_noisy()
    for (oa, ta, ea), (ob, tb, eb) in zip(a, b):
        assert ta == tb
        assert oa == ob
        assert ea == eb


def test_another_seed_changes_the_noise_but_not_the_truth():
    a, b = run_noisy(), run_noisy("seed = 5")
    assert a[-1][1] == b[-1][1]  # noise only touches what is sensed
    assert a[-1][0] != b[-1][0]


# --- physics of a latched unit -----------------------------------------------------------------------

@pytest.mark.parametrize(
    "offsets",
    [
        [],
        [(-0.9, 0.0)],
        [(0.0, 0.5)],
        [(-0.9, 0.0), (-1.8, 0.0)],
        [(0.9, 0.3)],
    ],
)
def test_unit_params_sum_with_parallel_axis_terms(offsets):
    members = [Member("R", Pose(0.0, 0.0, 0.0))] + [Member(f"M{k}", Pose(ox, oy, 0.0))
                                                    for k, (ox, oy) in enumerate(offsets)]
    pu = unit_params(P, members)
    n = len(members)
    np.testing.assert_allclose([pu.m11, pu.m22, pu.Xu, pu.Yv], [n * P.m11, n * P.m22, n * P.Xu, n * P.Yv], rtol=1e-12)
    np.testing.assert_allclose(pu.m33, n * P.m33 + sum(P.m22 * ox**2 + P.m11 * oy**2 for ox, oy in offsets),
                               rtol=1e-12)
    np.testing.assert_allclose(pu.Nr, n * P.Nr + sum(P.Yv * ox**2 + P.Xu * oy**2 for ox, oy in offsets), rtol=1e-12)
    assert (pu.a, pu.b, pu.thrust_max) == (P.a, P.b, P.thrust_max)


@pytest.mark.parametrize(
    "offset, thrust, tau_d, wrench",
    [
        (Pose(0.0, 0.0, 0.0), [1.0, 1.0, 0.0, 0.0], [0.0, 0.0, 0.0], [2.0, 0.0, 0.0]),
        (Pose(-0.9, 0.0, 0.0), [0.0, 0.0, 1.0, 0.0], [0.0, 0.0, 0.0], [0.0, 1.0, P.b / 2 - 0.9]),
        (Pose(0.0, 0.5, 0.0), [1.0, 1.0, 0.0, 0.0], [0.0, 0.0, 0.0], [2.0, 0.0, -1.0]),
        (Pose(0.9, 0.0, math.pi), [1.0, 1.0, 0.0, 0.0], [0.0, 0.0, 0.0], [-2.0, 0.0, 0.0]),  # facing back
        (Pose(-0.9, 0.0, 0.0), [0.0, 0.0, 0.0, 0.0], [0.0, -2.0, 0.1], [0.0, -2.0, 0.1 + 1.8]),
    ],
)
def test_member_wrench_in_the_root_frame(offset, thrust, tau_d, wrench):
    np.testing.assert_allclose(member_wrench_R(P, Member("M", offset), thrust, tau_d), wrench, atol=1e-12)


def test_unit_of_two_reaches_the_single_vessel_surge_speed():
    # twice the thrust, twice the damping: the same steady speed as one vessel
    members = [Member("R", Pose(0.0, 0.0, 0.0)), Member("M", Pose(-0.9, 0.0, 0.0))]
    F = [1.5, 1.5, 0.0, 0.0]
    state = [0.0] * 6
    for _ in range(60):
        state = integrate_unit(P, state, members, {"R": F, "M": F}, {"R": [0.0] * 3, "M": [0.0] * 3}, 1.0, 10)
    np.testing.assert_allclose(state[3], steady_surge_speed(F, P), rtol=1e-9)
    np.testing.assert_allclose(state[4:], 0.0, atol=1e-12)


def test_commands_beyond_the_thrust_bound_are_rejected_and_the_last_one_held():
    w = World(scenario({"A": (0.0, 0.0, 0.0), "B": (5.0, 0.0, 0.0)}))
    _, truth, _ = step(w, {"A": cmd(0, thrust=(6.0 * (1 + 1e-7), -6.0, 3.0, 0.0))})
    assert truth["A"].thrust == [6.0, -6.0, 3.0, 0.0]  # within solver tolerance: saturated
    too_much = cmd(1, thrust=(10.0, -10.0, 3.0, -6.5))
    assert "cmd.thrust" in w.command_error("A", too_much)
    _, truth, events = step(w, {"A": too_much})
    assert [e.kind for e in events] == ["bad_message"] and "cmd.thrust" in events[0].detail["reason"]
    assert truth["A"].thrust == [6.0, -6.0, 3.0, 0.0]
    _, truth, _ = step(w, {"A": None})  # None holds the last command
    assert truth["A"].thrust == [6.0, -6.0, 3.0, 0.0]


def test_the_compiled_period_is_the_python_rk4_bit_for_bit():
    from fleet.model import rk4_step

    rng = np.random.default_rng(3)
    states = rng.normal(size=(50, 6)) * [10, 10, 3, 1, 0.5, 0.5]
    thrusts, tau = rng.uniform(-6, 6, size=(50, 4)), rng.normal(size=(50, 3))
    p = VesselParams(m11=14.0, Nr=0.9)
    out = integrate(p, states, thrusts, tau, 0.2, 10)
    for k in range(50):
        x = list(states[k])
        for _ in range(10):
            x = rk4_step(x, list(thrusts[k]), list(tau[k]), p, 0.2 / 10)
        assert out[k].tolist() == x


def test_worlds_in_several_threads_integrate_as_one_alone():
    """A study may run worlds in threads of one process: each thread evaluates on arrays of its own."""
    rng = np.random.default_rng(1)
    cases = [(rng.random((4, 6)), rng.random((4, 4)), rng.random((4, 3))) for _ in range(4)]
    alone = [integrate(VesselParams(), *c, 0.2, 10) for c in cases]
    differ: list[int] = []

    def work(k: int) -> None:
        for _ in range(200):
            if not np.array_equal(integrate(VesselParams(), *cases[k], 0.2, 10), alone[k]):
                differ.append(k)

    threads = [threading.Thread(target=work, args=(k,)) for k in range(4)]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    assert differ == []


# --- large fleets: the grid of world.nearby changes no number ------------------------------------------

class _EveryPair(World):
    """The world's radio and contacts as they were written before the grid: every pair, one by one."""

    def _in_radio_range(self) -> list[list[str]]:
        r = self.sc.radio.range
        return [[j for j, vt in self.vessels.items()
                 if j != s and math.hypot(vt.state[0] - vs.state[0], vt.state[1] - vs.state[1]) <= r]
                for s, vs in self.vessels.items()]

    def _announce(self, sender: str, entry: dict, hearing: list[str]) -> None:
        for j in hearing:  # every copy through the outbox, then delivered
            if self.sc.radio.loss > 0 and self.rng_radio.random() < self.sc.radio.loss:
                continue
            self.outbox.append((self.tick + self.sc.radio.delay_ticks, sender, j, entry))

    def _close_candidates(self, reach: float) -> list[tuple[str, str]]:
        ids = sorted(self.vessels)
        xy = np.array([self.vessels[i].state[:2] for i in ids])
        d = np.hypot(xy[:, None, 0] - xy[None, :, 0], xy[:, None, 1] - xy[None, :, 1])
        rows, cols = np.nonzero(d < reach)
        near = {(ids[a], ids[b]) for a, b in zip(rows.tolist(), cols.tolist()) if a < b}
        return sorted(near | self.close_pairs | self.touching_pairs)


@pytest.mark.parametrize("seed", range(4))
def test_a_large_random_fleet_gives_the_same_observations_and_truths_as_every_pair(seed, monkeypatch):
    """Fleets of 48–150 vessels, close enough to collide and to be on the radio's edge, with a perfect
    or a lossy radio and noisy sensing: the grid's world and the every-pair world, observation by
    observation."""
    g = np.random.default_rng(seed)
    n = int(g.integers(48, 150))
    radio, sensing = float(g.choice([3.0, 12.0, 1000.0])), float(g.choice([5.0, 30.0]))
    spread = float(g.choice([20.0, 120.0]))
    poses = g.uniform(-spread, spread, (n, 2))
    poses[1] = poses[0] + [radio, 0.0]  # one pair exactly the radio's range apart
    text = (f'name = "cloud"\nseed = {seed}\n[sim]\nt_max = 10.0\n[radio]\nrange = {radio}\nloss = {0.3 * (seed % 2)}\n'
            f'[sensing]\nrange = {sensing}\nnoise_position = 0.02\n'
            + "".join(f'[[vessel]]\nid = "V{i:03d}"\npose = [{float(x)!r}, {float(y)!r}, {float(g.uniform(-3, 3))!r}]\n'
                      for i, (x, y) in enumerate(poses)))
    sc = parse_scenario(text, "cloud")
    grid, every = World(sc), _EveryPair(sc)
    monkeypatch.setattr("world.sensors.candidate_pairs", lambda x, y, reach: np.nonzero(~np.eye(len(x), dtype=bool)))
    every_obs = every.observation_payloads()
    monkeypatch.undo()
    assert grid.observation_payloads() == every_obs
    for tick in range(6):
        cmds = {v: Cmd(tick=tick, thrust=[float(f) for f in g.uniform(-2, 2, 4)], phase="forming", attempt=0,
                       docked_to=None, announce={"k": tick}) for v in sc.ids}
        a = grid.step(cmds)
        monkeypatch.setattr("world.sensors.candidate_pairs",
                            lambda x, y, reach: np.nonzero(~np.eye(len(x), dtype=bool)))
        b = every.step(cmds)
        every_obs = every.observation_payloads()
        monkeypatch.undo()
        assert a.truths == b.truths and a.events == b.events
        assert grid.observation_payloads() == every_obs
