"""The result of an optimal-control solve: :class:`OptimalResult`."""
from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from .base import Record, Result, counted, jsonable
from .frozen import ReadOnlyDict

#: The keys of :meth:`OptimalResult.to_dict` (the CLI's JSON), in order.
JSON_FIELDS = ("case", "objective", "status", "T", "objective_value", "iterations", "solve_s",
               "switching_times", "mesh", "verification",
               # beyond the list: whether the tolerances were met and why not, and the
               # times where the model changes mode (case 2: the rope end leaves the ground)
               "converged", "message", "mode_switch_times",
               # every parameter and option value used, as `simulate --json` gives them
               "params", "options")
#: the key :meth:`OptimalResult.to_dict` adds after :data:`JSON_FIELDS` where the
#: sensitivities of the optimum were asked for (``optimize(..., sensitivities=True)``)
SENSITIVITY_FIELD = "sensitivities"


@dataclass(frozen=True)
class Verification(Record):
    """IDAS re-simulation of the optimal control: ``x_error`` = ``|x(T) - target|`` (m),
    ``v_error`` = ``|v(T)|`` (m/s), ``max_path_violation`` (N/kg or N m, see OptimalResult);
    NaN with the reason in ``message`` where the re-simulation failed (or was not asked for)."""

    x_error: float
    v_error: float
    max_path_violation: float
    message: str = ""

    def __getitem__(self, name: str) -> float:
        return getattr(self, name)

    def to_dict(self) -> dict:
        return {"x_error": jsonable(self.x_error), "v_error": jsonable(self.v_error),
                "max_path_violation": jsonable(self.max_path_violation), "message": self.message}


@dataclass(frozen=True)
class MeshInfo(Record):
    """The final mesh: total ``intervals``, collocation ``degree``, number of ``refinements``;
    ``first_intervals``: the first, uniform mesh (the ``intervals`` argument; case 2 gives
    each of its two phases at least 5)."""

    intervals: int
    degree: int
    refinements: int
    first_intervals: int = 0

    def __getitem__(self, name: str) -> int:
        return getattr(self, name)

    def to_dict(self) -> dict:
        return {"intervals": self.intervals, "degree": self.degree, "refinements": self.refinements,
                "first_intervals": self.first_intervals}


@dataclass(frozen=True, eq=False, repr=False)
class OptimalResult(Result):
    """An optimal torque profile and its trajectory.

    ``T`` (s) is the final time, ``objective_value`` the optimum (s for ``time``,
    N^2 m^2 s for ``effort``, N m for ``peak``).  ``status`` is ``optimal`` when the optimum
    is verified: IPOPT converged on the final mesh, the mesh was refined until the
    objective's error estimate met its tolerance, and the IDAS re-simulation met the state
    and path tolerances (``tolerances`` lists those the result was held to).  It is
    ``unverified`` when nothing that was checked failed but the refinement or the
    re-simulation was not asked for (``refine=False``, ``verify_result=False``), and IPOPT's
    return status otherwise -- ``Solve_Succeeded`` where IPOPT converged but a tolerance was
    not met.  ``converged`` tells whether the mesh was refined to the objective's tolerance
    and every check asked for passed (so False with ``refine=False``); ``message`` says what
    failed or was not checked, and :attr:`success` whether ``status`` is ``optimal``.
    ``iterations`` counts the IPOPT iterations of all solves, ``solve_s`` is the wall time of
    the whole call (guess simulation, NLP builds, solves, refinement, verification) and
    ``ipopt_s`` the part spent in IPOPT; ``history`` lists every solve.

    Arrays are on the collocation grid: every interval contributes its start (right limit
    of the torque) and its Radau points, so a torque step appears as two entries at the
    same time.  ``t`` (s), ``x`` (m), ``v`` (m/s), ``S`` (N), ``M`` (N m), ``omega``
    (rad/s), ``r`` (m), ``taut`` (S/ms, N/kg), ``mode``.  :meth:`sample` evaluates any
    model output at any times from the collocation polynomials.

    ``arcs`` lists the arc structure: ``(kind, mode, t_start, t_end, intervals)`` with kind
    ``upper``/``lower`` (``|M|`` at its bound), ``taut`` (boundary arc S/ms = taut_margin),
    ``speed`` (``|v| = v_max``), ``free`` (piecewise-constant torque) or ``linear``
    (continuous piecewise-linear torque, ``control="linear"``).  ``switching_times``
    are the junctions where the kind changes, and the times where the torque leaves or meets
    its bound inside an interior arc (a bang arc next to an interior arc stays part of it,
    e.g. case 1 ``effort``: full torque until 0.42 s).  ``mode_switch_times``: where the
    model changes mode (case 2: the rope end leaves the ground).  ``verification`` holds the IDAS
    re-simulation of the optimal control from the initial state: ``x_error``
    = ``|x(T) - target|`` (m), ``v_error`` = ``|v(T)|`` (m/s), ``max_path_violation`` (largest
    violation of S/ms >= taut_margin in N/kg, ``|M| <= Mmax`` in N m and, if set, ``|v| <= v_max``
    in m/s, on a fine grid).

    ``sensitivities`` (empty unless ``optimize(..., sensitivities=True)``): the derivative of
    the optimal objective (T* for ``time``, J* for ``effort``, the peak for ``peak``) in every
    parameter of the case (the torque aside) and every problem parameter that is set
    (``Mmax``, ``target``, ``taut_margin``; ``T`` of ``effort`` and ``peak``; ``v_max``,
    ``dM_max`` when given), by name, in ``sensitivity_units`` (``s per N m``, ...): every other
    number held, except that a target not given is l and moves with it.  NaN where the
    final solve failed.  The arrays cannot be written; ``params``, ``options``,
    ``tolerances`` and the entries of ``history`` (with what they nest) are read-only
    mappings (:class:`~winchocp.results.ReadOnlyDict`), their lists tuples.
    """

    case: str
    objective: str
    status: str
    T: float
    objective_value: float
    iterations: int
    solve_s: float
    switching_times: tuple
    mesh: MeshInfo
    verification: Verification
    params: Mapping[str, float]
    options: Mapping[str, Any]
    t: np.ndarray
    x: np.ndarray
    v: np.ndarray
    S: np.ndarray
    M: np.ndarray
    omega: np.ndarray
    r: np.ndarray
    taut: np.ndarray
    mode: np.ndarray
    arcs: tuple
    mode_switch_times: tuple = ()
    ipopt_s: float = 0.0
    converged: bool = True
    tolerances: Mapping[str, float] = field(default_factory=ReadOnlyDict)
    history: tuple[Mapping[str, Any], ...] = ()
    message: str = ""
    sensitivities: Mapping[str, float] = field(default_factory=ReadOnlyDict)
    sensitivity_units: Mapping[str, str] = field(default_factory=ReadOnlyDict)
    _sampler: Any = field(default=None, repr=False, compare=False)

    @property
    def success(self) -> bool:
        """True when IPOPT converged and the stated tolerances are met (``status`` is
        ``optimal``)."""
        return self.status == "optimal"

    def _headline(self) -> list[str]:
        return [f"objective {self.objective} = {self.objective_value:.10g}, T = {self.T:.10g} s",
                counted(len(self.switching_times), "switching time"), counted(self.t.size, "point")]

    # -- evaluation -------------------------------------------------------------------------
    def sample(self, name: str, t) -> np.ndarray | float:
        """Model output ``name`` (``x``, ``v``, ``M``, ``S`` or any DAE output) at times ``t``
        (s; an array of any shape, or a float for a scalar) from the collocation polynomials.
        At a torque step (an interval boundary or an arc junction) the right limit, as on the
        grid.  On a boundary arc (taut, speed) M is the collocation polynomial of the torque
        that holds the constraint; between nodes it can miss the constraint by ~1e-5 (the
        verification replays the holding torque itself).  Times outside [0, T] or not finite
        raise ParameterError."""
        if self._sampler is None:
            raise RuntimeError("this result carries no sampler")
        return self._sampler(name, t)

    def torque_schedule(self) -> tuple[np.ndarray, np.ndarray] | None:
        """``(t_breaks, values)`` if the torque is piecewise constant everywhere, else None."""
        if any(arc[0] in ("taut", "speed", "linear") for arc in self.arcs):
            return None
        d1 = self.mesh.degree + 1             # every interval has d + 1 grid entries
        return np.append(self.t[::d1], self.T), self.M[::d1].copy()

    # -- serialisation ------------------------------------------------------------------------
    def to_dict(self, trajectory: bool = False) -> dict:
        """The JSON fields of the CLI (:data:`JSON_FIELDS`, then ``sensitivities`` where they
        were asked for); ``trajectory=True`` adds the grid arrays and arcs."""
        out = {name: jsonable(getattr(self, name)) for name in JSON_FIELDS}
        if self.sensitivities:
            out[SENSITIVITY_FIELD] = jsonable(self.sensitivities)
        if trajectory:
            for name in ("t", "x", "v", "S", "M", "omega", "r", "taut", "mode"):
                out[name] = jsonable(getattr(self, name))
            out["arcs"] = [dict(kind=k, mode=m, t_start=a, t_end=b, intervals=n)
                           for k, m, a, b, n in self.arcs]
        return out

    def to_json(self, indent: int | None = None, trajectory: bool = False) -> str:
        """:meth:`to_dict` as a JSON string."""
        return super().to_json(indent, trajectory=trajectory)

    def summary(self) -> str:
        """A few human-readable lines."""
        ver, mesh = self.verification, self.mesh
        sw = ", ".join(f"{s:.9g}" for s in self.switching_times) or "none"
        lines = [
            f"case {self.case}, objective {self.objective}: {self.status}"
            + ("" if self.converged or self.status == "unverified" else " (tolerances not met)"),
            f"  T = {self.T:.10g} s, objective = {self.objective_value:.10g}",
            f"  switching times: {sw}",
            "  arcs: " + ", ".join(f"{k}[{a:.6g}, {b:.6g}]" for k, _m, a, b, _n in self.arcs),
            f"  mesh: {mesh.intervals} intervals, degree {mesh.degree}, "
            f"{mesh.refinements} refinement{'' if mesh.refinements == 1 else 's'}; "
            f"{self.iterations} IPOPT iterations, "
            f"{self.solve_s:.3f} s",
            f"  re-simulation (IDAS): x_error = {ver.x_error:.3g} m, "
            f"v_error = {ver.v_error:.3g} m/s, path violation = "
            f"{ver.max_path_violation:.3g}",
        ]
        if self.message:
            lines.append("  " + self.message)
        return "\n".join(lines + self.sensitivity_lines())

    def sensitivity_lines(self) -> list[str]:
        """One line per sensitivity of the optimum (none where they were not asked for)."""
        if not self.sensitivities:
            return []
        width = max(len(name) for name in self.sensitivities)
        symbol = {"time": "T*", "effort": "J*", "peak": "peak"}.get(self.objective, "objective")
        return [f"  d{symbol}/d{name:{width}s} = {value: .9e} {self.sensitivity_units.get(name, '')}".rstrip()
                for name, value in self.sensitivities.items()]
