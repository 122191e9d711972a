"""ROS 2 bag export of a log (``fleet bag export --format rosbag2``; docs/design.md, "ROS 2 bags").

A log becomes a rosbag2 directory with MCAP storage (zstd chunks), its messages in CDR with the
ROS 2 Humble definitions, written with the ``rosbags`` library:

- ``/usv/<id>/odom`` (``nav_msgs/msg/Odometry``): the true pose in ``world``, the body velocities in
  ``usv_<id>``, from each ``truth``; covariances zero;
- ``/tf`` (``tf2_msgs/msg/TFMessage``): ``world → usv_<id>`` at the true pose, per ``truth``;
- ``/usv/<id>/thrust`` and ``/usv/<id>/disturbance`` (``geometry_msgs/msg/WrenchStamped`` in
  ``usv_<id>``): the resultant τ = B F of the four thrusters (eq. 7–8) and τ_d, per ``truth``;
- ``/usv/<id>/scan`` (``sensor_msgs/msg/LaserScan`` in ``usv_<id>``): each ``range_scan`` reading of
  the vessel's observations (``…/scan/<sensor>`` of each of several), its scan time the control period;
- ``/markers`` (``visualization_msgs/msg/MarkerArray``), one per log time: each vessel's hull, its
  reference pose and predicted path (``status``), the docking line it tracks while docking, the
  obstacles that move where they are, and the fixed dock and the obstacles at rest with the first
  array: a circle as a cylinder, a polygon as its closed outline, a shoreline as its line and the
  band on its land side (a triangle list), each with its id as a text.

Every header stamp and bag timestamp is the message's log time (simulation time, integer ns). The
frame names are those of the log's Foxglove channels. ``rosbags`` is imported only while a bag is
written. Nothing here prints.
"""

from __future__ import annotations

import math
from collections import Counter, defaultdict
from collections.abc import Callable, Iterable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from fleet import drawing
from fleet.drawing import (DOCK_COLOUR, DOCK_HEIGHT_M, DOCK_Z_M, DOCKING_LINE_WIDTH_M, HULL_COLOUR, HULL_HEIGHT_M,
                           LATCHED_COLOUR, PLAN_Z_M, PREDICTION_COLOUR, PREDICTION_WIDTH_M, REFERENCE_COLOUR)
from fleet.geometry import WORLD_FRAME, DockingGeometry, Pose, body_frame, docking_geometry
from fleet.logs.reader import LogContents, LogError, read_log
from fleet.model import VesselParams, body_force
from fleet.obstacles import Circle, Obstacle, Polygon
from fleet.protocol import Obs, Status, Truth
from fleet.scenario import Scenario
from fleet.sensor import RangeScanReading

TF_TOPIC = "/tf"
MARKERS_TOPIC = "/markers"
DOCK_NAMESPACE = "dock"
OBSTACLE_NAMESPACE = "obstacle"

ODOMETRY = "nav_msgs/msg/Odometry"
TF_MESSAGE = "tf2_msgs/msg/TFMessage"
MARKER_ARRAY = "visualization_msgs/msg/MarkerArray"
WRENCH_STAMPED = "geometry_msgs/msg/WrenchStamped"
LASER_SCAN = "sensor_msgs/msg/LaserScan"

# Version 8: metadata.yaml keeps each topic's QoS profiles as a string, the form older rosbag2
# releases read (version 9 makes it a list).
BAG_VERSION = 8
NS_PER_S = 1_000_000_000



def odometry_topic(vessel: str) -> str:
    return f"/usv/{vessel}/odom"


def thrust_topic(vessel: str) -> str:
    return f"/usv/{vessel}/thrust"


def disturbance_topic(vessel: str) -> str:
    return f"/usv/{vessel}/disturbance"


def scan_topic(vessel: str, suffix: str = "") -> str:
    """``/usv/<id>/scan``, and ``…/scan/<sensor>`` of each of several scans (:func:`fleet.drawing.scans`)."""
    return f"/usv/{vessel}/scan{suffix}"


def marker_namespace(vessel: str, what: str) -> str:
    """``usv_<id>/hull``, ``usv_<id>/reference``, ``usv_<id>/prediction``, ``usv_<id>/docking_line``."""
    return f"{body_frame(vessel)}/{what}"


@dataclass(frozen=True)
class RosbagExport:
    """What was written: the bag directory and the messages per topic."""

    path: Path
    counts: dict[str, int]  # topic → messages, topics sorted

    @property
    def message_count(self) -> int:
        return sum(self.counts.values())


@dataclass
class _LogTime:
    """The truths, statuses and scans of the fleet's vessels recorded at one log time."""

    truths: list[tuple[str, Truth]] = field(default_factory=list)  # in record order
    statuses: dict[str, Status] = field(default_factory=dict)
    scans: list[tuple[str, str, RangeScanReading]] = field(default_factory=list)  # (vessel, topic suffix, reading)

    def truth_of(self, vessel: str | None) -> Truth | None:
        found = [t for v, t in self.truths if v == vessel]
        return found[-1] if found else None


def _by_log_time(contents: LogContents, vessels: set[str], scans: dict[str, str]) -> dict[int, _LogTime]:
    """Truths, statuses and the ``scans`` (sensor name → topic suffix) of ``vessels`` by log time
    (ns), in time order; a scan whose reading is not a :class:`fleet.sensor.RangeScanReading` is left out."""
    by_time: dict[int, _LogTime] = defaultdict(_LogTime)
    for rec, info, msg in contents.decoded(Truth):
        if info.vessel in vessels:
            by_time[rec.log_time_ns].truths.append((info.vessel, msg))
    for rec, info, msg in contents.decoded(Status):
        if info.vessel in vessels:
            by_time[rec.log_time_ns].statuses[info.vessel] = msg
    for rec, info, msg in contents.decoded(Obs) if scans else ():
        for name, suffix in scans.items() if info.vessel in vessels else ():
            reading = drawing.scan_reading(msg.sensors, name)
            if reading is not None:
                by_time[rec.log_time_ns].scans.append((info.vessel, suffix, reading))
    return dict(sorted(by_time.items()))


def _tracked_line(scenario: Scenario, vessel: str, at: _LogTime) -> DockingGeometry | None:
    """The docking line ``vessel`` tracks: to the fixed dock, or to its host's port at the host's
    true pose (what the vessel computes from its sensing of the host, without sensor noise)."""
    host = at.truth_of(scenario.host_of(vessel))
    return docking_geometry(scenario, vessel, None if host is None else Pose(*host.state[:3]))


class _RosMessages:
    """Builders of the ROS 2 messages of a run, with the classes of one typestore."""

    def __init__(self, typestore: Any, params: VesselParams, dt_control_s: float) -> None:
        self._types = typestore.types
        self._params = params
        self._scan_time_s = dt_control_s  # a scan's: the control period
        self._hull_length_m = params.b  # the thruster rectangle, as the log's Foxglove channels draw it
        self._hull_width_m = params.a

    def _new(self, msgtype: str, **fields: Any) -> Any:
        return self._types[msgtype](**fields)

    # -- parts ----------------------------------------------------------------------------

    def header(self, t_ns: int, frame_id: str) -> Any:
        sec, nanosec = divmod(t_ns, NS_PER_S)
        return self._new("std_msgs/msg/Header", stamp=self._new("builtin_interfaces/msg/Time", sec=sec,
                                                                 nanosec=nanosec), frame_id=frame_id)

    def vector(self, x: float = 0.0, y: float = 0.0, z: float = 0.0) -> Any:
        return self._new("geometry_msgs/msg/Vector3", x=x, y=y, z=z)

    def point(self, x: float, y: float, z: float) -> Any:
        return self._new("geometry_msgs/msg/Point", x=x, y=y, z=z)

    def yaw(self, psi: float) -> Any:
        """Rotation by ψ (rad) about z as a unit quaternion."""
        return self._new("geometry_msgs/msg/Quaternion", x=0.0, y=0.0, z=math.sin(psi / 2), w=math.cos(psi / 2))

    def pose(self, x: float, y: float, z: float, psi: float) -> Any:
        return self._new("geometry_msgs/msg/Pose", position=self.point(x, y, z), orientation=self.yaw(psi))

    def colour(self, rgba: tuple[float, float, float, float]) -> Any:
        r, g, b, a = rgba
        return self._new("std_msgs/msg/ColorRGBA", r=r, g=g, b=b, a=a)

    # -- messages -------------------------------------------------------------------------

    def odometry(self, vessel: str, truth: Truth, t_ns: int) -> Any:
        """The true pose in W; the twist [u, v, r] in the body frame B (the child frame)."""
        x, y, psi, u, v, r = truth.state
        zeros = np.zeros(36, dtype=np.float64)
        pose = self._new("geometry_msgs/msg/PoseWithCovariance", pose=self.pose(x, y, 0.0, psi), covariance=zeros)
        twist = self._new("geometry_msgs/msg/TwistWithCovariance", covariance=zeros.copy(), twist=self._new(
            "geometry_msgs/msg/Twist", linear=self.vector(u, v), angular=self.vector(z=r)))
        return self._new(ODOMETRY, header=self.header(t_ns, WORLD_FRAME), child_frame_id=body_frame(vessel),
                         pose=pose, twist=twist)

    def transforms(self, vessel: str, truth: Truth, t_ns: int) -> Any:
        """``world → usv_<id>`` at the true pose."""
        x, y, psi = truth.state[:3]
        transform = self._new("geometry_msgs/msg/Transform", translation=self.vector(x, y), rotation=self.yaw(psi))
        stamped = self._new("geometry_msgs/msg/TransformStamped", header=self.header(t_ns, WORLD_FRAME),
                            child_frame_id=body_frame(vessel), transform=transform)
        return self._new(TF_MESSAGE, transforms=[stamped])

    def wrench(self, vessel: str, tau_B: Sequence[float], t_ns: int) -> Any:
        """A planar force and moment [X, Y, N] in the body frame B (N, N, N·m)."""
        X, Y, N = tau_B
        wrench = self._new("geometry_msgs/msg/Wrench", force=self.vector(X, Y), torque=self.vector(z=N))
        return self._new(WRENCH_STAMPED, header=self.header(t_ns, body_frame(vessel)), wrench=wrench)

    def thrust(self, vessel: str, truth: Truth, t_ns: int) -> Any:
        """τ = B F (eq. 7–8) of the thrust applied over the control period."""
        return self.wrench(vessel, body_force(truth.thrust, self._params), t_ns)

    def marker(self, t_ns: int, ns: str, kind: str, *, pose: tuple[float, float, float, float] = (0, 0, 0, 0),
               scale: tuple[float, float, float] = (0, 0, 0), rgba: tuple[float, float, float, float] = (0, 0, 0, 0),
               points_W: Iterable[tuple[float, float, float]] = (), text: str = "", delete: bool = False) -> Any:
        """One marker in W, id 0 of its namespace, shown until replaced (lifetime 0)."""
        cls = self._types["visualization_msgs/msg/Marker"]
        empty = np.zeros(0, dtype=np.uint8)
        return cls(
            header=self.header(t_ns, WORLD_FRAME), ns=ns, id=0, type=getattr(cls, kind),
            action=cls.DELETE if delete else cls.ADD, pose=self.pose(*pose), scale=self.vector(*scale),
            color=self.colour(rgba), lifetime=self._new("builtin_interfaces/msg/Duration", sec=0, nanosec=0),
            frame_locked=False, points=[self.point(*p) for p in points_W], colors=[], texture_resource="",
            texture=self._new("sensor_msgs/msg/CompressedImage", header=self.header(0, ""), format="",
                              data=empty),
            uv_coordinates=[], text=text, mesh_resource="",
            mesh_file=self._new("visualization_msgs/msg/MeshFile", filename="", data=empty.copy()),
            mesh_use_embedded_materials=False)

    def hull(self, vessel: str, truth: Truth, t_ns: int) -> Any:
        """A box length b × width a × 0.2 m at the true pose; another colour while latched."""
        x, y, psi = truth.state[:3]
        rgba = LATCHED_COLOUR if truth.latched_to is not None else HULL_COLOUR
        return self.marker(t_ns, marker_namespace(vessel, "hull"), "CUBE", pose=(x, y, HULL_HEIGHT_M / 2, psi),
                           scale=(self._hull_length_m, self._hull_width_m, HULL_HEIGHT_M), rgba=rgba)

    def plan(self, vessel: str, status: Status, t_ns: int) -> list[Any]:
        """The reference pose (an arrow) and the predicted path (a line strip) of a status."""
        x, y, psi = status.ref
        reference = self.marker(t_ns, marker_namespace(vessel, "reference"), "ARROW", pose=(x, y, PLAN_Z_M, psi),
                                scale=(0.3, 0.03, 0.08), rgba=REFERENCE_COLOUR)
        ns = marker_namespace(vessel, "prediction")
        if len(status.pred) < 2:
            return [reference, self.marker(t_ns, ns, "LINE_STRIP", delete=True)]
        prediction = self.marker(t_ns, ns, "LINE_STRIP", scale=(PREDICTION_WIDTH_M, 0, 0), rgba=PREDICTION_COLOUR,
                                 points_W=[(p[0], p[1], PLAN_Z_M) for p in status.pred])
        return [reference, prediction]

    def docking_line(self, vessel: str, line: DockingGeometry | None, t_ns: int) -> Any:
        """The straight line from the origin to the port (None: remove the one drawn)."""
        ns = marker_namespace(vessel, "docking_line")
        if line is None:
            return self.marker(t_ns, ns, "LINE_STRIP", delete=True)
        origin, port = line.origin_W, line.port_W
        return self.marker(t_ns, ns, "LINE_STRIP", scale=(DOCKING_LINE_WIDTH_M, 0, 0), rgba=REFERENCE_COLOUR,
                           points_W=[(origin.x, origin.y, DOCK_Z_M), (port.x, port.y, DOCK_Z_M)])

    def dock(self, line: DockingGeometry, t_ns: int) -> list[Any]:
        """A fixed dock: the port as a flat box of the hull's size and the docking line to it."""
        origin, port = line.origin_W, line.port_W
        box = self.marker(t_ns, f"{DOCK_NAMESPACE}/port", "CUBE", pose=(port.x, port.y, DOCK_Z_M, port.psi),
                          scale=(self._hull_length_m, self._hull_width_m, DOCK_HEIGHT_M), rgba=DOCK_COLOUR)
        approach = self.marker(t_ns, f"{DOCK_NAMESPACE}/line", "LINE_STRIP", scale=(DOCKING_LINE_WIDTH_M, 0, 0),
                               rgba=DOCK_COLOUR, points_W=[(origin.x, origin.y, DOCK_Z_M), (port.x, port.y, DOCK_Z_M)])
        return [box, approach]

    def obstacle(self, obstacle: Obstacle, t_ns: int) -> list[Any]:
        """An obstacle where it is at ``t_ns``, in namespaces ``obstacle/<id>[/…]``: a circle as a
        cylinder, a polygon as its closed outline, a shoreline as its line and its land band; its id."""
        shape, ns, z = obstacle.at(t_ns / NS_PER_S), f"{OBSTACLE_NAMESPACE}/{obstacle.id}", drawing.OBSTACLE_Z_M
        width, text = drawing.OBSTACLE_LINE_WIDTH_M, obstacle.id
        if isinstance(shape, Circle):
            (x, y), d, h = shape.centre.tolist(), 2 * shape.radius, drawing.BUOY_HEIGHT_M
            markers = [self.marker(t_ns, ns, "CYLINDER", pose=(x, y, h / 2, 0.0), scale=(d, d, h),
                                   rgba=drawing.BUOY_COLOUR)]
        elif isinstance(shape, Polygon):
            outline = [(x, y, z) for x, y in shape.points.tolist() + shape.points[:1].tolist()]
            markers = [self.marker(t_ns, ns, "LINE_STRIP", scale=(width, 0, 0), rgba=drawing.LAND_COLOUR,
                                   points_W=outline)]
        else:
            line, band = drawing.shoreline(shape)
            markers = [self.marker(t_ns, ns, "LINE_STRIP", scale=(width, 0, 0), rgba=drawing.LAND_COLOUR,
                                   points_W=[(x, y, z) for x, y in line.tolist()]),
                       self.marker(t_ns, f"{ns}/land", "TRIANGLE_LIST", scale=(1, 1, 1), rgba=drawing.LAND_BAND_COLOUR,
                                   points_W=[(x, y, z) for x, y in drawing.triangles(band).tolist()])]
            text = f"{obstacle.id}: land ▸ {shape.side}"
        x, y = drawing.anchor(shape)
        return markers + [self.marker(t_ns, f"{ns}/label", "TEXT_VIEW_FACING",
                                      pose=(x, y, drawing.OBSTACLE_LABEL_Z_M, 0),
                                      scale=(0, 0, 0.2), rgba=(1.0, 1.0, 1.0, 1.0), text=text)]

    def laser_scan(self, vessel: str, reading: RangeScanReading, t_ns: int) -> Any:
        """A ``range_scan`` reading in the vessel's body frame: beam k at angle_min + k · angle_step."""
        n = len(reading.ranges)
        return self._new(LASER_SCAN, header=self.header(t_ns, body_frame(vessel)), angle_min=reading.angle_min,
                         angle_max=reading.angle_min + (n - 1) * reading.angle_step, angle_increment=reading.angle_step,
                         time_increment=0.0, scan_time=self._scan_time_s, range_min=0.0, range_max=reading.range_max,
                         ranges=np.asarray(reading.ranges, dtype=np.float32), intensities=np.zeros(0, dtype=np.float32))

    def marker_array(self, markers: list[Any]) -> Any:
        return self._new(MARKER_ARRAY, markers=markers)


def export_rosbag2(path: Path | str, outdir: Path | str) -> RosbagExport:
    """Write the log at ``path`` as a ROS 2 bag (MCAP storage) in the new directory ``outdir``.

    Raises
    ------
    LogError
        The log cannot be read, holds no valid scenario or no truth, or ``outdir`` exists or cannot be
        written.
    """
    contents = read_log(path)
    scenario = contents.scenario()
    if scenario is None:
        raise LogError(f"{path}: no valid recorded scenario (the hull size and the thrusters' geometry come from it)")
    by_time = _by_log_time(contents, set(scenario.ids), drawing.scans(scenario))
    if not any(at.truths for at in by_time.values()):
        raise LogError(f"{path}: no truth message to export")
    outdir = Path(outdir)
    if outdir.exists() or outdir.is_symlink():
        raise LogError(f"{outdir}: already exists; a ROS 2 bag is written to a new directory "
                       "(remove it or choose another output directory)")

    from rosbags.rosbag2 import (
        CompressionFormat,
        CompressionMode,
        StoragePlugin,
        Writer,
        WriterError,
    )
    from rosbags.typesys import Stores, get_typestore

    typestore = get_typestore(Stores.ROS2_HUMBLE)
    ros = _RosMessages(typestore, scenario.model.params(), scenario.sim.dt_control)
    counts: Counter[str] = Counter()
    try:
        writer = Writer(outdir, version=BAG_VERSION, storage_plugin=StoragePlugin.MCAP)
        writer.set_compression(CompressionMode.STORAGE, CompressionFormat.ZSTD)  # zstd chunks inside the MCAP
        with writer:
            meta = contents.scenario_metadata or {}
            if meta.get("run"):
                writer.set_custom_data("fleet.run", meta["run"])
            writer.set_custom_data("fleet.scenario", scenario.name)
            connections: dict[str, Any] = {}

            def write(topic: str, msgtype: str, msg: Any, t_ns: int) -> None:
                connection = connections.get(topic)
                if connection is None:
                    connection = connections[topic] = writer.add_connection(topic, msgtype, typestore=typestore)
                writer.write(connection, t_ns, typestore.serialize_cdr(msg, msgtype))
                counts[topic] += 1

            _write_run(ros, scenario, by_time, write)
    except WriterError as exc:
        raise LogError(f"{outdir}: cannot write the bag: {exc}") from None
    except OSError as exc:
        raise LogError(f"{outdir}: cannot write the bag: {exc.strerror or exc}") from None
    return RosbagExport(outdir, dict(sorted(counts.items())))


Write = Callable[[str, str, Any, int], None]  # (topic, message type, message, bag time in ns)


def _write_run(ros: _RosMessages, scenario: Scenario, by_time: dict[int, _LogTime], write: Write) -> None:
    """Every log time in order: per truth its odometry, frame and wrenches; the scans; then the markers."""
    dock, first_ns = docking_geometry(scenario), next(iter(by_time), 0)
    every = [table.obstacle() for table in scenario.obstacle]
    moving = [o for o in every if o.path is not None]
    pending = ros.dock(dock, first_ns) if dock is not None else []  # with the first array
    pending += [m for o in every if o.path is None for m in ros.obstacle(o, first_ns)]
    lines_drawn: set[str] = set()
    for t_ns, at in by_time.items():
        for vessel, truth in at.truths:
            write(odometry_topic(vessel), ODOMETRY, ros.odometry(vessel, truth, t_ns), t_ns)
            write(TF_TOPIC, TF_MESSAGE, ros.transforms(vessel, truth, t_ns), t_ns)
            write(thrust_topic(vessel), WRENCH_STAMPED, ros.thrust(vessel, truth, t_ns), t_ns)
            write(disturbance_topic(vessel), WRENCH_STAMPED, ros.wrench(vessel, truth.tau_d, t_ns), t_ns)
        for vessel, suffix, reading in at.scans:
            write(scan_topic(vessel, suffix), LASER_SCAN, ros.laser_scan(vessel, reading, t_ns), t_ns)
        markers, pending = pending, []
        markers += [m for o in moving for m in ros.obstacle(o, t_ns)] if at.truths else []
        for vessel in scenario.ids:
            truth = at.truth_of(vessel)
            if truth is not None:
                markers.append(ros.hull(vessel, truth, t_ns))
        for vessel, status in at.statuses.items():
            markers += ros.plan(vessel, status, t_ns)
            line = _tracked_line(scenario, vessel, at) if status.phase == "docking" else None
            if line is not None:
                markers.append(ros.docking_line(vessel, line, t_ns))
                lines_drawn.add(vessel)
            elif vessel in lines_drawn:  # the attempt is over: remove its line
                markers.append(ros.docking_line(vessel, None, t_ns))
                lines_drawn.discard(vessel)
        if markers:
            write(MARKERS_TOPIC, MARKER_ARRAY, ros.marker_array(markers), t_ns)
