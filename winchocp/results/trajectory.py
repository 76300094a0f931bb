"""The result of a simulation: :class:`Trajectory`."""
from __future__ import annotations

import io
from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from ..errors import ParameterError, unknown_name
from .base import Record, Result, counted, jsonable
from .frozen import ReadOnlyDict, frozen_array

#: The per-point arrays of a :class:`Trajectory` (its other outputs are in ``extra``)
ARRAY_FIELDS = ("t", "x", "v", "S", "omega", "r", "ms", "mb", "a", "taut", "mode")
#: Columns written by :meth:`Trajectory.to_csv`, in order (the ``extra`` outputs follow).
CSV_COLUMNS = ARRAY_FIELDS


@dataclass(frozen=True)
class EventRecord(Record):
    """An event located during simulation: its name, time (s) and state (m, m/s).

    ``t_error`` (s): an estimate of the error of ``t``, the difference to the same event of
    a run at tolerances 100 times tighter (``error_estimate=True``; ``inf`` where that run's
    events differ), or None where no estimate was asked for."""

    name: str
    t: float
    x: float
    v: float
    t_error: float | None = None


@dataclass(frozen=True)
class SolverStats(Record):
    """Integrator work spent on one run.

    ``integrator_calls`` counts every call; ``steps``, ``rhs_evals`` and ``jac_evals``
    (SUNDIALS' counters) are summed over the output-grid integrations of a single run (the
    short event-location integrations add a few per cent and are not read; a batch of runs
    in one mapped call reports none)."""

    integrator_calls: int = 0
    steps: int = 0
    rhs_evals: int = 0
    jac_evals: int = 0
    #: largest ``|alg|`` (N) of the integrator's own interpolated S, before S is recomputed
    #: from the algebraic equation at the output points (0 for CVODES, which has no S)
    interpolated_alg_residual: float = 0.0


@dataclass(frozen=True, eq=False, repr=False)
class Trajectory(Result):
    """A simulated run of one case.

    Arrays share the time grid ``t`` (s), which ends at the terminal event (or ``t_end``):
    wound length ``x`` (m), speed ``v`` (m/s), rope tension ``S`` (N), drum angular
    velocity ``omega`` (rad/s), radius ``r`` (m), hanging and wound rope masses ``ms``,
    ``mb`` (kg), acceleration ``a`` (m/s^2), tension per hanging mass ``taut`` (N/kg) and
    the model ``mode`` index.  ``extra`` holds the case's other outputs (``power``, energy
    terms, ``work`` of the torque, ...).  ``status`` is the name of the terminal event,
    ``t_end``, or ``failed``.  The arrays cannot be written (not even after
    ``flags.writeable = True``, which numpy refuses); ``params``, ``options`` and ``extra``
    are read-only mappings (:class:`~winchocp.results.ReadOnlyDict`; ``dict(tr.params)`` to
    change and pass on).

    Each event point is on the grid once; it closes the stretch before the event, so at a
    mode switch (case 2) or a torque step it holds the values of the mode and torque before
    it (the left limits of S, a, taut, ...).  :meth:`sample` interpolates between the points.
    """

    case: str
    method: str
    params: Mapping[str, Any]
    options: Mapping[str, Any]
    t: np.ndarray
    x: np.ndarray
    v: np.ndarray
    S: np.ndarray
    omega: np.ndarray
    r: np.ndarray
    ms: np.ndarray
    mb: np.ndarray
    a: np.ndarray
    taut: np.ndarray
    mode: np.ndarray
    events: tuple[EventRecord, ...]
    status: str
    message: str
    max_alg_residual: float
    energy_balance_error: float | None
    stats: SolverStats
    rtol: float
    atol: float
    extra: Mapping[str, np.ndarray] = field(default_factory=ReadOnlyDict)
    #: an estimate of the error of ``t_final`` (s), as ``EventRecord.t_error``; None if not asked for
    t_final_error: float | None = None

    @property
    def success(self) -> bool:
        """True unless the integrator failed (``status`` is not ``failed``)."""
        return self.status != "failed"

    def _headline(self) -> list[str]:
        names = ", ".join(e.name for e in self.events)
        return [f"t = {self.t_final:.6g} s ({self.method})",
                counted(len(self.events), "event") + (f" ({names})" if names else ""),
                counted(self.t.size, "point")]

    @property
    def t_final(self) -> float:
        """The last time of the grid (s): the terminal event's, ``t_end``, or the failure's."""
        return float(self.t[-1])

    @property
    def final(self) -> dict[str, float]:
        """The state at the last point: x, v, S, omega, r."""
        return {k: float(getattr(self, k)[-1]) for k in ("x", "v", "S", "omega", "r")}

    def sample(self, name: str, t) -> np.ndarray | float | int:
        """Output ``name`` at times ``t`` (s; an array of any shape, or a number for a scalar
        time), between the output points.

        ``name`` is one of ``x``, ``v``, ``S``, ``omega``, ``r``, ``ms``, ``mb``, ``a``,
        ``taut``, ``mode`` or an ``extra`` output.  ``x`` is the cubic Hermite interpolant
        with ``v`` as its derivative, ``v`` the one with ``a``; the other outputs are
        interpolated linearly and ``mode`` is the mode each stretch was integrated in (an
        int).  At a grid time the grid value, exactly; at a repeated time the later entry
        (the right limit).  Between a mode switch and the next output point the values of
        the new mode: the switching point holds the old mode's values, so there ``v`` is the
        quadratic through both ends with the slope ``a`` of the right end, and the other
        outputs follow the line through the next two points of the new mode.  A torque step
        of a schedule is not marked on the grid: on the stretch after it the interpolation
        joins the two sides (an output that jumps there, ``a``, ``S``, ``taut``, ``power``,
        is off by up to its jump; ``v`` by about the jump of ``a`` times the spacing).

        Raises :class:`~winchocp.ParameterError` for an unknown name or times that are not
        finite or outside ``[t[0], t[-1]]``.
        """
        known = ARRAY_FIELDS[1:] + tuple(sorted(self.extra))
        if not isinstance(name, str) or name not in known:
            raise unknown_name("output of the trajectory", str(name), known)
        ts = np.asarray(t)
        if ts.dtype.kind not in "iuf":  # "1.0" would be taken as a time
            raise ParameterError("t", f"{t!r} is not a time or an array of times",
                                 f"numbers in [{self.t[0]:.6g}, {self.t_final:.6g}] s")
        ts = ts.astype(float)
        if not np.all(np.isfinite(ts)) or np.any(ts < self.t[0]) or np.any(ts > self.t[-1]):
            raise ParameterError("t", "outside the trajectory",
                                 f"finite times in {self.t[0]:.6g} <= t <= {self.t_final:.6g} s")
        values = self.extra[name] if name in self.extra else getattr(self, name)
        kind = {"x": "hermite", "v": "hermite-jump", "mode": "step"}.get(name, "linear")
        out = _interpolate(self.t, self.mode, values, ts.ravel(), kind, {"x": self.v, "v": self.a}.get(name))
        return out[0].item() if ts.shape == () else out.reshape(ts.shape)

    def event(self, name: str) -> EventRecord | None:
        """The first event called ``name``, or None."""
        return next((e for e in self.events if e.name == name), None)

    def report(self) -> dict[str, Any]:
        """The compact summary printed by ``winchocp simulate --json``: ``case``, ``params``,
        ``options``, ``method``, ``status``, ``message``, ``t_final``, ``final``, ``events``,
        ``max_alg_residual``, ``energy_balance_error``, ``stats``, ``t_final_error``."""
        return jsonable({
            "case": self.case, "params": self.params, "options": self.options,
            "method": self.method, "status": self.status, "message": self.message,
            "t_final": self.t_final, "final": self.final,
            "events": [e.to_dict() for e in self.events],
            "max_alg_residual": self.max_alg_residual,
            "energy_balance_error": self.energy_balance_error,
            "stats": self.stats.to_dict(), "t_final_error": self.t_final_error,
        })

    def to_dict(self, trajectory: bool = True) -> dict:
        """Every field as a JSON value, the arrays and ``extra`` included; with
        ``trajectory=False`` the fields of :meth:`report` only."""
        return super().to_dict() if trajectory else self.report()

    def to_json(self, indent: int | None = None, trajectory: bool = True) -> str:
        """:meth:`to_dict` as a JSON string."""
        return super().to_json(indent, trajectory=trajectory)

    def to_csv(self) -> str:
        """The arrays as CSV: a header line of :data:`CSV_COLUMNS` then the sorted ``extra``
        names, one row per output point, every digit (``%.17g``)."""
        extra = sorted(self.extra)
        buf = io.StringIO()
        buf.write(",".join(CSV_COLUMNS + tuple(extra)) + "\n")
        cols = [getattr(self, c) for c in CSV_COLUMNS] + [self.extra[k] for k in extra]
        np.savetxt(buf, np.column_stack(cols), delimiter=",", fmt="%.17g")  # every digit, as in the JSON
        return buf.getvalue()

    def summary(self) -> str:
        """A few human-readable lines."""
        f = self.final
        lines = [
            f"case {self.case} ({self.method}): {self.status} at t = {self.t_final:.6g} s",
            f"  {self.message}",
            f"  final x = {f['x']:.6g} m, v = {f['v']:.6g} m/s, S = {f['S']:.6g} N, "
            f"omega = {f['omega']:.6g} rad/s, r = {f['r']:.6g} m",
        ]
        for e in self.events:
            lines.append(f"  event {e.name:15s} t = {e.t:.9g} s  x = {e.x:.6g} m  v = {e.v:.6g} m/s")
        lines.append(f"  max |alg residual| = {self.max_alg_residual:.2e} N")
        if self.energy_balance_error is not None:
            lines.append(f"  energy balance error = {self.energy_balance_error:.2e} J")
        return "\n".join(lines)


def _interpolate(t: np.ndarray, mode: np.ndarray, y: np.ndarray, ts: np.ndarray,
                 kind: str, dy: np.ndarray | None = None) -> np.ndarray:
    """``y``, given on the grid ``t``, at the times ``ts`` (inside ``[t[0], t[-1]]``).

    ``kind``: ``hermite`` (cubic, derivative ``dy``, continuous: x with v), ``hermite-jump``
    (cubic, derivative ``dy`` that jumps at a mode switch: v with a), ``linear``, or
    ``step`` (the value at the right end of each stretch: the mode).  See
    :meth:`Trajectory.sample` for the stretch after a mode switch.
    """
    idx = np.searchsorted(t, ts, side="right") - 1   # the last grid time <= ts
    out = y[idx].copy()                              # the grid values at the grid times
    off = np.flatnonzero(t[idx] != ts)
    if off.size == 0:
        return out
    k = idx[off]                                     # ts in (t[k], t[k+1]), t[k+1] > t[k]
    h = t[k + 1] - t[k]
    s = (ts[off] - t[k]) / h
    y0, y1 = y[k], y[k + 1]
    if kind == "step":
        out[off] = y1
        return out
    if kind == "linear":
        out[off] = y0 + s * (y1 - y0)
    else:
        m0, m1 = h * dy[k], h * dy[k + 1]
        out[off] = ((1 + 2 * s) * (1 - s) ** 2 * y0 + s * (1 - s) ** 2 * m0
                    + s * s * (3 - 2 * s) * y1 + s * s * (s - 1) * m1)
    if kind == "hermite":
        return out
    # t[k] closes the stretch of the old mode: its derivative (v) or value (the others)
    # belongs to that mode, so the stretch uses the new mode's data on its right only
    switch = np.flatnonzero(mode[k] != mode[k + 1])
    if switch.size == 0:
        return out
    k, s, h, y0, y1 = k[switch], s[switch], h[switch], y0[switch], y1[switch]
    if kind == "hermite-jump":                       # the quadratic through y0, y1 with slope dy[k+1] at y1
        q, m1 = s - 1, h * dy[k + 1]
        out[off[switch]] = y1 + q * m1 + q * q * (y0 - y1 + m1)
        return out
    # the line through the next two points of the new mode, else its first value
    nxt = np.minimum(k + 2, t.size - 1)
    line = (nxt > k + 1) & (mode[nxt] == mode[k + 1])
    rate = np.where(line, (y[nxt] - y1) / np.where(line, t[nxt] - t[k + 1], 1.0), 0.0)
    out[off[switch]] = y1 + (s - 1) * h * rate
    return out


def pack_trajectories(trajectories: list[Trajectory]) -> tuple:
    """Many Trajectories as a few concatenated arrays plus per-run metadata: what a worker
    process sends back (pickling ~15 small arrays per run costs more than the run)."""
    sizes = [tr.t.size for tr in trajectories]
    arrays = {k: np.concatenate([getattr(tr, k) for tr in trajectories]) for k in ARRAY_FIELDS} if sizes else {}
    keys = sorted({k for tr in trajectories for k in tr.extra})
    extra = {k: np.concatenate([tr.extra.get(k, np.full(tr.t.size, np.nan)) for tr in trajectories])
             for k in keys}
    meta = [(tr.case, tr.method, tr.params, tr.options, tr.events, tr.status, tr.message,
             tr.max_alg_residual, tr.energy_balance_error, tr.stats, tr.rtol, tr.atol, tuple(tr.extra))
            for tr in trajectories]
    return sizes, arrays, extra, meta


def unpack_trajectories(packed: tuple) -> list[Trajectory]:
    """The inverse of :func:`pack_trajectories`: each concatenated array is frozen once
    (:func:`~winchocp.results.frozen.frozen_array`: one copy), and the arrays of the runs
    are views of it."""
    sizes, arrays, extra, meta = packed
    arrays = {k: frozen_array(v) for k, v in arrays.items()}
    extra = {k: frozen_array(v) for k, v in extra.items()}
    out, start = [], 0
    for size, (case, method, params, options, events, status, message, alg, energy, stats,
               rtol, atol, names) in zip(sizes, meta):
        sl = slice(start, start + size)
        start += size
        out.append(Trajectory(case=case, method=method, params=params, options=options,
                              **{k: arrays[k][sl] for k in ARRAY_FIELDS}, events=events,
                              status=status, message=message, max_alg_residual=alg,
                              energy_balance_error=energy, stats=stats, rtol=rtol, atol=atol,
                              extra={k: extra[k][sl] for k in names}))
    return out

