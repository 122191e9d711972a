"""An independent reader — Foxglove's TypeScript @mcap/core, via tools/mcap-verify — agrees with us.

Needs Node.js and ``npm install --prefix tools/mcap-verify``; without them the test fails (it is
never skipped), saying what to run.
"""

from __future__ import annotations

import json

import pytest
from mcap.reader import make_reader

from fleet.logs import log_info
from fleet.protocol import RECORDING_METADATA, SCENARIO_METADATA
from tests.logs import mcap_verify, mission_records, write_log

pytestmark = pytest.mark.slow  # runs Node.js


def test_typescript_reader_counts_equal_log_info(tmp_path):
    records = mission_records()
    path = write_log(tmp_path / "mission.mcap", records)
    result = mcap_verify(path)
    assert result.returncode == 0, result.stderr
    verified = json.loads(result.stdout)
    info = log_info(path)
    assert verified["channels"] == {c.topic: c.count for c in info.channels}
    assert verified["messages"] == info.message_count
    assert sum(c.count for c in info.channels if c.message_encoding == "msgpack") == len(records)  # not empty
    for c in info.channels:
        assert verified["schemas"][c.topic] == {
            "messageEncoding": c.message_encoding, "schemaName": c.schema_name,
            "schemaEncoding": "jsonschema" if c.schema_name else ""}
    assert verified["metadata"] == [SCENARIO_METADATA, RECORDING_METADATA]


# Chunk record: opcode (1), length (8), message start and end time (8 + 8), uncompressed size (8),
# then the uncompressed CRC-32 (4).
CHUNK_CRC_OFFSET = 1 + 8 + 8 + 8 + 8


def test_typescript_reader_validates_chunk_crcs(tmp_path):
    path = write_log(tmp_path / "mission.mcap", mission_records())
    with open(path, "rb") as f:
        chunk = make_reader(f).get_summary().chunk_indexes[1]
    data = bytearray(path.read_bytes())
    data[chunk.chunk_start_offset + CHUNK_CRC_OFFSET] ^= 0x01  # the data is intact, its CRC is not
    path.write_bytes(bytes(data))
    result = mcap_verify(path)
    assert result.returncode == 1
    assert "crc" in result.stderr.lower()
    info = log_info(path)  # our reader checks CRCs too: the log ends at the first bad chunk
    assert info.truncated and "crc" in info.truncation_note.lower()


def test_typescript_reader_rejects_a_truncated_log(tmp_path):
    path = write_log(tmp_path / "mission.mcap", mission_records())
    path.write_bytes(path.read_bytes()[:-100])
    result = mcap_verify(path)
    assert result.returncode == 1
    assert log_info(path).truncated
