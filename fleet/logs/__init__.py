"""Recorded runs: reading MCAP logs, the outcome of a run, export, replay, plots (``fleet bag``).

- :mod:`.reader` reads every complete record of a log, a truncated one too;
- :mod:`.outcome` is the one model of what happened in a run (summary, per-vessel outcome);
- :mod:`.info`, :mod:`.export`, :mod:`.replay` and :mod:`.plot` serve ``fleet bag``'s verbs.

Only :mod:`.plot` imports matplotlib; import it where a figure is drawn.
"""

from fleet.logs.export import export_csv
from fleet.logs.info import LogInfo, log_info
from fleet.logs.reader import LogContents, LogError, RecordedMessage, read_log
from fleet.logs.replay import Player, play, replayable, topic_filter

__all__ = ["LogContents", "LogError", "LogInfo", "Player", "RecordedMessage", "export_csv", "log_info", "play",
           "read_log", "replayable", "topic_filter"]
