"""Griffe extension for the API reference: the docstrings' Sphinx roles as Markdown.

The project's docstrings name other objects with Sphinx roles (``:class:`~planners.heightmap.Sweep```,
``:func:`planners.ot.transport_plan```) and end a paragraph before a literal block with ``::``. Markdown
has neither: this extension turns each role into a code span that links to the object where the API
reference documents it (an optional cross-reference: a name it does not document stays plain code,
without a warning), and ``::`` into ``:``. It changes only what the site shows, not the source.
Loaded by mkdocs.yml (``extensions`` of the python handler).
"""

from __future__ import annotations

import re

import griffe

_ROLE = re.compile(r":(?:class|func|meth|attr|mod|data|exc|obj|const):`(~?)([\w.]+)(\(\))?`")
_LITERAL = re.compile(r"(\S)::$", re.MULTILINE)


def _link(m: re.Match) -> str:
    short, path, call = m.group(1), m.group(2), m.group(3) or ""
    shown = (path.rsplit(".", 1)[-1] if short else path) + call
    return f'<autoref identifier="{path}" optional><code>{shown}</code></autoref>'


def markdown_roles(text: str) -> str:
    """``text`` with its Sphinx roles as optional cross-references and ``::`` as ``:``."""
    return _LITERAL.sub(r"\1:", _ROLE.sub(_link, text))


class SphinxRoles(griffe.Extension):
    def on_instance(self, *, obj, **kwargs) -> None:
        if obj.docstring is not None:
            obj.docstring.value = markdown_roles(obj.docstring.value)
