"""Executed code in the documentation: ``runblock`` (Python) and ``runcli`` (winchocp commands).

``runblock`` runs its content as Python while the page is read and shows the source
followed by what it printed::

    ```{runblock}
    import winchocp as wc
    print(wc.threshold("ex3").threshold)
    ```

The blocks of one page share a namespace, in page order.  Option ``:hide-source:`` shows
the output only; ``:hide-output:`` runs the code and shows the source only.

``runcli`` runs each line of its content (``winchocp ARGS...``) through
:func:`winchocp.cli.main` and shows ``$ winchocp ARGS`` followed by the output, as a
terminal would.  A line with a non-zero exit code fails the build unless ``:exit: N``
names it.

An exception in the code, or an unexpected exit code, stops the build with the page, the
line and the traceback: a worked example that does not run is a broken page.
"""
from __future__ import annotations

import contextlib
import io
import shlex
import traceback

from docutils import nodes
from docutils.parsers.rst import directives
from sphinx.errors import ExtensionError
from sphinx.util.docutils import SphinxDirective

_NS_KEY = "runblock_namespace"


class ExampleFailed(ExtensionError):
    """A worked example of the documentation raised (or a command failed)."""

    category = "Worked example failed"


def _literal(text: str, language: str) -> nodes.literal_block:
    node = nodes.literal_block(text, text)
    node["language"] = language
    return node


class RunBlock(SphinxDirective):
    has_content = True
    option_spec = {"hide-source": directives.flag, "hide-output": directives.flag}

    def run(self) -> list[nodes.Node]:
        code = "\n".join(self.content)
        namespace = self.env.temp_data.setdefault(_NS_KEY, {"__name__": "__docs__"})
        where = f"{self.env.docname}:{self.lineno}"
        out = io.StringIO()
        try:
            compiled = compile(code, f"<runblock {where}>", "exec")
            with contextlib.redirect_stdout(out):
                exec(compiled, namespace)  # noqa: S102 - the documentation's own examples
        except BaseException as err:  # noqa: BLE001 - SystemExit too: the page is wrong
            if isinstance(err, SystemExit) and err.code in (None, 0):
                pass
            else:
                raise ExampleFailed(f"the example at {where} raised:\n{traceback.format_exc()}") from err
        result: list[nodes.Node] = []
        if "hide-source" not in self.options:
            result.append(_literal(code, "python"))
        text = out.getvalue().rstrip("\n")
        if text and "hide-output" not in self.options:
            result.append(_literal(text, "text"))
        return result


class RunCli(SphinxDirective):
    has_content = True
    option_spec = {"exit": directives.nonnegative_int}

    def run(self) -> list[nodes.Node]:
        from winchocp.cli import main

        expected = self.options.get("exit", 0)
        where = f"{self.env.docname}:{self.lineno}"
        shown = []
        for line in self.content:
            if not line.strip():
                continue
            argv = shlex.split(line)
            if argv[0] != "winchocp":
                raise ExampleFailed(f"{where}: runcli runs winchocp commands only, not {line!r}")
            out, err = io.StringIO(), io.StringIO()
            try:
                with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
                    code = main(argv[1:])
            except SystemExit as stop:  # --help, argparse errors
                code = stop.code if isinstance(stop.code, int) else (0 if stop.code is None else 2)
            except BaseException as exc:  # noqa: BLE001
                raise ExampleFailed(f"{where}: {line!r} raised:\n{traceback.format_exc()}") from exc
            if code != expected:
                raise ExampleFailed(f"{where}: {line!r} exited with {code}, not {expected}:\n"
                                    f"{out.getvalue()}{err.getvalue()}")
            text = (out.getvalue() + err.getvalue()).rstrip("\n")
            shown.append(f"$ {line.strip()}" + (f"\n{text}" if text else ""))
        return [_literal("\n".join(shown), "console")]


def setup(app):
    app.add_directive("runblock", RunBlock)
    app.add_directive("runcli", RunCli)
    return {"version": "1", "parallel_read_safe": True, "parallel_write_safe": True}
