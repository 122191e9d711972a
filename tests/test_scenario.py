"""Unit tests of scenario files (fleet.scenario): built-ins, validation errors, derived quantities."""

from __future__ import annotations

import itertools
import math

import numpy as np
import pytest

from fleet.brain import BrainError
from fleet.brains import fleet_brains
from vessel_agent.paper_params import PaperParams
from fleet.scenario import (
    Scenario,
    ScenarioError,
    builtin_names,
    load_scenario,
    parse_scenario,
)

TWO = '''name = "t"
[[vessel]]
id = "A"
pose = [0.0, 0.0, 0.0]
[[vessel]]
id = "B"
pose = [3.0, 0.0, 0.0]
'''

ONE = '''name = "t"
[[vessel]]
id = "A"
pose = [0.0, 1.0, 0.0]
'''


def line_of(ids: str, extra: str = "", poses: bool = True) -> str:
    """A scenario text with one [[vessel]] per letter of ``ids`` (line order), ``extra`` before them."""
    text = f'name = "t"\n{extra}\n'
    for k, i in enumerate(ids):
        text += f'[[vessel]]\nid = "{i}"\n' + (f"pose = [{3.0 * k}, 0.0, 0.0]\n" if poses else "")
    return text


# --- built-ins --------------------------------------------------------------------------------------

EXPECTED_KINDS = {
    "buoy-transit": "formation",
    "docking-waves": "fixed_dock",
    "paper-docking-combined": "fixed_dock",
    "paper-docking-current": "fixed_dock",
    "paper-docking-mismatch": "fixed_dock",
    "paper-formation": "formation",
    "paper-formation-noapf": "formation",
    "paper-mission": "mission",
    "station-keeping": "station_keeping",
    "waypoints": "waypoints",
}


def test_builtin_names_are_the_shipped_files():
    assert builtin_names() == sorted(EXPECTED_KINDS)


@pytest.mark.parametrize("name, kind", sorted(EXPECTED_KINDS.items()))
def test_every_builtin_loads_with_its_kind(name, kind):
    sc = load_scenario(name)
    assert sc.name == name
    assert sc.kind == kind
    assert all(v.pose is not None for v in sc.vessel)


def test_paper_docking_builtins_use_the_papers_line():
    sc = load_scenario("paper-docking-mismatch")
    assert sc.docking.port == (2.0, 0.0, 0.0)
    assert sc.vessel[0].pose == (0.0, 1.0, 0.0)
    assert sc.vessel[0].prediction_model.params(sc.model.params()).Xu == 0.1
    assert sc.sim.dt_control == 0.2 and sc.sim.substeps == 10


def test_load_scenario_reads_a_file_by_path(tmp_path):
    path = tmp_path / "mine.toml"
    path.write_text(TWO.replace('"t"', '"mine"'))
    sc = load_scenario(str(path))
    assert sc.name == "mine" and sc.ids == ["A", "B"]


def test_load_scenario_of_a_missing_path_lists_the_builtins(tmp_path):
    missing = str(tmp_path / "nope.toml")
    with pytest.raises(ScenarioError, match="not a file and not one of") as info:
        load_scenario(missing)
    msg = str(info.value)
    assert "\n" not in msg
    assert missing in msg
    for name in builtin_names():
        assert name in msg


# --- validation errors ------------------------------------------------------------------------------

ERRORS = [
    # (id, text, regex naming the key)
    ("not-toml", "name = ", r"not valid TOML"),
    ("name-too-long", TWO.replace('name = "t"', f'name = "{"n" * 101}"'), r"^case.toml: name: String should have at most 100 characters$"),
    ("unknown-top-level-key", "colour = 1\n" + TWO, r"unknown key 'colour'"),
    ("unknown-nested-key", TWO + '[docking]\norder = ["B"]\n[docking.capture]\nsize = 1.0\n',
     r"unknown key 'docking\.capture\.size'"),
    ("unknown-vessel-key", TWO.replace('id = "B"', 'id = "B"\nspeed = 1.0'), r"unknown key 'vessel\.1\.speed'"),
    ("unknown-table", TWO + "[weather]\nwind = 1.0\n", r"unknown key 'weather'"),
    ("wrong-type-float", TWO + '[sim]\nt_max = "long"\n', r"sim\.t_max: .*valid number"),
    ("wrong-literal", TWO + '[sim]\nmode = "fast"\n', r"sim\.mode: Input should be 'lockstep' or 'realtime'"),
    ("wrong-tuple-length", TWO + "[formation]\nstart = [0.0, 1.0, 2.0]\n", r"formation\.start: "),
    ("radio-loss-1", TWO + "[radio]\nloss = 1.0\n", r"radio\.loss: .*less than 1"),
    ("old-style-controller", TWO + "[controller]\nNp = 5\nsolver = \"ipopt\"\n",
     r"the paper's tuning is the paper brain's parameters now \(set them in \[brain_params\], or "
     r"\[vessel\.brain_params\]\): controller\.Np → brain_params\.controller\.Np, "
     r"controller\.solver → brain_params\.controller\.solver$"),
    ("old-style-gains", TWO + "[formation]\nstart = [0.0, 1.0]\napf = false\nk = 0.1\n",
     r": formation\.k → brain_params\.formation\.k, formation\.apf → brain_params\.formation\.apf$"),
    ("old-style-empty", TWO + "[controller]\n", r": controller → brain_params\.controller$"),
    ("old-style-timings", TWO + '[docking]\norder = ["B"]\nduration = 30.0\nrepeat_after_capture = true\n',
     r": docking\.duration → brain_params\.docking\.duration, "
     r"docking\.repeat_after_capture → brain_params\.docking\.repeat_after_capture$"),
    ("nan", TWO + "[sim]\nt_max = nan\n", r"sim\.t_max: .*finite"),
    ("dt-physics-not-dividing", TWO + "[sim]\ndt_control = 0.2\ndt_physics = 0.03\n",
     r"sim\.dt_physics must divide sim\.dt_control"),
    ("docking-both", TWO + '[docking]\norder = ["B"]\nport = [1.0, 0.0, 0.0]\n',
     r"exactly one of docking\.order or docking\.port"),
    ("docking-neither", TWO + "[docking]\napproach = [-2.0, 1.0]\n", r"exactly one of docking\.order or docking\.port"),
    ("port-with-two-vessels", TWO + "[docking]\nport = [1.0, 0.0, 0.0]\n", r"docking\.port .*exactly one vessel"),
    ("order-unknown-vessel", TWO + '[docking]\norder = ["Z"]\n', r"docking\.order names unknown vessel 'Z'"),
    ("order-twice", TWO + '[docking]\norder = ["B", "B"]\n', r"docking\.order names a vessel twice"),
    ("order-without-anchor", TWO + '[docking]\norder = ["A", "B"]\n', r"docking\.order: 'A' has no line neighbour"),
    ("duplicate-vessel-id", TWO + '[[vessel]]\nid = "A"\npose = [6.0, 0.0, 0.0]\n', r"vessel\.id must be unique"),
    ("bad-vessel-id", TWO.replace('"B"', '"B C"'), r"vessel\.1\.id: .*pattern"),
    ("no-vessel", 'name = "t"\n', r"vessel: Field required"),
    ("disturbance-unknown-vessel", TWO + '[[disturbance]]\nkind = "force"\nvalue = [1.0, 0.0, 0.0]\nvessels = ["Z"]\n',
     r"disturbance\.vessels names unknown vessel 'Z'"),
    ("disturbance-stop-before-start",
     TWO + '[[disturbance]]\nkind = "force"\nvalue = [1.0, 0.0, 0.0]\nstart = 2.0\nstop = 1.0\n',
     r"disturbance\.stop must be after disturbance\.start"),
    ("disturbance-bad-kind", TWO + '[[disturbance]]\nkind = "tide!"\nvalue = [1.0]\n', r"disturbance\.0\.kind: "),
    ("disturbance-bad-name", TWO + '[[disturbance]]\nkind = "force"\nname = "a/b"\n', r"disturbance\.0\.name: "),
    ("start-box-too-small", line_of("ABCD", "[start]\nbox = [0.0, 0.0, 1.0, 1.0]\nmin_separation = 2.0",
                                    poses=False), r"start\.box is too small for 4 vessels 2 m apart"),
]


@pytest.mark.parametrize("text, match", [e[1:] for e in ERRORS], ids=[e[0] for e in ERRORS])
def test_parse_scenario_error_is_one_line_naming_the_key(text, match):
    with pytest.raises(ScenarioError, match=match) as info:
        parse_scenario(text, source="case.toml")
    msg = str(info.value)
    assert "\n" not in msg
    assert msg.startswith("case.toml: ")


@pytest.mark.parametrize("table, line", [
    ("sim", 'dt_control = "0.2"'), ("formation", 'apf = "yes"'), ("formation", "apf = 1"), (None, "seed = true"),
])
def test_parse_scenario_rejects_wrong_types_instead_of_converting(table, line):
    text = (f"{line}\n" + TWO) if table is None else (TWO + f"[{table}]\n{line}\n")
    with pytest.raises(ScenarioError, match=line.split(" ")[0]):
        parse_scenario(text)


def test_scenario_is_immutable():
    sc = parse_scenario(TWO)
    with pytest.raises(Exception, match="frozen"):
        sc.seed = 2  # type: ignore[misc]


def test_defaults_are_the_papers_values():
    sc = parse_scenario(TWO)
    assert sc.kind == "formation"
    assert sc.model.params().Xu == 6.012
    p = PaperParams()  # the paper brain's own tuning
    assert (p.formation.k, p.formation.Q_star, p.formation.beta, p.formation.gamma) == (0.07, 1.5, 0.08, 0.08)
    assert p.controller.Q == (50.0, 50.0, 10.0) and p.controller.R == (0.01,) * 4
    assert (p.controller.Np, p.controller.Nc) == (10, 9)


@pytest.mark.parametrize("table, message", [
    ('[brain_params.controller]\nNp = "ten"', "brain_params.controller.Np: Input should be a valid integer"),
    ("[brain_params.controller]\nNp = 10.5", "brain_params.controller.Np: Input should be a valid integer"),
    ("[brain_params.controller]\nNp = 0", "brain_params.controller.Np: Input should be greater than or equal to 1"),
    ("[brain_params.controller]\nNp = 5\nNc = 6", "brain_params.controller: controller.Nc must not exceed controller.Np"),
    ("[brain_params.formation]\ntheta_d_deg = 95", "brain_params.formation.theta_d_deg: Input should be less than 90"),
    ("[brain_params.formation]\nk = -0.07", "brain_params.formation.k: Input should be greater than 0"),
    ("[brain_params.formation]\nspeed = 1.0", "brain_params.formation.speed: unknown parameter"),
    ("[brain_params.docking]\nmax_attempts = 0", "brain_params.docking.max_attempts: Input should be greater than or equal to 1"),
    ("[brain_params.docking]\nduration = -1.0", "brain_params.docking.duration: Input should be greater than 0"),
])
def test_the_paper_brains_tuning_is_checked_by_its_own_model(table, message):
    with pytest.raises(BrainError) as err:
        fleet_brains(parse_scenario(TWO + table + "\n"))
    assert str(err.value) == f"vessel A: brain 'paper': {message}"


@pytest.mark.parametrize("dt_control, dt_physics, substeps", [(0.2, 0.02, 10), (0.2, 0.05, 4), (0.1, 0.1, 1),
                                                              (0.3, 0.1, 3)])
def test_substeps(dt_control, dt_physics, substeps):
    sc = parse_scenario(TWO + f"[sim]\ndt_control = {dt_control}\ndt_physics = {dt_physics}\n")
    assert sc.sim.substeps == substeps


# --- hosts, slots -----------------------------------------------------------------------------------

@pytest.mark.parametrize(
    "vessel, host, ahead",
    [("C", "D", True), ("B", "C", True), ("A", "B", True), ("D", None, False)],
)
def test_host_of_in_the_paper_mission(vessel, host, ahead):
    sc = load_scenario("paper-mission")
    assert sc.ids == ["A", "B", "C", "D"] and sc.docking.order == ("C", "B", "A")
    assert sc.host_of(vessel) == host
    assert sc.host_is_ahead(vessel) is ahead


@pytest.mark.parametrize(
    "vessel, host",
    [("E", "F"), ("D", "E"), ("C", "D"), ("B", "C"), ("A", "B"), ("F", None)],
)
def test_host_of_in_a_six_vessel_line(vessel, host):
    sc = parse_scenario(line_of("ABCDEF", "[docking]\norder = [\"E\", \"D\", \"C\", \"B\", \"A\"]"))
    assert sc.host_of(vessel) == host


@pytest.mark.parametrize(
    "order, vessel, host, ahead",
    [
        ('["B", "C"]', "B", "A", False),  # B's right neighbour C is in the order: the anchor is A, behind
        ('["B", "C"]', "C", "B", False),
        ('["C"]', "C", "D", True),  # both neighbours free: the one ahead is the anchor
        ('["A"]', "A", "B", True),
        ('["D"]', "D", "C", False),
        ('["C"]', "A", None, False),  # not in the order: does not dock
    ],
)
def test_host_of_picks_the_free_line_neighbour(order, vessel, host, ahead):
    sc = parse_scenario(line_of("ABCD", f"[docking]\norder = {order}"))
    assert sc.host_of(vessel) == host
    assert sc.host_is_ahead(vessel) is ahead


def test_host_of_without_an_order_is_none():
    assert parse_scenario(TWO).host_of("A") is None
    assert load_scenario("paper-docking-current").host_of("A") is None


@pytest.mark.parametrize(
    "formation, vessel, slot",
    [
        ("", "A", (0.0, 2.0)),  # the paper's w^d(α) = 10α + 2j
        ("", "B", (10 / 3, 2.0)),
        ("", "C", (20 / 3, 2.0)),
        ("", "D", (10.0, 2.0)),
        ("[formation]\nstart = [1.0, -1.0]\nend = [1.0, 5.0]", "B", (1.0, 1.0)),
        ("[formation]\nstart = [0.0, 0.0]\nend = [3.0, 6.0]", "C", (2.0, 4.0)),
    ],
)
def test_slot_is_evenly_spaced_along_the_line(formation, vessel, slot):
    sc = parse_scenario(line_of("ABCD", formation))
    np.testing.assert_allclose(sc.slot(vessel), slot, atol=1e-12)


@pytest.mark.parametrize(
    "formation, heading",
    [("", 0.0), ("[formation]\nstart = [1.0, -1.0]\nend = [1.0, 5.0]", math.pi / 2),
     ("[formation]\nstart = [4.0, 0.0]\nend = [0.0, 0.0]", math.pi)],
)
def test_the_paper_brain_heads_along_the_line_of_its_briefing(formation, heading):
    from vessel_agent.paper import PaperBrain

    sc = parse_scenario(line_of("AB", formation))
    np.testing.assert_allclose(PaperBrain(fleet_brains(sc)["A"].context(sc, "A"))._line_heading, heading, atol=1e-12)


# --- seeded start poses -----------------------------------------------------------------------------

def random_start(seed: int, n: int = 5, box=(0.0, 4.0, 10.0, 10.0), sep: float = 2.0) -> Scenario:
    start = f"seed = {seed}\n[start]\nbox = [{', '.join(map(str, box))}]\nmin_separation = {sep}"
    return parse_scenario(line_of("ABCDEFGH"[:n], start, poses=False))


def test_start_poses_are_deterministic_for_a_seed():
    assert [v.pose for v in random_start(3).vessel] == [v.pose for v in random_start(3).vessel]
    assert [v.pose for v in load_scenario("paper-mission").vessel] == [
        v.pose for v in load_scenario("paper-mission").vessel]


@pytest.mark.parametrize("seed_a, seed_b", [(1, 2), (3, 4), (0, 100)])
def test_start_poses_differ_across_seeds(seed_a, seed_b):
    a = np.array([v.pose for v in random_start(seed_a).vessel])
    b = np.array([v.pose for v in random_start(seed_b).vessel])
    assert np.abs(a - b).max() > 1e-3


@pytest.mark.parametrize("seed", range(8))
@pytest.mark.parametrize("box, sep", [((0.0, 4.0, 10.0, 10.0), 2.0), ((-5.0, -5.0, -1.0, 1.0), 1.0)])
def test_start_poses_respect_the_box_and_min_separation(seed, box, sep):
    poses = [v.pose for v in random_start(seed, 5, box, sep).vessel]
    assert len(poses) == 5
    for x, y, psi in poses:
        assert box[0] <= x <= box[2] and box[1] <= y <= box[3]
        assert -math.pi <= psi <= math.pi
    for p, q in itertools.combinations(poses, 2):
        assert math.hypot(p[0] - q[0], p[1] - q[1]) >= sep


def test_given_poses_are_kept_and_only_missing_ones_drawn():
    text = line_of("AB", "seed = 5\n[start]\nbox = [20.0, 20.0, 30.0, 30.0]", poses=False)
    text += '[[vessel]]\nid = "C"\npose = [1.0, 2.0, 0.5]\n'
    sc = parse_scenario(text)
    assert sc.vessel_config("C").pose == (1.0, 2.0, 0.5)
    for i in "AB":
        x, y, _ = sc.vessel_config(i).pose
        assert 20.0 <= x <= 30.0 and 20.0 <= y <= 30.0
