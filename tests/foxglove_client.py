"""A Foxglove WebSocket client for the tests (subprotocol ``foxglove.sdk.v1``), written from the
protocol: JSON text frames (``serverInfo``, ``advertise``, ``subscribe``) and binary frames
(0x01 message data, 0x02 time, 0x05 playback state; the client's 0x03 playback control request)."""

from __future__ import annotations

import json
import struct
import time
from dataclasses import dataclass, field
from typing import Any

from websockets.exceptions import ConnectionClosed
from websockets.sync.client import ClientConnection, connect

SUBPROTOCOL = "foxglove.sdk.v1"
MESSAGE_DATA, TIME, PLAYBACK_STATE = 0x01, 0x02, 0x05
PLAYBACK_CONTROL = 0x03
PLAY, PAUSE = 0, 1


@dataclass
class Received:
    channel: dict[str, Any]
    log_time_ns: int
    message: dict[str, Any]


@dataclass
class FoxgloveClient:
    ws: ClientConnection
    server_info: dict[str, Any]
    channels: dict[int, dict[str, Any]] = field(default_factory=dict)  # id → advertised channel
    subscriptions: dict[int, int] = field(default_factory=dict)  # subscription id → channel id
    messages: list[Received] = field(default_factory=list)
    times_ns: list[int] = field(default_factory=list)
    playback_states: list[dict[str, Any]] = field(default_factory=list)

    @classmethod
    def open(cls, url: str, timeout_s: float) -> FoxgloveClient:
        """Connect, retrying while the server starts, and read its serverInfo."""
        deadline = time.monotonic() + timeout_s
        while True:
            try:
                ws = connect(url, subprotocols=[SUBPROTOCOL], open_timeout=2).__enter__()  # closed by close()
                break
            except (OSError, TimeoutError):
                if time.monotonic() > deadline:
                    raise
                time.sleep(0.05)  # the server's port is not open yet: poll for it
        assert ws.subprotocol == SUBPROTOCOL
        info = json.loads(ws.recv(timeout=timeout_s))
        assert info["op"] == "serverInfo"
        return cls(ws, info)

    def close(self) -> None:
        self.ws.close()

    def topics(self) -> dict[str, dict[str, Any]]:
        return {c["topic"]: c for c in self.channels.values()}

    def receive(self, timeout_s: float) -> bool:
        """Handle one frame; False when none came within the timeout or the server closed."""
        try:
            frame = self.ws.recv(timeout=timeout_s)
        except (TimeoutError, ConnectionClosed):
            return False
        if isinstance(frame, str):
            msg = json.loads(frame)
            if msg["op"] == "advertise":
                for c in msg["channels"]:
                    self.channels[c["id"]] = c
            elif msg["op"] == "unadvertise":
                for cid in msg["channelIds"]:
                    self.channels.pop(cid, None)
            return True
        op = frame[0]
        if op == MESSAGE_DATA:
            sub_id, log_time = struct.unpack_from("<IQ", frame, 1)
            channel = self.channels[self.subscriptions[sub_id]]
            self.messages.append(Received(channel, log_time, json.loads(frame[13:])))
        elif op == TIME:
            self.times_ns.append(struct.unpack_from("<Q", frame, 1)[0])
        elif op == PLAYBACK_STATE:
            status, current, speed, did_seek, n = struct.unpack_from("<BQfBI", frame, 1)
            request_id = frame[1 + struct.calcsize("<BQfBI"):][:n].decode()
            self.playback_states.append({"status": status, "current_time": current, "speed": speed,
                                         "did_seek": bool(did_seek), "request_id": request_id})
        return True

    def receive_until(self, done, timeout_s: float) -> bool:
        """Handle frames until ``done(self)`` holds; False if it does not within the timeout."""
        deadline = time.monotonic() + timeout_s
        while not done(self):
            left = deadline - time.monotonic()
            if left <= 0 or not self.receive(left):
                return done(self)
        return True

    def subscribe_all(self) -> None:
        subs = [{"id": i, "channelId": cid} for i, cid in enumerate(sorted(self.channels), start=1)]
        self.subscriptions.update({s["id"]: s["channelId"] for s in subs})
        self.ws.send(json.dumps({"op": "subscribe", "subscriptions": subs}))

    def control(self, command: int, speed: float, seek_ns: int | None, request_id: str) -> None:
        rid = request_id.encode()
        self.ws.send(bytes([PLAYBACK_CONTROL]) + struct.pack(
            "<BfBQI", command, speed, seek_ns is not None, seek_ns or 0, len(rid)) + rid)
