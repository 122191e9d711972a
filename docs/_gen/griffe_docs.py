"""A griffe extension for the API reference: the package's docstrings as Markdown.

The docstrings cite names with reStructuredText roles (:class:`Decision`) and literals (``obs.nav``),
and close a paragraph before an example with ``::``; the reference shows them as code spans and code
blocks. An attribute without a docstring — a dataclass's or a model's field — takes the comment beside
it in the source (``dt: float  # s, the control period``), which is how the package documents its
fields.
"""

from __future__ import annotations

import io
import re
import textwrap
import tokenize

from griffe import Docstring, Extension

ROLE = re.compile(r":(?:class|mod|func|meth|data|attr|obj|exc):`~?([^`]+)`")
LITERAL = re.compile(r"``([^`]+)``")


def markdown(text: str) -> str:
    text = ROLE.sub(r"`\1`", text)
    text = LITERAL.sub(r"`\1`", text)
    return re.sub(r"::\n(\s*\n)", r":\n\1", text)  # "an example::" then its indented block


def comment_of(source: str) -> str | None:
    """The comments written beside an attribute's code (not on lines of their own), joined."""
    try:
        tokens = list(tokenize.generate_tokens(io.StringIO(textwrap.dedent(source)).readline))
    except (tokenize.TokenError, IndentationError, SyntaxError):
        return None
    beside = [t.string.lstrip("#").strip() for t in tokens
              if t.type == tokenize.COMMENT and t.line[:t.start[1]].strip()]
    return " ".join(beside) or None


class DocstringsAsMarkdown(Extension):
    def on_instance(self, *, obj, **kwargs) -> None:
        if obj.docstring is not None:
            obj.docstring.value = markdown(obj.docstring.value)
        elif obj.is_attribute:
            try:
                comment = comment_of(obj.source)
            except (OSError, ValueError, AttributeError):
                comment = None
            if comment and not comment.startswith(("noqa", "type:")):
                obj.docstring = Docstring(markdown(comment), parent=obj)
