"""Outcome maps: constant-torque runs on a grid of two parameters, each cell classified by
how its run ends (:func:`outcome_map`).

The cells are simulated in chunks of :data:`CHUNK_CELLS` through
:func:`winchocp.simulate_many` (``keep="summary"``), each chunk reduced to outcome codes,
times to wind and messages before the next starts, so that memory grows with the grid, not
with what a run holds.  The outcomes are read from the model's DAE: one per terminal event
(``fully_wound``, ``rope_unwound``, ``slack``, and a model's own), then :data:`STALLED`
(the run reached t_end) and :data:`FAILED`.  With a ``checkpoint`` folder every finished
chunk is kept (:mod:`winchocp.studies.checkpoint`) and a later call with the same settings
simulates only the chunks that are missing.
"""
from __future__ import annotations

import math
import sys
import time
from dataclasses import dataclass
from typing import Any, Callable, Mapping

import numpy as np

from .. import checks, interrupts
from ..errors import ParameterError, unknown_name
from ..models import get_model
from ..numerics import get_method
from ..results import OutcomeMap
from ..simulation import simulate_many
from ..thresholds import sweep, threshold_inputs
from .checkpoint import Checkpoint

#: most cells of a map (nx * ny): a million runs take about 20 minutes at 800 runs/s, and
#: the map holds about 150 bytes a cell (its message the most)
MAX_CELLS = 1_000_000
#: cells per chunk: simulated in one call of simulate_many, kept in a checkpoint as one file
CHUNK_CELLS = 1_000
#: the terminal event whose time is the time to wind
GOAL = "fully_wound"
#: the outcome of a run that reaches t_end, and the run status behind it
STALLED, T_END = "stalled", "t_end"
FAILED = "failed"
#: the torque: with it as an axis, the map carries the threshold curve along the other
TORQUE = "M"
_DESCRIPTIONS = {STALLED: "t_end reached without winding the rope: stalled, oscillating, or still short of l",
                 FAILED: "the run failed (its message says where and why)"}


@dataclass(frozen=True)
class Axis:
    """One axis of a map: ``n`` values of the parameter ``name`` from ``lo`` to ``hi``."""

    name: str
    lo: float
    hi: float
    n: int
    unit: str

    @property
    def values(self) -> np.ndarray:
        return np.linspace(self.lo, self.hi, self.n)

    @property
    def spec(self) -> list:
        """``[name, lo, hi, n]`` (JSON values)."""
        return [self.name, self.lo, self.hi, self.n]


def grid_axis(model, which: str, spec) -> Axis:
    """``spec = (name, lo, hi, n)`` checked as axis ``which`` (``x`` or ``y``) of a map of
    ``model``; ParameterError named ``which`` for anything a map cannot take."""
    try:
        name, lo, hi, n = spec
    except (TypeError, ValueError):
        raise ParameterError(which, f"{checks.shown(spec)} is not (name, lo, hi, n)",
                             "a tuple (name, lo, hi, n), e.g. ('M', 40, 80, 41)") from None
    numeric = ", ".join(model.parameter_map)
    if not isinstance(name, str):
        raise ParameterError(which, f"{checks.shown(name)} is not a parameter name", numeric)
    if name in model.option_map:
        raise ParameterError(which, f"{name!r} is an option, not a numeric parameter", numeric)
    if name not in model.parameter_map:
        err = unknown_name(f"parameter of case {model.name}", name, model.parameter_map)
        raise ParameterError(which, f"{name!r}: {err.message}", err.allowed)
    allowed = f"N >= 2 values of {name} (at most {MAX_CELLS:,} cells in all)"
    n = checks.integer(which, n, -sys.maxsize, allowed=allowed)  # an integer; its range below
    if not 2 <= n <= MAX_CELLS // 2:
        raise ParameterError(which, f"{name} with N = {n:,} values: a map needs at least 2 on each axis, and at "
                             f"most {MAX_CELLS:,} cells", allowed)
    ends = [checks.as_float(v) for v in (lo, hi)]
    if None in ends or not all(map(math.isfinite, ends)):
        raise ParameterError(which, f"{name} from {checks.shown(lo)} to {checks.shown(hi)}: the ends are not "
                             "finite numbers", f"finite LO < HI in {model.parameter_map[name].allowed}")
    lo, hi = ends
    if not lo < hi:
        raise ParameterError(which, f"{name} from {lo:g} to {hi:g}: LO is not below HI", "LO < HI")
    parameter = model.parameter_map[name]
    for end, v in (("LO", lo), ("HI", hi)):
        try:
            parameter.check(v)
        except ParameterError:
            raise ParameterError(which, f"{name} from {lo:g} to {hi:g}: {end} = {v:g} is outside the valid "
                                 f"range of {name}", f"LO and HI in {parameter.allowed}") from None
    return Axis(name, lo, hi, n, parameter.unit)


def _check_grid(model, params: dict, xa: Axis, ya: Axis) -> tuple[dict, dict]:
    """The values and options of the parameters off the axes; ParameterError unless every
    cell on the edges of the grid is a valid parameter set (the relations between the
    parameters, such as x0 <= l, are linear: valid on the edges, valid inside)."""
    if xa.name == ya.name:
        raise ParameterError("y", f"{ya.name} is the x axis too; a map needs two different parameters",
                             f"a parameter of case {model.name} other than {xa.name}")
    for which, a in (("x", xa), ("y", ya)):
        if a.name in params:
            raise ParameterError("params", f"{a.name} is the {which} axis; it cannot also be set",
                                 f"the parameters and options of case {model.name} other than {xa.name} and {ya.name}")
    if xa.n * ya.n > MAX_CELLS:
        raise ParameterError("grid", f"{xa.n} x {ya.n} = {xa.n * ya.n:,} cells, more than a map takes "
                             f"(MAX_CELLS = {MAX_CELLS:,})", f"nx * ny <= {MAX_CELLS:,}")
    values, options = model.resolve(params)
    xs, ys = xa.values, ya.values
    edges = [(u, v) for u in xs for v in (ys[0], ys[-1])] + [(u, v) for v in ys[1:-1] for u in (xs[0], xs[-1])]
    for u, v in edges:
        try:
            model.resolve({**params, xa.name: u, ya.name: v})
        except ParameterError as err:
            name = {xa.name: "x", ya.name: "y"}.get(err.name, err.name)
            raise ParameterError(name, f"at the cell {xa.name} = {u:g}, {ya.name} = {v:g}: {err.message}",
                                 err.allowed) from None
    return {k: v for k, v in values.items() if k not in (xa.name, ya.name)}, options


def outcome_labels(model, options: Mapping[str, Any]) -> tuple[tuple, tuple, tuple]:
    """(labels, run statuses, descriptions) of the outcomes of a map of ``model``: one per
    terminal event of its DAE for ``options``, then :data:`STALLED` and :data:`FAILED`."""
    terminal = [e for e in model.dae(options).events if e.action == "terminal"]
    labels = tuple(e.name for e in terminal) + (STALLED, FAILED)
    statuses = tuple(e.name for e in terminal) + (T_END, FAILED)
    descriptions = tuple(e.description for e in terminal) + (_DESCRIPTIONS[STALLED], _DESCRIPTIONS[FAILED])
    return labels, statuses, descriptions


def _classified(summaries: list, code_of: dict, failed: int) -> tuple[list, list, list]:
    """Outcome codes, times to wind (s, NaN unless fully wound) and messages of the runs."""
    codes, t_wind, messages = [], [], []
    for s in summaries:
        code, message = code_of.get(s.status), s.message
        if code is None:  # a status the model does not declare: reported, never dropped
            code, message = failed, f"status {s.status!r}: {message}"
        codes.append(code)
        t_wind.append(s.t_final if s.status == GOAL else math.nan)
        messages.append(message)
    return codes, t_wind, messages


@dataclass
class _Plan:
    """What one map computes: the grid, the settings of its runs, the curve's values."""

    model: Any
    params: dict  # as given
    values: dict  # the values of the parameters off the axes
    options: dict
    x: Axis
    y: Axis
    settings: dict
    labels: tuple
    statuses: tuple
    descriptions: tuple
    chunk_size: int
    curve_axis: Axis | None
    curve_ok: list
    curve_errors: dict
    note: str

    @property
    def cells(self) -> int:
        return self.x.n * self.y.n

    @property
    def total(self) -> int:
        """The work counted by ``progress``: the cells, then the values of the curve."""
        return self.cells + len(self.curve_ok)


def _curve_plan(model, params: dict, xa: Axis, ya: Axis, curve: bool) -> tuple:
    """(axis of the curve, indices of its values with a threshold problem, errors of the
    others by index, note): the curve is M*(other axis), with ``M`` an axis."""
    if not curve or TORQUE not in (xa.name, ya.name):
        return None, [], {}, ""
    other = ya if xa.name == TORQUE else xa
    ok, errors = [], {}
    for i, v in enumerate(other.values):
        try:
            threshold_inputs(model, {**params, other.name: v})
            ok.append(i)
        except ParameterError as err:  # no threshold problem at this value (x0 = l, say)
            errors[i] = " ".join(str(err).split())
    note = "" if ok else f"no threshold curve: {next(iter(errors.values()))}"
    return other, ok, errors, note


def _plan(case, x, y, params, method, rtol, atol, t_end, executor, chunk_size, curve) -> _Plan:
    """Every argument of :func:`outcome_map` checked, before any run."""
    model = get_model(case)
    params = checks.mapping("params", params, "{'gr': 0.02}")
    xa, ya = grid_axis(model, "x", x), grid_axis(model, "y", y)
    values, options = _check_grid(model, params, xa, ya)
    chunk_size = checks.integer("chunk_size", chunk_size, 1, MAX_CELLS)
    curve = checks.flag("curve", curve)
    if t_end is None:
        t_end = model.t_end
    # the simulation settings checked by simulate_many itself, on an empty batch
    simulate_many(model, [], method=method, rtol=rtol, atol=atol, t_end=t_end, keep="summary",
                  **({} if executor is None else {"executor": executor}))
    settings = {"method": get_method(method), "rtol": float(rtol), "atol": float(atol), "t_end": float(t_end)}
    labels, statuses, descriptions = outcome_labels(model, options)
    curve_axis, ok, errors, note = _curve_plan(model, params, xa, ya, curve)
    return _Plan(model, params, values, options, xa, ya, settings, labels, statuses, descriptions, chunk_size, curve_axis, ok,
                 errors, note)


def _manifest(plan: _Plan) -> dict:
    """Every setting that changes a cell, as JSON values (what a checkpoint must match)."""
    s = plan.settings
    return {"case": plan.model.name, "x": plan.x.spec, "y": plan.y.spec, "params": plan.values,
            "options": plan.options,
            "method": s["method"].name, "rtol": s["rtol"], "atol": s["atol"], "t_end": s["t_end"],
            "chunk_size": plan.chunk_size, "labels": list(plan.labels), "curve": plan.curve_axis is not None}


# -- public API -----------------------------------------------------------------------------
@interrupts.surfaced
def outcome_map(case, x, y, params: Mapping[str, Any] | None = None, *, method="idas", rtol: float = 1e-10,
                atol: float = 1e-12, t_end: float | None = None, executor=None,
                progress: Callable[[int, int], Any] | None = None, checkpoint=None,
                chunk_size: int = CHUNK_CELLS, curve: bool = True) -> OutcomeMap:
    """How constant-torque runs of ``case`` end on a grid of two parameters.

    ``x`` and ``y`` are ``(name, lo, hi, n)``: ``n`` >= 2 values of a numeric parameter of
    the case from ``lo`` to ``hi`` (``lo < hi``, both in the parameter's valid range; the two
    names differ), nx * ny at most :data:`MAX_CELLS` = 1,000,000 cells.  ``params`` sets the
    other parameters and options (not the axes; missing ones take the paper's data).  Each
    cell is one run from the case's initial state with the constant torque ``M`` (an axis,
    or set in ``params``) until a terminal event or ``t_end`` (s, default per case), through
    :func:`winchocp.simulate_many` with ``method``, ``rtol`` and ``atol`` as there.  Its
    outcome: the terminal event that ended it (``fully_wound``, ``rope_unwound``, ``slack``,
    or an event of the model's own), :data:`STALLED` when it reached ``t_end`` (it stalled,
    oscillates about a stall, or winds too slowly), or ``failed``; its time to wind is the
    time of ``fully_wound`` (NaN otherwise).

    With ``M`` as an axis (and ``curve``), the threshold torque M* is computed along the
    other axis (:func:`winchocp.sweep`): the boundary of the fully wound cells.  Where no
    threshold problem exists (``v0`` != 0, ``x0`` = l, ``v0`` as the other axis) the curve
    is left out, and ``note`` of the result says why.

    ``executor``, a ``concurrent.futures.Executor``, is passed on to simulate_many.
    ``progress(done, total)`` is called as runs finish and once each chunk is done: ``done``
    counts cells and then the values of the threshold curve, ``total`` both.  ``checkpoint``,
    a folder, keeps every finished chunk of ``chunk_size`` cells
    (:mod:`winchocp.studies.checkpoint`): a call with the same settings and the same folder
    simulates only the missing chunks, with the same result; a folder holding another map
    is refused.  Bad input raises :class:`~winchocp.errors.ParameterError` naming it
    (``x``, ``y``, ``params``, ``grid``, ``checkpoint``, or the setting) before any run.
    Returns an :class:`~winchocp.results.OutcomeMap`.
    """
    started = time.perf_counter()
    if progress is not None and not callable(progress):
        raise ParameterError("progress", f"{type(progress).__name__} is not callable",
                             "a callable progress(done, total) or None")
    plan = _plan(case, x, y, params, method, rtol, atol, t_end, executor, chunk_size, curve)
    store = None if checkpoint is None else Checkpoint.open(checkpoint, _manifest(plan))
    outcome, t_wind, messages = _cells(plan, executor, progress, store)
    threshold, note = _curve(plan, progress, store)
    return _result(plan, outcome, t_wind, messages, threshold, note, time.perf_counter() - started)


def _within(progress, base: int, size: int, total: int):
    """simulate_many's ``progress`` for a chunk of ``size`` cells after ``base`` done: passed
    on, except at the chunk's end, reported once the chunk is kept."""
    if progress is None:
        return None

    def forward(done: int, _: int) -> None:
        if done < size:
            progress(base + done, total)
    return forward


def _cells(plan: _Plan, executor, progress, store: Checkpoint | None) -> tuple:
    """Outcome codes, times to wind and messages of every cell, (ny, nx) each: chunks kept
    in ``store`` read back, the others simulated (and kept)."""
    n, size = plan.cells, plan.chunk_size
    xs, ys = np.tile(plan.x.values, plan.y.n), np.repeat(plan.y.values, plan.x.n)
    outcome, t_wind, messages = np.empty(n, np.int8), np.empty(n), np.empty(n, dtype=object)
    code_of = {status: k for k, status in enumerate(plan.statuses)}
    failed = plan.labels.index(FAILED)
    extra = {} if executor is None else {"executor": executor}
    todo, done = [], 0
    for k, start in enumerate(range(0, n, size)):
        stop = min(start + size, n)
        kept = None if store is None else store.chunk(k, stop - start)
        if kept is None:
            todo.append((k, start, stop))
        else:
            outcome[start:stop], t_wind[start:stop], messages[start:stop] = kept
            done += stop - start
    if done and progress is not None:
        progress(done, plan.total)
    for k, start, stop in todo:
        sets = [{**plan.params, plan.x.name: float(xs[i]), plan.y.name: float(ys[i])} for i in range(start, stop)]
        summaries = simulate_many(plan.model, sets, keep="summary", progress=_within(progress, done, stop - start,
                                                                                     plan.total),
                                  **plan.settings, **extra)
        codes, tw, msgs = _classified(summaries, code_of, failed)
        outcome[start:stop], t_wind[start:stop], messages[start:stop] = codes, tw, msgs
        if store is not None:
            store.save_chunk(k, codes, tw, msgs)
        done += stop - start
        if progress is not None:
            progress(done, plan.total)
    shape = (plan.y.n, plan.x.n)
    return outcome.reshape(shape), t_wind.reshape(shape), messages.reshape(shape)


def _curve(plan: _Plan, progress, store: Checkpoint | None) -> tuple[dict | None, str]:
    """The threshold curve along the other axis (kept in ``store``, or solved), and a note."""
    a = plan.curve_axis
    if a is None or not plan.curve_ok:
        return None, plan.note
    kept = None if store is None else store.curve(a.n)
    if kept is not None:
        if progress is not None:
            progress(plan.total, plan.total)
        return kept, plan.note
    threshold, error = np.full(a.n, math.nan), [plan.curve_errors.get(i, "") for i in range(a.n)]
    step = None if progress is None else (lambda i, n, row: progress(plan.cells + i, plan.total))
    try:
        rows = sweep(plan.model, a.name, a.values[plan.curve_ok], plan.params, progress=step)
    except ParameterError as err:  # the axis is no parameter a threshold can follow (v0)
        return None, f"no threshold curve: {' '.join(str(err).split())}"
    for i, row in zip(plan.curve_ok, rows):
        threshold[i], error[i] = row["threshold"], row["error"]
    kept = {"param": a.name, "values": a.values, "threshold": threshold, "error": error}
    if store is not None:
        store.save_curve(kept)
    return kept, plan.note


def _result(plan: _Plan, outcome, t_wind, messages, curve, note: str, elapsed: float) -> OutcomeMap:
    counts = {label: int(np.count_nonzero(outcome == k)) for k, label in enumerate(plan.labels)}
    failed = counts[FAILED]
    message = f"{failed:,} of {plan.cells:,} cells failed (see their messages)" if failed else ""
    s = plan.settings
    return OutcomeMap(case=plan.model.name, params=plan.values, options=plan.options, method=s["method"].name,
                      x_name=plan.x.name, x_unit=plan.x.unit, x=plan.x.values, y_name=plan.y.name,
                      y_unit=plan.y.unit, y=plan.y.values, labels=plan.labels, descriptions=plan.descriptions,
                      statuses=plan.statuses, outcome=outcome, t_wind=t_wind, messages=messages, counts=counts,
                      threshold=curve, note=note, status="failed_cells" if failed else "complete",
                      message=message, t_end=s["t_end"], rtol=s["rtol"], atol=s["atol"], elapsed=elapsed)
