"""Foxglove visualisation messages: well-known schemas and pure builders (docs/design.md, "Recording").

Foxglove cannot decode msgpack, so the recorder adds channels in ``json`` encoding with Foxglove's
well-known schema names; a log then opens in Foxglove as it is. The JSON Schemas below follow the
ones Foxglove publishes (github.com/foxglove/foxglove-sdk, ``schemas/jsonschema``): same titles,
field names, types and required fields (the recent optional ``message_id``/``lineage`` are left out).

Frames: ``world`` is the world frame W (x east, y north, z up, m); ``usv_<id>`` is vessel ``<id>``'s
body frame B. Timestamps are ``{sec, nsec}`` of simulation time.

The scenario's obstacles are drawn on ``/viz/obstacles``: the ones at rest once (at t = 0), the
moving ones where they are at each ``clock``. Each vessel's ``range_scan`` reading, in its
observation, is a ``foxglove.LaserScan`` in its body frame.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any

from fleet import drawing
from fleet.geometry import WORLD_FRAME, body_frame, docking_geometry
from fleet.obstacles import Circle, Obstacle, Polygon
from fleet.protocol import Clock, Event, Message, Obs, SeaState, Status, Truth
from fleet.scenario import Scenario
from fleet.sensor import RangeScanReading

FRAMES_TOPIC = "/viz/frames"
EVENTS_TOPIC = "/viz/events"
DOCK_TOPIC = "/viz/dock"
SEA_TOPIC = "/viz/sea"
OBSTACLES_TOPIC = "/viz/obstacles"

SCENE_UPDATE = "foxglove.SceneUpdate"
FRAME_TRANSFORMS = "foxglove.FrameTransforms"
LOG = "foxglove.Log"
LASER_SCAN = "foxglove.LaserScan"

# foxglove.LogLevel
UNKNOWN, DEBUG, INFO, WARNING, ERROR, FATAL = range(6)
# Events that mean something went wrong; every other kind is INFO.
EVENT_LEVEL: dict[str, int] = {
    "collision": ERROR,
    "vessel_lost": ERROR,
    "bad_message": WARNING,
    "near_miss": WARNING,
    "late_cmd": WARNING,
    "docking_abandoned": WARNING,
}

_HULL_COLOUR = dict(zip("rgba", drawing.HULL_COLOUR))  # foxglove.Color
_LATCHED_COLOUR = dict(zip("rgba", drawing.LATCHED_COLOUR))
_REF_COLOUR = dict(zip("rgba", drawing.REFERENCE_COLOUR))
_PRED_COLOUR = dict(zip("rgba", drawing.PREDICTION_COLOUR))
_DOCK_COLOUR = dict(zip("rgba", drawing.DOCK_COLOUR))
_SEA_COLOUR = dict(zip("rgba", drawing.SEA_COLOUR))
_SEA_FORCE_COLOUR = dict(zip("rgba", drawing.SEA_FORCE_COLOUR))
_BUOY_COLOUR = dict(zip("rgba", drawing.BUOY_COLOUR))
_LAND_COLOUR = dict(zip("rgba", drawing.LAND_COLOUR))
_LAND_BAND_COLOUR = dict(zip("rgba", drawing.LAND_BAND_COLOUR))
_WHITE = {"r": 1.0, "g": 1.0, "b": 1.0, "a": 1.0}


def hull_topic(vessel: str) -> str:
    return f"/viz/usv/{vessel}/hull"


def plan_topic(vessel: str) -> str:
    return f"/viz/usv/{vessel}/plan"


def scan_topic(vessel: str, suffix: str = "") -> str:
    """``/viz/usv/<id>/scan``, and ``…/scan/<sensor>`` of each of several scans (:func:`fleet.drawing.scans`)."""
    return f"/viz/usv/{vessel}/scan{suffix}"


# ---------------------------------------------------------------------------------------------
# JSON Schemas (as published by Foxglove)


def _obj(title: str, properties: dict[str, Any], required: list[str] | None = None) -> dict[str, Any]:
    schema: dict[str, Any] = {"title": title, "type": "object", "properties": properties}
    schema["required"] = list(properties) if required is None else required
    return schema


def _enum(title: str, names: list[str]) -> dict[str, Any]:
    return {"title": title, "oneOf": [{"title": n, "const": i} for i, n in enumerate(names)]}


_NUM = {"type": "number"}
_STR = {"type": "string"}
_BOOL = {"type": "boolean"}
_UINT = {"type": "integer", "minimum": 0}
_NSEC = {"type": "integer", "minimum": 0, "maximum": 999_999_999}
TIME = {"type": "object", "title": "time", "properties": {"sec": _UINT, "nsec": _NSEC}}
DURATION = {"type": "object", "title": "duration", "properties": {"sec": {"type": "integer"}, "nsec": _NSEC}}
VECTOR3 = _obj("foxglove.Vector3", {"x": _NUM, "y": _NUM, "z": _NUM})
POINT3 = _obj("foxglove.Point3", {"x": _NUM, "y": _NUM, "z": _NUM})
QUATERNION = _obj("foxglove.Quaternion", {"x": _NUM, "y": _NUM, "z": _NUM, "w": _NUM})
POSE = _obj("foxglove.Pose", {"position": VECTOR3, "orientation": QUATERNION})
COLOR = _obj("foxglove.Color", {"r": _NUM, "g": _NUM, "b": _NUM, "a": _NUM})
KEY_VALUE = _obj("foxglove.KeyValuePair", {"key": _STR, "value": _STR})


def _array(items: dict[str, Any]) -> dict[str, Any]:
    return {"type": "array", "items": items}


PRIMITIVES: dict[str, dict[str, Any]] = {
    "arrows": _obj("foxglove.ArrowPrimitive", {
        "pose": POSE, "shaft_length": _NUM, "shaft_diameter": _NUM, "head_length": _NUM,
        "head_diameter": _NUM, "color": COLOR}),
    "cubes": _obj("foxglove.CubePrimitive", {"pose": POSE, "size": VECTOR3, "color": COLOR}),
    "spheres": _obj("foxglove.SpherePrimitive", {"pose": POSE, "size": VECTOR3, "color": COLOR}),
    "cylinders": _obj("foxglove.CylinderPrimitive", {
        "pose": POSE, "size": VECTOR3, "bottom_scale": _NUM, "top_scale": _NUM, "color": COLOR}),
    "lines": _obj("foxglove.LinePrimitive", {
        "type": _enum("foxglove.LineType", ["LINE_STRIP", "LINE_LOOP", "LINE_LIST"]),
        "pose": POSE, "thickness": _NUM, "scale_invariant": _BOOL, "points": _array(POINT3),
        "color": COLOR, "colors": _array(COLOR), "indices": _array(_UINT)}),
    "triangles": _obj("foxglove.TriangleListPrimitive", {
        "pose": POSE, "points": _array(POINT3), "color": COLOR, "colors": _array(COLOR),
        "indices": _array(_UINT)}),
    "texts": _obj("foxglove.TextPrimitive", {
        "pose": POSE, "billboard": _BOOL, "font_size": _NUM, "scale_invariant": _BOOL,
        "color": COLOR, "text": _STR}),
    "models": _obj("foxglove.ModelPrimitive", {
        "pose": POSE, "scale": VECTOR3, "color": COLOR, "override_color": _BOOL, "url": _STR,
        "media_type": _STR, "data": {"type": "string", "contentEncoding": "base64"}}),
}
SCENE_ENTITY = _obj("foxglove.SceneEntity", {
    "timestamp": TIME, "frame_id": _STR, "id": _STR, "lifetime": DURATION, "frame_locked": _BOOL,
    "metadata": _array(KEY_VALUE), **{name: _array(p) for name, p in PRIMITIVES.items()}})
SCENE_ENTITY_DELETION = _obj("foxglove.SceneEntityDeletion", {
    "timestamp": TIME, "type": _enum("foxglove.SceneEntityDeletionType", ["MATCHING_ID", "ALL"]),
    "id": _STR})
FRAME_TRANSFORM = _obj("foxglove.FrameTransform", {
    "timestamp": TIME, "parent_frame_id": _STR, "child_frame_id": _STR, "translation": VECTOR3,
    "rotation": QUATERNION})

SCHEMAS: dict[str, dict[str, Any]] = {
    SCENE_UPDATE: _obj(SCENE_UPDATE, {
        "deletions": _array(SCENE_ENTITY_DELETION), "entities": _array(SCENE_ENTITY)}),
    FRAME_TRANSFORMS: _obj(FRAME_TRANSFORMS, {"transforms": _array(FRAME_TRANSFORM)}),
    LOG: _obj(LOG, {
        "timestamp": TIME,
        "level": _enum("foxglove.LogLevel", ["UNKNOWN", "DEBUG", "INFO", "WARNING", "ERROR", "FATAL"]),
        "message": _STR, "name": _STR, "file": _STR, "line": _UINT}),
    LASER_SCAN: _obj(LASER_SCAN, {
        "timestamp": TIME, "frame_id": _STR, "pose": POSE, "start_angle": _NUM, "end_angle": _NUM,
        "ranges": _array(_NUM), "intensities": _array(_NUM)}),
}


# ---------------------------------------------------------------------------------------------
# Builders: message → dict (pure)


def stamp(t_ns: int) -> dict[str, int]:
    """Integer nanoseconds → Foxglove ``{sec, nsec}``."""
    sec, nsec = divmod(t_ns, 1_000_000_000)
    return {"sec": sec, "nsec": nsec}


def seconds_to_ns(t_s: float) -> int:
    return round(t_s * 1e9)


def yaw_quaternion(psi: float) -> dict[str, float]:
    """Rotation by ψ (rad) about z as a unit quaternion."""
    return {"x": 0.0, "y": 0.0, "z": math.sin(psi / 2), "w": math.cos(psi / 2)}


def _pose(x: float, y: float, z: float, psi: float) -> dict[str, Any]:
    return {"position": {"x": x, "y": y, "z": z}, "orientation": yaw_quaternion(psi)}


def _entity(t_ns: int, entity_id: str, metadata: dict[str, str], frame: str = WORLD_FRAME,
            **primitives: list[dict[str, Any]]) -> dict[str, Any]:
    """A SceneEntity in W, or locked to ``frame`` (it moves with it)."""
    entity: dict[str, Any] = {
        "timestamp": stamp(t_ns), "frame_id": frame, "id": entity_id,
        "lifetime": {"sec": 0, "nsec": 0},  # until replaced by the next update of the same id
        "frame_locked": frame != WORLD_FRAME, "metadata": [{"key": k, "value": v} for k, v in metadata.items()],
    }
    for name in PRIMITIVES:
        entity[name] = primitives.get(name, [])
    return entity


def _line_strip(points_W: Sequence[Sequence[float]], z: float, thickness_m: float,
                colour: dict[str, float], closed: bool = False) -> dict[str, Any]:
    """A LINE_STRIP through the points (x, y) at height z; ``closed``: a LINE_LOOP."""
    return {
        "type": 1 if closed else 0, "pose": _pose(0.0, 0.0, 0.0, 0.0), "thickness": thickness_m,
        "scale_invariant": False,
        "points": [{"x": x, "y": y, "z": z} for x, y in points_W], "color": colour, "colors": [],
        "indices": [],
    }


def _label(x: float, y: float, z: float, text: str) -> dict[str, Any]:
    return {"pose": _pose(x, y, z, 0.0), "billboard": True, "font_size": 14.0, "scale_invariant": True,
            "color": _WHITE, "text": text}


def hull_scene(vessel: str, truth: Truth, length_m: float, width_m: float, t_ns: int) -> dict[str, Any]:
    """SceneUpdate: the hull of ``vessel`` as a box length × width × 0.2 m at its true pose in W.

    A latched vessel is drawn in another colour.
    """
    x, y, psi = truth.state[0], truth.state[1], truth.state[2]
    colour = _LATCHED_COLOUR if truth.latched_to is not None else _HULL_COLOUR
    cube = {"pose": _pose(x, y, drawing.HULL_HEIGHT_M / 2, psi),
            "size": {"x": length_m, "y": width_m, "z": drawing.HULL_HEIGHT_M}, "color": colour}
    meta = {"latched_to": truth.latched_to or ""}
    entity = _entity(t_ns, body_frame(vessel), meta, cubes=[cube],
                     texts=[_label(x, y, drawing.HULL_HEIGHT_M + 0.15, vessel)])
    return {"deletions": [], "entities": [entity]}


def vessel_transform(vessel: str, truth: Truth, t_ns: int) -> dict[str, Any]:
    """FrameTransforms: world → usv_<id> (the body frame B at the true pose)."""
    x, y, psi = truth.state[0], truth.state[1], truth.state[2]
    transform = {"timestamp": stamp(t_ns), "parent_frame_id": WORLD_FRAME, "child_frame_id": body_frame(vessel),
                 "translation": {"x": x, "y": y, "z": 0.0}, "rotation": yaw_quaternion(psi)}
    return {"transforms": [transform]}


def plan_scene(vessel: str, status: Status, t_ns: int) -> dict[str, Any]:
    """SceneUpdate: the reference pose (arrow) and the predicted path (line strip) of ``vessel``."""
    x_ref, y_ref, psi_ref = status.ref
    arrow = {"pose": _pose(x_ref, y_ref, drawing.PLAN_Z_M, psi_ref), "shaft_length": 0.3, "shaft_diameter": 0.03,
             "head_length": 0.1, "head_diameter": 0.08, "color": _REF_COLOUR}
    lines = [_line_strip([(p[0], p[1]) for p in status.pred], drawing.PLAN_Z_M, drawing.PREDICTION_WIDTH_M,
                          _PRED_COLOUR)] if status.pred else []
    meta = {"phase": status.phase, "attempt": str(status.attempt), "solver_ok": str(status.solver_ok).lower()}
    entity = _entity(t_ns, f"plan_{vessel}", meta, arrows=[arrow], lines=lines)
    return {"deletions": [], "entities": [entity]}


def dock_scene(port_W: tuple[float, float, float], origin_W: tuple[float, float], length_m: float,
               width_m: float, t_ns: int) -> dict[str, Any]:
    """SceneUpdate: a fixed dock — the port pose as a flat outline box and the docking line to it."""
    x, y, psi = port_W
    port = {"pose": _pose(x, y, drawing.DOCK_Z_M, psi), "color": _DOCK_COLOUR,
            "size": {"x": length_m, "y": width_m, "z": drawing.DOCK_HEIGHT_M}}
    line = _line_strip([origin_W, (x, y)], drawing.DOCK_Z_M, drawing.DOCKING_LINE_WIDTH_M, _DOCK_COLOUR)
    entity = _entity(t_ns, "dock", {}, cubes=[port], lines=[line], texts=[_label(x, y, 0.2, "port")])
    return {"deletions": [], "entities": [entity]}


def sea_scene(sea: SeaState, t_ns: int) -> dict[str, Any]:
    """SceneUpdate: the sea at each vessel, in its body frame — the water at the waves' elevation there
    (a flat disc, where a component reports ``elevation``), the arrow of the sea's whole force [X, Y]
    on the hull, and a label with the force and the elevation."""
    elevations = [values for name, values in sea.values.items() if name.endswith(".elevation")]
    entities = []
    for k, vessel in enumerate(sea.vessels):
        X = sum(f[k][0] for f in sea.force.values())
        Y = sum(f[k][1] for f in sea.force.values())
        zeta = sum(e[k] for e in elevations) if elevations else None
        newtons = math.hypot(X, Y)
        arrows = [{"pose": _pose(0.0, 0.0, drawing.SEA_FORCE_Z_M, math.atan2(Y, X)),
                   "shaft_length": min(drawing.SEA_FORCE_M_PER_N * newtons, drawing.SEA_FORCE_MAX_M),
                   "shaft_diameter": 0.02, "head_length": 0.06, "head_diameter": 0.05,
                   "color": _SEA_FORCE_COLOUR}] if newtons > 0 else []
        discs = [] if zeta is None else [{
            "pose": _pose(0.0, 0.0, zeta, 0.0), "bottom_scale": 1.0, "top_scale": 1.0, "color": _SEA_COLOUR,
            "size": {"x": drawing.SEA_DISC_DIAMETER_M, "y": drawing.SEA_DISC_DIAMETER_M,
                     "z": drawing.SEA_DISC_HEIGHT_M}}]
        text = f"sea {newtons:.2f} N" + ("" if zeta is None else f", ζ {100 * zeta:+.1f} cm")
        entities.append(_entity(t_ns, f"sea_{vessel}", {"force_n": f"{newtons:.3f}"}, body_frame(vessel),
                                arrows=arrows, cylinders=discs,
                                texts=[_label(0.0, 0.0, drawing.SEA_FORCE_Z_M + 0.1, text)]))
    return {"deletions": [], "entities": entities}


def _obstacle(obstacle: Obstacle, t_s: float, t_ns: int) -> dict[str, Any]:
    """The SceneEntity ``obstacle_<id>`` of one obstacle where it is at ``t_s``: a circle as a cylinder,
    a polygon as its outline, a shoreline as its line with a band on its land side; its id as a label."""
    shape, z, width = obstacle.at(t_s), drawing.OBSTACLE_Z_M, drawing.OBSTACLE_LINE_WIDTH_M
    text, primitives = obstacle.id, {}
    if isinstance(shape, Circle):
        (x, y), d, h = shape.centre.tolist(), 2 * shape.radius, drawing.BUOY_HEIGHT_M
        primitives["cylinders"] = [{"pose": _pose(x, y, h / 2, 0.0), "size": {"x": d, "y": d, "z": h},
                                    "bottom_scale": 1.0, "top_scale": 1.0, "color": _BUOY_COLOUR}]
    elif isinstance(shape, Polygon):
        primitives["lines"] = [_line_strip(shape.points.tolist(), z, width, _LAND_COLOUR, closed=True)]
    else:
        line, band = drawing.shoreline(shape)
        primitives["lines"] = [_line_strip(line.tolist(), z, width, _LAND_COLOUR)]
        primitives["triangles"] = [{"pose": _pose(0.0, 0.0, 0.0, 0.0), "color": _LAND_BAND_COLOUR, "colors": [],
                                    "indices": [], "points": [
                                        {"x": x, "y": y, "z": z} for x, y in drawing.triangles(band).tolist()]}]
        text = f"{obstacle.id}: land ▸ {shape.side}"
    x, y = drawing.anchor(shape)
    meta = {"kind": type(shape).__name__.lower(), "safe_distance_m": f"{obstacle.safe_distance:g}",
            "moving": str(obstacle.path is not None).lower()}
    return _entity(t_ns, f"obstacle_{obstacle.id}", meta, texts=[_label(x, y, drawing.OBSTACLE_LABEL_Z_M, text)],
                   **primitives)


def obstacles_scene(obstacles: Sequence[Obstacle], t_s: float, t_ns: int) -> dict[str, Any]:
    """SceneUpdate: the obstacles where they are at ``t_s`` (s), one entity each."""
    return {"deletions": [], "entities": [_obstacle(o, t_s, t_ns) for o in obstacles]}


def laser_scan(vessel: str, reading: RangeScanReading, t_ns: int) -> dict[str, Any]:
    """foxglove.LaserScan: a vessel's ``range_scan`` reading in its body frame, beam k at bearing
    angle_min + k · angle_step (0 ahead, positive to port)."""
    end = reading.angle_min + (len(reading.ranges) - 1) * reading.angle_step
    return {"timestamp": stamp(t_ns), "frame_id": body_frame(vessel), "pose": _pose(0.0, 0.0, drawing.SCAN_Z_M, 0.0),
            "start_angle": reading.angle_min, "end_angle": end, "ranges": reading.ranges, "intensities": []}


def event_log(event: Event, t_ns: int) -> dict[str, Any]:
    """foxglove.Log of an event; the level follows :data:`EVENT_LEVEL` (INFO otherwise)."""
    who = f" {event.vessel}" if event.vessel is not None else ""
    detail = " ".join(f"{k}={v}" for k, v in event.detail.items())
    return {
        "timestamp": stamp(t_ns), "level": EVENT_LEVEL.get(event.kind, INFO),
        "message": f"{event.kind}{who}" + (f": {detail}" if detail else ""),
        "name": body_frame(event.vessel) if event.vessel is not None else "world",
        "file": "", "line": 0,
    }


# ---------------------------------------------------------------------------------------------
# The channels derived from a run's messages (the recorder and the live view share them)


@dataclass(frozen=True, slots=True)
class VizMessage:
    """One message of a Foxglove channel: topic, well-known schema name, JSON-ready payload."""

    topic: str
    schema: str
    message: dict[str, Any]


@dataclass(frozen=True, slots=True)
class SceneSpec:
    """What drawing a run needs from its scenario: the hull size, the control period, the fixed dock,
    the obstacles and the vessels' scans.

    The drawn hull is the thruster rectangle: length b (longitudinal spacing) × width a (transverse).
    """

    hull_length_m: float
    hull_width_m: float
    dt_control_s: float
    dock: VizMessage | None  # the fixed dock, drawn once at t = 0
    obstacles: VizMessage | None = None  # the obstacles at rest, drawn once at t = 0
    moving: tuple[Obstacle, ...] = ()  # the obstacles on a path: drawn where they are at each clock
    scans: Mapping[str, str] = field(default_factory=dict)  # each range_scan's name → its topics' suffix

    @classmethod
    def of(cls, scenario: Scenario) -> "SceneSpec":
        dock, line = None, docking_geometry(scenario)
        if line is not None:
            dock = VizMessage(DOCK_TOPIC, SCENE_UPDATE, dock_scene(
                line.port_W, line.origin_W[:2], scenario.model.b, scenario.model.a, 0))
        every = [table.obstacle() for table in scenario.obstacle]
        resting = [o for o in every if o.path is None]
        obstacles = VizMessage(OBSTACLES_TOPIC, SCENE_UPDATE, obstacles_scene(resting, 0.0, 0)) if resting else None
        return cls(scenario.model.b, scenario.model.a, scenario.sim.dt_control, dock, obstacles,
                   tuple(o for o in every if o.path is not None), drawing.scans(scenario))

    @property
    def fixed(self) -> tuple[VizMessage, ...]:
        """What does not move — the dock, the obstacles at rest: drawn once at t = 0 (the live view
        draws them again every simulated second, for late viewers)."""
        return tuple(m for m in (self.dock, self.obstacles) if m is not None)


def derive(spec: SceneSpec, vessel: str | None, msg: Message) -> list[VizMessage]:
    """The Foxglove messages drawn from one run message (``vessel``: the key's vessel, if any).

    ``truth`` → the hull and the body frame; ``status`` → the plan; an event → a log line; the sea →
    its force and elevation at every vessel; an observation → the vessel's scans; the clock → the
    moving obstacles where they are; anything else → nothing. A scan's reading that is not a
    :class:`fleet.sensor.RangeScanReading` is not drawn.
    """
    if isinstance(msg, Truth) and vessel is not None:
        t_ns = seconds_to_ns(msg.t)
        return [VizMessage(hull_topic(vessel), SCENE_UPDATE,
                           hull_scene(vessel, msg, spec.hull_length_m, spec.hull_width_m, t_ns)),
                VizMessage(FRAMES_TOPIC, FRAME_TRANSFORMS, vessel_transform(vessel, msg, t_ns))]
    if isinstance(msg, Status) and vessel is not None:
        t_ns = seconds_to_ns(msg.tick * spec.dt_control_s)
        return [VizMessage(plan_topic(vessel), SCENE_UPDATE, plan_scene(vessel, msg, t_ns))]
    if isinstance(msg, Event):
        return [VizMessage(EVENTS_TOPIC, LOG, event_log(msg, seconds_to_ns(msg.t)))]
    if isinstance(msg, SeaState):
        return [VizMessage(SEA_TOPIC, SCENE_UPDATE, sea_scene(msg, seconds_to_ns(msg.t)))]
    if isinstance(msg, Obs) and vessel is not None and spec.scans:
        readings = {suffix: drawing.scan_reading(msg.sensors, name) for name, suffix in spec.scans.items()}
        return [VizMessage(scan_topic(vessel, suffix), LASER_SCAN, laser_scan(vessel, reading, seconds_to_ns(msg.t)))
                for suffix, reading in readings.items() if reading is not None]
    if isinstance(msg, Clock) and spec.moving:
        return [VizMessage(OBSTACLES_TOPIC, SCENE_UPDATE, obstacles_scene(spec.moving, msg.t, seconds_to_ns(msg.t)))]
    return []


def derived_topics(spec: SceneSpec, msg_type: type[Message], vessel: str | None) -> tuple[str, ...]:
    """The channels :func:`derive` draws messages of ``msg_type`` on ``vessel``'s key onto, known
    before drawing any: a recorder that records none of them does not draw them."""
    if msg_type is Truth and vessel is not None:
        return hull_topic(vessel), FRAMES_TOPIC
    if msg_type is Status and vessel is not None:
        return (plan_topic(vessel),)
    if msg_type is Event:
        return (EVENTS_TOPIC,)
    if msg_type is SeaState:
        return (SEA_TOPIC,)
    if msg_type is Obs and vessel is not None:
        return tuple(scan_topic(vessel, suffix) for suffix in spec.scans.values())
    if msg_type is Clock and spec.moving:
        return (OBSTACLES_TOPIC,)
    return ()
