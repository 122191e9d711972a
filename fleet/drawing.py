"""How a run is drawn: the sizes and colours that the Foxglove channels (``world.foxglove``: the
log's and the live view's), the ROS 2 bags (``fleet.logs.rosbag``) and the plots (``fleet.logs.plot``)
share, so that a run looks the same in each. Sizes in m; colours (r, g, b, a), each in [0, 1]. And
what of a scenario is drawn beyond its hulls: its obstacles' outlines (:func:`shoreline`,
:func:`anchor`, :func:`triangles`) and its vessels' scans (:func:`scans`, :func:`scan_reading`)."""

from __future__ import annotations

from collections.abc import Mapping
from typing import TYPE_CHECKING, Any

import msgspec
import numpy as np

from fleet.obstacles import Circle, Polygon, Polyline, Shape
from fleet.sensor import RangeScanReading

if TYPE_CHECKING:
    from fleet.scenario import Scenario

Rgba = tuple[float, float, float, float]

HULL_HEIGHT_M = 0.2  # drawn height of the hull box (length b × width a)
PLAN_Z_M = 0.05  # height of the reference arrow and the predicted path
PREDICTION_WIDTH_M = 0.02  # of the predicted path's line
DOCK_Z_M = 0.01  # height of the fixed dock and the docking lines
DOCK_HEIGHT_M = 0.02  # of the fixed dock's flat box
DOCKING_LINE_WIDTH_M = 0.015
SEA_DISC_DIAMETER_M = 1.6  # the water drawn under each hull, at the waves' elevation there
SEA_DISC_HEIGHT_M = 0.005
SEA_FORCE_Z_M = 0.25  # height of the arrow of the sea's force on a hull
SEA_FORCE_M_PER_N = 0.1  # its length per newton of the force's [X, Y] ...
SEA_FORCE_MAX_M = 2.0  # ... up to this
BUOY_HEIGHT_M = 0.3  # drawn height of a circle obstacle's cylinder (its diameter: the circle's)
OBSTACLE_Z_M = 0.02  # height of a polygon's outline, a shoreline's line and its land band
OBSTACLE_LINE_WIDTH_M = 0.05
OBSTACLE_LABEL_Z_M = 0.5  # height of an obstacle's label (its id)
LAND_BAND_M = 0.4  # width of the band drawn on a shoreline's land side
SHORE_EXTENSION_M = 10.0  # a shoreline goes on to infinity: drawn this far beyond its first and last points
SCAN_Z_M = 0.1  # height of a vessel's range scan above its body frame

HULL_COLOUR: Rgba = (0.15, 0.45, 0.9, 0.9)
LATCHED_COLOUR: Rgba = (0.1, 0.75, 0.3, 0.9)  # a hull latched to its host or the dock
REFERENCE_COLOUR: Rgba = (1.0, 0.55, 0.0, 0.9)
PREDICTION_COLOUR: Rgba = (0.9, 0.2, 0.6, 0.9)
DOCK_COLOUR: Rgba = (0.4, 0.4, 0.4, 0.9)
SEA_COLOUR: Rgba = (0.1, 0.45, 0.75, 0.35)
SEA_FORCE_COLOUR: Rgba = (0.0, 0.8, 0.85, 0.9)
BUOY_COLOUR: Rgba = (0.95, 0.3, 0.1, 0.9)  # a circle obstacle
LAND_COLOUR: Rgba = (0.55, 0.42, 0.25, 0.9)  # a polygon obstacle's outline and fill, a shoreline's line
LAND_BAND_COLOUR: Rgba = (0.55, 0.42, 0.25, 0.45)  # the band on a shoreline's land side

RANGE_SCAN = "range_scan"  # the sensor kind whose readings are drawn as scans


def anchor(shape: Shape) -> tuple[float, float]:
    """Where an obstacle's label goes, and the point whose path a moving one draws: a circle's centre,
    a polygon's middle (of its box), a shoreline's middle point."""
    if isinstance(shape, Circle):
        x, y = shape.centre
    elif isinstance(shape, Polygon):
        x, y = shape.bound()[0]
    else:
        x, y = shape.points[len(shape.points) // 2]
    return float(x), float(y)


def shoreline(line: Polyline) -> tuple[np.ndarray, np.ndarray]:
    """A shoreline as drawn: its points (K, 2), the first and last moved :data:`SHORE_EXTENSION_M`
    out along their edges, and the band on its land side, one quad per edge (K − 1, 4, 2): the edge
    and its copy :data:`LAND_BAND_M` into the land."""
    p = line.points.copy()
    for end, edge in ((0, p[0] - p[1]), (-1, p[-1] - p[-2])):
        p[end] += edge / np.hypot(*edge) * SHORE_EXTENSION_M
    inland = line.n * LAND_BAND_M  # the edges' unit normals point into the land
    return p, np.stack([p[:-1], p[1:], p[1:] + inland, p[:-1] + inland], axis=1)


def triangles(quads: np.ndarray) -> np.ndarray:
    """(6 Q, 2): quads (Q, 4, 2) as a triangle list, two triangles each."""
    return quads[:, [0, 1, 2, 0, 2, 3]].reshape(-1, 2)


def scans(scenario: Scenario) -> dict[str, str]:
    """Each ``range_scan`` sensor of ``scenario`` by its name → the suffix of its scan's topics: none
    for a sensor alone, ``/<name>`` for each of several."""
    names = [s.name for s in scenario.sensor if s.kind == RANGE_SCAN]
    return {name: "" if len(names) == 1 else f"/{name}" for name in names}


def scan_reading(sensors: Mapping[str, Any], name: str) -> RangeScanReading | None:
    """The reading of scan ``name`` in an observation's ``sensors``; None if it has none, or one that
    is not a :class:`fleet.sensor.RangeScanReading` (not drawn)."""
    try:
        return msgspec.convert(sensors.get(name), RangeScanReading)
    except msgspec.ValidationError:
        return None
