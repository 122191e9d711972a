"""``fleet bag info``: what a log holds and what happened in it.

The per-vessel outcome and the event counts come from :mod:`fleet.logs.outcome`, the same code as
``fleet run``'s summary. How the log was recorded comes from two places: the chunk compression from
the chunk records themselves, the exclude patterns from the ``recording`` metadata record.
"""

from __future__ import annotations

import json
from collections import Counter
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

from fleet.logs.outcome import VesselOutcome, bad_messages, summarise, task_figures, vessel_outcomes
from fleet.logs.reader import ChannelInfo, read_log
from fleet.protocol import (BRAINS_METADATA, RECORDING_METADATA, TASK_METADATA, Event, ProtocolError, decode,
                            parse_key, trusted_event)


@dataclass(frozen=True)
class LogInfo:
    """Summary of a log (``fleet bag info``)."""

    path: Path
    run: str | None
    scenario_name: str | None
    start_s: float | None
    end_s: float | None
    message_count: int
    channels: list[ChannelInfo]
    vessels: list[VesselOutcome]
    event_counts: dict[str, int]  # trusted events only (fleet.logs.outcome)
    bad_messages: int  # what the bad_message events stand for; those the world rejected are on /rejected/<key>
    mission_complete: bool
    truncated: bool
    truncation_note: str | None  # what truncation means for this log
    chunk_compression: dict[str, int]  # "zstd", "lz4" or "none" → chunks, as the chunk records say
    recorded_compression: str | None  # what the recording record says (None: no such record)
    excluded: list[str] | None  # patterns of the channels not recorded (None: the log does not say)
    # vessel → {name, source, package, version, params} of its brain (None: the log does not say)
    brains: dict[str, dict[str, Any]] | None = None
    task: str | None = None  # the scenario's task (None: the log has no scenario)
    # {name, source, package, version, params} of the task (None: the log does not say)
    task_record: dict[str, Any] | None = None
    goal_met: bool | None = None  # the task's verdict, as the world ended the run (None: it did not end)
    figures: dict[str, Any] | None = None  # the task's figures (None: not recorded)
    trailing_bytes: int = 0  # bytes after the footer's closing magic (no writer puts any)
    undecodable: dict[str, int] = field(default_factory=dict)  # topic → payloads that do not decode

    @property
    def duration_s(self) -> float:
        if self.start_s is None or self.end_s is None:
            return 0.0
        return round(self.end_s - self.start_s, 9)  # ns resolution

    def to_dict(self) -> dict[str, Any]:
        return {
            "path": str(self.path), "run": self.run, "scenario": self.scenario_name,
            "start_s": self.start_s, "end_s": self.end_s, "duration_s": self.duration_s,
            "messages": self.message_count,
            "channels": [asdict(c) for c in self.channels],
            "vessels": [asdict(v) for v in self.vessels],
            "events": self.event_counts, "bad_messages": self.bad_messages,
            "mission_complete": self.mission_complete,
            "truncated": self.truncated, "truncation_note": self.truncation_note,
            "chunk_compression": self.chunk_compression,
            "recording": None if self.excluded is None else {"compression": self.recorded_compression,
                                                             "exclude": self.excluded},
            "brains": self.brains,
            "task": self.task, "task_record": self.task_record, "goal_met": self.goal_met, "figures": self.figures,
            "trailing_bytes": self.trailing_bytes, "undecodable": self.undecodable,
        }


def _recording(meta: dict[str, str] | None) -> tuple[str | None, list[str] | None]:
    """(compression, exclude patterns) of a ``recording`` record; (None, None) if absent or unreadable."""
    if meta is None or "exclude" not in meta:
        return None, None
    try:
        exclude = json.loads(meta["exclude"])
    except ValueError:
        return None, None
    if not isinstance(exclude, list) or not all(isinstance(p, str) for p in exclude):
        return None, None
    return meta.get("compression"), exclude


def _brains(meta: dict[str, str] | None) -> dict[str, dict[str, Any]] | None:
    """Each vessel's brain from a ``brains`` record; None if absent, a vessel's entry dropped if unreadable."""
    if meta is None:
        return None
    out = {}
    for vessel, text in meta.items():
        try:
            record = json.loads(text)
        except ValueError:
            continue
        if isinstance(record, dict) and isinstance(record.get("name"), str):
            out[vessel] = record
    return out


def _task_record(meta: dict[str, str] | None) -> dict[str, Any] | None:
    """The task from a ``task`` record; None if absent or unreadable."""
    try:
        record = json.loads((meta or {})["record"])
    except (KeyError, ValueError):
        return None
    return record if isinstance(record, dict) and isinstance(record.get("name"), str) else None


def log_info(path: Path | str) -> LogInfo:
    """Summarise a log: run, scenario, time span, channels, per-vessel outcome, truncation."""
    contents = read_log(path)
    meta = contents.scenario_metadata or {}
    scenario = contents.scenario()
    times = [m.log_time_ns for m in contents.messages]
    wire = [(m.topic, m.data) for m in contents.wire]
    events = [ev for rec, info, ev in contents.decoded(Event) if trusted_event(info, ev)]
    finished = [ev for ev in events if ev.kind == "run_finished"]
    goal_met = bool(finished[-1].detail.get("ok")) if finished else None
    figures = task_figures(events) if any(ev.kind == "task_result" for ev in events) else None
    if scenario is not None:
        summary = summarise(scenario, wire, meta.get("run"))
        vessels, kinds, mission_complete = summary.vessels, summary.events, summary.mission_complete
        bad = summary.bad_messages
    else:  # no usable scenario record: the events alone
        ids = list(dict.fromkeys(i.vessel for i in map(parse_key, (k for k, _ in wire)) if i and i.vessel))
        vessels, kinds = vessel_outcomes(ids, events), dict(Counter(ev.kind for ev in events))
        mission_complete, bad = "mission_complete" in kinds, bad_messages(events)
    note = None
    if contents.truncated:
        if contents.last_complete_ns is None:
            note = f"no complete message; {contents.damage}"
        else:
            note = (f"last complete message at t = {contents.last_complete_ns / 1e9:.3f} s; anything after it "
                    f"was lost ({contents.damage})")
    recorded_compression, excluded = _recording(contents.metadata.get(RECORDING_METADATA))
    return LogInfo(
        path=contents.path,
        run=meta.get("run"),
        scenario_name=meta.get("name"),
        start_s=min(times) / 1e9 if times else None,
        end_s=max(times) / 1e9 if times else None,
        message_count=len(contents.messages),
        channels=contents.channels,
        vessels=vessels,
        event_counts=dict(kinds),
        bad_messages=bad,
        mission_complete=mission_complete,
        truncated=contents.truncated,
        truncation_note=note,
        chunk_compression=contents.chunk_compression,
        recorded_compression=recorded_compression,
        excluded=excluded,
        brains=_brains(contents.metadata.get(BRAINS_METADATA)),
        task=scenario.kind if scenario is not None else None,
        task_record=_task_record(contents.metadata.get(TASK_METADATA)),
        goal_met=goal_met,
        figures=figures,
        trailing_bytes=contents.trailing_bytes,
        undecodable=_undecodable(contents),
    )


def _undecodable(contents) -> dict[str, int]:
    """Topic → how many of its payloads do not decode as the key table's message (the readers skip them)."""
    out: Counter[str] = Counter()
    for rec in contents.wire:
        info = parse_key(rec.topic)
        if info is not None and info.msg_type is not None:
            try:
                decode(rec.data, info.msg_type)
            except ProtocolError:
                out[rec.topic] += 1
    return dict(out)
