"""Zenoh session configuration: the world's router on one loopback port, the others its clients.

Local runs listen on one loopback TCP port with multicast scouting off, so nothing leaks onto a
network and no external router is needed (docs/design.md, "Finding the run").
"""

from __future__ import annotations

import dataclasses
import json
import socket
import threading
import time
from dataclasses import dataclass, field

import zenoh


DEFAULT_PORT = 7447  # also the default of zenohd
DEFAULT_ENDPOINT = f"tcp/127.0.0.1:{DEFAULT_PORT}"
CONNECT_ATTEMPT_MS = 1000  # one connection attempt of a process that retries while the router starts
RETRY_S = 0.1  # s between attempts (interruptible)
MOVE_ATTEMPTS = 10  # free ports a listener that must move tries, in case another process takes one first
ADDRESS_IN_USE = "Address already in use"  # in the error of a Zenoh listener whose port is taken


def free_port(host: str = "127.0.0.1") -> int:
    """A TCP port on ``host`` (an IPv4 or IPv6 address) that is free now."""
    with socket.socket(socket.AF_INET6 if ":" in host else socket.AF_INET, socket.SOCK_STREAM) as s:
        s.bind((host, 0))
        return s.getsockname()[1]


def loopback_endpoint(port: int) -> str:
    return f"tcp/127.0.0.1:{port}"


def port_is_free(port: int, host: str = "127.0.0.1") -> bool:
    """Whether a TCP port on ``host`` can be listened on now: nothing listens there.

    It binds as a listener does, with ``SO_REUSEADDR`` (Zenoh's and the view's listeners set it), so
    the connections of a run that just ended on the port, lingering in TIME_WAIT, do not hold it."""
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
        s.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
        try:
            s.bind((host, port))
        except OSError:
            return False
    return True


@dataclass(frozen=True)
class ZenohSettings:
    """How a process joins the fleet's Zenoh network."""

    connect: tuple[str, ...] = ()
    listen: tuple[str, ...] = ()
    mode: str = "peer"  # "peer" | "client" | "router"
    config_file: str | None = None  # a full Zenoh JSON5 config (TLS, auth, access control)
    extra: dict[str, str] = field(default_factory=dict)  # JSON5 values by config path
    config_text: str | None = None  # the same, inline: what a process on another host is handed

    def config(self) -> zenoh.Config:
        conf = (zenoh.Config.from_file(self.config_file) if self.config_file
                else zenoh.Config.from_json5(self.config_text) if self.config_text else zenoh.Config())
        conf.insert_json5("mode", json.dumps(self.mode))
        conf.insert_json5("scouting/multicast/enabled", "false")
        if self.mode == "router":
            # A router sleeps scouting/delay (500 ms by default, half of a world's start-up) before
            # its session opens, for peers to be scouted: with multicast off there are none. (A peer
            # waits at most that long, until it has connected: its delay is kept.)
            conf.insert_json5("scouting/delay", "0")
        if self.connect:
            conf.insert_json5("connect/endpoints", json.dumps(list(self.connect)))
        if self.listen:
            conf.insert_json5("listen/endpoints", json.dumps(list(self.listen)))
        elif not (self.config_file or self.config_text):
            conf.insert_json5("listen/endpoints", "[]")
        for path, value in self.extra.items():
            conf.insert_json5(path, value)
        return conf


def open_session(settings: ZenohSettings) -> zenoh.Session:
    """Open a Zenoh session; raise RuntimeError with one line naming the cause on failure."""
    try:
        return zenoh.open(settings.config())
    except Exception as exc:  # zenoh raises ZError with a multi-line message
        first = str(exc).strip().splitlines()[0] if str(exc).strip() else type(exc).__name__
        raise RuntimeError(f"cannot open Zenoh session ({settings.mode}, connect={list(settings.connect)}, "
                           f"listen={list(settings.listen)}): {first}") from None


def open_listening(settings: ZenohSettings, move_if_taken: bool = False) -> tuple[zenoh.Session, tuple[str, ...]]:
    """A session listening on ``settings.listen``, and the endpoints it listens on.

    With ``move_if_taken``, when the first endpoint's port is taken the session listens on a free
    port of the same host instead: the session binds it itself, and tries another if a process
    takes it first (no check-then-bind). Raises RuntimeError (one line) otherwise.
    """
    try:
        return open_session(settings), settings.listen
    except RuntimeError as exc:
        if not (move_if_taken and settings.listen and ADDRESS_IN_USE in str(exc)):
            raise
        taken = exc
    protocol, address = settings.listen[0].split("/", 1)
    host = address.rsplit(":", 1)[0]
    for _ in range(MOVE_ATTEMPTS):
        listen = (f"{protocol}/{host}:{free_port(host.strip('[]'))}", *settings.listen[1:])
        try:
            return open_session(dataclasses.replace(settings, listen=listen)), listen
        except RuntimeError as exc:
            if ADDRESS_IN_USE not in str(exc):
                raise
    raise taken


def connect_retrying(settings: ZenohSettings, timeout_s: float, stop: threading.Event) -> zenoh.Session | None:
    """A session to a router that may still be starting, retried until ``timeout_s``.

    Returns None when ``stop`` is set first; raises RuntimeError (one line) at the timeout.
    """
    attempt = dataclasses.replace(settings, extra={**settings.extra, "connect/timeout_ms": str(CONNECT_ATTEMPT_MS),
                                                   "connect/exit_on_failure": "true"})
    deadline = time.monotonic() + timeout_s
    while not stop.is_set():
        try:
            return open_session(attempt)
        except RuntimeError as exc:
            if time.monotonic() >= deadline:
                raise RuntimeError(f"{exc} (for {timeout_s:g} s)") from None
            stop.wait(RETRY_S)
    return None
