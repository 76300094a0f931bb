"""Case files: one TOML file per figure in ``cases/``.

A file names the case, the runs (label, parameters and options, line style) and what is
plotted.  ``kind = "simulate"`` (default) simulates every run; ``kind = "optimize"`` solves
one optimal-control problem and plots its profile.
"""
from __future__ import annotations

import tomllib
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from ..errors import InfeasibleError, ParameterError

_COMMON_KEYS = {"figure", "title", "caption", "case", "kind"}
#: the keys each kind of file uses (a key of the other kind would be silently ignored)
_KIND_KEYS = {"simulate": _COMMON_KEYS | {"x", "y", "ylabel", "styles", "t_end", "method", "runs"},
              "optimize": _COMMON_KEYS | {"objective", "params", "intervals", "degree"}}
_TOP_KEYS = set().union(*_KIND_KEYS.values())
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
    """Read and check one case file; unknown keys are errors that name the file."""
    path = Path(path)
    try:
        data: dict[str, Any] = tomllib.loads(path.read_text())
    except tomllib.TOMLDecodeError as err:
        raise ParameterError(str(path), f"not valid TOML: {err}") from None
    unknown = set(data) - _TOP_KEYS
    if unknown:
        raise ParameterError(str(path), f"unknown key(s) {sorted(unknown)}", ", ".join(sorted(_TOP_KEYS)))
    for key in ("figure", "title", "case"):
        if key not in data:
            raise ParameterError(str(path), f"missing key '{key}'")
    runs = []
    for i, run in enumerate(data.get("runs", [])):
        bad = set(run) - _RUN_KEYS
        if bad:
            raise ParameterError(f"{path}: runs[{i}]", f"unknown key(s) {sorted(bad)}", ", ".join(sorted(_RUN_KEYS)))
        runs.append(RunSpec(str(run.get("label", f"run {i + 1}")), dict(run.get("params", {})),
                            str(run.get("style", "-"))))
    kind = data.get("kind", "simulate")
    if kind not in _KIND_KEYS:
        raise ParameterError(f"{path}: kind", f"{kind!r} is not known", "simulate or optimize")
    misplaced = set(data) - _KIND_KEYS[kind]
    if misplaced:
        raise ParameterError(str(path), f"key(s) {sorted(misplaced)} do not apply to a {kind} figure",
                             ", ".join(sorted(_KIND_KEYS[kind])))
    if kind == "simulate" and not runs:
        raise ParameterError(str(path), "a simulate figure needs at least one [[runs]] table")
    y = data.get("y", ["x"])
    y = tuple([y] if isinstance(y, str) else y)
    x = str(data.get("x", "t"))
    if kind == "simulate":
        _check_runs(path, str(data["case"]), runs, (x,) + y)
        _check_settings(path, data)
    else:
        _check_optimize(path, data)
    return FigureSpec(
        path=path, figure=str(data["figure"]), title=str(data["title"]), case=str(data["case"]),
        kind=kind, caption=str(data.get("caption", "")), x=x, y=y, ylabel=str(data.get("ylabel", "")),
        styles=tuple(data.get("styles", ("--", "-"))), t_end=data.get("t_end"),
        method=str(data.get("method", "idas")), runs=tuple(runs),
        objective=str(data.get("objective", "time")), params=dict(data.get("params", {})),
        intervals=data.get("intervals"), degree=data.get("degree"),
    )


#: quantities of every simulated run besides the model's outputs
_RUN_SERIES = ("t", "x", "v", "mode", "work")


def _check_runs(path: Path, case: str, runs: list, plotted: tuple) -> None:
    """The case, every run's parameters and the plotted quantities, checked before any work;
    errors name the file."""
    from ..models import get_model

    try:
        model = get_model(case)
    except ParameterError as err:
        raise ParameterError(f"{path}: case", err.message, err.allowed) from None
    for i, run in enumerate(runs):
        try:
            _, options = model.resolve(run.params)
        except ParameterError as err:
            raise ParameterError(f"{path}: runs[{i}].params.{err.name}", err.message, err.allowed) from None
        known = _RUN_SERIES + model.dae(options).output_names
        for name in plotted:
            if not isinstance(name, str) or name not in known:
                raise ParameterError(f"{path}: x/y", f"{name!r} is not a quantity of a {case} run",
                                     ", ".join(known))


def _check_settings(path: Path, data: dict) -> None:
    """The integrator and span of a simulate figure, checked at load (errors name the file)."""
    from .. import checks
    from ..numerics import METHODS, get_method

    method = data.get("method", "idas")
    try:
        if not isinstance(method, str):  # a case file names its method
            raise ParameterError("method", f"{method!r} is not a method name", " or ".join(METHODS))
        get_method(method)
    except ParameterError as err:
        raise ParameterError(f"{path}: method", err.message, err.allowed) from None
    if data.get("t_end") is not None:
        try:
            checks.number("t_end", data["t_end"], 0.0, float("inf"), low_open=True, high_open=True)
        except ParameterError as err:
            raise ParameterError(f"{path}: t_end", err.message, "a finite number > 0 (s)") from None


def _check_optimize(path: Path, data: dict) -> None:
    """The objective, mesh and parameters of an optimize figure, checked as optimize() checks
    them, before any work (a misspelt ``Mmaxx`` was silently ignored)."""
    from .. import checks
    from ..ocp import check_request
    from ..ocp import MAX_FIRST_INTERVALS

    try:
        for name, low, high in (("intervals", 2, MAX_FIRST_INTERVALS), ("degree", 1, 9)):
            if data.get(name) is not None:
                checks.integer(name, data[name], low, high)
        check_request(str(data["case"]), str(data.get("objective", "time")).lower(), dict(data.get("params", {})))
    except ParameterError as err:
        raise ParameterError(f"{path}: {err.name}", err.message, err.allowed) from None
    except InfeasibleError as err:
        raise InfeasibleError(f"{path}: {err.name}", err.message) from None


def load_all(folder: "str | Path") -> list[FigureSpec]:
    """Every ``*.toml`` in ``folder``, sorted by name."""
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
