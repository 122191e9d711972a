"""Run ids: checked, and minted from a scenario's name (docs/design.md, "Key space")."""

from __future__ import annotations

from datetime import datetime, timezone
import secrets

from fleet.protocol.base import RUN_ID

def check_run_id(run: str) -> str:
    """The run id if it is one key chunk of letters, digits, ``-``, ``_`` and ``.``; else ValueError."""
    if not isinstance(run, str) or not RUN_ID.match(run) or run in (".", ".."):
        raise ValueError(f"run id {run!r}: use 1 to 96 letters, digits, '-', '_' and '.' "
                         "(no key-expression characters)")
    return run


# The fixed run ids: what `fleet world` and `fleet agent` started by hand share when not given
# --run (the same on every host, so they meet), and the in-process runner's (its keys are hashed
# with the truths, tools/truth_hashes.py).
MANUAL_RUN = "manual"
LOCAL_RUN = "local"
RUN_NAME_CUT = 60  # characters of a run's name kept in a minted id: room left for the tag


def mint_run_id(name: str, tag: str | None = None) -> str:
    """The id of a new run of ``name`` (a scenario's or a sweep's): ``<name>-<tag>``, checked.

    Without a tag, the UTC time to the millisecond and 8 random hex digits
    (``<name>-YYYYmmdd-HHMMSS-mmm-xxxxxxxx``): unique within the same millisecond, so two runs
    started together never share a log or a key space. With one (a sweep's content key), the same
    run gets the same id again. The name is cut to :data:`RUN_NAME_CUT` characters, so that a long
    scenario name still makes a valid id.
    """
    if tag is None:
        now = datetime.now(timezone.utc)
        tag = f"{now.strftime('%Y%m%d-%H%M%S')}-{now.microsecond // 1000:03d}-{secrets.token_hex(4)}"
    return check_run_id(f"{name[:RUN_NAME_CUT]}-{tag}")
