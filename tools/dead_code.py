"""Find the package's unused functions, classes, methods and variables (vulture): exit 1 if any.

The package is fleet/, world/ and vessel_agent/; what uses it is itself, the tests, the examples, the
benchmarks and the tools. Used, though nothing of ours calls them by name:

- the classes the entry points of pyproject.toml register (found by name: brains, tasks,
  disturbances, sensors) — read from pyproject.toml, not listed by hand;
- what a framework calls through its decorator: pydantic's validators, typer's commands;
- the reviewed allow-list, tools/dead_code_allow.py, each entry with why.

A merge that brings back removed code fails here.

    python tools/dead_code.py
"""

from __future__ import annotations

import subprocess
import sys
import tomllib
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
PACKAGE = ("fleet", "world", "vessel_agent")
USERS = ("tests", "examples", "benchmarks", "tools")
DECORATORS = ("@model_validator", "@field_validator", "@app.command", "@bag_app.command", "@topic_app.command",
              "@app.callback", "@pytest.fixture")


def registered() -> list[str]:
    """The class names the entry points of pyproject.toml register."""
    project = tomllib.loads((ROOT / "pyproject.toml").read_text())["project"]
    return sorted({value.rpartition(":")[2] for group in project.get("entry-points", {}).values()
                   for value in group.values()})


def main() -> int:
    command = [sys.executable, "-m", "vulture", *PACKAGE, *USERS, "tools/dead_code_allow.py",
               "--exclude", "tools/mcap-verify", "--ignore-decorators", ",".join(DECORATORS),
               "--ignore-names", ",".join(registered())]
    out = subprocess.run(command, cwd=ROOT, capture_output=True, text=True)
    if out.returncode not in (0, 3):  # 3: vulture found something
        print(out.stderr.strip() or f"vulture exited {out.returncode}", file=sys.stderr)
        return 2
    unused = [line for line in out.stdout.splitlines() if line.startswith(tuple(f"{p}/" for p in PACKAGE))]
    for line in unused:
        print(line)
    print(f"{len(unused)} unused in {', '.join(PACKAGE)}" if unused else "no unused code in the package")
    return 1 if unused else 0


if __name__ == "__main__":
    sys.exit(main())
