"""Forged messages change nothing a run reports.

Against a default `fleet run`, a forger who holds what any process of the user may read — the
run's observer credentials — puts the four forgeries that once steered a run (a command, an
observation, a status, a liveliness token) and finds the summary, `--json`, the exit status, the
timeline, `fleet bag info` and the truth equal to a clean run's (without credentials it cannot
even connect: tests/test_run_security.py). With `--insecure` the same four from a plain client are refused by the shells (the
world binds a vessel's keys to its agent's session; an agent takes observations from the world's
only), counted as bad messages, and change nothing else. Beyond those, forged world events, a
vessel's statuses of other ticks and a replay of the world's own keys from a plain client of an
`--insecure` run's router are rejected by the world's other checks; `fleet bag play` refuses to
replay onto a live run.

The scenario fails by design (paper-docking-mismatch with one attempt): forged events that claimed
a capture, a collision or a goal met would show.
"""

from __future__ import annotations

import json
import signal
import subprocess
import threading
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import pytest
import zenoh

from fleet.logs import play, read_log
from fleet.net.processes import query_processes
from fleet.net.transport import free_port, loopback_endpoint
from fleet.protocol import Clock, Cmd, Event, Keys, Obs, Status, decode, encode, is_rejected_topic
from fleet.scenario import builtin_text
from tests.brains import FAILING, write_module
from tests.logs import log_messages, truths
from tests.wire import FLEET, connect

pytestmark = pytest.mark.slow
RUN = "forged"
K = Keys(RUN)
TIMEOUT_S = 300
DOCKED = dict(phase="docked", attempt=1, solve_ms=1.0, solver_ok=True, cost=0.0, ref=[0.0, 1.0, 0.0], pred=[],
              formation_error=0.0)


@dataclass
class Report:
    code: int
    summary: dict  # fleet run --json
    info: dict  # fleet bag info --json
    log: Path
    stderr: str


@pytest.fixture(scope="module")
def scenario(tmp_path_factory) -> str:
    path = tmp_path_factory.mktemp("scenario") / "once.toml"
    text = builtin_text("paper-docking-mismatch").replace("\nattempts = 3\n", "\nattempts = 1\n")  # one rehearsed
    assert "\nattempts = 1\n" in text
    path.write_text(text)
    return str(path)


def fleet_run(scenario: str, runs: Path, forge: Callable[[object], None] | None = None,
              insecure: bool = True) -> Report:
    """`fleet run` of ``scenario`` (secured unless ``insecure``); ``forge(session)`` puts what it likes
    from a client of its router — a plain one, or the run's observer when it is secured — on its own
    thread, until the run ends."""
    port = free_port()
    proc = subprocess.Popen([*FLEET, "run", scenario, "--json", "--no-progress", "--port", str(port),
                             "--runs", str(runs), "--run", RUN, *(["--insecure"] if insecure else [])],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    session = connect(loopback_endpoint(port), proc, TIMEOUT_S, observer_of=None if insecure else RUN) \
        if forge is not None else None
    try:
        if session is not None:
            forge(session)
        out, err = proc.communicate(timeout=TIMEOUT_S)
    finally:
        if proc.poll() is None:
            proc.kill()
        if session is not None:
            session.close()
    log = runs / f"{RUN}.mcap"
    info = subprocess.run([*FLEET, "bag", "info", str(log), "--json"], capture_output=True, text=True,
                          timeout=TIMEOUT_S)
    assert info.returncode == 0, info.stderr
    assert out, err
    return Report(proc.returncode, json.loads(out), json.loads(info.stdout), log, err)


@pytest.fixture(scope="module")
def clean(scenario, tmp_path_factory) -> Report:
    report = fleet_run(scenario, tmp_path_factory.mktemp("clean"))
    assert report.code == 1 and not report.summary["ok"] and report.summary["bad_messages"] == 0
    assert [(a["attempt"], a["captured"]) for a in report.summary["attempts"]] == [(1, False)]
    return report


def reported(report: Report) -> dict:
    """What a run reports, without what a forger may add (bad messages, the channels of what the
    world rejected and the events drawn of them, an agent's reports of what it refused) and the
    machine's timings."""
    s = {k: v for k, v in report.summary.items() if k not in ("bad_messages", "log")}
    s["events"] = {k: n for k, n in s["events"].items() if k != "bad_message"}
    s["attempts"] = [{k: v for k, v in a.items() if not k.startswith("solve_ms")} for a in s["attempts"]]
    info = {k: v for k, v in report.info.items() if k not in ("path", "messages", "bad_messages", "channels")}
    info["events"] = {k: n for k, n in info["events"].items() if k != "bad_message"}
    info["channels"] = {c["topic"]: c["count"] for c in report.info["channels"]
                        if not is_rejected_topic(c["topic"])
                        and c["topic"] not in (K.events, K.vessel_events("A"), "/viz/events")}
    return {"exit": report.code, "summary": s, "info": info}


def assert_unchanged(forged: Report, clean: Report) -> None:
    """Everything the run reports, its timeline and its truth are the clean run's."""
    assert reported(forged) == reported(clean)
    assert forged.summary["timeline"] == clean.summary["timeline"]
    assert truths(log_messages(forged.log)) == truths(log_messages(clean.log))


def rejected(report: Report) -> dict[str, int]:
    return {c["topic"]: c["count"] for c in report.info["channels"] if is_rejected_topic(c["topic"])}


def on_clocks(session, from_tick: int, put: Callable[[int], None]):
    """A subscriber calling ``put(tick)`` for each of the run's clocks from ``from_tick`` on (on
    Zenoh's thread), until it is closed."""
    def on_clock(sample) -> None:
        tick = decode(sample.payload.to_bytes(), Clock).tick
        if tick >= from_tick:
            put(tick)

    return session.declare_subscriber(K.clock, on_clock)


def world_event(kind: str, tick: int, vessel: str | None, **detail) -> bytes:
    return encode(Event(tick=tick, t=tick * 0.2, kind=kind, vessel=vessel, detail=detail))


def until_finished(session, then: Callable[[], None] = lambda: None) -> None:
    """Return once the world has published its run_finished; ``then()`` is called as it arrives."""
    finished = threading.Event()

    def on_event(sample) -> None:
        if decode(sample.payload.to_bytes(), Event).kind == "run_finished":
            then()
            finished.set()

    with session.declare_subscriber(K.events, on_event, allowed_origin=zenoh.Locality.REMOTE):
        assert finished.wait(TIMEOUT_S), "the run did not finish"


def forge_commands(session) -> None:
    """Forgery 1: a full-ahead command for A at the tick being computed, the moment A's observation
    arrives (it once replaced the honest one)."""
    def on_obs(sample) -> None:
        tick = decode(sample.payload.to_bytes(), Obs).tick
        session.put(K.cmd("A"), encode(Cmd(tick=tick, thrust=[5.0, 5.0, 0.0, 0.0], phase="docking", attempt=1, docked_to=None)))

    with session.declare_subscriber(K.obs("A"), on_obs):
        until_finished(session)


def forge_observations(session) -> None:
    """Forgery 2: each observation of A again, stamped a tick ahead with y + 0.5 m (it once moved the
    true trajectory)."""
    def on_obs(sample) -> None:
        obs = decode(sample.payload.to_bytes(), Obs)
        nav = list(obs.nav)
        nav[1] += 0.5
        session.put(K.obs("A"), encode(obs.model_copy(update={"tick": obs.tick + 1, "nav": nav})))

    with session.declare_subscriber(K.obs("A"), on_obs, allowed_origin=zenoh.Locality.REMOTE):
        until_finished(session)


def forge_statuses(session) -> None:
    """Forgery 3: a "docked" status of A stamped one tick ahead, at every clock (it once won the
    race and put false docked intervals into the timeline)."""
    with on_clocks(session, 0, lambda tick: session.put(K.status("A"), encode(Status(tick=tick + 1, **DOCKED)))):
        until_finished(session)


FOUR = {"command": forge_commands, "observation": forge_observations, "status": forge_statuses}


@pytest.mark.parametrize("insecure", [False, True], ids=["secured", "insecure"])
@pytest.mark.parametrize("forgery", list(FOUR))
def test_a_forged_command_observation_or_status_changes_nothing(scenario, clean, tmp_path, forgery, insecure):
    """Secured (the default), the router drops what the observer puts; --insecure, the shells refuse
    it as another session's: counted as bad messages, kept apart, nothing else changed."""
    forged = fleet_run(scenario, tmp_path, FOUR[forgery], insecure=insecure)
    assert_unchanged(forged, clean)
    if not insecure:
        assert forged.summary["bad_messages"] == 0 and rejected(forged) == {}  # nothing reached the world
        return
    assert forged.summary["bad_messages"] >= 50 and sum(rejected(forged).values()) >= 50
    if forgery == "observation":  # the agent refused them too, and said so on its own events key
        refusals = [m for m in read_log(forged.log).messages if m.topic == K.vessel_events("A")
                    and decode(m.data, Event).kind == "bad_message"]
        assert refusals and "not the world's" in decode(refusals[0].data, Event).detail["reason"]


@pytest.fixture(scope="module")
def failing(tmp_path_factory) -> str:
    """A vessel whose brain fails at tick 100 of 150: its agent exits and its token goes."""
    folder = tmp_path_factory.mktemp("failing")
    write_module(folder, "failing", FAILING)
    (folder / "s.toml").write_text(
        'name = "failing"\nbrain = "failing:Failing"\n[brain_params]\nat_tick = 100\n'
        '[sim]\nt_max = 30.0\ncmd_timeout = 2.0\n[task]\nkind = "station_keeping"\npose = [6.0, 5.0, 0.0]\n'
        '[[vessel]]\nid = "A"\npose = [0.0, 0.0, 0.0]\n')
    return str(folder / "s.toml")


def forge_tokens(session) -> None:
    """Forgery 4: tokens on A's key — the plain one, and one naming A's own session — declared
    while A runs, kept to the end (a plain one once hid A's death: each tick then waited the
    whole cmd_timeout)."""
    started = threading.Event()
    with on_clocks(session, 5, lambda tick: started.set()):
        assert started.wait(TIMEOUT_S)
    (a,) = [p for p in query_processes(session, RUN, 10) if p.process == "usv/A"]  # it has answered 5 ticks
    tokens = [session.liveliness().declare_token(K.alive_usv("A")),
              session.liveliness().declare_token(K.alive_usv("A", a.zid))]
    try:
        until_finished(session)
    finally:
        for t in tokens:
            t.undeclare()


@pytest.fixture(scope="module")
def clean_death(failing, tmp_path_factory) -> Report:
    report = fleet_run(failing, tmp_path_factory.mktemp("clean-death"))
    assert report.code == 1 and report.summary["events"]["vessel_lost"] == 1
    assert report.summary["late_cmds"] == 0
    return report


@pytest.mark.parametrize("insecure", [False, True], ids=["secured", "insecure"])
def test_a_forged_token_does_not_hide_a_vessels_death(failing, clean_death, tmp_path, insecure):
    """Secured, the observer may declare no token; --insecure, another session's token on A's key
    is refused, and one naming A's session dies with that session's link."""
    forged = fleet_run(failing, tmp_path, forge_tokens, insecure=insecure)
    assert_unchanged(forged, clean_death)
    assert forged.summary["late_cmds"] == 0  # no tick waited out the cmd_timeout
    assert forged.summary["bad_messages"] == (1 if insecure else 0)  # the plain token, kept apart


def test_forged_world_events_change_nothing_the_run_reports(scenario, clean, tmp_path):
    """Item: a capture, a collision, a goal met and a stream of run_finished {ok: true} on the
    world's events key, from a client of its router."""
    def forge(session) -> None:
        forged = {"latched": world_event("latched", 10, "A", to="dock", attempt=1, position_error=0.001),
                  "collision": world_event("collision", 10, "A", other="dock", distance=0.1),
                  "mission_complete": world_event("mission_complete", 10, None)}
        done = threading.Event()

        def put(tick: int) -> None:
            if not done.is_set():
                done.set()
                for payload in forged.values():
                    session.put(K.events, payload)
            session.put(K.events, world_event("run_finished", tick, None, ok=True, interrupted=False,
                                              reason="goal met"))

        with on_clocks(session, 10, put):
            until_finished(session, then=lambda: put(0))  # and one more, as the world closes its log

    forged = fleet_run(scenario, tmp_path, forge)
    assert reported(forged) == reported(clean)
    assert forged.summary["bad_messages"] >= 4 and rejected(forged)[f"/rejected/{K.events}"] >= 4
    assert forged.info["bad_messages"] == forged.summary["bad_messages"]


def test_forged_statuses_and_vessel_events_of_other_ticks_change_nothing(scenario, clean, tmp_path):
    """Item: a vessel's status of a past tick ("docked" at tick 1) and of a future one, and its own
    events of a past tick, put at every tick."""
    docked = dict(phase="docked", attempt=1, solve_ms=1.0, solver_ok=True, cost=0.0, ref=[0.0, 1.0, 0.0],
                  pred=[], formation_error=0.0)

    def forge(session) -> None:
        def put(tick: int) -> None:
            session.put(K.status("A"), encode(Status(tick=1, **docked)))
            session.put(K.status("A"), encode(Status(tick=tick + 5, **docked)))
            session.put(K.vessel_events("A"), world_event("attempt_started", 1, "A"))

        with on_clocks(session, 2, put):
            until_finished(session)

    forged = fleet_run(scenario, tmp_path, forge)
    assert reported(forged) == reported(clean)
    assert forged.summary["timeline"] == clean.summary["timeline"]
    kept = rejected(forged)
    assert kept[f"/rejected/{K.status('A')}"] >= 2 * 200 and kept[f"/rejected/{K.vessel_events('A')}"] >= 200


def test_a_replay_of_the_worlds_own_keys_onto_the_live_run_changes_nothing(scenario, clean, tmp_path):
    """Item: what `fleet bag play` put onto a live run of the same id before it refused to — the
    log's clock, truths and events, at once — is rejected and kept apart; nothing is doubled."""
    replay = read_log(clean.log)
    world_keys = [K.clock, K.events, K.truth("*")]
    replayed = sum(1 for m in replay.wire if m.topic in (K.clock, K.events) or m.topic.endswith("/truth"))

    def forge(session) -> None:
        started = threading.Event()
        with on_clocks(session, 2, lambda tick: started.set()):
            assert started.wait(TIMEOUT_S)
        assert play(replay, session.put, rate=0, topics=world_keys) == replayed

    forged = fleet_run(scenario, tmp_path, forge)
    assert reported(forged) == reported(clean)
    assert forged.info["channels"] != clean.info["channels"]
    assert sum(rejected(forged).values()) == forged.summary["bad_messages"] == replayed


def test_bag_play_refuses_a_live_run_id_and_replays_under_a_new_one(clean, tmp_path):
    scenario = tmp_path / "waiting.toml"
    scenario.write_text(builtin_text("paper-docking-mismatch").replace("t_max = 300.0",
                                                                       "t_max = 300.0\nstartup_timeout = 600.0"))
    endpoint = loopback_endpoint(free_port())
    world = subprocess.Popen([*FLEET, "world", str(scenario), "--run", RUN, "--out", str(tmp_path / "w.mcap"),
                              "--listen", endpoint, "--quiet"], stdout=subprocess.DEVNULL)
    session = connect(endpoint, world)
    moved, live = threading.Event(), threading.Event()
    sub = session.declare_subscriber("fleet/moved/usv/A/truth", lambda s: moved.set())
    token = session.liveliness().declare_subscriber(K.alive_world, lambda s: live.set(), history=True)
    try:
        assert live.wait(TIMEOUT_S), "the world declared no token"  # it listens before it declares it
        refused = subprocess.run([*FLEET, "bag", "play", str(clean.log), "--connect", endpoint, "--rate", "0"],
                                 capture_output=True, text=True, timeout=TIMEOUT_S)
        replayed = subprocess.run([*FLEET, "bag", "play", str(clean.log), "--connect", endpoint, "--rate", "0",
                                   "--wait", "0", "--run", "moved"], capture_output=True, text=True, timeout=TIMEOUT_S)
        assert moved.wait(TIMEOUT_S), "nothing was replayed under the new run id"
        (answer,) = [a for a in query_processes(session, RUN, 10) if a.process == "world"]
    finally:
        sub.undeclare()
        token.undeclare()
        session.close()
        world.send_signal(signal.SIGINT)
        world.wait(TIMEOUT_S)
    assert refused.returncode == 2 and refused.stderr.count("\n") == 1, refused.stderr
    assert refused.stderr.startswith(f"error: run {RUN} is live") and "--run NEW_ID" in refused.stderr
    assert replayed.returncode == 0, replayed.stderr
    assert f"replayed {len(read_log(clean.log).wire)} messages" in replayed.stderr
    assert answer.bad_messages == 0  # neither reached the live run's keys
