"""How a run is drawn: the sizes and colours that the Foxglove channels (``world.foxglove``: the
log's and the live view's) and the ROS 2 bags (``fleet.logs.rosbag``) share, so that a run looks the
same in either. Sizes in m; colours (r, g, b, a), each in [0, 1]."""

from __future__ import annotations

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

HULL_COLOUR: Rgba = (0.15, 0.45, 0.9, 0.9)
LATCHED_COLOUR: Rgba = (0.1, 0.75, 0.3, 0.9)  # a hull latched to its host or the dock
REFERENCE_COLOUR: Rgba = (1.0, 0.55, 0.0, 0.9)
PREDICTION_COLOUR: Rgba = (0.9, 0.2, 0.6, 0.9)
DOCK_COLOUR: Rgba = (0.4, 0.4, 0.4, 0.9)
SEA_COLOUR: Rgba = (0.1, 0.45, 0.75, 0.35)
SEA_FORCE_COLOUR: Rgba = (0.0, 0.8, 0.85, 0.9)
