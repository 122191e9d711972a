"""The code's references to docs/design.md name sections and items that are there."""

from __future__ import annotations

import re
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
DESIGN = (ROOT / "docs" / "design.md").read_text()
# A section is a heading (``## Live view`` is cited as "Live view", or by the words before its colon:
# "Lifecycle" for ``## Lifecycle: processes that…``) or a bold item (``**Sequencing.**``).
NAMES = ({m.group(1).strip() for m in re.finditer(r"^#+ (.+)$", DESIGN, re.M)}
         | {m.group(1).split(":")[0].strip() for m in re.finditer(r"^#+ (.+)$", DESIGN, re.M)}
         | {m.group(1) for m in re.finditer(r"\*\*([^*]+?)\.\*\*", DESIGN)})
CITED = sorted({(str(p.relative_to(ROOT)), " ".join(m.group(1).split()))
                for folder in ("fleet", "world", "vessel_agent", "tools", "examples", "benchmarks")
                for p in (ROOT / folder).rglob("*.py")
                for m in re.finditer(r'design\.md,\s+"([^"]+)"', p.read_text())})


def test_the_code_cites_the_design():
    assert len(CITED) > 20  # the pattern finds the citations


@pytest.mark.parametrize("where, section", CITED, ids=[f"{w}:{s}" for w, s in CITED])
def test_every_cited_section_of_the_design_exists(where, section):
    assert section in NAMES, f"{where} cites docs/design.md, {section!r}, which has no such section"
