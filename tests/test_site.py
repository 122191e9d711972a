"""The documentation site and the README: every Python block of the tutorials and of the README runs as
written, the README stays a ten-minute read whose links resolve and whose command table names every
command, and the pages the site generates at build time (docs/_gen/reference.py) hold what the code has.

A block is run in a fresh namespace, in a temporary folder of its page's own (on ``sys.path``), the
page's blocks in order. A fenced block right after ``<!-- file: NAME -->`` is first written there as
NAME — a brain's module, its scenario — so that the blocks after it find it as a user would.
"""

from __future__ import annotations

import importlib.util
import re
import sys
import unicodedata
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
DOCS = ROOT / "docs"
README = ROOT / "README.md"
TUTORIALS = sorted((DOCS / "tutorials").glob("*.md"))
FENCE = re.compile(r"(?:<!-- file: (?P<file>[\w.\-]+) -->\n)?```(?P<lang>\w*)\n(?P<body>.*?)^```", re.S | re.M)


def blocks(page: Path) -> list[tuple[str, str, str | None]]:
    """The fenced blocks of a page, in order: (language, text, the file it is saved as, if any)."""
    return [(m["lang"], m["body"], m["file"]) for m in FENCE.finditer(page.read_text())]


def reference():
    spec = importlib.util.spec_from_file_location("site_reference", DOCS / "_gen" / "reference.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def run_page(page: Path, folder: Path, monkeypatch) -> int:
    """Run every Python block of ``page`` in ``folder``; how many ran."""
    monkeypatch.chdir(folder)
    monkeypatch.syspath_prepend(str(folder))
    before = set(sys.modules)
    ran = 0
    try:
        for lang, text, name in blocks(page):
            if name is not None:
                (folder / name).write_text(text)
            if lang == "python":
                exec(compile(text, f"{page.relative_to(ROOT)} block {ran + 1}", "exec"), {"__name__": "__main__"})
                ran += 1
    finally:  # the page's own modules (its brain, its task) are not the next page's
        for name in set(sys.modules) - before:
            if str(folder) in str(getattr(sys.modules[name], "__file__", None) or ""):
                del sys.modules[name]
    return ran


@pytest.mark.parametrize("page", TUTORIALS, ids=[p.stem for p in TUTORIALS])
def test_every_python_block_of_the_tutorials_runs_as_written(page, tmp_path, monkeypatch):
    expected = sum(lang == "python" for lang, _, _ in blocks(page))
    assert run_page(page, tmp_path, monkeypatch) == expected


def test_the_tutorials_that_write_code_have_blocks_that_run_it():
    ran = {p.stem: sum(lang == "python" and name is None for lang, _, name in blocks(p)) for p in TUTORIALS}
    assert all(ran[stem] >= 1 for stem in ("brain", "task", "disturbance", "sensor", "learn")), ran


def test_every_python_block_of_the_readme_runs_as_written(tmp_path, monkeypatch):
    assert run_page(README, tmp_path, monkeypatch) == 2  # the brain, the learning example


def test_the_readme_is_a_ten_minute_read():
    lines = README.read_text().splitlines()
    assert len(lines) <= 250
    # nothing in it to re-count by hand: the suite's size and timings live in the site and BENCHMARKS.md
    text = README.read_text()
    assert not re.search(r"\b\d[\d ]* tests\b|\bminutes?\b|× real time|\bms/tick\b", text)


def slug(heading: str) -> str:
    """A heading's anchor as MkDocs makes it (Python-Markdown's toc slugify)."""
    text = unicodedata.normalize("NFKD", heading).encode("ascii", "ignore").decode()
    text = re.sub(r"[^\w\s-]", "", re.sub(r"\{[^}]*\}", "", text)).strip().lower()
    return re.sub(r"[-\s]+", "-", text)


def anchors(page: Path) -> set[str]:
    text = re.sub(r"^```.*?^```", "", page.read_text(), flags=re.S | re.M)
    return {slug(m.group(1)) for m in re.finditer(r"^#+ (.+)$", text, re.M)}


def test_every_relative_link_of_the_readme_resolves_to_a_file():
    links = re.findall(r"\]\(([^)\s]+)\)", README.read_text())
    relative = [link for link in links if not re.match(r"[a-z]+://", link)]
    assert len(relative) > 20  # the pattern finds them
    for link in relative:
        path, _, anchor = link.partition("#")
        target = ROOT / path
        assert target.is_file(), f"README links to {link}: no such file"
        if anchor:
            assert target.suffix == ".md" and anchor in anchors(target), f"README links to {link}: no such heading"


def test_the_readmes_command_table_names_every_command_once():
    rows = re.findall(r"^\| `fleet ([a-z ]+?)(?: [A-Z\[][^`]*)?` \|", README.read_text(), re.M)
    commands = reference().cli_commands()
    leaves = [c for c in commands if not any(d[:len(c)] == c and d != c for d in commands)]
    assert sorted(rows) == sorted(" ".join(c) for c in leaves)


def test_the_readmes_brain_is_the_tutorials():
    def first(page: Path, heading: str) -> tuple[str, str]:
        text = page.read_text()
        section = text[text.index(heading):]
        section = section[:section.find("\n## ", 1) if "\n## " in section[1:] else len(section)]
        return (re.search(r"```python\n(.*?)```", section, re.S).group(1),
                re.search(r"```toml\n(.*?)```", section, re.S).group(1))

    assert first(README, "## Write your own brain") == first(DOCS / "tutorials" / "brain.md", "## A brain and its scenario")


def test_the_set_up_commands_are_the_readmes_and_ci_runs_the_test_one():
    commands = [body.strip() for lang, body, _ in blocks(README) if lang == "sh"]
    assert len(commands) == 2 and all(c in (DOCS / "getting-started.md").read_text() for c in commands)
    ci = (ROOT / ".ci" / "run").read_text().splitlines()
    test_line = ci[ci.index("# The README's test command:") + 1]
    assert commands[1].endswith(test_line) and "mkdocs build --strict" in "\n".join(ci)


def test_the_command_reference_has_every_command_and_option():
    import typer.main

    from fleet.cli import app

    ref = reference()
    page = ref.cli_page()
    top = typer.main.get_command(app)
    for path, cmd, _ in ref._commands(top, ()):
        assert f"`fleet {' '.join(path)}` {{ #fleet-{'-'.join(path)} }}" in page
        for param in cmd.params:
            names = [n for n in (*getattr(param, "opts", ()), *getattr(param, "secondary_opts", ())) if n != "--help"]
            if getattr(param, "param_type_name", "") == "option" and names:
                assert all(f"`{n}" in page or f" {n}" in page for n in names), (path, names)


def test_the_scenario_reference_has_every_table_and_key():
    from fleet.scenario import Scenario

    page = reference().scenario_page()

    def walk(model, key):
        ref = reference()
        for name, info in model.model_fields.items():
            table, array = ref._table_of(info.annotation)
            if table is not None and table.model_fields:
                sub = f"{key}.{name}" if key else name
                assert (f"`[[{sub}]]`" if array else f"`[{sub}]`") in page
                walk(table, sub)
            elif name != "params":
                assert f"| `{name}` |" in page, (key, name)

    walk(Scenario, "")


def test_the_plug_in_reference_has_every_registered_plug_in():
    import importlib

    ref = reference()
    page = ref.plugins_page()
    for plural, module, attr, _ in ref.PLUGIN_KINDS:
        kind = getattr(importlib.import_module(module), attr)
        names = sorted(kind.registered())
        assert names and all(f"### `{name}`" in page for name in names), plural


def test_the_wire_contract_has_every_key_and_message():
    from fleet.protocol import KEY_TABLE, MESSAGE_TYPES, schema_name

    page = reference().wire_page()
    assert all(f"`fleet/<run>/{c.path}`" in page for c in KEY_TABLE)
    assert all(f"### `{schema_name(m)}`" in page for m in MESSAGE_TYPES.values())
    for m in MESSAGE_TYPES.values():  # the copies the page links to
        assert (DOCS / "schema" / f"{schema_name(m)}.json").is_file()


def test_the_benchmark_page_keeps_its_machine_and_date_and_its_figures_resolve():
    page = reference().benchmarks_page()
    assert "Machine:" in page and "Date:" in page
    for target in re.findall(r"\]\(([^)\s]+\.png)\)", page):
        assert (DOCS / target).is_file(), target
