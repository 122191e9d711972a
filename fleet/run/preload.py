"""What the agents' fork server does once for all of them (fleet/run/forkserver.py): read the
installed plug-ins and import the built-in tasks, which every agent needs to learn its briefing."""

from fleet.plugins import installed
from world import tasks  # noqa: F401  (imported for the forks)

installed()
