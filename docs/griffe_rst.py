"""A griffe extension for the API reference: the docstrings' reStructuredText markup as Markdown.

The docstrings use Sphinx roles (``:class:`~gpijax.scenario.Scenario```), ``.. math::`` blocks and
``text::`` literal-block markers, which Markdown would print as they stand. This renders a role as
inline code of its target (the last component under ``~``), drops the ``.. math::`` line (its
indented body stays a code block) and ends a ``::`` line with one colon. The docstrings themselves
are unchanged. Loaded by mkdocs.yml (``extensions: [docs/griffe_rst.py]``).
"""

from __future__ import annotations

import re

import griffe

ROLE = re.compile(r":(?:py:)?(?:class|func|meth|mod|data|attr|exc|obj|const):`(~?)([^`]+)`")
MATH = re.compile(r"^[ \t]*\.\. math::[ \t]*\n", flags=re.M)
LITERAL = re.compile(r"(?<=\S)::[ \t]*$", flags=re.M)


def _role(match: re.Match) -> str:
    tilde, target = match.groups()
    return f"`{target.rsplit('.', 1)[-1] if tilde else target}`"


def markdown(text: str) -> str:
    """``text`` with its reStructuredText roles, math directives and literal markers rewritten.

    >>> markdown("See :class:`~gpijax.scenario.Scenario` and :func:`solve`::")
    'See `Scenario` and `solve`:'
    """
    return LITERAL.sub(":", MATH.sub("", ROLE.sub(_role, text)))


class RstMarkup(griffe.Extension):
    """Rewrite each object's docstring with :func:`markdown` as griffe loads it."""

    def on_instance(self, *, obj: griffe.Object, **kwargs) -> None:
        if obj.docstring is not None:
            obj.docstring.value = markdown(obj.docstring.value)
