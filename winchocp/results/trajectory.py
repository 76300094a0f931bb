"""The result of a simulation: :class:`Trajectory`."""
from __future__ import annotations

import io
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from .base import ResultMixin, jsonable

#: The per-point arrays of a :class:`Trajectory` (its other outputs are in ``extra``)
ARRAY_FIELDS = ("t", "x", "v", "S", "omega", "r", "ms", "mb", "a", "taut", "mode")
#: Columns written by :meth:`Trajectory.to_csv`, in order (the ``extra`` outputs follow).
CSV_COLUMNS = ARRAY_FIELDS


@dataclass(frozen=True)
class EventRecord(ResultMixin):
    """An event located during simulation: its name, time (s) and state (m, m/s)."""

    name: str
    t: float
    x: float
    v: float


@dataclass(frozen=True)
class SolverStats(ResultMixin):
    """Integrator work spent on one run.

    ``integrator_calls`` counts every call; ``steps``, ``rhs_evals`` and ``jac_evals``
    (SUNDIALS' counters) are summed over the output-grid integrations of a single run (the
    short event-location integrations add a few per cent and are not read; a batch of runs
    in one mapped call reports none)."""

    integrator_calls: int = 0
    steps: int = 0
    rhs_evals: int = 0
    jac_evals: int = 0
    #: largest |alg| (N) of the integrator's own interpolated S, before S is recomputed
    #: from the algebraic equation at the output points (0 for CVODES, which has no S)
    interpolated_alg_residual: float = 0.0


@dataclass(frozen=True, eq=False)
class Trajectory(ResultMixin):
    """A simulated run of one case.

    Arrays share the time grid ``t`` (s), which ends at the terminal event (or ``t_end``):
    wound length ``x`` (m), speed ``v`` (m/s), rope tension ``S`` (N), drum angular
    velocity ``omega`` (rad/s), radius ``r`` (m), hanging and wound rope masses ``ms``,
    ``mb`` (kg), acceleration ``a`` (m/s^2), tension per hanging mass ``taut`` (N/kg) and
    the model ``mode`` index.  ``extra`` holds the case's other outputs (``power``, energy
    terms, ``work`` of the torque, ...).  ``status`` is the name of the terminal event,
    ``t_end``, or ``failed``.
    """

    case: str
    method: str
    params: dict
    options: dict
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
    extra: dict = field(default_factory=dict)

    @property
    def success(self) -> bool:
        """True unless the integrator failed."""
        return self.status != "failed"

    @property
    def t_final(self) -> float:
        return float(self.t[-1])

    @property
    def final(self) -> dict[str, float]:
        """The state at the last point: x, v, S, omega, r."""
        return {k: float(getattr(self, k)[-1]) for k in ("x", "v", "S", "omega", "r")}

    def event(self, name: str) -> EventRecord | None:
        """The first event called ``name``, or None."""
        return next((e for e in self.events if e.name == name), None)

    def report(self) -> dict[str, Any]:
        """The compact summary printed by ``winchocp simulate --json``."""
        return jsonable({
            "case": self.case, "params": self.params, "options": self.options,
            "method": self.method, "status": self.status, "message": self.message,
            "t_final": self.t_final, "final": self.final,
            "events": [e.to_dict() for e in self.events],
            "max_alg_residual": self.max_alg_residual,
            "energy_balance_error": self.energy_balance_error,
            "stats": self.stats.to_dict(),
        })

    def to_csv(self) -> str:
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
    """The inverse of :func:`pack_trajectories` (arrays are views of the shared buffers)."""
    sizes, arrays, extra, meta = packed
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

