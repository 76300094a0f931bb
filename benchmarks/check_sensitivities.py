"""Sensitivities of the optimum against finite differences of re-solves: every parameter of
every case and objective at the paper's data (issue 16).

Run: ``python benchmarks/check_sensitivities.py [--cases ex1,ex2] [--objectives time,peak]
[--control linear] [--rel 1e-3] [--out benchmarks/results/check_sensitivities.txt]``.

For each case and objective, ``optimize(case, objective, sensitivities=True)`` gives the
envelope-theorem derivative of the optimum in every parameter it reports.  Each is compared
with two finite differences, the parameter q moved by +-h (h = rel ``|q|``, or rel in the
parameter's unit where q = 0), every other number as given -- central where both sides are
accepted by ``optimize``, else one-sided of second order, (-3 J(q) + 4 J(q + h) - J(q + 2 h))
/ 2 h, towards the side that is (x0 = 0, v0 = 0, taut_margin = 0 and target = l end their
ranges):

- ``re-solve``: ``optimize`` itself at the moved values (structure detection, refinement,
  verification).  Its refinement may end on another mesh at q + h than at q -- the
  objective then moves by its discretisation error (up to its tolerance, 1e-5 relative for a
  piecewise-constant torque), which over 2 h swamps the derivative -- so the difference is
  taken with the first of the steps h, 2 h, h / 2, 4 h, h / 4 whose re-solves end on the
  mesh sizes of the optimum (the step used is listed where it is not h);
- ``same NLP``: the final NLP of the optimum (its arcs and meshes, the switching times
  free) re-solved at the moved values, each solution polished as the optimum's is for its
  sensitivities (the barrier parameter driven to 1e-16): the derivative the envelope
  theorem computes.

The criterion is the issue's: agreement to 1e-4 relative or 1e-6 absolute.  Case 1 ``time``
is compared, in addition, with the complex-step derivative of its closed-form optimum
(tests/test_ocp_sensitivities.py), to 1e-6 relative.  Also reported: the time the
sensitivities take (:func:`winchocp.ocp.sensitivity.optimum_sensitivities` in an identical
repeated call, best of 5).
"""
from __future__ import annotations

import argparse
import importlib
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))            # the checkout, as the other benchmarks
sys.path.insert(0, str(ROOT / "tests"))  # the closed form of case 1
import winchocp  # noqa: E402
from winchocp.errors import InfeasibleError, ParameterError  # noqa: E402
from winchocp.ocp import check_request  # noqa: E402
from winchocp.ocp.sensitivity import moved  # noqa: E402

driver = importlib.import_module("winchocp.ocp.driver")

CASES = ("ex1", "ex2", "ex3", "ex4")
OBJECTIVES = ("time", "effort", "peak")
REL_TOL, ABS_TOL, CLOSED_FORM_TOL = 1e-4, 1e-6, 1e-6
STEP_FACTORS = (1.0, 2.0, 0.5, 4.0, 0.25)


class Report(list):
    """The lines of the report, each printed as it is added."""

    def append(self, line: str) -> None:
        print(line, flush=True)
        super().append(line)


def agrees(value: float, fd: float) -> bool:
    return abs(value - fd) <= max(REL_TOL * abs(fd), ABS_TOL)


def solved_with_nlp(case: str, objective: str, params: dict, kw: dict):
    """``optimize(..., sensitivities=True)`` and the final NLP it differentiated:
    (result, (problem, transcription, solution, fractions))."""
    inner, seen = driver.optimum_sensitivities, []

    def spy(*args):
        seen.append(args)
        return inner(*args)
    driver.optimum_sensitivities = spy
    try:
        res = winchocp.optimize(case, objective, params=params, sensitivities=True, **kw)
    finally:
        driver.optimum_sensitivities = inner
    return res, seen[-1]


def side_of(case: str, objective: str, params: dict, name: str, q: float, h: float) -> float:
    """0 if q +- h are both accepted, else the sign of the side that is."""
    ok = []
    for value in (q + h, q - h):
        try:
            check_request(case, objective, dict(params, **{name: value}))
            ok.append(True)
        except (ParameterError, InfeasibleError):
            ok.append(False)
    return 0.0 if all(ok) else (1.0 if ok[0] else -1.0)


def difference(J, side: float, h: float) -> float:
    """The central (side 0) or one-sided second-order difference of J(step)."""
    if side == 0.0:
        return (J(h) - J(-h)) / (2 * h)
    return side * (-3 * J(0.0) + 4 * J(side * h) - J(2 * side * h)) / (2 * h)


def resolve_difference(case, objective, params, kw, name, q, h, side, counts):
    """The ``re-solve`` difference (see the module doc): (derivative, step factor, note)."""
    first = None
    for factor in STEP_FACTORS:
        seen = []

        def J(step):
            res = winchocp.optimize(case, objective, params=dict(params, **{name: q + step}), **kw)
            seen.append((res.status, tuple(a[4] for a in res.arcs)))
            return res.objective_value
        fd = difference(J, side, factor * h)
        statuses = {s for s, _ in seen}
        same_mesh = all(c == counts for _, c in seen)
        note = "" if statuses == {"optimal"} else f"re-solves {sorted(statuses)}"
        if first is None:
            first = (fd, factor, note + ("" if same_mesh else " other mesh sizes: " + str([c for _, c in seen])))
        if same_mesh:
            return fd, factor, note
    return first


def _objective(tr, prob, sol) -> float:
    """The optimal objective at the unknowns of ``sol`` (a polished solution keeps the
    objective of the one it started from)."""
    if tr.objective == "time":
        return float(tr.W.get(sol.w, f"t{len(tr.arcs) - 1}")[0, -1])
    if tr.objective == "peak":
        return float(tr.W.get(sol.w, "peak")[0, 0])
    import casadi as ca

    f = ca.Function("f", [tr.W.sym, tr.P.sym], [tr._nlp["f"]])
    return float(f(sol.w, tr.parameters(prob, [a.frac for a in sol.arcs]))) * prob["obj_scale"]


def same_nlp_difference(nlp, name, h, side) -> float:
    """The ``same NLP`` difference (see the module doc)."""
    pr, tr, sol, fracs = nlp
    kept = tr.memory.last    # the NLP's restart memory stays that of the optimum

    def J(step):
        prob = moved(pr, name, step).prob()
        out = tr.solve(prob, fracs, sol.w, warm=sol)
        polished = tr.polish(prob, fracs, out) if out.success else None
        if polished is None:
            raise RuntimeError(f"the same NLP at {name} + {step:g}: {out.status}")
        return _objective(tr, prob, polished)
    try:
        return difference(J, side, h)
    finally:
        tr.memory.last = kept


def sensitivity_cost(case: str, objective: str, params: dict, kw: dict) -> float:
    """Seconds :func:`optimum_sensitivities` takes in an identical repeated call (best of 5)."""
    inner, spent = driver.optimum_sensitivities, []

    def timed(*args):
        t0 = time.perf_counter()
        out = inner(*args)
        spent.append(time.perf_counter() - t0)
        return out
    driver.optimum_sensitivities = timed
    try:
        for _ in range(5):
            winchocp.optimize(case, objective, params=params, sensitivities=True, **kw)
    finally:
        driver.optimum_sensitivities = inner
    return min(spent)


def check(case: str, objective: str, kw: dict, rel: float, lines: list[str]) -> tuple[int, int, float]:
    """Compare every sensitivity of one case and objective; returns (passed, total, the
    largest difference in units of the criterion)."""
    params: dict = {}
    t0 = time.perf_counter()
    res, nlp = solved_with_nlp(case, objective, params, kw)
    counts = tuple(a[4] for a in res.arcs)
    lines.append(f"\n{case} {objective} ({kw['control']} torque): {res.status}, objective {res.objective_value:.12g}, arcs "
                 f"{' '.join(a[0] for a in res.arcs)}, intervals {counts} ({time.perf_counter() - t0:.2f} s)")
    lines.append(f"  {'parameter':12s} {'envelope':>17s} {'re-solve':>17s} {'rel.diff':>9s} {'same NLP':>17s} "
                 f"{'rel.diff':>9s} {'kind':8s} {'unit':19s} ok")
    passed = total = 0
    worst = 0.0
    for name, value in res.sensitivities.items():
        q = res.params[name]
        h = rel * abs(q) if q != 0.0 else rel
        side = side_of(case, objective, params, name, q, h)
        fd, factor, note = resolve_difference(case, objective, params, kw, name, q, h, side, counts)
        fd_nlp = same_nlp_difference(nlp, name, h, side)
        ok = agrees(value, fd) and agrees(value, fd_nlp) and not note
        worst = max(worst, abs(value - fd) / max(REL_TOL * abs(fd), ABS_TOL),
                    abs(value - fd_nlp) / max(REL_TOL * abs(fd_nlp), ABS_TOL))
        passed += ok
        total += 1
        kind = {0.0: "central", 1.0: "forward", -1.0: "backward"}[side]
        step = "" if factor == 1.0 else f"  step {factor:g} h"
        rd = lambda ref: abs(value - ref) / max(abs(ref), 1e-300)  # noqa: E731
        lines.append(f"  {name:12s} {value: .10e} {fd: .10e} {rd(fd):9.2e} {fd_nlp: .10e} {rd(fd_nlp):9.2e} "
                     f"{kind:8s} {res.sensitivity_units[name]:19s} {'yes' if ok else 'NO'}{step}"
                     f"{'  ' + note if note else ''}")
    if case == "ex1" and objective == "time":
        from test_ocp_sensitivities import PAPER_CASE1, case1_time_derivative

        # (a parameter that case 1's default equations do not hold has the derivative 0)
        errors = {name: (abs(v - case1_time_derivative(name)) / abs(case1_time_derivative(name))
                         if name in PAPER_CASE1 or name == "target" else abs(v))
                  for name, v in res.sensitivities.items()}
        name = max(errors, key=errors.get)
        ok = errors[name] <= CLOSED_FORM_TOL
        lines.append(f"  against the closed form: largest relative difference {errors[name]:.2e} ({name}) "
                     f"{'yes' if ok else 'NO'}")
        passed += ok
        total += 1
    cost = sensitivity_cost(case, objective, params, kw)
    lines.append(f"  the sensitivities take {1e3 * cost:.2f} ms ({len(res.sensitivities)} parameters)")
    return passed, total, worst


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--cases", default=",".join(CASES))
    ap.add_argument("--objectives", default=",".join(OBJECTIVES))
    ap.add_argument("--rel", type=float, default=1e-3, help="relative step of the differences")
    ap.add_argument("--control", default="constant", help="torque on interior arcs (optimize's control)")
    ap.add_argument("--out", type=Path, default=None, help="also write the report here")
    args = ap.parse_args(argv)
    lines = Report()
    lines.append(f"sensitivities of the optimum against finite differences (step {args.rel:g} relative; "
                 f"criterion {REL_TOL:g} relative or {ABS_TOL:g} absolute)")
    t0 = time.perf_counter()
    passed = total = 0
    for case in args.cases.split(","):
        for objective in args.objectives.split(","):
            p, n, worst = check(case, objective, {"control": args.control}, args.rel, lines)
            passed, total = passed + p, total + n
            lines.append(f"  largest difference / criterion: {worst:.3f}")
    lines.append(f"\n{passed} of {total} checks pass; {time.perf_counter() - t0:.0f} s")
    if args.out is not None:
        args.out.write_text("\n".join(lines) + "\n")
    return 0 if passed == total else 1


if __name__ == "__main__":
    sys.exit(main())
