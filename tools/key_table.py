"""Print the key space's table in Markdown, as ``docs/design.md`` ("Key space") holds it.

The table is derived from :data:`fleet.protocol.KEY_TABLE`; a test checks that the design's copy
is this one, so a change to the key table is a change to the design's text.

    python tools/key_table.py
"""

from __future__ import annotations

from typing import get_args

from fleet.protocol import EVENT_KINDS, KEY_TABLE, Channel, EventKind

_WHAT = {"message": "", "queryable": " (queryable)", "token": " (liveliness token)"}
_ASKED = {"message": "", "queryable": "asked by ", "token": "watched by "}


def _who(role: str, channel: Channel) -> str:
    if role == "agent":
        return "agent `<id>`" if channel.per_vessel else "agents"
    return role


def _payload(channel: Channel) -> str:
    if channel.msg_type is None:
        return f"presence of the {'agent' if channel.per_vessel else 'world'}"
    if channel.msg_type.msg_name == "event":
        kinds = [k for k in get_args(EventKind) if k in EVENT_KINDS[channel.speaker]]
        about = " about itself" if channel.speaker == "agent" else ""
        return "`Event` of kinds " + ", ".join(f"`{k}`" for k in kinds) + about
    fields = [f for f in channel.msg_type.model_fields if f != "v"]
    if len(fields) > 12:  # a process's whole report: docs/schema holds its fields
        return f"`{channel.msg_type.__name__}`"
    return f"`{channel.msg_type.__name__} {{{', '.join(fields)}}}`"


def key_table() -> str:
    """The Markdown table of every row of the key table."""
    lines = ["| key | published by | read by | payload | reliability |", "|---|---|---|---|---|"]
    for c in KEY_TABLE:
        readers = _ASKED[c.what] + ", ".join(_who(r, c) for r in c.readers)
        reliability = "—" if c.what != "message" else c.reliability if c.delivery == "express" \
            else f"{c.reliability}, {c.delivery}"
        lines.append(f"| `fleet/<run>/{c.path}` | {_who(c.speaker, c)}{_WHAT[c.what]} | {readers} "
                     f"| {_payload(c)} | {reliability} |")
    return "\n".join(lines) + "\n"


if __name__ == "__main__":
    print(key_table(), end="")
