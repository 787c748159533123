"""Directives of torsionkit's docs: the public API by name, and the command's help.

``.. tk-api:: NAME NAME ...`` documents each listed name of ``torsionkit.__all__``
(autoclass with members for classes, autofunction otherwise); names not (yet) in
``__all__`` are skipped, so the page can list a feature before it lands.
``.. tk-api-rest::`` documents every public name no ``tk-api`` listed, so a new
public name is never missing from the reference. ``.. tk-cli::`` renders
``torsionkit --help`` and each subcommand's ``--help`` from the real parser.
"""

from __future__ import annotations

import argparse
import inspect

from docutils import nodes
from docutils.statemachine import StringList
from sphinx.util.docutils import SphinxDirective
from sphinx.util.nodes import nested_parse_with_titles

import torsionkit

_LISTED = "tk_api_listed"
_SKIP = {"__version__"}


def _autodoc_lines(name: str) -> list[str]:
    obj = getattr(torsionkit, name)
    if inspect.isclass(obj):
        return [f".. autoclass:: torsionkit.{name}", "   :members:", ""]
    return [f".. autofunction:: torsionkit.{name}", ""]


class _Base(SphinxDirective):
    def _parse(self, lines: list[str], titles: bool = False) -> list[nodes.Node]:
        node = nodes.container()
        content = StringList(lines, source=self.get_source_info()[0])
        if titles:
            nested_parse_with_titles(self.state, content, node)
        else:
            self.state.nested_parse(content, self.content_offset, node)
        return node.children


class TkApi(_Base):
    has_content = True

    def run(self) -> list[nodes.Node]:
        listed = self.env.temp_data.setdefault(_LISTED, set())
        lines: list[str] = []
        for name in " ".join(self.content).split():
            listed.add(name)
            if name in torsionkit.__all__:
                lines += _autodoc_lines(name)
        return self._parse(lines)


class TkApiRest(_Base):
    def run(self) -> list[nodes.Node]:
        listed = self.env.temp_data.get(_LISTED, set())
        rest = [n for n in torsionkit.__all__ if n not in listed and n not in _SKIP]
        if not rest:
            return []
        lines = ["Other public names", "------------------", ""]
        for name in rest:
            lines += _autodoc_lines(name)
        return self._parse(lines, titles=True)


class TkCli(_Base):
    def run(self) -> list[nodes.Node]:
        from torsionkit.cli import build_parser

        parser = build_parser()
        sub = next(a for a in parser._actions if isinstance(a, argparse._SubParsersAction))
        lines = ["``torsionkit``", "--------------", "", "::", ""]
        lines += _indented(parser.format_help())
        for name, subparser in sub.choices.items():
            title = f"``torsionkit {name}``"
            lines += [title, "-" * len(title), "", "::", ""]
            lines += _indented(subparser.format_help())
        return self._parse(lines, titles=True)


def _indented(text: str) -> list[str]:
    return ["   " + line if line.strip() else "" for line in text.splitlines()] + [""]


def setup(app):
    app.add_directive("tk-api", TkApi)
    app.add_directive("tk-api-rest", TkApiRest)
    app.add_directive("tk-cli", TkCli)
    return {"parallel_read_safe": False, "parallel_write_safe": True}
