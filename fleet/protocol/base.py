"""The names every part of the wire contract shares: the schema version, the key root, the id rules, the error."""

from __future__ import annotations

import re

SCHEMA_VERSION = 1
ROOT = "fleet"
# A vessel id or run id is one key chunk: no key-expression characters (``*``, ``$``, ``?``, ``#``)
# and no ``/``, so that neither can widen or change the key space it is put into.
ID_PATTERN = r"^[A-Za-z0-9_\-]+$"
RUN_ID = re.compile(r"^[A-Za-z0-9_\-.]{1,96}$")
MAX_ID_LENGTH = 32


class ProtocolError(ValueError):
    """A payload that is not a valid message of the expected type."""
