"""The wire contract: Zenoh key space, msgpack messages, run ids (docs/design.md, "Key space").

The only package that builds key strings or touches msgpack. Every payload is a msgpack map with a
schema version ``v``; decoding is strict (unknown or missing field, wrong type, non-finite number,
out-of-range value → :class:`ProtocolError`), so a process can count and drop it. One module a
concern, every name importable from here:

- :mod:`fleet.protocol.base` — the schema version, the key root, the id rules, the error;
- :mod:`fleet.protocol.messages` — the typed messages, their encoding and strict decoding, schemas;
- :mod:`fleet.protocol.observation` — the observation on the hot path: the world's encoder and the
  agent's decoder, derived from the message and the scenario's sensors;
- :mod:`fleet.protocol.keys` — the key table and the classification of a key;
- :mod:`fleet.protocol.acceptance` — what of a vessel's agent counts, once per tick;
- :mod:`fleet.protocol.runs` — run ids;
- :mod:`fleet.protocol.recording` — the names the recorder and the log readers share.
"""

from __future__ import annotations

from fleet.protocol.base import ID_PATTERN, MAX_ID_LENGTH, ProtocolError, ROOT, RUN_ID, SCHEMA_VERSION
from fleet.protocol.recording import (BRAINS_METADATA, COMPRESSIONS, RECORDING_METADATA, REJECTED_PREFIX,
    SCENARIO_METADATA, TASK_METADATA, VIZ_HZ, is_rejected_topic, rejected_topic)
from fleet.protocol.runs import LOCAL_RUN, MANUAL_RUN, RUN_NAME_CUT, check_run_id, mint_run_id
from fleet.protocol.messages import (AGENT_EVENTS, ANNOUNCE_ENTRIES, ANNOUNCE_KEY, ANNOUNCE_LIST, ANNOUNCE_TEXT,
    Announcement, Clock, Cmd, ComponentName, DetailValue, Event, EventKind, FIXED_DOCK, FixedDock, INT64, InboxEntry,
    MAX_READINGS_BYTES, MESSAGE_TYPES, Message, Neighbour, Obs, Phase, ProcessInfo, ProcessName, Quantity, RunId,
    ScenarioInfo, SeaState, SensorName, Status, Tick, Time, Truth, Vec2, Vec3, Vec4, Vec6, VesselId, WORLD_EVENTS,
    ZenohId, announcement_problem, decode, encode, json_schema, schema_name)
from fleet.protocol.observation import (InboxRecord, NeighbourRecord, ObsRecord, decode_obs, encode_obs, obs_decoder,
    reading_attribute)
from fleet.protocol.keys import (ALIVE_USV, ALIVE_WORLD, CLOCK, CMD, Channel, EVENTS, EVENT_KINDS, KEY_TABLE, KeyInfo,
    Keys, OBS, PARSED_KEYS_MAX, PARSED_KEY_CHARS_MAX, PS_USV, PS_WORLD, Reader, SCENARIO, SEA, STATUS, Speaker, TRUTH,
    VESSEL_EVENTS, parse_alive_key, parse_key, run_of, trusted_event)
from fleet.protocol.acceptance import FirstOfTick

__all__ = [
    "AGENT_EVENTS", "ALIVE_USV", "ALIVE_WORLD", "ANNOUNCE_ENTRIES", "ANNOUNCE_KEY", "ANNOUNCE_LIST",
    "ANNOUNCE_TEXT", "Announcement", "BRAINS_METADATA", "CLOCK", "CMD", "COMPRESSIONS", "Channel", "Clock", "Cmd",
    "ComponentName", "DetailValue", "EVENTS", "EVENT_KINDS", "Event", "EventKind", "FIXED_DOCK", "FirstOfTick",
    "FixedDock", "ID_PATTERN", "INT64", "InboxEntry", "InboxRecord", "KEY_TABLE", "KeyInfo", "Keys", "LOCAL_RUN",
    "MANUAL_RUN", "MAX_ID_LENGTH", "MAX_READINGS_BYTES", "MESSAGE_TYPES", "Message", "Neighbour", "NeighbourRecord",
    "OBS", "Obs", "ObsRecord", "PARSED_KEYS_MAX", "PARSED_KEY_CHARS_MAX", "PS_USV", "PS_WORLD", "Phase",
    "ProcessInfo", "ProcessName", "ProtocolError", "Quantity", "RECORDING_METADATA", "REJECTED_PREFIX", "ROOT",
    "RUN_ID", "RUN_NAME_CUT", "Reader", "RunId", "SCENARIO", "SCENARIO_METADATA", "SCHEMA_VERSION", "SEA", "STATUS",
    "ScenarioInfo", "SeaState", "SensorName", "Speaker", "Status", "TASK_METADATA", "TRUTH", "Tick", "Time",
    "Truth", "VESSEL_EVENTS", "VIZ_HZ", "Vec2", "Vec3", "Vec4", "Vec6", "VesselId", "WORLD_EVENTS", "ZenohId",
    "announcement_problem", "check_run_id", "decode", "decode_obs", "encode", "encode_obs", "is_rejected_topic",
    "json_schema", "mint_run_id", "obs_decoder", "parse_alive_key", "parse_key", "reading_attribute",
    "rejected_topic", "run_of", "schema_name", "trusted_event",
]
