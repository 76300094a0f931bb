"""Case files: one TOML file per figure in ``cases/``.

A file names the case, the runs (label, parameters and options, line style) and what is
plotted.  ``kind = "simulate"`` (default) simulates every run; ``kind = "optimize"`` solves
one optimal-control problem and plots its profile.

:func:`load` checks a file completely (every key, its type and value, the parameters of every
run, the line styles and the formulas of the texts the figure shows) before anything runs;
every error is a :class:`~winchocp.errors.ParameterError` named ``"FILE: KEY"``.
"""
from __future__ import annotations

import datetime
import tomllib
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from ..checks import shown
from ..errors import InfeasibleError, ParameterError, unknown_name

_COMMON_KEYS = {"figure", "title", "caption", "case", "kind"}
#: the keys each kind of file uses (a key of the other kind would be silently ignored)
_KIND_KEYS = {"simulate": _COMMON_KEYS | {"x", "y", "ylabel", "styles", "t_end", "method", "runs"},
              "optimize": _COMMON_KEYS | {"objective", "params", "intervals", "degree"}}
_TOP_KEYS = set().union(*_KIND_KEYS.values())
_REQUIRED_KEYS = ("figure", "title", "case")
_ARTICLE = {"simulate": "a", "optimize": "an"}
_RUN_KEYS = {"label", "params", "style"}


@dataclass(frozen=True)
class RunSpec:
    label: str
    params: dict
    style: str = "-"


@dataclass(frozen=True)
class FigureSpec:
    """What one case file asks for."""

    path: Path
    figure: str
    title: str
    case: str
    kind: str = "simulate"
    caption: str = ""
    x: str = "t"
    y: tuple[str, ...] = ("x",)
    ylabel: str = ""
    styles: tuple[str, ...] = ("--", "-")
    t_end: float | None = None
    method: str = "idas"
    runs: tuple[RunSpec, ...] = ()
    objective: str = "time"
    params: dict = field(default_factory=dict)
    intervals: int | None = None
    degree: int | None = None

    @property
    def stem(self) -> str:
        return self.path.stem


def load(path: "str | Path") -> FigureSpec:
    """Read and check one case file completely; every error names the file and the key."""
    path = Path(path)
    data = _read(path)
    _check_known(path, "", data, _TOP_KEYS)
    kind = _text(path, data, "kind", "simulate")
    if kind not in _KIND_KEYS:
        raise _error(path, "kind", f"{shown(kind)} is not known", "simulate or optimize")
    misplaced = sorted(set(data) - _KIND_KEYS[kind])
    if misplaced:
        raise _error(path, misplaced[0], f"key(s) {misplaced} do not apply to {_ARTICLE[kind]} {kind} figure",
                     ", ".join(sorted(_KIND_KEYS[kind])))
    for key in _REQUIRED_KEYS:
        if key not in data:
            raise _error(path, key, f"missing key '{key}'", f"a case file names its {', '.join(_REQUIRED_KEYS)}")
    texts = {key: _text(path, data, key, "") for key in ("figure", "title", "caption", "case")}
    model = _model(path, texts["case"])
    common = dict(path=path, kind=kind, **texts)
    if kind == "optimize":
        return FigureSpec(**common, **_optimize_fields(path, data, texts["case"]))
    return FigureSpec(**common, **_simulate_fields(path, data, model, texts))


def _read(path: Path) -> dict:
    """The TOML table of a file (UTF-8, a byte-order mark allowed)."""
    if not path.is_file():  # a folder, or a pipe that would block the read
        raise ParameterError(str(path), "is not a regular file", "a case file")
    try:
        raw = path.read_bytes()
    except OSError as err:
        raise ParameterError(str(path), f"cannot be read ({err.strerror or err})") from None
    try:
        text = raw.decode("utf-8-sig")
    except UnicodeDecodeError as err:
        line = raw[: err.start].count(b"\n") + 1
        raise ParameterError(f"{path}: line {line}", f"byte {raw[err.start]:#04x} is not UTF-8 text",
                             "a case file in UTF-8") from None
    try:
        return tomllib.loads(text)
    except ValueError as err:  # TOMLDecodeError, or an integer beyond Python's 4300 digits
        raise ParameterError(str(path), f"not valid TOML: {err}") from None
    except RecursionError:
        raise ParameterError(str(path), "not valid TOML: arrays or tables nested too deeply") from None


def _error(path: Path, key: str, message: str, allowed: str = "") -> ParameterError:
    return ParameterError(f"{path}: {key}", message, allowed)


_TOML_TYPES = ((bool, "a boolean"), (int, "an integer"), (float, "a number"), (str, "a string"),
               (list, "an array"), (dict, "a table"), (datetime.datetime, "a date-time"),
               (datetime.date, "a date"), (datetime.time, "a time"))


def _is_a(value: Any) -> str:
    """What a TOML value is, in words ("an array")."""
    return next((words for cls, words in _TOML_TYPES if isinstance(value, cls)), type(value).__name__)


def _check_known(path: Path, where: str, table: dict, known: set) -> None:
    """No key of ``table`` beyond ``known`` (the first unknown one named, with a suggestion)."""
    unknown = sorted(set(table) - known)
    if unknown:
        err = unknown_name("key of a case file", unknown[0], known)
        more = f" (and {len(unknown) - 1} more unknown)" if len(unknown) > 1 else ""
        raise _error(path, where + unknown[0], err.message + more, err.allowed)


def _text(path: Path, table: dict, key: str, default: str, where: str = "") -> str:
    value = table.get(key, default)
    if not isinstance(value, str):
        raise _error(path, where + key, f"{shown(value)} is {_is_a(value)}, not a string",
                     f'a string in quotes, e.g. {key} = "{default or "..."}"')
    return value


def _table(path: Path, key: str, value: Any, example: str) -> dict:
    if not isinstance(value, dict):
        raise _error(path, key, f"{shown(value)} is {_is_a(value)}, not a table",
                     f"a table of names to values, e.g. {example}")
    return value


def _strings(path: Path, data: dict, key: str, default: tuple) -> tuple:
    """A string or a non-empty array of strings, as a tuple."""
    value = data.get(key, default)
    items = [value] if isinstance(value, str) else value
    if not isinstance(items, (list, tuple)) or not items:
        raise _error(path, key, f"{shown(value)} is " + ("empty" if items == [] else
                                                         f"{_is_a(value)}, not a string or an array"),
                     "a string or a non-empty array of strings, e.g. "
                     f"{key} = [{', '.join(map(repr, default))}]".replace("'", '"'))
    for i, item in enumerate(items):
        if not isinstance(item, str):
            raise _error(path, f"{key}[{i}]", f"{shown(item)} is {_is_a(item)}, not a string",
                         "a string in quotes")
    return tuple(items)


def _model(path: Path, case: str):
    from ..models import get_model

    try:
        return get_model(case)
    except ParameterError as err:
        raise _error(path, "case", err.message, err.allowed) from None


def _simulate_fields(path: Path, data: dict, model, texts: dict) -> dict:
    """The fields of a simulate figure: runs, plotted quantities, styles, method and span."""
    runs, run_options = _runs(path, data, model)
    x = _text(path, data, "x", "t")
    y = _strings(path, data, "y", ("x",))
    plotted = [("x", x)] + [(f"y[{k}]" if len(y) > 1 else "y", name) for k, name in enumerate(y)]
    for i, options in enumerate(run_options):
        known = _RUN_SERIES + model.dae(options).output_names
        for key, name in plotted:
            if name not in known:
                raise _error(path, key, f"{shown(name)} is not a quantity of a run of case {model.name}"
                             + (f" with the options of runs[{i}]" if i else ""), ", ".join(known))
    styles = _strings(path, data, "styles", ("--", "-"))
    for k, style in enumerate(styles):
        _check_style(path, f"styles[{k}]", style)
    ylabel = _text(path, data, "ylabel", "")
    _check_formulas(path, "title", f"Fig. {texts['figure']}: {texts['title']}")
    _check_formulas(path, "ylabel", ylabel)
    _check_formulas(path, "caption", texts["caption"], wrap=True)
    return dict(x=x, y=y, ylabel=ylabel, styles=styles, runs=tuple(runs),
                method=_method(path, data), t_end=_t_end(path, data))


#: quantities of every simulated run besides the model's outputs
_RUN_SERIES = ("t", "x", "v", "mode", "work")


def _runs(path: Path, data: dict, model) -> tuple[list[RunSpec], list[dict]]:
    """Every ``[[runs]]`` table checked (its keys, label, style and parameters), and the
    options of each run."""
    value = data.get("runs", [])
    if not isinstance(value, list):
        raise _error(path, "runs", f"{shown(value)} is {_is_a(value)}, not an array of tables",
                     "[[runs]] tables, each with label, params and style")
    if not value:
        raise _error(path, "runs", "a simulate figure needs at least one [[runs]] table",
                     "[[runs]] tables, each with label, params and style")
    runs, run_options = [], []
    for i, run in enumerate(value):
        where = f"runs[{i}]"
        _table(path, where, run, '[[runs]] label = "..." params = { M = 50 }')
        _check_known(path, where + ".", run, _RUN_KEYS)
        label = _text(path, run, "label", f"run {i + 1}", where + ".")
        style = _text(path, run, "style", "-", where + ".")
        params = dict(_table(path, where + ".params", run.get("params", {}), "params = { M = 50 }"))
        try:
            run_options.append(model.resolve(params)[1])
        except ParameterError as err:
            raise _error(path, f"{where}.params.{err.name}", err.message, err.allowed) from None
        _check_style(path, where + ".style", style)
        _check_formulas(path, where + ".label", label)
        runs.append(RunSpec(label, params, style))
    return runs, run_options


def _method(path: Path, data: dict) -> str:
    from ..numerics import METHODS, get_method

    method = data.get("method", "idas")
    if not isinstance(method, str):  # a case file names its method
        raise _error(path, "method", f"{shown(method)} is {_is_a(method)}, not a method name",
                     " or ".join(METHODS))
    try:
        get_method(method)
    except ParameterError as err:
        raise _error(path, "method", err.message, err.allowed) from None
    return method


def _t_end(path: Path, data: dict) -> float | None:
    from .. import checks

    if data.get("t_end") is None:
        return None
    try:
        return checks.number("t_end", data["t_end"], 0.0, float("inf"), low_open=True, high_open=True)
    except ParameterError as err:
        raise _error(path, "t_end", err.message, "a finite number > 0 (s)") from None


def _optimize_fields(path: Path, data: dict, case: str) -> dict:
    """The objective, mesh and parameters of an optimize figure, checked as optimize() checks
    them (names, ranges, relations, feasibility), before any work."""
    from .. import checks
    from ..ocp import MAX_FIRST_INTERVALS, OBJECTIVES, check_request

    objective = _text(path, data, "objective", "time")
    if objective.lower() not in OBJECTIVES:
        raise _error(path, "objective", f"{shown(objective)} is not an objective", " or ".join(OBJECTIVES))
    params = dict(_table(path, "params", data.get("params", {}), "params = { Mmax = 80 }"))
    mesh = {}
    for name, low, high in (("intervals", 2, MAX_FIRST_INTERVALS), ("degree", 1, 9)):
        if data.get(name) is not None:
            try:
                mesh[name] = checks.integer(name, data[name], low, high)
            except ParameterError as err:
                raise _error(path, name, err.message, err.allowed) from None
    try:
        check_request(case, objective.lower(), params)
    except (ParameterError, InfeasibleError) as err:
        raise _error(path, f"params.{err.name}", err.message, getattr(err, "allowed", "")) from None
    return dict(objective=objective, params=params, **mesh)


def _check_style(path: Path, key: str, style: str) -> None:
    """A matplotlib format string (``"--"``, ``"o-"``, ``"r:"``, a colour), as ``plot`` takes it."""
    try:
        _style_axes().plot([0.0], [0.0], style)[0].remove()
    except ValueError as err:
        raise _error(path, key, " ".join(str(err).split()),
                     'a matplotlib format string: line style, marker and colour, e.g. "--", "o-", "r:"') from None


def _style_axes():
    """One matplotlib Axes (no pyplot, no window) on which the line styles are tried."""
    if not _AXES:
        from matplotlib.figure import Figure

        _AXES.append(Figure().add_subplot())
    return _AXES[0]


_AXES: list = []


def _check_formulas(path: Path, key: str, text: str, wrap: bool = False) -> None:
    """Every line of a text matplotlib shows with an even number of unescaped ``$`` is
    mathtext: it must parse.  ``wrap``: the lines of the caption as it is shown, wrapped at
    100 columns (as :func:`~winchocp.plotting.plot_figure` does)."""
    import textwrap

    for line in (textwrap.fill(text, 100) if wrap else text).split("\n"):
        dollars = line.count("$") - line.count(r"\$")
        if dollars > 0 and dollars % 2 == 0:
            from matplotlib.mathtext import MathTextParser

            try:
                MathTextParser("path").parse(line)
            except RecursionError:
                raise _error(path, key, f"{shown(line)}: its formula is nested too deeply",
                             "formulas of matplotlib's mathtext between $ signs") from None
            except ValueError as err:
                why = next((s.split(":", 1)[1] for s in str(err).splitlines() if "Exception:" in s), "")
                why = " ".join(why.split())
                raise _error(path, key, f"{shown(line)} is not valid mathtext between its $ signs"
                             + (f" ({why if len(why) <= 80 else why[:77] + '...'})" if why else ""),
                             r"text, with formulas in matplotlib's mathtext between $ signs; \$ for a dollar") from None


def load_all(folder: "str | Path") -> list[FigureSpec]:
    """Every ``*.toml`` in ``folder``, sorted by name, each checked completely."""
    folder = Path(folder)
    if not folder.is_dir():
        raise ParameterError("--cases", f"{folder} is not a folder of case files")
    files = sorted(folder.glob("*.toml"))
    if not files:
        raise ParameterError("--cases", f"no *.toml case files in {folder}")
    return [load(f) for f in files]


def default_folder() -> Path:
    """``./cases`` if there is one, else the case files installed with the package (or
    ``cases/`` beside the source tree)."""
    here = Path(__file__).resolve().parent.parent  # the package folder
    for candidate in (Path.cwd() / "cases", here / "cases", here.parent / "cases"):
        if candidate.is_dir():
            return candidate
    return Path.cwd() / "cases"
