"""The ``winchocp`` command line.

Each sub-command lives in a module of this package exposing ``register(subparsers)``.  Bad
input (a :class:`~winchocp.errors.ParameterError` or :class:`~winchocp.errors.InfeasibleError`,
or an argparse error) prints one line on stderr and exits with code 2; a numerical failure
prints where and why and exits with code 1, as does any other exception (a defect: one line
naming it; ``WINCHOCP_DEBUG=1`` re-raises it).  No traceback reaches the user.
"""
from __future__ import annotations

import argparse
import json
import os
import re
import sys
import tempfile
from importlib import import_module
from pathlib import Path
from typing import Any, Sequence

from ..errors import ConvergenceError, IntegrationError, ParameterError, WinchError

#: sub-command modules, in the order ``winchocp --help`` lists them
COMMAND_MODULES = ("simulate_cmd", "threshold_cmd", "optimize_cmd", "reproduce_cmd")


class _Parser(argparse.ArgumentParser):
    """argparse with one-line errors (exit code 2), and negative numbers in exponent form
    (``--rtol -1e-8``) taken as values, as argparse does for ``-2`` and ``-0.5``."""

    def __init__(self, *args, **kwargs):
        super().__init__(*args, **kwargs)
        self._negative_number_matcher = re.compile(r"^-(\d+\.?\d*|\.\d+)([eE][-+]?\d+)?$")

    def error(self, message: str):  # noqa: D401 - argparse API
        self.exit(2, f"{self.prog}: error: {message}\n")


def parse_sets(items: Sequence[str] | None) -> dict[str, Any]:
    """``["M=50", "bending=false", "inertia=annulus"]`` -> ``{"M": 50.0, ...}``.

    Values are numbers, ``true``/``false``, or option names (left as strings).
    """
    out: dict[str, Any] = {}
    for item in items or ():
        name, sep, text = item.partition("=")
        name, text = name.strip(), text.strip()
        if not sep or not name or not text:
            raise ParameterError("--set", f"{item!r} is not NAME=VALUE", "NAME=VALUE, e.g. --set M=50")
        low = text.lower()
        if low in ("true", "false"):
            out[name] = low == "true"
        else:
            try:
                out[name] = float(text)
            except ValueError:
                out[name] = text
    return out


def out_folder(text: str) -> Path:
    """argparse type of ``--out``: a folder, created when missing; an existing file is an error."""
    path = Path(text)
    if path.exists() and not path.is_dir():
        raise argparse.ArgumentTypeError(f"{text} is a file, not a folder (a folder is created if missing)")
    if path.is_symlink() and not path.exists():
        raise argparse.ArgumentTypeError(f"{text} is a symbolic link to nothing, not a folder")
    # the nearest existing folder must take new entries (found out before any work is done:
    # a probe, since os.access says yes to root even on /proc)
    base = next(p for p in [path, *path.absolute().parents] if p.exists())
    try:
        os.rmdir(tempfile.mkdtemp(prefix=".winchocp-probe-", dir=base))
    except OSError as err:
        raise argparse.ArgumentTypeError(f"{text}: cannot write here ({err.strerror})") from None
    return path


def emit_json(obj: Any) -> None:
    """Print one JSON object on stdout."""
    from ..results.base import jsonable

    sys.stdout.write(json.dumps(jsonable(obj), indent=2) + "\n")
    sys.stdout.flush()


def add_set_argument(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--set", dest="sets", action="append", metavar="NAME=VALUE", default=[],
                        help="set a parameter or option (repeatable); see 'winchocp cases'")


def build_parser() -> argparse.ArgumentParser:
    parser = _Parser(prog="winchocp", description="Dynamics and optimal control of a winch drum "
                     "winding a heavy rope (four cases of the paper, as CasADi DAEs).")
    from .. import __version__

    parser.add_argument("--version", action="version", version=f"winchocp {__version__}")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND", parser_class=_Parser)
    sub.required = True
    for name in COMMAND_MODULES:
        import_module(f"{__name__}.{name}").register(sub)
    return parser


def _one_line(err: Exception) -> str:
    return " ".join(str(err).split())


def main(argv: Sequence[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        return int(args.func(args) or 0)
    except ConvergenceError as err:
        print(f"winchocp: no convergence: {_one_line(err)}", file=sys.stderr)
        return 1
    except IntegrationError as err:
        print(f"winchocp: integration failed: {_one_line(err)}", file=sys.stderr)
        return 1
    except WinchError as err:  # bad input or an infeasible request
        print(f"winchocp: error: {_one_line(err)}", file=sys.stderr)
        return 2
    except BrokenPipeError:  # e.g. piped into head: stop quietly
        sys.stdout = open(os.devnull, "w")
        return 0
    except OSError as err:  # e.g. an output folder that cannot be written
        print(f"winchocp: error: {err.filename or ''}: {err.strerror or err}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("winchocp: interrupted", file=sys.stderr)
        return 130
    except Exception as err:  # a defect of the package: one line for the user, exit 1
        if os.environ.get("WINCHOCP_DEBUG"):
            raise
        print(f"winchocp: internal error ({type(err).__name__}: {_one_line(err)}); please report it "
              "(WINCHOCP_DEBUG=1 shows the traceback)", file=sys.stderr)
        return 1


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
