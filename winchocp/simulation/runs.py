"""A run of :func:`~winchocp.simulation.driver.simulate_many` while it advances, and the
:class:`~winchocp.results.Trajectory` (or :class:`~winchocp.results.RunSummary`) it ends as."""
from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from ..models import DAE
from ..numerics import Method
from ..results import ARRAY_FIELDS, RunSummary, SolverStats, Trajectory
from .integrators import pointwise


@dataclass
class Run:
    """Mutable state of one run while it advances."""

    values: dict
    options: dict
    breaks: np.ndarray  # M = torques[i] on [breaks[i], breaks[i+1]), the last one held
    torques: np.ndarray
    t_end: float
    x: np.ndarray
    mode: int
    t: float = 0.0
    work: float = 0.0
    started: bool = False
    target: float = 0.0
    max_span: float = math.inf
    just_fired: set = field(default_factory=set)
    status: str | None = None
    message: str = ""
    pieces: list = field(default_factory=list)  # (t, X, W, p, Z) of stored output points
    events: list = field(default_factory=list)
    stats: dict = field(default_factory=lambda: dict(integrator_calls=0, steps=0, rhs_evals=0, jac_evals=0))
    schedule: bool = False  # the torque comes from a schedule, not from M
    #: the stacked engine's prediction of where the run's stretch stops: (end of the scout
    #: interval with the stop, the scout's x and v there, its work over the interval)
    ahead: tuple | None = None
    unscouted: bool = False  # go on without a prediction for one stretch
    p_kept: tuple | None = None  # ((torque segment, mode), parameter vector)

    def p(self, model) -> list[float]:
        """The DAE parameter vector at the run's time: its torque segment and mode (kept
        until either changes; the list is shared, not to be changed)."""
        seg = min(int(np.searchsorted(self.breaks, self.t, side="right") - 1), len(self.torques) - 1)
        if self.p_kept is None or self.p_kept[0] != (seg, self.mode):
            vals = dict(self.values, M=float(self.torques[seg]))
            self.p_kept = ((seg, self.mode), model.p_vector(vals, self.mode))
        return self.p_kept[1]

    def span(self, stretch: float) -> float:
        """Length of the next stretch: ``stretch``, or the time the run has lasted if longer
        (a long run costs stretches in proportion to log(t_end), not t_end, and its grid
        stays dense relative to its length), cut at the next torque break and at t_end."""
        while True:
            seg = int(np.searchsorted(self.breaks, self.t, side="right") - 1)
            nxt = self.breaks[seg + 1] if seg + 1 < len(self.breaks) - 1 else self.t_end
            end = min(self.t + min(max(stretch, self.t), self.max_span), nxt, self.t_end)
            if end < self.t_end and end - self.t < 1e-12 * max(1.0, abs(end)):
                self.t = end  # within round-off of a torque break: land on it exactly
                continue
            self.target = end
            return end - self.t

    def keep(self, t, X, W, p, Z=None) -> None:
        """Store output points with the parameter vector ``p`` they were integrated with;
        ``Z`` is the integrator's own S at them (None where it has none)."""
        t = np.atleast_1d(t)
        self.pieces.append((t, np.reshape(X, (2, -1)), np.atleast_1d(W), p,
                            None if Z is None else np.broadcast_to(Z, t.shape)))


def assemble(model, dae: DAE, runs: list[Run], method: Method, rtol: float, atol: float,
             summary: bool = False) -> list[Trajectory] | list[RunSummary]:
    """Turn finished runs into Trajectories (with ``summary``: into RunSummaries, the same
    fields without the arrays); the outputs of all runs in one evaluation.

    S at the output points comes from the algebraic equation at the integrated state, as DAE
    codes do at output times (IDAS's interpolated S is consistent only to about ``rtol |S|``;
    how far it was is kept in ``stats.interpolated_alg_residual``).
    """
    pieces = [pc for r in runs for pc in r.pieces]
    sizes = [sum(pc[0].size for pc in r.pieces) for r in runs]
    t = np.concatenate([pc[0] for pc in pieces])
    X = np.concatenate([pc[1] for pc in pieces], axis=1)
    W = np.concatenate([pc[2] for pc in pieces])
    P = np.repeat(np.column_stack([pc[3] for pc in pieces]), [pc[0].size for pc in pieces], axis=1)
    own = np.concatenate([np.full(pc[0].size, np.nan) if pc[4] is None else pc[4] for pc in pieces])
    out = pointwise(dae.assembly_function, t, X, P)
    own_alg = np.zeros(t.size)
    if method.algebraic:
        has = np.isfinite(own)
        own_alg[has] = pointwise(dae.alg_function, t[has], X[:, has], P[:, has], own[has].reshape(1, -1)).ravel()
    names = ("S", "alg") + dae.output_names
    result, start = [], 0
    for r, size in zip(runs, sizes):
        sl = slice(start, start + size)
        start += size
        o = dict(zip(names, out[:, sl]))
        energy_error = None
        if dae.has_energy:
            with np.errstate(all="ignore"):  # overflowing values of a failed run: NaN, quietly
                energy = o["kinetic"] + o["potential"]
                energy_error = float(np.max(np.abs(W[sl] - (energy - energy[0]))))
        params = dict(r.values)
        if r.schedule:  # the torque of a schedule, not M: its value if it has one, else None
            params["M"] = float(r.torques[0]) if len(r.torques) == 1 else None
        fields = dict(
            case=model.name, method=method.name, params=params, options=dict(r.options), events=tuple(r.events),
            status=r.status or "t_end", message=r.message,
            max_alg_residual=float(np.max(np.abs(o["alg"]))), energy_balance_error=energy_error,
            stats=SolverStats(**r.stats, interpolated_alg_residual=float(np.max(np.abs(own_alg[sl])))),
            rtol=rtol, atol=atol)
        arrays = dict(t=t[sl], x=X[0, sl], v=X[1, sl], S=o["S"], omega=o["omega"], r=o["r"])
        if summary:
            result.append(RunSummary.at_end(arrays, **fields))
            continue
        extra = {k: v for k, v in o.items() if k not in ARRAY_FIELDS and k != "alg"}
        extra["work"] = W[sl]
        result.append(Trajectory(**arrays, ms=o["ms"], mb=o["mb"], a=o["a"], taut=o["taut"],
                                 mode=P[-1, sl].astype(int), extra=extra, **fields))
    return result
