"""The names the recording contract shares between the recorder and the log readers: metadata records, compressions, the drawing rate, the channel of rejected messages."""

from __future__ import annotations

# The recording contract: the MCAP metadata record holding the scenario, and the schema names.
SCENARIO_METADATA = "scenario"  # {run, name, toml}
# How the world recorded: {compression: one of COMPRESSIONS, exclude: a JSON list of the patterns
# whose channels it did not record (fleet.bus.topic_matcher)}.
RECORDING_METADATA = "recording"
COMPRESSIONS = ("zstd", "lz4", "none")  # chunk compression of a log; "none": uncompressed chunks
# Hz of log time at which a log draws each vessel's hull, body frame and plan by default (fleet run
# --viz-hz). Drawing every control period (5 Hz) was most of the world's own work at large fleets;
# 1 Hz still shows the manoeuvres (a vessel moves about half a metre), and the wire keeps every tick.
VIZ_HZ = 1.0
# Each vessel's brain: {<vessel id>: JSON {name, source, package, version, params}} (fleet.brains).
BRAINS_METADATA = "brains"
TASK_METADATA = "task"  # {"record": the JSON of the task's name, source, package, version and parameters}
# What the world rejected is recorded as it came, apart: on the channel ``/rejected/<key>``, a topic
# that no key of the key space begins with, so that no reader of the wire channels takes it for one.
REJECTED_PREFIX = "/rejected/"


def rejected_topic(key: str) -> str:
    """The log channel of the messages the world rejected on ``key``: ``/rejected/<key>``."""
    return REJECTED_PREFIX + key


def is_rejected_topic(topic: str) -> bool:
    return topic.startswith(REJECTED_PREFIX)
