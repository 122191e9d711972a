"""The environments (fleet.envs) and the policy brain, in process: the encoding, the Farama checkers,
determinism, seeds, rewards and endings, recording, and the truth of a policy's episode against the
in-process runner with the policy as the vessels' brain."""

from __future__ import annotations

import math
import warnings

import gymnasium
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env
from pettingzoo.test import parallel_api_test

import fleet.envs
from fleet.brain import BrainError
from fleet.envs import rewards as rw
from fleet.envs.single import REGISTERED, VesselEnv
from fleet.logs import read_log
from fleet.logs.info import log_info
from fleet.model import body_force
from fleet.protocol import Event, InboxEntry, Neighbour, Obs
from fleet.run.inprocess import MemorySink, run_inprocess
from fleet.run.loading import load
from fleet.scenario import builtin_text, load_scenario
from vessel_agent.policy import OWN, PER_NEIGHBOUR, Encoding, PolicyBrain, load_policy
from tests.brains import LIAR, MISSION_OF_LIARS, POLICIES, drive, write_module
from tests.logs import log_messages, truths

SIX = "examples/six-vessel-mission.toml"
# What check_env says of every environment here by design: actions are thrusts in N (the issue's
# [−thrust_max, thrust_max], not [−1, 1]), and positions and speeds have no bound.
BY_DESIGN = ("symmetric and normalized", "minimum value is -infinity", "maximum value is infinity")

@pytest.fixture
def policies(tmp_path, monkeypatch):
    """The module ``envpolicies`` (POLICIES) on the path."""
    (tmp_path / "envpolicies.py").write_text(POLICIES)
    monkeypatch.syspath_prepend(str(tmp_path))
    yield "envpolicies"


def checked(check, *args, **kwargs):
    """Run a Farama checker; any warning but those BY_DESIGN fails the test."""
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        check(*args, **kwargs)
    unexpected = [str(w.message) for w in caught if not any(b in str(w.message) for b in BY_DESIGN)]
    assert unexpected == []


# -- the encoding ----------------------------------------------------------------------------------
def test_the_observation_is_in_its_documented_order_with_neighbours_in_line_order():
    sc = load_scenario("paper-formation")  # A B C D
    enc = Encoding.of(sc, "B")
    assert enc.neighbours == ["A", "C", "D"]  # the nearest in the line first, the lower of a tie first
    assert enc.names[:len(OWN)] == OWN and len(enc.names) == len(OWN) + 3 * len(PER_NEIGHBOUR)
    obs = Obs(tick=3, t=0.6, nav=[6.0, 9.0, math.pi / 2, 0.1, -0.2, 0.3],
              neighbours=[Neighbour(id="C", dx=1.0, dy=-2.0, dpsi=0.5)],  # A and D out of sensing range
              inbox=[InboxEntry(id="A", tick=2, phase="formed", attempt=0, docked_to=None)], latched_to=None)
    o = dict(zip(enc.names, enc.observe(obs).tolist()))
    assert [o[k] for k in ("x", "y", "psi", "u", "v", "r")] == pytest.approx([6.0, 9.0, math.pi / 2, 0.1, -0.2, 0.3])
    # B's slot w^d(1/3) = (10/3, 2) from (6, 9), heading north: 7 m astern, 8/3 m to port
    assert o["slot.present"] == 1.0
    assert (o["slot.dx"], o["slot.dy"]) == pytest.approx((-7.0, 6.0 - 10.0 / 3), abs=1e-6)
    assert o["dock.present"] == 0.0 and o["latched"] == 0.0 and o["t"] == pytest.approx(0.6)
    assert [o[f"neighbour[0].{f}"] for f in ("sensed", "heard", "phase.formed", "phase.forming")] == [0.0, 1.0, 1.0, 0.0]
    assert [o[f"neighbour[1].{f}"] for f in ("sensed", "dx", "dy", "dpsi", "heard")] == [1.0, 1.0, -2.0, 0.5, 0.0]
    assert sum(o[f"neighbour[2].{f}"] for f in PER_NEIGHBOUR) == 0.0  # D: neither sensed nor heard
    space = fleet.envs.parallel_env("paper-formation").observation_space("B")
    assert enc.observe(obs) in space and space.shape == (len(enc.names),)


def test_the_goal_and_the_next_waypoint_are_seen_in_the_vessels_frame():
    def seen(enc, x, y, psi):
        obs = Obs(tick=0, t=0.0, nav=[x, y, psi, 0.0, 0.0, 0.0], neighbours=[], inbox=[], latched_to=None)
        o = dict(zip(enc.names, enc.observe(obs).tolist()))
        return [o[f"target.{f}"] for f in ("present", "dx", "dy", "dpsi")]

    goal = Encoding.of(load_scenario("station-keeping"), "A")  # the goal (6, 5, π/2)
    assert seen(goal, 6.0, 3.0, 1.5708) == pytest.approx([1.0, 2.0, 0.0, 0.0], abs=1e-5)  # 2 m ahead
    way = Encoding.of(load_scenario("waypoints"), "A")  # (10, 0), (10, 6), (0, 6), (0, 0); radius 1 m
    assert seen(way, 2.0, 0.0, 0.0) == pytest.approx([1.0, 8.0, 0.0, 0.0], abs=1e-6)
    assert seen(way, 9.5, 0.0, 0.0) == pytest.approx([1.0, 0.5, 6.0, math.pi / 2], abs=1e-6)  # passed: the next
    assert seen(way, 2.0, 0.0, 0.0)[1:3] == pytest.approx([8.0, 6.0], abs=1e-6)  # and it stays passed
    way.restart()
    assert seen(way, 2.0, 0.0, 0.0)[1:3] == pytest.approx([8.0, 0.0], abs=1e-6)
    assert seen(Encoding.of(load_scenario("paper-formation"), "A"), 0.0, 0.0, 0.0) == [0.0] * 4


def test_the_docking_line_is_seen_in_the_vessels_frame():
    sc = load_scenario("paper-docking-current")  # port (2, 0, 0), origin (0, 1)
    enc = Encoding.of(sc, "A")
    obs = Obs(tick=0, t=0.0, nav=[0.0, 1.0, 0.0, 0.0, 0.0, 0.0], neighbours=[], inbox=[], latched_to=None)
    o = dict(zip(enc.names, enc.observe(obs).tolist()))
    assert [o[k] for k in ("dock.present", "dock.port_dx", "dock.port_dy", "dock.port_dpsi", "dock.origin_dx",
                           "dock.origin_dy", "slot.present")] == [1.0, 2.0, -1.0, 0.0, 0.0, 0.0, 0.0]
    assert enc.size == len(OWN)  # alone: no neighbour slots


def test_a_decision_says_what_the_rule_says_and_a_wrench_goes_through_the_allocation():
    sc = load_scenario("paper-docking-current")
    enc = Encoding.of(sc, "A", action="wrench")
    obs = Obs(tick=0, t=0.0, nav=[0.0, 1.0, 0.0, 0.0, 0.0, 0.0], neighbours=[], inbox=[], latched_to=None)
    d = enc.decide([2.0, 1.0, 0.1], obs)
    assert d.phase == "docking" and d.attempt == 1 and [e.kind for e in d.events] == ["attempt_started"]
    assert body_force(d.thrust, enc.model) == pytest.approx([2.0, 1.0, 0.1])  # the wrench asked for
    assert max(map(abs, enc.decide([30.0, 0.0, 0.0], obs).thrust)) == pytest.approx(6.0)  # scaled to fit
    assert list(d.ref) == [0.0, 1.0, 0.0]  # the docking line's origin at t = 0
    later = obs.model_copy(update={"tick": 5, "t": 20.0})
    assert enc.decide([0.0, 0.0, 0.0], later).events == [] and list(enc.decide([0, 0, 0], later).ref) == [1.0, 0.5, 0.0]
    latched = obs.model_copy(update={"latched_to": "dock"})
    assert (enc.decide([0, 0, 0], latched).phase, enc.decide([0, 0, 0], latched).docked_to) == ("docked", "dock")
    with pytest.raises(ValueError, match=r"a wrench action has shape \(3,\), not \(4,\)"):
        enc.decide([0.0] * 4, obs)
    formation = Encoding.of(load_scenario("paper-formation"), "A")
    at_slot = Obs(tick=1, t=0.2, nav=[0.05, 2.0, 0.0, 0.0, 0.0, 0.0], neighbours=[], inbox=[], latched_to=None)
    assert formation.decide([0.0] * 4, at_slot).phase == "formed"
    assert formation.decide([0.0] * 4, at_slot.model_copy(update={"nav": [1.0, 2.0, 0, 0, 0, 0]})).phase == "forming"


# -- the Farama checkers ----------------------------------------------------------------------------
@pytest.mark.parametrize("env_id", sorted(REGISTERED))
def test_every_registered_environment_passes_check_env(env_id):
    env = gymnasium.make(env_id)
    checked(check_env, env.unwrapped)
    env.close()


@pytest.mark.parametrize("scenario, controlled", [(SIX, None), ("paper-formation", None),
                                                   ("paper-formation", ["A", "D"]), ("paper-docking-current", None)])
def test_the_parallel_environment_passes_parallel_api_test(scenario, controlled):
    env = fleet.envs.parallel_env(scenario, controlled, overrides=("sim.t_max=6.0",))  # two whole episodes
    checked(parallel_api_test, env, num_cycles=100)
    env.close()


@pytest.mark.slow  # a thousand steps of six vessels
def test_the_six_vessel_parallel_environment_passes_parallel_api_test_over_a_whole_episode():
    env = fleet.envs.parallel_env(SIX)
    assert env.possible_agents == ["A", "B", "C", "D", "E", "F"]
    checked(parallel_api_test, env, num_cycles=1000)


# -- seeds and determinism ---------------------------------------------------------------------------
def test_reset_sets_the_scenarios_seed():
    env = fleet.envs.parallel_env(SIX)
    poses = lambda obs: [o[:3].tolist() for o in obs.values()]  # noqa: E731
    expected = lambda seed: [v.pose for v in load(SIX, sets=(f"seed={seed}",)).scenario.vessel]  # noqa: E731
    first, _ = env.reset()
    assert poses(first) == [pytest.approx(p, abs=1e-6) for p in expected(3)]  # the file's own seed: what `fleet run` plays
    seeded, info = env.reset(seed=11)
    assert poses(seeded) == [pytest.approx(p, abs=1e-6) for p in expected(11)] and info["A"]["seed"] == 11
    assert poses(seeded) != poses(first)


def test_the_same_seed_and_actions_give_the_same_observations_bit_for_bit():
    def episode(seed: int):
        env = fleet.envs.parallel_env(SIX, overrides=("sim.t_max=5.0", "sensing.noise_position=0.05"))
        rng = np.random.default_rng(0)  # the same actions
        obs, _ = env.reset(seed=seed)
        out = [np.stack([obs[v] for v in env.possible_agents]).tobytes()]
        while env.agents:
            obs, rewards, *_ = env.step({v: rng.uniform(-1.0, 1.0, 4) for v in env.agents})
            out.append(np.stack([obs[v] for v in obs]).tobytes() + np.array(list(rewards.values())).tobytes())
        return out

    a, b, other = episode(7), episode(7), episode(8)
    assert len(a) > 10 and a == b
    assert a[1:] != other[1:]  # the sensing noise is the seed's


def test_reset_without_a_seed_draws_the_next_episodes_seed_from_the_last_one():
    env = fleet.envs.parallel_env(SIX)
    env.reset(seed=5)
    _, info_a = env.reset()
    env.reset(seed=5)
    _, info_b = env.reset()
    assert info_a["A"]["seed"] == info_b["A"]["seed"] != 5


# -- the sea and domain randomization ---------------------------------------------------------------
def _zero_episode(env: gymnasium.Env, seed: int) -> tuple[list[bytes], dict]:
    """Every observation (bytes) of an episode of zero wrench from ``seed``, and the reset's info."""
    obs, info = env.reset(seed=seed)
    out, done = [obs.tobytes()], False
    while not done:
        obs, _, terminated, truncated, _ = env.step(np.zeros(3, np.float32))
        out.append(obs.tobytes())
        done = terminated or truncated
    return out, info


def test_docking_plays_one_episode_for_every_seed_and_docking_waves_a_new_one(tmp_path):
    fixed = gymnasium.make("usv_fleet/Docking-v0", action="wrench", overrides=("sim.t_max=4.0",))
    assert _zero_episode(fixed, 5)[0] == _zero_episode(fixed, 6)[0]  # nothing in it is random
    env = gymnasium.make("usv_fleet/Docking-Waves-v0", action="wrench", overrides=("sim.t_max=4.0",))
    (a, info), (b, _), (again, info_again) = (_zero_episode(env, s) for s in (5, 6, 5))
    assert a == again and info == info_again and a[0] != b[0] and a[1:] != b[1:]
    drawn = info["randomized"]
    ranges = REGISTERED["usv_fleet/Docking-Waves-v0"]["randomize"]
    assert list(drawn) == list(ranges)
    for key, (lo, hi) in ranges.items():
        assert np.all(np.array(lo) <= np.array(drawn[key])) and np.all(np.array(drawn[key]) <= np.array(hi)), key
    x, y, psi = drawn["vessel[0].pose"]  # the start drawn is where the vessel starts
    assert a[0] != b[0] and np.frombuffer(a[0], np.float32)[:3].tolist() == pytest.approx([x, y, psi], abs=1e-6)


def test_a_randomized_episode_replays_from_its_log(tmp_path):
    env = gymnasium.make("usv_fleet/Docking-Waves-v0", action="wrench", overrides=("sim.t_max=4.0",),
                         record=str(tmp_path / "ep-{episode}.mcap"))
    played, info = _zero_episode(env, 9)
    env.close()
    toml = read_log(tmp_path / "ep-0.mcap").scenario_metadata["toml"]  # the scenario as drawn
    (tmp_path / "drawn.toml").write_text(toml)
    replay = gymnasium.make("usv_fleet/Docking-v0", scenario=str(tmp_path / "drawn.toml"), action="wrench",
                            overrides=())
    assert _zero_episode(replay, 9)[0] == played
    hs = info["randomized"]["disturbance[0].hs"]
    assert [d.params["hs"] for d in load(str(tmp_path / "drawn.toml")).scenario.disturbance if d.kind == "waves"] == [hs]


def test_the_sea_is_an_option_added_to_the_scenarios_own():
    calm = fleet.envs.parallel_env("paper-docking-current", overrides=("sim.t_max=2.0",))
    rough = fleet.envs.parallel_env("paper-docking-current", overrides=("sim.t_max=2.0",),
                                    sea=[{"kind": "waves", "hs": 0.05, "tp": 1.0}])
    assert [d.kind for d in rough.scenario.disturbance] == ["force", "waves"]
    for env in (calm, rough):
        env.reset(seed=1)
        for _ in range(5):
            obs, *_ = env.step({"A": np.zeros(4)})
    assert obs["A"].tolist() != calm.step({"A": np.zeros(4)})[0]["A"].tolist()
    assert rough.episode.world.vessels["A"].tau_d != calm.episode.world.vessels["A"].tau_d


@pytest.mark.parametrize("kwargs, message", [
    ({"sea": [{"kind": "waves", "hs": -1.0, "tp": 1.0}]}, r"^option sea: disturbance 'waves': disturbance\[1\]\.hs: Input should be greater"),
    ({"sea": [{"kind": "tsunami"}]}, r"^option sea: .*tsunami"),
    ({"randomize": {"disturbance[5].hs": [0.0, 1.0]}}, r"^option randomize: .*disturbance.* has 1 entries"),
    ({"randomize": {"disturbance[0].value": [[0.0, 0.0], [1.0]]}}, r"^option randomize.disturbance\[0\]\.value: "),
    ({"randomize": {"disturbance[0].frame": [0.0, 1.0]}}, r"^option randomize: .*disturbance\[0\]\.frame"),
    ({"randomize": {"seed": [2.0, 1.0]}}, r"^option randomize.seed: low 2.0 is above high 1.0$"),
])
def test_a_wrong_sea_or_range_is_one_line_naming_it_at_construction(kwargs, message):
    with pytest.raises(ValueError, match=message) as caught:
        fleet.envs.parallel_env("paper-docking-current", **kwargs)
    assert "\n" not in str(caught.value)


def test_the_observation_ends_with_the_vessels_sensors_in_their_order():
    env = gymnasium.make("usv_fleet/Transit-v0")
    names = env.unwrapped.fleet.encodings["B"].names
    first = names.index("obstacles[0].present")
    assert names[first:first + 6] == tuple(f"obstacles[0].{f}" for f in ("present", "dx", "dy", "distance", "radius",
                                                                          "edge"))
    assert names[-91] == "obstacles[15].edge" and names[-90:] == tuple(f"range_scan.range[{k}]" for k in range(90))
    obs, _ = env.reset(seed=1)
    seen = env.unwrapped.fleet.episode.world.observations()["B"].sensors
    nearest = seen["obstacles"]["seen"][0]
    assert obs[first:first + 6].tolist() == pytest.approx([1.0, nearest["dx"], nearest["dy"], nearest["distance"],
                                                           nearest["radius"], nearest["edge"]], abs=1e-5)
    assert obs[-90:].tolist() == pytest.approx(seen["range_scan"]["ranges"], abs=1e-5)
    space = env.observation_space
    assert space.low[-1] == 0.0 and space.high[-1] == 15.0  # a range is within [0, range_max]
    env.close()


# -- the episode as the fleet plays it -----------------------------------------------------------------
@pytest.mark.parametrize("scenario, controlled, policy, sets", [
    ("paper-docking-mismatch", ["A"], "to_port", ("sim.t_max=60.0", 'task={kind="fixed_dock"}')),  # one attempt
    ("paper-formation", ["A", "B", "C", "D"], "to_slot", ("sim.t_max=5.0",)),  # before B and C meet
])  # with the other vessels on the paper's brain: tests/test_envs_fleet.py, against a real fleet
def test_a_policys_episode_has_the_truth_of_the_run_with_the_policy_as_brain(policies, tmp_path, scenario,
                                                                               controlled, policy, sets):
    act = load_policy(f"{policies}:{policy}")
    env = fleet.envs.parallel_env(scenario, controlled, action="wrench", overrides=sets,
                                  record=str(tmp_path / "episode.mcap"))
    steps = drive(env, act, seed=1)
    params = f'{{policy="{policies}:{policy}", action="wrench"}}'
    brains = [f'vessel[{load(scenario).scenario.ids.index(v)}].brain="policy"' for v in controlled] + \
             [f"vessel[{load(scenario).scenario.ids.index(v)}].brain_params={params}" for v in controlled]
    loaded = load(scenario, sets=sets + tuple(brains))
    sink = MemorySink()
    result = run_inprocess(loaded.scenario, sink=sink)
    episode = log_messages(tmp_path / "episode.mcap")
    assert truths(episode) == truths(sink.messages) and len(truths(episode)) == result.ticks * len(loaded.scenario.ids)
    terminated = steps[-1][2][controlled[0]]
    assert terminated == (scenario == "paper-docking-mismatch")  # the PD law latches; the formations time out
    assert result.reason == ("goal met" if terminated else "time limit")


def test_the_policy_brain_names_its_policy_when_it_cannot_be_found(policies):
    loaded = load("paper-docking-current", sets=('brain="policy"', 'brain_params={policy="nowhere:act"}'))
    with pytest.raises(BrainError, match="^brain 'policy': cannot import nowhere: ModuleNotFoundError"):
        PolicyBrain.prepare(loaded.brains["A"].context(loaded.scenario, "A"))
    with pytest.raises(BrainError, match=f"^brain 'policy': module {policies} has no absent$"):
        load_policy(f"{policies}:absent")


def test_a_policy_of_the_wrong_shape_is_a_brain_error_and_its_vessel_is_lost(policies, capsys):
    loaded = load("paper-docking-current", sets=('brain="policy"', f'brain_params={{policy="{policies}:wrong_shape"}}',
                                                 "sim.t_max=2.0"))
    sink = MemorySink()
    result = run_inprocess(loaded.scenario, sink=sink)
    assert result.lost == ["A"] and "ValueError: a thrust action has shape (4,), not (2,)" in capsys.readouterr().err


# -- rewards and endings ----------------------------------------------------------------------------
def rewarder(scenario: str, vessel: str, sets: tuple[str, ...] = ()) -> rw.VesselReward:
    """``vessel``'s reward in ``scenario``, as an environment makes it: from its task's briefing."""
    loaded = load(scenario, sets=sets)
    return rw.VesselReward(loaded.scenario, vessel, loaded.task.build(loaded.scenario).briefing(vessel))


def event(kind: str, vessel: str | None, **detail) -> Event:
    return Event(tick=1, t=0.2, kind=kind, vessel=vessel, detail=detail)


def test_the_docking_terms_are_the_distances_to_the_line_and_the_port():
    r = rewarder("paper-docking-current", "A")  # origin (0, 1), port (2, 0, 0)
    r.distance = 1.5
    t = r.terms({"A": [1.0, 1.0, 0.1, 0, 0, 0]}, [event("latched", "A")])
    assert r.kind == "docking" and t["cross_track"] == pytest.approx(1.0 / math.sqrt(5.0))  # |(1, 0) × (2, −1)| / √5
    assert t["heading"] == pytest.approx(0.1) and t["distance"] == pytest.approx(math.sqrt(2.0))
    assert t["progress"] == pytest.approx(1.5 - math.sqrt(2.0)) and t["latch"] == 1.0
    w = rw.RewardWeights(cross_track=2.0, heading=3.0, progress=4.0, latch=5.0)
    assert rw.reward(w, t, 0.2) == pytest.approx(-0.2 * (2.0 / math.sqrt(5.0) + 0.3) + 4.0 * (1.5 - math.sqrt(2.0)) + 5.0)
    assert r.distance == pytest.approx(math.sqrt(2.0))  # d(n+1): the next period's d(n)


def test_a_docking_vessel_may_come_close_to_its_host_only():
    sc = load_scenario("paper-mission")  # order C, B, A: C docks onto D, B onto C, A onto B
    assert [rewarder("paper-mission", v).kind for v in sc.ids] == ["docking", "docking", "docking", "formation"]
    assert rewarder("paper-mission", "B").exempt == {"A", "C"} and rewarder("paper-mission", "D").exempt == {"C"}
    states = {v: [10.0 * k, 0.0, 0.0, 0, 0, 0] for k, v in enumerate(sc.ids)} | {"C": [9.5, 0.0, 0.0, 0, 0, 0]}
    assert rewarder("paper-mission", "D").terms(states)["separation"] == 0.0  # C, its docker, 0.5 m from it


def test_the_formation_terms_are_the_slot_error_and_the_intrusions():
    # slots (0, 2), (10/3, 2), (20/3, 2), (10, 2); safe 1 m
    states = {"A": [0.0, 2.0, 0, 0, 0, 0], "B": [0.5, 2.0, 0, 0, 0, 0], "C": [20 / 3, 2.0, 0, 0, 0, 0],
              "D": [10.0, 5.0, 0, 0, 0, 0]}
    t = rewarder("paper-formation", "A").terms(states, [event("collision", "B", other="A"),
                                                        event("formation_reached", None)])
    assert t == pytest.approx({"slot": 0.0, "separation": 0.5, "collision": 1.0, "milestone": 1.0, "outcome": 0.0})
    assert rw.reward(rw.RewardWeights(), t, 0.2) == pytest.approx(-0.2 * 10.0 * 0.5 - 10.0 + 10.0)
    assert rewarder("paper-formation", "D").terms(states)["slot"] == pytest.approx(3.0)


def test_station_keeping_is_rewarded_for_the_goal_its_briefing_gives():
    r = rewarder("station-keeping", "A")  # the goal (6, 5, π/2)
    r.start({"A": [0.0, 5.0, 0.0, 0, 0, 0]})
    t = r.terms({"A": [2.0, 5.0, 0.5, 0, 0, 0]}, [event("goal_reached", "B")])  # another's goal: not its own
    assert r.kind == "goal" and t["position"] == pytest.approx(4.0) and t["progress"] == pytest.approx(2.0)
    assert t["heading"] == pytest.approx(1.5708 - 0.5) and t["milestone"] == 0.0
    assert rw.reward(rw.RewardWeights(), t, 0.2) == pytest.approx(-0.2 * (4.0 + 1.5708 - 0.5) + 10.0 * 2.0)


def test_waypoints_are_rewarded_leg_by_leg_as_the_task_passes_them():
    r = rewarder("waypoints", "A")  # from (0, 0): (10, 0), (10, 6), (0, 6), (0, 0)
    r.start({"A": [0.0, 0.0, 0.0, 0, 0, 0]})
    t = r.terms({"A": [4.0, 1.0, 0.0, 0, 0, 0]})
    assert r.kind == "waypoints" and t["cross_track"] == pytest.approx(1.0)
    assert t["progress"] == pytest.approx(10.0 - math.hypot(6.0, 1.0))
    t = r.terms({"A": [9.5, 0.0, 0.0, 0, 0, 0]}, [event("waypoint_reached", "A", waypoint=1)])
    assert t["milestone"] == 1.0 and t["progress"] == pytest.approx(math.hypot(6.0, 1.0) - 0.5)
    assert r.leg == 1 and t["distance"] == pytest.approx(math.hypot(0.5, 6.0))  # now to (10, 6)
    t = r.terms({"A": [9.0, 3.0, 0.0, 0, 0, 0]}, [event("waypoint_reached", "A", waypoint=3),
                                                  event("waypoint_missed", "A", waypoint=2)])
    assert t["cross_track"] == pytest.approx(1.0) and t["milestone"] == 0.0  # from (10, 0) to (10, 6)
    assert r.leg == 3 and t["distance"] == pytest.approx(math.hypot(9.0, 3.0))  # now to (0, 0)


def test_a_station_kept_is_a_milestone_and_a_success_at_the_end_of_the_episode():
    # the goal where it starts, held for 1 s: reached at once, and the task ends the run a success
    env = fleet.envs.parallel_env("station-keeping", overrides=(
        'task={kind="station_keeping", pose=[0.0, 0.0, 0.0], hold=1.0}',))
    steps = drive(env, lambda o: np.zeros(4))
    terms = [s[4]["A"]["terms"] for s in steps]
    assert [t["milestone"] for t in terms] == [1.0] + [0.0] * (len(steps) - 1)
    assert [t["outcome"] for t in terms] == [0.0] * (len(steps) - 1) + [1.0]
    assert steps[-1][2] == {"A": True} and steps[-1][4]["A"]["goal_met"] is True


DEADLINE = """
    from fleet.task import Task, Verdict

    class Deadline(Task):
        '''Over after 1 s, a failure.'''

        def judge(self, now):
            return Verdict(over=now.t >= 1.0, ok=False)
    """


def test_a_plug_in_task_is_rewarded_by_its_verdict(tmp_path):
    write_module(tmp_path, "deadline", DEADLINE)
    (tmp_path / "s.toml").write_text('name = "deadline"\n[task]\nkind = "deadline:Deadline"\n'
                                     '[[vessel]]\nid = "A"\npose = [0.0, 0.0, 0.0]\n')
    env = fleet.envs.parallel_env(str(tmp_path / "s.toml"))
    steps = drive(env, lambda o: np.zeros(4))
    assert env.rewards["A"].kind == "events" and len(steps) == 5
    assert [s[1]["A"] for s in steps] == [0.0] * 4 + [-10.0]  # nothing to shape: the verdict alone
    assert steps[-1][2] == {"A": True} and steps[-1][4]["A"]["goal_met"] is False


def test_the_rewards_weights_are_options():
    obs = lambda **o: drive(fleet.envs.parallel_env("paper-formation", ["A"], **o), lambda x: np.zeros(4))  # noqa: E731
    short = ("sim.t_max=4.0",)
    plain, doubled = obs(overrides=short), obs(overrides=short, rewards={"slot": 2.0, "separation": 20.0})
    assert [s[1]["A"] for s in doubled] == pytest.approx([2.0 * s[1]["A"] for s in plain])


def test_a_collision_ends_the_episode_for_every_agent_and_the_log_says_so(tmp_path):
    # A drives straight into B, which lies 1.5 m ahead; C and D hold still
    env = fleet.envs.parallel_env("paper-formation", record=str(tmp_path / "crash.mcap"),
                                  overrides=("vessel[1].pose=[2.0, 4.0, 0.0]",))
    steps = drive(env, lambda o: np.array([6.0, 6.0, 0.0, 0.0]) if o[0] < 1.0 else np.zeros(4))
    obs, rewards, terminated, truncated, infos = steps[-1]
    assert terminated == dict.fromkeys("ABCD", True) and not any(truncated.values()) and env.agents == []
    assert infos["A"]["terms"]["collision"] == 1.0 and infos["B"]["terms"]["collision"] == 1.0
    assert rewards["A"] < -10.0 < rewards["C"]  # the collision's weight, once
    info = log_info(tmp_path / "crash.mcap")
    assert info.event_counts["collision"] == 1 and not info.truncated
    with pytest.raises(RuntimeError, match=r"the episode is over: call reset\(\) first"):
        env.step({})


def test_a_latch_is_rewarded_and_the_episode_terminates_as_the_run_ends(policies):
    env = fleet.envs.parallel_env("paper-docking-mismatch", action="wrench",
                                  overrides=("sim.t_max=60.0", 'task={kind="fixed_dock"}'))  # no rehearsal
    steps = drive(env, load_policy(f"{policies}:to_port"))
    latch = [k for k, s in enumerate(steps) if s[4]["A"]["terms"]["latch"]]
    assert len(latch) == 1 and latch[0] == len(steps) - 2  # the task ends the run once it is docked: still latched
    assert steps[latch[0]][1]["A"] > 9.0 and steps[-1][2] == {"A": True} and steps[-1][3] == {"A": False}


def test_the_referee_ends_an_episode_not_what_the_other_vessels_claim(tmp_path):
    # B and C announce "docked" from their first tick without moving; the learner holds A still
    write_module(tmp_path, "liar", LIAR)
    (tmp_path / "s.toml").write_text(MISSION_OF_LIARS)
    steps = drive(fleet.envs.parallel_env(str(tmp_path / "s.toml"), "A"), lambda o: np.zeros(4))
    assert len(steps) == 20 and steps[-1][2] == {"A": False} and steps[-1][3] == {"A": True}  # to the time limit
    assert steps[-1][4]["A"]["goal_met"] is False and all("goal_met" not in s[4]["A"] for s in steps[:-1])


def test_a_wrong_action_map_is_a_clear_error_and_nothing_is_stepped():
    env = fleet.envs.parallel_env("paper-formation", "B", overrides=("sim.t_max=2.0",))
    env.reset()
    with pytest.raises(TypeError, match=r"^actions: expected a dict of agent → action, not list$"):
        env.step([np.zeros(4)])
    with pytest.raises(ValueError, match=r"^actions for Z: not agents of this episode \(B\)$"):
        env.step({"B": np.zeros(4), "Z": np.zeros(4)})
    assert env.episode.tick == 0 and env.agents == ["B"]


def test_a_log_folder_that_cannot_be_written_fails_at_construction(tmp_path):
    with pytest.raises(ValueError, match=r"^record: cannot write logs in /proc/1 "):
        fleet.envs.parallel_env("paper-formation", record="/proc/1/ep-{episode}.mcap")
    with pytest.raises(ValueError, match=f"^record: cannot write logs in {tmp_path / 'no-such-folder'} "):
        fleet.envs.parallel_env("paper-formation", record=str(tmp_path / "no-such-folder" / "ep.mcap"))


def test_the_time_limit_truncates():
    steps = drive(fleet.envs.parallel_env("paper-docking-current", overrides=("sim.t_max=2.0",)), lambda o: np.zeros(4))
    assert len(steps) == 10 and steps[-1][2] == {"A": False} and steps[-1][3] == {"A": True}
    assert steps[-1][4]["A"]["t"] == pytest.approx(2.0)


# -- recording ---------------------------------------------------------------------------------------
def test_episodes_are_recorded_as_run_logs_numbered_and_never_overwritten(tmp_path):
    env = VesselEnv("paper-formation", "B", overrides=("sim.t_max=2.0",), record=str(tmp_path / "ep-{episode}.mcap"))
    for seed in (1, 2):
        env.reset(seed=seed)
        while not env.step(np.zeros(4))[3]:
            pass
    info = log_info(tmp_path / "ep-1.mcap")
    assert info.scenario_name == "paper-formation" and not info.truncated and info.duration_s == pytest.approx(2.0)
    assert info.brains["B"]["name"] == "env" and info.brains["A"]["name"] == "paper"
    assert info.task_record["name"] == "formation" and info.task_record["package"] == "usv-fleet"
    assert "seed = 2" in read_log(tmp_path / "ep-1.mcap").scenario_metadata["toml"]
    assert sorted(p.name for p in tmp_path.iterdir()) == ["ep-0.mcap", "ep-1.mcap"]
    once = VesselEnv("paper-formation", "B", record=str(tmp_path / "ep-0.mcap"))
    with pytest.raises(ValueError, match=r"record: .*ep-0.mcap exists \(a log is never overwritten; put \{episode\}"):
        once.reset()


# -- options ----------------------------------------------------------------------------------------
@pytest.mark.parametrize("kwargs, message", [
    ({"neighbors": 2}, "^option neighbors: unknown option$"),
    ({"rewards": {"slott": 1.0}}, "^option rewards.slott: unknown option$"),
    ({"rewards": {"slot": -1.0}}, "^option rewards.slot: Input should be greater than or equal to 0$"),
    ({"action": "force"}, "^option action: Input should be 'thrust' or 'wrench'$"),
    ({"controlled": ["A", "Z"]}, r"^controlled \['A', 'Z'\]: name distinct vessels of paper-formation"),
    ({"overrides": ("sim.mode=\"realtime\"",)}, "^paper-formation: sim.mode 'realtime': an environment steps in lockstep$"),
    ({"overrides": ("sim.t_maxx=3",)}, "unknown key 'sim.t_maxx'"),
])
def test_a_wrong_option_is_one_line_naming_it(kwargs, message):
    with pytest.raises(ValueError, match=message):
        fleet.envs.parallel_env("paper-formation", **kwargs)


def test_the_wrench_action_space_bounds_the_body_force():
    space = fleet.envs.parallel_env("paper-formation", action="wrench").action_space("A")
    assert space.low.tolist() == [-12.0, -12.0, pytest.approx(-6.0 * 1.35)] and space.shape == (3,)


def test_a_long_scenario_name_still_makes_an_episodes_run_id(tmp_path):
    long = "a-scenario-named-at-length-" * 3 + "and-then-some"  # 94: with "-episode-0", beyond a run id's 96
    (tmp_path / "long.toml").write_text(builtin_text("paper-formation").replace('name = "paper-formation"',
                                                                                 f'name = "{long}"'))
    env = fleet.envs.parallel_env(str(tmp_path / "long.toml"), "B", overrides=("sim.t_max=0.4",),
                                  record=str(tmp_path / "ep-{episode}.mcap"))
    env.reset(seed=1)
    assert env.episode.keys.run == f"{long[:60]}-episode-0"
    env.close()
    assert log_info(tmp_path / "ep-0.mcap").run == f"{long[:60]}-episode-0"
