"""Every `fleet run` secured by default: the run's credentials, the presence that binds a vessel's
keys to its agent's session, and what a user sees of both.

The credentials and the token keys are checked in process; the presence against a real Zenoh
router on loopback (sessions that open and close, tokens declared and undeclared: every wait is on
an event); the launcher with real `fleet run`s.
"""

from __future__ import annotations

import json
import os
import signal
import stat
import subprocess
import threading

import pytest

from fleet.net import discovery, processes, security
from fleet.net.presence import ZenohPresence
from fleet.net.transport import ZenohSettings, free_port, loopback_endpoint, open_session
from fleet.protocol import Keys
from fleet.scenario import load_scenario
from tests.wire import FLEET, connect

RUN = "guarded"
K = Keys(RUN)


def mode(path) -> int:
    return stat.S_IMODE(os.stat(path).st_mode)


def test_the_run_credentials_are_private_owned_and_replaced_only_when_their_launcher_is_gone():
    sc = load_scenario("paper-mission")
    creds = security.for_run(sc, RUN)
    try:
        assert creds.folder == discovery.credentials_dir(RUN) and mode(creds.folder) == 0o700
        names = {p.name for p in creds.folder.iterdir()}
        assert names == {"users.txt", "world.json5", "observer.json5", "owner",
                         *(f"vessel-{v}.json5" for v in sc.ids)}
        assert all(mode(p) == 0o600 for p in creds.folder.iterdir())
        assert discovery.credentials_owner(creds.folder) == os.getpid()
        assert security.observer_config(RUN) == str(creds.observer)
        (creds.folder / "owner").write_text(str(os.getppid()))  # a launcher that is still running
        with pytest.raises(FileExistsError, match=f"run {RUN} is going on"):
            security.for_run(sc, RUN)
        dead = _dead_pid()
        (creds.folder / "owner").write_text(str(dead))  # one killed: its folder is stale
        discovery.live_runs()
        assert not creds.folder.exists() and security.observer_config(RUN) is None
        again = security.for_run(sc, RUN)
        assert json.loads(again.vessel("A").read_text())["transport"]["auth"]["usrpwd"]["user"] == "vessel-A"
    finally:
        creds.remove()
    assert not creds.folder.exists()


def _dead_pid() -> int:
    proc = subprocess.Popen(["true"])
    proc.wait()
    return proc.pid


@pytest.mark.slow
def test_the_presence_binds_a_vessel_to_the_session_its_first_token_names():
    endpoint = loopback_endpoint(free_port())
    foreign: list[tuple[str, str]] = []
    changed = threading.Condition()

    def client():
        return open_session(ZenohSettings(connect=(endpoint,), mode="client"))

    with open_session(ZenohSettings(listen=(endpoint,), mode="router")) as world, \
            ZenohPresence(world, K) as presence:
        presence.report_foreign(lambda key, why: (foreign.append((key, why)), _notify(changed)))

        def until(condition) -> None:
            stop = threading.Event()
            assert presence._wait(condition, 10.0, stop), "the presence did not change"

        agent, forger = client(), client()
        own = agent.liveliness().declare_token(K.alive_usv("A", str(agent.zid())))
        until(lambda: "A" in presence.alive())
        assert presence.speaks_for("A", str(agent.zid())) and not presence.speaks_for("A", str(forger.zid()))
        plain = forger.liveliness().declare_token(K.alive_usv("A"))  # another session's: foreign
        copied = forger.liveliness().declare_token(K.alive_usv("A", str(agent.zid())))  # one token to the world
        with changed:
            assert changed.wait_for(lambda: foreign, 10.0)
        assert foreign[0][0] == K.alive_usv("A") and "while" in foreign[0][1]
        agent_zid = str(agent.zid())
        agent.close()  # its link closes: A is gone, though a token on its very key remains
        until(lambda: "A" not in presence.alive())
        assert not presence.speaks_for("A", None)
        assert presence.speaks_for("A", agent_zid)  # its last words, in flight, are still its own
        again = client()  # a restarted agent's session takes the vessel over
        token = again.liveliness().declare_token(K.alive_usv("A", str(again.zid())))
        until(lambda: "A" in presence.alive())
        assert presence.speaks_for("A", str(again.zid())) and not presence.speaks_for("A", str(forger.zid()))
        assert not presence.speaks_for("A", agent_zid)
        for t in (token, plain, copied, own):
            t.undeclare()
        again.close()
        forger.close()


def _notify(cond: threading.Condition) -> None:
    with cond:
        cond.notify_all()


@pytest.mark.slow
def test_a_default_run_admits_only_its_own_and_insecure_says_so_in_one_line(tmp_path):
    """An --insecure run warns in one line. A run that waits for its external vessel: the credentials
    are private while it goes on, a client without them cannot connect, `fleet ps` finds the run and
    reads it as its observer, `fleet bag play` refuses its router in one line, the external vessel
    is told where its file is; all gone with the run."""
    insecure = subprocess.run([*FLEET, "run", "station-keeping", "--json", "--no-progress", "--port", str(free_port()),
                               "--runs", str(tmp_path), "--insecure"], capture_output=True, text=True, timeout=300)
    assert insecure.returncode == 0 and json.loads(insecure.stdout)["ok"]
    (warning,) = [line for line in insecure.stderr.splitlines() if line.startswith("warning:")]
    assert "--insecure" in warning and "any client may steer the run" in warning
    port = free_port()
    launcher = subprocess.Popen([*FLEET, "run", "station-keeping", "--external", "A", "--no-progress", "--port",
                                 str(port), "--runs", str(tmp_path), "--run", RUN], stdout=subprocess.PIPE,
                                stderr=subprocess.PIPE, text=True)
    observer = connect(loopback_endpoint(port), launcher, 120, observer_of=RUN)
    folder = discovery.credentials_dir(RUN)
    assert mode(folder) == 0o700 and all(mode(p) == 0o600 for p in folder.iterdir())
    with pytest.raises(RuntimeError, match="Unable to connect"):  # no credentials: no connection
        open_session(ZenohSettings(connect=(loopback_endpoint(port),), mode="client",
                                   extra={"connect/timeout_ms": "1000", "connect/exit_on_failure": "true"}))
    ps = subprocess.run([*FLEET, "ps", "--run", RUN, "--json"], capture_output=True, text=True, timeout=60)
    play = subprocess.run([*FLEET, "bag", "play", json.loads(insecure.stdout)["log"], "--connect",
                           loopback_endpoint(port), "--run", "replayed", "--rate", "0"],
                          capture_output=True, text=True, timeout=60)
    assert play.returncode == 2 and play.stderr.count("\n") == 1 and f"is run {RUN}'s" in play.stderr, play.stderr
    vessel = open_session(ZenohSettings(connect=(loopback_endpoint(port),), mode="client",
                                        config_file=str(folder / "vessel-A.json5")))
    world_zid = processes.world_zid(vessel, RUN, timeout_s=10)  # what an agent asks: the world answers it
    assert world_zid is not None and world_zid in {str(z) for z in vessel.info.routers_zid()}
    vessel.close()
    observer.close()
    launcher.send_signal(signal.SIGINT)
    out, err = launcher.communicate(timeout=120)
    assert launcher.returncode == 1 and "error: interrupted and wrote no log" in err, err
    assert f"its Zenoh configuration {folder / 'vessel-A.json5'}" in err and "warning" not in err
    assert not folder.exists()  # gone with the run
    assert ps.returncode == 0, ps.stderr
    assert "as its observer" in ps.stderr
    (world,) = json.loads(ps.stdout)
    assert world["process"] == "world" and world["info"]["waiting_for"] == ["A"]
