"""The live view: a Foxglove WebSocket server drawing a run as it goes, or a log as it plays.

- :mod:`.server` is the server and its channels (the log's Foxglove channels plus per-vessel plots);
- :mod:`.plots` derives the tracking-error and thrust plots (pure);
- :mod:`.feed` feeds a view from a run's Zenoh keys.

It is its own process (``fleet view``, or beside ``fleet run --view``), a subscriber like any
other, so the world stays deterministic. Its submodules import ``foxglove`` (the foxglove-sdk package); the
CLI imports only this module's constants at start, the rest inside ``fleet view`` and the ``--view``
options, and no world or agent process imports it.
"""

from pathlib import Path

DEFAULT_HOST = "127.0.0.1"
DEFAULT_PORT = 8765  # Foxglove's default WebSocket port


def layout_path() -> Path:
    """The Foxglove layout that ships with the project: the 3D scene, the plots, the events."""
    return Path(__file__).with_name("layout.json")


def connection_help(url: str) -> str:
    """What a person does with the view's address."""
    return (f"live view on {url}: in Foxglove or Lichtblick (after 1.21: subprotocol foxglove.sdk.v1), "
            f"Open connection → Foxglove WebSocket → {url}; layout: {layout_path()}")
