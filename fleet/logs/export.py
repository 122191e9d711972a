"""CSV export of a log (``fleet bag export``): one file per message type per vessel."""

from __future__ import annotations

import csv
import json
from collections import defaultdict
from pathlib import Path
from typing import Any

from fleet.logs.reader import LogError, read_log
from fleet.protocol import MESSAGE_TYPES, Event, Message

# Column suffixes of the fixed-length vectors of the messages.
VECTOR_NAMES: dict[str, tuple[str, ...]] = {
    "state": ("x", "y", "psi", "u", "v", "r"),
    "nav": ("x", "y", "psi", "u", "v", "r"),
    "thrust": ("f1", "f2", "f3", "f4"),
    "tau_d": ("X", "Y", "N"),
    "ref": ("x", "y", "psi"),
}


def flatten(msg: Message) -> dict[str, Any]:
    """A message as flat CSV columns: ``state_x, …``; variable-length lists and maps as JSON."""
    row: dict[str, Any] = {}
    for name, value in msg.model_dump().items():
        if name in VECTOR_NAMES and isinstance(value, list) and len(value) == len(VECTOR_NAMES[name]):
            row.update({f"{name}_{suffix}": x for suffix, x in zip(VECTOR_NAMES[name], value)})
        elif isinstance(value, (list, dict)):
            row[name] = json.dumps(value, separators=(",", ":"))
        else:
            row[name] = "" if value is None else value
    return row


def output_folder(outdir: Path | str) -> Path:
    """``outdir``, created if need be, to write an export or figures into.

    Raises
    ------
    LogError
        It cannot be: a file of that name, no permission (one line).
    """
    outdir = Path(outdir)
    try:
        outdir.mkdir(parents=True, exist_ok=True)
    except FileExistsError:
        raise LogError(f"{outdir}: exists and is not a folder") from None
    except OSError as exc:
        raise LogError(f"{outdir}: cannot create the folder: {exc.strerror or exc}") from None
    return outdir


def export_csv(path: Path | str, outdir: Path | str) -> list[Path]:
    """Write one CSV per message type per vessel (``truth_A.csv``, …), plus ``events.csv`` and
    ``clock.csv``; the first column is the log time in s. Returns the files written."""
    contents = read_log(path)
    outdir = output_folder(outdir)
    rows: dict[str, list[dict[str, Any]]] = defaultdict(list)
    for msg_type in MESSAGE_TYPES.values():
        for rec, info, msg in contents.decoded(msg_type):
            name = "events" if msg_type is Event else msg_type.msg_name
            stem = f"{name}_{info.vessel}" if info.vessel is not None else name
            rows[stem].append({"log_time_s": rec.log_time_s, **flatten(msg)})
    written = []
    for stem in sorted(rows):
        columns: dict[str, None] = {}
        for row in rows[stem]:
            columns.update(dict.fromkeys(row))
        out = outdir / f"{stem}.csv"
        with open(out, "w", newline="") as f:
            writer = csv.DictWriter(f, fieldnames=list(columns), restval="")
            writer.writeheader()
            writer.writerows(rows[stem])
        written.append(out)
    return written

