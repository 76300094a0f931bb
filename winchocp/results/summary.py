"""The summary of a simulated run: :class:`RunSummary`, what ``simulate_many(...,
keep="summary")`` returns instead of a :class:`~winchocp.Trajectory`."""
from __future__ import annotations

from dataclasses import dataclass

from .base import Result, counted
from .trajectory import EventRecord, SolverStats, Trajectory

#: the state of :attr:`RunSummary.final` (and of :attr:`Trajectory.final`)
FINAL = ("x", "v", "S", "omega", "r")


@dataclass(frozen=True, eq=False, repr=False)
class RunSummary(Result):
    """A simulated run without its arrays, for Monte Carlo studies and parameter maps: under
    2 KB in memory (0.4 KB pickled) where a trajectory of case 1 holds about 20 KB.

    Every field has the value of the same field (or property) of the run's
    :class:`~winchocp.Trajectory`: ``case``, ``params``, ``options``, ``method``, ``status``
    (the terminal event, ``t_end`` or ``failed``) and ``message``; ``t_final`` (s), the last
    time of its grid; ``final``, the state there (``x`` m, ``v`` m/s, ``S`` N, ``omega``
    rad/s, ``r`` m); ``events``, the located events; ``max_alg_residual`` (N),
    ``energy_balance_error`` (J, None for a case without an energy balance), ``stats`` and
    the tolerances ``rtol`` and ``atol``.  :meth:`to_dict` gives the keys of
    :meth:`Trajectory.report` and the tolerances.
    """

    case: str
    params: dict
    options: dict
    method: str
    status: str
    message: str
    t_final: float
    final: dict
    events: tuple[EventRecord, ...]
    max_alg_residual: float
    energy_balance_error: float | None
    stats: SolverStats
    rtol: float
    atol: float
    t_final_error: float | None = None

    @classmethod
    def of(cls, trajectory: Trajectory) -> RunSummary:
        """The summary of ``trajectory`` (none of its arrays is referenced)."""
        tr = trajectory
        return cls.at_end({k: getattr(tr, k) for k in ("t",) + FINAL}, case=tr.case, params=tr.params,
                          options=tr.options, method=tr.method, status=tr.status, message=tr.message,
                          events=tr.events, max_alg_residual=tr.max_alg_residual,
                          energy_balance_error=tr.energy_balance_error, stats=tr.stats, rtol=tr.rtol,
                          atol=tr.atol, t_final_error=tr.t_final_error)

    @classmethod
    def at_end(cls, arrays, **fields) -> RunSummary:
        """The summary of a run whose output arrays ``t`` and :data:`FINAL` are ``arrays``
        (their last entries are read), with the other ``fields``: a summary without the
        run's Trajectory."""
        return cls(t_final=float(arrays["t"][-1]), final={k: float(arrays[k][-1]) for k in FINAL}, **fields)

    # the same as a Trajectory's: every attribute they read is a field here
    success = Trajectory.success
    event = Trajectory.event
    summary = Trajectory.summary

    def _headline(self) -> list[str]:
        names = ", ".join(e.name for e in self.events)
        return [f"t = {self.t_final:.6g} s ({self.method})",
                counted(len(self.events), "event") + (f" ({names})" if names else "")]
