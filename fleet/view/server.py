"""The Foxglove WebSocket server that draws one run (docs/design.md, "Live view").

It serves the ``json`` channels the log carries — hulls, plans (reference and predicted path),
frames, events, the sea, the fixed dock, the obstacles, the vessels' scans — drawn by the same code as
the recorder (:func:`world.foxglove.derive`),
plus per-vessel plots of the tracking error and the thrust (:mod:`fleet.view.plots`). Every
channel of the run is advertised from the start, so a viewer can open its panels before the first
tick. The server's clock is the simulation's: it broadcasts the simulated time of what it draws.
For a log it also offers the log's time range and answers the viewer's play, pause, speed and
seek controls through a :class:`fleet.logs.replay.Player`.
"""

from __future__ import annotations

import json
import threading
from collections import Counter

import foxglove
from foxglove.websocket import (Capability, PlaybackCommand, PlaybackControlRequest, PlaybackState,
                                PlaybackStatus, ServerListener)

from fleet.logs.reader import RecordedMessage
from fleet.logs.replay import Player
from fleet.protocol import (Clock, Event, KeyInfo, Message, Obs, ProtocolError, SeaState, Status, Truth, decode,
                            parse_key)
from fleet.scenario import Scenario
from fleet.view import DEFAULT_HOST, DEFAULT_PORT, plots
from world import foxglove as viz

DRAWN = (Clock, Truth, Status, Event, SeaState)  # what the view reads (and the observations, for scans)
FIXED_REDRAW_NS = 1_000_000_000  # the dock and the obstacles at rest: drawn again every simulated second, for late viewers


def view_topics(scenario: Scenario) -> dict[str, str]:
    """Every channel the view of ``scenario`` serves: topic → schema name."""
    topics = {viz.FRAMES_TOPIC: viz.FRAME_TRANSFORMS, viz.EVENTS_TOPIC: viz.LOG}
    spec = viz.SceneSpec.of(scenario)
    if spec.dock is not None:
        topics[viz.DOCK_TOPIC] = viz.SCENE_UPDATE
    if scenario.disturbance:
        topics[viz.SEA_TOPIC] = viz.SCENE_UPDATE
    if scenario.obstacle:
        topics[viz.OBSTACLES_TOPIC] = viz.SCENE_UPDATE
    for v in scenario.ids:
        topics.update({viz.hull_topic(v): viz.SCENE_UPDATE, viz.plan_topic(v): viz.SCENE_UPDATE,
                       plots.tracking_plot_topic(v): plots.TRACKING_ERROR, plots.thrust_plot_topic(v): plots.THRUST})
        topics.update({viz.scan_topic(v, suffix): viz.LASER_SCAN for suffix in spec.scans.values()})
    return topics


def schema_of(name: str) -> dict:
    """The JSON Schema of a channel's schema name (Foxglove's well-known ones and the plots')."""
    return viz.SCHEMAS[name] if name in viz.SCHEMAS else plots.SCHEMAS[name]


class FleetView:
    """A Foxglove WebSocket server drawing the run of ``scenario``; use as a context manager.

    :meth:`feed` takes each run message (any thread); ``player``, for a log, is what the viewer's
    playback controls drive.
    """

    def __init__(self, scenario: Scenario, run: str, host: str = DEFAULT_HOST, port: int = DEFAULT_PORT,
                 player: Player | None = None) -> None:
        self._spec = viz.SceneSpec.of(scenario)
        self._plots = plots.TrackingPlots(self._spec.dt_control_s)
        self._vessels = frozenset(scenario.ids)
        self._lock = threading.Lock()
        self._reads = DRAWN + ((Obs,) if self._spec.scans else ())
        self._time_ns = -1
        self._fixed_drawn_ns: int | None = None
        self._player = player
        self._subscribed = threading.Condition(self._lock)
        self._subscriptions = 0
        self.bad_messages = 0
        self.drawn: Counter[str] = Counter()  # messages logged per channel
        self._context = foxglove.Context()
        self._channels = {
            topic: foxglove.Channel(topic, schema=foxglove.Schema(
                name=schema, encoding="jsonschema", data=json.dumps(schema_of(schema)).encode()),
                message_encoding="json", context=self._context)
            for topic, schema in view_topics(scenario).items()}
        time_range = player.time_range_ns if player is not None else None
        try:
            self._server = foxglove.start_server(
                name=f"usv-fleet {run}", host=host, port=port, context=self._context,
                capabilities=[Capability.Time], playback_time_range=time_range,
                server_listener=_Listener(self))
        except Exception as exc:  # the SDK raises RuntimeError/OSError variants with multi-line text
            first = str(exc).strip().splitlines()[0] if str(exc).strip() else type(exc).__name__
            raise RuntimeError(f"cannot serve the view on {host}:{port}: {first}") from None

        self._host = DEFAULT_HOST if host in ("0.0.0.0", "") else host

    @property
    def draws_scans(self) -> bool:
        """Whether it draws the vessels' scans: it reads their observations."""
        return Obs in self._reads

    @property
    def url(self) -> str:
        """Where a viewer connects: ``ws://host:port``."""
        return f"ws://{self._host}:{self._server.port}"

    # -- input -------------------------------------------------------------------------------

    def decode(self, key: str, payload: bytes) -> tuple[KeyInfo, Message] | None:
        """A wire message the view draws, decoded with what its key names; None for any other.

        A payload that does not decode is counted in :attr:`bad_messages`.
        """
        info = parse_key(key)
        if info is None or info.msg_type not in self._reads or (
                info.vessel is not None and info.vessel not in self._vessels):
            return None
        try:
            return info, decode(payload, info.msg_type)
        except ProtocolError:
            with self._lock:
                self.bad_messages += 1
            return None

    def feed_payload(self, key: str, payload: bytes, log_time_ns: int) -> None:
        """Draw one recorded wire message at its log time."""
        decoded = self.decode(key, payload)
        if decoded is not None:
            self.feed(decoded[0].vessel, decoded[1], log_time_ns)

    def feed(self, vessel: str | None, msg: Message, t_ns: int) -> None:
        """Draw one decoded run message at simulated time ``t_ns``."""
        out = viz.derive(self._spec, vessel, msg)
        with self._lock:
            if vessel is not None and isinstance(msg, (Truth, Status)):
                out += self._plots.derive(vessel, msg)
            if self._spec.fixed and (
                    self._fixed_drawn_ns is None or t_ns - self._fixed_drawn_ns >= FIXED_REDRAW_NS):
                self._fixed_drawn_ns = t_ns
                out += self._spec.fixed
            advanced = t_ns > self._time_ns
            if advanced:
                self._time_ns = t_ns
            self.drawn.update(m.topic for m in out)
        for m in out:
            self._channels[m.topic].log(m.message, log_time=t_ns)
        if advanced:
            self._server.broadcast_time(t_ns)

    def feed_recorded(self, msg: RecordedMessage) -> None:
        """Draw one message the player plays, at its log time; at the end, tell the viewer so."""
        self.feed_payload(msg.topic, msg.data, msg.log_time_ns)
        if self._player is not None and self._player.ended:
            self.broadcast_playback_state()

    def sim_time_ns(self, msg: Message) -> int:
        """The simulated time of a live message: its ``t``, or its tick's."""
        t = getattr(msg, "t", None)
        return viz.seconds_to_ns(t if t is not None else msg.tick * self._spec.dt_control_s)

    def wait_subscribed(self, n: int, timeout_s: float) -> bool:
        """Wait until viewers hold at least ``n`` channel subscriptions; False at the timeout."""
        with self._subscribed:
            return self._subscribed.wait_for(lambda: self._subscriptions >= n, timeout_s)

    def _count_subscription(self, change: int) -> None:
        with self._subscribed:
            self._subscriptions += change
            self._subscribed.notify_all()

    # -- playback ------------------------------------------------------------------------------

    def seeked(self) -> None:
        """After a seek: time may go back, pairs of truth and status start again."""
        with self._lock:
            self._plots.reset()
            self._time_ns = -1
            self._fixed_drawn_ns = None

    def playback_state(self, request_id: str = "", did_seek: bool = False) -> PlaybackState:
        player = self._player
        assert player is not None
        status = (PlaybackStatus.Ended if player.ended else
                  PlaybackStatus.Paused if player.paused else PlaybackStatus.Playing)
        return PlaybackState(status=status, current_time=player.position_ns, playback_speed=player.rate or 1.0,
                             did_seek=did_seek, request_id=request_id)

    def broadcast_playback_state(self) -> None:
        if self._player is not None:
            self._server.broadcast_playback_state(self.playback_state())

    # -- lifetime ------------------------------------------------------------------------------

    def close(self) -> None:
        self._server.stop()

    def __enter__(self) -> FleetView:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


class _Listener(ServerListener):
    """What viewers ask: subscriptions (counted) and playback controls (applied to the player)."""

    def __init__(self, view: FleetView) -> None:
        self._view = view

    def on_subscribe(self, client: object, channel: object) -> None:
        self._view._count_subscription(+1)

    def on_unsubscribe(self, client: object, channel: object) -> None:
        self._view._count_subscription(-1)

    def on_playback_control_request(self, request: PlaybackControlRequest) -> PlaybackState | None:
        view, player = self._view, self._view._player
        if player is None:
            return None  # a live run: nothing to control
        seek = request.seek_time
        if seek is not None:
            player.seek(seek)
            view.seeked()
        if request.playback_speed > 0:
            player.set_rate(request.playback_speed)
        if request.playback_command == PlaybackCommand.Pause:
            player.pause()
        else:
            player.resume()
        return view.playback_state(request.request_id, did_seek=seek is not None)
