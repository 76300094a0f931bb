"""``submodules``: the module docstrings of every module of a package, found when the docs are built.

Used inside an ``eval-rst`` block of a MyST page::

    .. submodules:: winchocp.ocp
       :first: driver, problem
       :exclude: transcription

emits ``.. automodule:: winchocp.ocp.NAME`` with ``:no-members:`` for each module of the
package (subpackages and their modules too; names relative to the package, e.g.
``arcs.detect``), the ``:first:`` ones first and the rest in alphabetical order,
leaving out private modules (``_name``) and the ``:exclude:`` ones.  The API pages therefore
follow the package's layout as it is, without a list of module names to keep up to date.
"""
from __future__ import annotations

import importlib
import pkgutil

from docutils import nodes
from docutils.statemachine import StringList
from sphinx.errors import ExtensionError
from sphinx.util.docutils import SphinxDirective


def _names(option: str | None) -> list[str]:
    return [n.strip() for n in (option or "").split(",") if n.strip()]


class Submodules(SphinxDirective):
    required_arguments = 1
    option_spec = {"first": str, "exclude": str}

    def run(self) -> list[nodes.Node]:
        package = self.arguments[0]
        try:
            pkg = importlib.import_module(package)
        except ImportError as err:
            raise ExtensionError(f"{self.env.docname}: cannot import {package}: {err}") from err
        found = sorted(m.name[len(package) + 1:] for m in pkgutil.walk_packages(pkg.__path__, package + ".")
                       if not any(part.startswith("_") for part in m.name.split(".")))
        exclude = set(_names(self.options.get("exclude")))
        first = [n for n in _names(self.options.get("first")) if n in found]
        order = first + [n for n in found if n not in first and n not in exclude]
        lines = []
        for name in order:
            lines += [f".. automodule:: {package}.{name}", "   :no-members:", ""]
        container = nodes.container()
        self.state.nested_parse(StringList(lines, source=f"<submodules {package}>"), self.content_offset,
                                container)
        return container.children


def setup(app):
    app.add_directive("submodules", Submodules)
    return {"version": "1", "parallel_read_safe": True, "parallel_write_safe": True}
