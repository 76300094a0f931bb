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
import signal
import sys
import tempfile
import warnings
from importlib import import_module
from pathlib import Path
from typing import Any, Sequence

from .. import interrupts
from ..errors import ConvergenceError, IntegrationError, ParameterError, WinchError

#: sub-command modules, in the order ``winchocp --help`` lists them
COMMAND_MODULES = ("simulate_cmd", "threshold_cmd", "map_cmd", "optimize_cmd", "reproduce_cmd")


class _Parser(argparse.ArgumentParser):
    """argparse with one-line errors (exit code 2), and negative numbers in exponent form
    (``--rtol -1e-8``) taken as values, as argparse does for ``-2`` and ``-0.5``."""

    def __init__(self, *args, **kwargs):
        super().__init__(*args, **kwargs)
        self._negative_number_matcher = re.compile(r"^-(\d+\.?\d*|\.\d+)([eE][-+]?\d+)?$")

    def error(self, message: str):  # noqa: D401 - argparse API
        # one line: argparse quotes some arguments as typed (a newline or \r in them too)
        self.exit(2, f"{self.prog}: error: {' '.join(message.split())}\n")


def parse_sets(items: Sequence[str] | None) -> dict[str, Any]:
    """``["M=50", "bending=false", "inertia=annulus"]`` -> ``{"M": 50.0, ...}``.

    Values are numbers (written in ASCII digits: ``float()`` would also take other scripts'
    digits), ``true``/``false``, or option names (left as strings).  A name given twice is an
    error: neither value would be right to drop silently.
    """
    out: dict[str, Any] = {}
    for item in items or ():
        name, sep, text = item.partition("=")
        name, text = name.strip(), text.strip()
        if not sep or not name or not text:
            raise ParameterError("--set", f"{item!r} is not NAME=VALUE", "NAME=VALUE, e.g. --set M=50")
        if name in out:
            raise ParameterError("--set", f"{name} is given twice ({name}={out[name]!r} and {item!r})",
                                 "each name once")
        low = text.lower()
        if low in ("true", "false"):
            out[name] = low == "true"
        else:
            try:
                out[name] = float(text) if text.isascii() else text
            except ValueError:
                out[name] = text
    return out


def writable_folder(text: str) -> Path:
    """A folder that can take new files (created when missing; an existing file is an error),
    checked before any work is done; raises ValueError saying why not."""
    if "\x00" in text:  # pathlib says such a path does not exist; creating it fails
        raise ValueError(f"{_shown(text)!r} holds a NUL byte, which no path can hold")
    path = Path(text)
    try:
        if path.exists() and not path.is_dir():
            raise ValueError(f"{text} is a file, not a folder (a folder is created if missing)")
        if path.is_symlink() and not path.exists():
            raise ValueError(f"{text} is a symbolic link to nothing, not a folder")
        # the nearest existing folder must take new entries (a probe, since os.access says
        # yes to root even on /proc)
        base = next(p for p in [path, *path.absolute().parents] if p.exists())
        os.rmdir(tempfile.mkdtemp(prefix=".winchocp-probe-", dir=base))
    except OSError as err:  # a name too long, a folder that cannot be read, a full disk
        raise ValueError(f"{_shown(text)}: cannot write here ({err.strerror or err})") from None
    return path


def out_folder(text: str) -> Path:
    """argparse type of ``--out``: :func:`writable_folder`."""
    try:
        return writable_folder(text)
    except ValueError as err:
        raise argparse.ArgumentTypeError(str(err)) from None


def figure_folder(out: Path | None) -> Path:
    """Where ``--plot`` writes without ``--out`` (the current folder), checked before any
    work; raises ParameterError naming --plot."""
    if out is not None:
        return out
    try:
        return writable_folder(".")
    except ValueError as err:
        raise ParameterError("--plot", f"the figure goes to the current folder, and {err}",
                             "a writable current folder, or --out DIR") from None


def _shown(text: str, width: int = 60) -> str:
    """A path as typed, cut to a readable length."""
    return text if len(text) <= width else text[: width - 3] + "..."


_PROGRESS_OPEN = [False]  # a progress line on stderr waits for its end


def show_progress(text: str, final: bool = False) -> None:
    """Redraw the progress line on stderr (``final``: and end it)."""
    sys.stderr.write("\r" + text + ("\n" if final else ""))
    sys.stderr.flush()
    _PROGRESS_OPEN[0] = not final


def say(line: str) -> None:
    """One line on stderr, after the end of an unfinished progress line."""
    if _PROGRESS_OPEN[0]:
        sys.stderr.write("\n")
        _PROGRESS_OPEN[0] = False
    print(line, file=sys.stderr)


def emit_json(obj: Any) -> None:
    """Print one JSON object on stdout."""
    from ..results import jsonable

    sys.stdout.write(json.dumps(jsonable(obj), indent=2) + "\n")
    sys.stdout.flush()


def add_set_argument(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--set", dest="sets", action="append", metavar="NAME=VALUE", default=[],
                        help="set a parameter or option (repeatable); see 'winchocp cases'")


def add_integration_arguments(parser: argparse.ArgumentParser, t_end_help: str) -> None:
    """``--method``, ``--t-end``, ``--rtol`` and ``--atol`` of a command that simulates."""
    parser.add_argument("--method", default="idas", help="idas (DAE, default) or cvodes (ODE form)")
    parser.add_argument("--t-end", type=float, default=None, help=t_end_help)
    parser.add_argument("--rtol", type=float, default=1e-10,
                        help="relative tolerance, 1e-14 <= R < 1 (default 1e-10)")
    parser.add_argument("--atol", type=float, default=1e-12,
                        help="absolute tolerance on x (m) and v (m/s), 1e-30 <= A < 1 (default 1e-12)")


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


class Terminated(BaseException):
    """SIGTERM, raised where the process is when it arrives (like KeyboardInterrupt for
    SIGINT), so that the output set of the command is discarded on the way out."""


# the signals that stop a command are recorded in winchocp.interrupts: code that catches
# exceptions on the way out (a C extension turning the exception into its own error)
# cannot hide them
interrupts.register(Terminated)


def _terminate(signum, frame) -> None:
    interrupts.record(signum, Terminated)
    raise Terminated()


def _interrupt(signum, frame) -> None:
    interrupts.record(signum)
    raise KeyboardInterrupt()


def _stopped_by_signal() -> int | None:
    """Exit code and message for a command stopped by SIGINT (130) or SIGTERM (143)."""
    signalled = interrupts.pending()
    if not signalled:
        return None
    if signalled[0] == signal.SIGTERM:
        say("winchocp: terminated")
        return 143
    say("winchocp: interrupted")
    return 130


def _as_typed(parser: argparse.ArgumentParser, args: argparse.Namespace, err: ParameterError) -> ParameterError:
    """The error with the flag the user typed in place of the Python argument it went to
    (``t_end`` -> ``--t-end``)."""
    sub = next((a for a in parser._actions if isinstance(a, argparse._SubParsersAction)), None)
    command = sub.choices.get(getattr(args, "command", None)) if sub is not None else None
    for action in command._actions if command is not None else ():
        if action.dest == err.name and action.option_strings:
            flag = max(action.option_strings, key=len)
            def typed(text: str) -> str:
                return re.sub(rf"\b{re.escape(err.name)}\b", flag, text)
            return ParameterError(flag, typed(err.message), typed(err.allowed))
    return err


def main(argv: Sequence[str] | None = None) -> int:
    if sys.stdout is None or sys.stderr is None:  # started with fd 1 or 2 closed (>&-)
        if sys.stderr is not None:
            print("winchocp: error: standard output is closed; nothing can be printed", file=sys.stderr)
        return 2
    handlers = {}
    if _main_thread():
        handlers = {signal.SIGTERM: signal.signal(signal.SIGTERM, _terminate),
                    signal.SIGINT: signal.signal(signal.SIGINT, _interrupt)}
    interrupts.clear()
    try:
        with warnings.catch_warnings():  # no raw (numpy) warning reaches the terminal
            warnings.simplefilter("ignore")
            code = _run(argv)
        stopped = _stopped_by_signal()
        return code if stopped is None else stopped
    finally:
        interrupts.clear()
        for signum, previous in handlers.items():
            signal.signal(signum, previous)


def _main_thread() -> bool:
    import threading

    return threading.current_thread() is threading.main_thread()


def _run(argv: Sequence[str] | None) -> int:
    """Parse and run one command; the exit code, with one line on stderr for a failure.
    Once a signal has arrived, its report (from :func:`main`) replaces any other."""
    try:
        parser = build_parser()
        args = parser.parse_args(argv)
    except (KeyboardInterrupt, Terminated):
        return 0  # the code and the message come from _stopped_by_signal
    try:
        return int(args.func(args) or 0)
    except (KeyboardInterrupt, Terminated):
        if not interrupts.pending():  # raised by code, not by a signal (a test's KeyboardInterrupt)
            interrupts.record(signal.SIGINT)
        return 0
    except BrokenPipeError:  # e.g. piped into head: stop quietly
        sys.stdout = open(os.devnull, "w")
        return 0
    except Exception as err:
        if interrupts.pending():  # a C extension turned the interrupt into its own error
            return 1
        if not isinstance(err, (WinchError, OSError)) and os.environ.get("WINCHOCP_DEBUG"):
            raise
        code, line = _failure(parser, args, err)
        say(f"winchocp: {line}")
        return code


def _failure(parser: argparse.ArgumentParser, args: argparse.Namespace, err: Exception) -> tuple[int, str]:
    """Exit code and one-line report of an exception: 2 for bad input or an infeasible
    request, 1 for a numerical failure or a defect of the package."""
    if isinstance(err, ParameterError):
        return 2, f"error: {_one_line(_as_typed(parser, args, err))}"
    if isinstance(err, ConvergenceError):
        return 1, f"no convergence: {_one_line(err)}"
    if isinstance(err, IntegrationError):
        return 1, f"integration failed: {_one_line(err)}"
    if isinstance(err, WinchError):
        return 2, f"error: {_one_line(err)}"
    if isinstance(err, OSError):  # e.g. an output folder that cannot be written
        return 2, "error: " + " ".join(f"{err.filename or ''}: {err.strerror or err}".split())
    return 1, (f"internal error ({type(err).__name__}: {_one_line(err)}); please report it "
               "(WINCHOCP_DEBUG=1 shows the traceback)")


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
