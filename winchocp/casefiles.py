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

from .errors import ParameterError

_TOP_KEYS = {"figure", "title", "caption", "case", "kind", "x", "y", "ylabel", "styles", "t_end",
             "method", "runs", "objective", "params", "intervals", "degree"}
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
    if kind not in ("simulate", "optimize"):
        raise ParameterError(f"{path}: kind", f"{kind!r} is not known", "simulate or optimize")
    if kind == "simulate" and not runs:
        raise ParameterError(str(path), "a simulate figure needs at least one [[runs]] table")
    y = data.get("y", ["x"])
    y = tuple([y] if isinstance(y, str) else y)
    x = str(data.get("x", "t"))
    if kind == "simulate":
        _check_runs(path, str(data["case"]), runs, (x,) + y)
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
    from .models import get_model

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
    here = Path(__file__).resolve().parent
    for candidate in (Path.cwd() / "cases", here / "cases", here.parent / "cases"):
        if candidate.is_dir():
            return candidate
    return Path.cwd() / "cases"
