"""The mkdocs-gen-files script: writes the generated reference pages into the site as it is built.

A page that exists in docs/ (its introduction, what GitHub shows) gets the generated part appended;
one that does not is written whole.
"""

import importlib.util
from pathlib import Path

import mkdocs_gen_files

_spec = importlib.util.spec_from_file_location("site_reference", Path(__file__).with_name("reference.py"))
reference = importlib.util.module_from_spec(_spec)
_spec.loader.exec_module(reference)

APPENDED = {
    "reference/cli.md": reference.cli_page,
    "reference/scenario.md": reference.scenario_page,
    "reference/plugins.md": reference.plugins_page,
    "reference/wire.md": reference.wire_page,
}

for page, make in APPENDED.items():
    with mkdocs_gen_files.open(page, "a") as f:
        f.write("\n" + make() + "\n")
    mkdocs_gen_files.set_edit_path(page, None)

with mkdocs_gen_files.open("benchmarks.md", "w") as f:
    f.write(reference.benchmarks_page())
