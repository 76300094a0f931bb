"""Benchmark of ``winchocp.optimize`` against rockit and plain CasADi Opti (issue 4).

Case 1, ``time`` and ``effort`` (T = 8 s), Mmax = 80, 100 Radau IIA intervals of degree 3,
piecewise-constant torque, S algebraic, S/ms >= 0 -- the same NLP written three ways:

- winchocp: the uniform NLP of :mod:`winchocp.ocp.transcription` (cached, parameters and bounds
  as NLP inputs; first answer = ``optimize(refine=False)``) and the full
  :func:`~winchocp.optimize.optimize` (structure detection, switching times, refinement,
  IDAS verification), for ``effort`` also with ``control="linear"``, and
  ``optimize(control="linear", refine=False, verify_result=False)``: Opti's work (one
  uniform solve of 100 intervals, no re-simulation) with a piecewise-linear torque;
- rockit 0.6.7 ``DirectCollocation(N=100, degree=3, scheme="radau")`` (optional dependency
  ``rockit-meco``; the initial guess is given as expressions of ``ocp.t``);
- CasADi ``Opti`` with the collocation equations written by hand.

All three take the DAE functions from ``winchocp.models`` (the same equations).  Reported:
time to the first answer (build + solve), re-solve time after a parameter change (Mmax 80 ->
78, always started from the Mmax = 80 solution: Opti from its primal values, the winchocp
NLP from its primal-dual solution, optimize() from its cached NLPs' last solutions after a
call with Mmax = 80; rockit as its solve() does), and the optimum each reaches against the
independent reference (the analytic two-arc optimum; Pontryagin's conditions of the
linear-quadratic effort problem), also after the re-solve.  Then what
``optimize(intervals=n, refine=False)`` costs from 50 to 800 intervals.

Run: ``python benchmarks/bench_optimize.py [--quick]``.  Writes
``benchmarks/results/bench_optimize.json`` next to this file.
"""
from __future__ import annotations

import argparse
import json
import math
import sys
import time
from pathlib import Path

import casadi as ca
import numpy as np
from scipy.linalg import expm
from scipy.optimize import brentq

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from winchocp.ocp import parts as ocp_parts, transcription as collocation  # noqa: E402
from winchocp.models import get_model  # noqa: E402
from winchocp import optimize  # noqa: E402
from winchocp.fileio import write_atomic  # noqa: E402

N = 100
DEGREE = 3
REPEAT = 5
MMAX = 80.0
T_EFFORT = 8.0
IPOPT = {"ipopt.print_level": 0, "print_time": False, "ipopt.sb": "yes", "ipopt.tol": 1e-10,
         "ipopt.max_iter": 1000}

# -- independent references (case 1, eq. 3.6) -----------------------------------------------
m, Mb, r, l, g = 20.0, 10.0, 0.25, 20.0, 9.81
ME = m + Mb / 2
K, ALPHA, BETA = g * (m / l) / ME, 1 / (r * ME), g * m / ME


def ref_time(Mmax: float) -> float:
    c = ALPHA * Mmax - BETA
    xs = brentq(lambda x: 2 * c * x + K * x**2 - 2 * g * (l - x), 0.0, l, xtol=1e-15)
    return math.acosh(1 + K * xs / c) / math.sqrt(K) + math.sqrt(2 * c * xs + K * xs**2) / g


def ref_effort(T: float, Mmax: float = MMAX) -> float:
    A1 = np.zeros((5, 5))
    A1[0, 1] = 1; A1[1, 0] = K; A1[1, 4] = ALPHA * Mmax - BETA; A1[2, 3] = -K; A1[3, 2] = -1
    A2 = A1.copy(); A2[1, 4] = -BETA; A2[1, 3] = -ALPHA**2 / 2

    def shoot(ts):
        def end(lam):
            zs = expm(A1 * ts) @ np.array([0, 0, lam[0], lam[1], 1.0])
            return expm(A2 * (T - ts)) @ zs, zs
        z0, za, zb = end([0, 0])[0], end([1, 0])[0], end([0, 1])[0]
        lam = np.linalg.solve(np.column_stack([za[:2] - z0[:2], zb[:2] - z0[:2]]),
                              np.array([l, 0.0]) - z0[:2])
        return end(lam)[1]

    grid = np.linspace(0.01, 0.9 * T, 200)
    vals = [-ALPHA * shoot(t)[3] / 2 - Mmax for t in grid]
    i = int(np.nonzero(np.diff(np.sign(vals)))[0][0])
    ts = brentq(lambda t: -ALPHA * shoot(t)[3] / 2 - Mmax, grid[i], grid[i + 1], xtol=1e-15)
    zs = shoot(ts)
    xg, wg = np.polynomial.legendre.leggauss(40)
    J = Mmax**2 * ts
    edges = np.linspace(ts, T, 41)
    for a, b in zip(edges[:-1], edges[1:]):
        for ti, wi in zip((a + b) / 2 + (b - a) / 2 * xg, wg):
            J += wi * (b - a) / 2 * (ALPHA * (expm(A2 * (ti - ts)) @ zs)[3] / 2) ** 2
    return J


# -- the DAE as CasADi functions (shared by rockit and Opti) ---------------------------------
MODEL = get_model("ex1")
DAE = MODEL.dae({})
VALUES, _ = MODEL.resolve({})
P_NUM = MODEL.p_vector(VALUES, 0)
I_M = list(DAE.p_names).index("M")
F_ODE = ca.Function("f", [DAE.x, DAE.z, DAE.p], [DAE.ode])
F_ALG = ca.Function("g", [DAE.x, DAE.z, DAE.p], [DAE.alg])
F_TAUT = ca.Function("taut", [DAE.x, DAE.z, DAE.p], [DAE.outputs["taut"]])


def p_with(M):
    return ca.vertcat(*[M if i == I_M else P_NUM[i] for i in range(len(P_NUM))])


def guess(T0):
    return dict(x=lambda t: 20.0 * t / T0, v=20.0 / T0, M=60.0)


# -- rockit ----------------------------------------------------------------------------------
def run_rockit(objective: str, changed: float):
    from rockit import DirectCollocation, FreeTime, Ocp

    t0 = time.perf_counter()
    T0 = 3.4 if objective == "time" else T_EFFORT
    if objective == "time":
        ocp = Ocp(T=FreeTime(T0))
    else:
        ocp = Ocp(T=T_EFFORT)
    x, v, S, M = ocp.state(), ocp.state(), ocp.algebraic(), ocp.control()
    Mmax = ocp.parameter()
    X, P = ca.vertcat(x, v), p_with(M)
    ode = F_ODE(X, S, P)
    ocp.set_der(x, ode[0])
    ocp.set_der(v, ode[1])
    ocp.add_alg(F_ALG(X, S, P))
    ocp.subject_to(ocp.at_t0(x) == 0)
    ocp.subject_to(ocp.at_t0(v) == 0)
    ocp.subject_to(ocp.at_tf(x) == l)
    ocp.subject_to(ocp.at_tf(v) == 0)
    ocp.subject_to(-Mmax <= (M <= Mmax))
    ocp.subject_to(F_TAUT(X, S, P) >= 0)
    ocp.subject_to(0 <= (x <= l))
    ocp.add_objective(ocp.T if objective == "time" else ocp.integral(M**2))
    ocp.set_value(Mmax, MMAX)
    # rockit 0.6.7: give the guess as expressions of ocp.t (a numpy array fails)
    ocp.set_initial(x, l * ocp.t / T0)
    ocp.set_initial(v, l / T0)
    ocp.set_initial(S, 100.0)
    ocp.set_initial(M, 60.0)
    ocp.solver("ipopt", dict(IPOPT, expand=True))
    ocp.method(DirectCollocation(N=N, degree=DEGREE, scheme="radau"))
    sol = ocp.solve()
    first = time.perf_counter() - t0
    val = sol.value(ocp.objective)
    ocp.set_value(Mmax, changed)   # re-solve with a changed parameter
    times = []
    for _ in range(REPEAT):
        t0 = time.perf_counter()
        sol2 = ocp.solve()
        times.append(time.perf_counter() - t0)
    resolve = float(np.median(times))
    val2 = sol2.value(ocp.objective)
    return first, resolve, val, val2


# -- plain Opti --------------------------------------------------------------------------------
def run_opti(objective: str, changed: float):
    t0 = time.perf_counter()
    C = ocp_parts.radau(DEGREE)[1]     # derivatives at the Radau points of the Lagrange basis on 0 + Radau points
    opti = ca.Opti()
    Mmax, Tfix = opti.parameter(), opti.parameter()
    X = opti.variable(2, N * DEGREE + 1)
    S = opti.variable(1, N * DEGREE)
    U = opti.variable(1, N)
    T = opti.variable() if objective == "time" else Tfix
    h = T / N
    cost = 0
    for k in range(N):
        Xk = X[:, k * DEGREE: k * DEGREE + DEGREE + 1]
        P = p_with(U[k])
        for j in range(1, DEGREE + 1):
            xp = ca.mtimes(Xk, C[:, j - 1])
            xj, Sj = Xk[:, j], S[k * DEGREE + j - 1]
            opti.subject_to(xp == h * F_ODE(xj, Sj, P))
            opti.subject_to(F_ALG(xj, Sj, P) == 0)
            opti.subject_to(F_TAUT(xj, Sj, P) >= 0)
        cost += h * U[k] ** 2
    opti.subject_to(X[:, 0] == 0)
    opti.subject_to(X[0, -1] == l)
    opti.subject_to(X[1, -1] == 0)
    opti.subject_to(opti.bounded(-Mmax, U, Mmax))
    opti.subject_to(opti.bounded(0, X[0, :], l))
    if objective == "time":
        opti.subject_to(T >= 0.1)
    opti.minimize(T if objective == "time" else cost)
    T0 = 3.4 if objective == "time" else T_EFFORT
    tt = np.linspace(0, T0, N * DEGREE + 1)
    opti.set_initial(X, np.vstack([l * tt / T0, np.full_like(tt, l / T0)]))
    opti.set_initial(S, 100.0)
    opti.set_initial(U, 60.0)
    if objective == "time":
        opti.set_initial(T, T0)
    opti.set_value(Mmax, MMAX)
    opti.set_value(Tfix, T_EFFORT)
    opti.solver("ipopt", dict(IPOPT, expand=True))
    sol = opti.solve()
    first = time.perf_counter() - t0
    val = sol.value(T if objective == "time" else cost)
    start = sol.value_variables()
    opti.set_value(Mmax, changed)
    times = []
    for _ in range(REPEAT):
        opti.set_initial(start)
        t0 = time.perf_counter()
        sol2 = opti.solve()
        times.append(time.perf_counter() - t0)
    resolve = float(np.median(times))
    val2 = sol2.value(T if objective == "time" else cost)
    return first, resolve, val, val2


# -- winchocp ------------------------------------------------------------------------------------
def _timed(fn):
    t0 = time.perf_counter()
    out = fn()
    return time.perf_counter() - t0, out


def run_winchocp(objective: str, changed: float):
    """Rows of winchocp: the uniform NLP (as Opti: one solve, then a re-solve from the
    previous solution) and the full optimize() method; each re-solve is optimize() (or the
    NLP) for Mmax = ``changed`` started from the Mmax = 80 solution, like Opti's."""
    from winchocp.ocp.problem import build_problem

    params = {} if objective == "time" else {"T": T_EFFORT}
    rows = []
    # the uniform NLP, first answer through optimize(refine=False) from an empty cache
    collocation.clear_cache()
    first, res = _timed(lambda: optimize("ex1", objective, params=params, intervals=N,
                                         degree=DEGREE, refine=False, verify_result=False))
    arcs = [ocp_parts.Arc(0, N, "free")]
    tr = collocation.transcription("ex1", MODEL.option_key({}), objective, arcs, DEGREE)
    fr = [np.full(N, 1.0 / N)]
    prob = build_problem("ex1", objective, {**params, "Mmax": changed}, None).prob()
    base = build_problem("ex1", objective, params, None).prob()
    sol0 = tr.solve(base, fr, tr.initial(_grid_guess(res), [res.T], fr, base))
    times = []
    for _ in range(REPEAT):
        t, sol = _timed(lambda: tr.solve(prob, fr, sol0.w, warm=sol0))   # primal-dual restart
        times.append(t)
    rows.append(("winchocp (uniform)", first, float(np.median(times)), res.objective_value,
                 sol.objective, "first: optimize(refine=False); re-solve: the cached NLP, "
                 "median of %d, primal-dual warm start" % REPEAT))
    full_note = "full method (structure, refinement, IDAS verification)"
    variants = [("winchocp optimize()", {}, full_note)]
    if objective == "effort":
        variants.append(("winchocp ... linear M", {"control": "linear"}, full_note))
        # the same mesh and work as Opti's (one uniform solve, no re-simulation), with the
        # torque piecewise linear instead of piecewise constant
        variants.append(("winchocp linear, uniform", {"control": "linear", "refine": False,
                                                      "verify_result": False},
                         "optimize(control='linear', refine=False, verify_result=False): one "
                         "uniform solve, no re-simulation"))
    for name, kw, what in variants:
        collocation.clear_cache()
        t_first, full = _timed(lambda: optimize("ex1", objective, params=params, intervals=N,
                                                degree=DEGREE, **kw))
        times = []
        for _ in range(REPEAT):
            optimize("ex1", objective, params=params, intervals=N, degree=DEGREE, **kw)
            t, again = _timed(lambda: optimize("ex1", objective, params={**params, "Mmax": changed},
                                               intervals=N, degree=DEGREE, **kw))
            times.append(t)
        rows.append((name, t_first, float(np.median(times)), full.objective_value,
                     again.objective_value, f"{what}; re-solve: optimize() again with Mmax "
                     f"{changed:g} after one with Mmax 80 (cached NLPs restart from it), median of "
                     f"{REPEAT}", full))
    return rows


def _grid_guess(res):
    def f(t):
        t = np.asarray(t, float)
        return tuple(np.interp(t, res.t, a) for a in (res.x, res.v, res.S, res.M))
    return f


#: Runs per mesh size in :func:`scaling`: at least this many, more for small meshes (about
#: SCALING_WORK / n runs), so that every size's minimum is taken over a similar stretch of time.
SCALING_REPEAT = 5
SCALING_WORK = 2400


def scaling(sizes, repeat=SCALING_REPEAT):
    """What optimize('ex1', 'time', intervals=n, refine=False) does for each mesh size from
    an empty cache (uniform piecewise-constant mesh; from 200 intervals on started by a
    50-interval solve): wall time (build + solve), NLP build time of the fine mesh, IPOPT
    time and iterations (all solves; ``fine_*``: the solve on the n-interval mesh alone, so
    that its time per iteration is not mixed with the coarse starting solve's), and the
    re-solve with Mmax 78 after one with 80.  Each time is the minimum over
    max(``repeat``, SCALING_WORK // n) runs, each from an empty cache, the sizes taken in
    turn round by round so that a noisy stretch of the machine does not hit one size only
    (iterations are the same in every run)."""
    counts = {n: max(repeat, SCALING_WORK // n) for n in sizes}
    runs = {n: [] for n in sizes}
    for rnd in range(max(counts.values())):
        for n in sizes:
            if rnd >= counts[n]:
                continue
            kw = dict(intervals=n, refine=False, verify_result=False)
            collocation.clear_cache()
            wall, res = _timed(lambda: optimize("ex1", "time", **kw))
            build = max(tr.build_s for tr in collocation._CACHE.values())
            wall2, res2 = _timed(lambda: optimize("ex1", "time", params={"Mmax": 78.0}, **kw))
            fine = res.history[-1]
            runs[n].append(dict(intervals=n, wall_s=wall, build_s=build,
                                solve_s=res.ipopt_s, iterations=res.iterations,
                                fine_iterations=fine["iterations"], fine_solve_s=fine["ipopt_s"],
                                coarse_solve_s=res.ipopt_s - fine["ipopt_s"],
                                coarse_iterations=res.iterations - fine["iterations"], T=res.T,
                                resolve_wall_s=wall2, resolve_s=res2.ipopt_s,
                                resolve_iterations=res2.iterations))
    rows = []
    for n in sizes:
        rs = runs[n]
        row = {k: (min(r[k] for r in rs) if k.endswith("_s") else rs[0][k]) for k in rs[0]}
        row["fine_per_iteration_s"] = row["fine_solve_s"] / max(row["fine_iterations"], 1)
        row["repeats"] = len(rs)
        rows.append(row)
    return rows


def derivative_paths(sizes):
    """One uniform 'time' NLP per mesh size and derivative path of
    :class:`~winchocp.ocp.transcription.Transcription` (``assembled``: mapped SX derivatives of one
    interval, the default; ``sx``: the NLP expanded to SX; ``mx``: CasADi's AD of the mapped
    MX graph), solved from the simulated guess: build time, IPOPT time per iteration."""
    from winchocp.ocp.guess import simulated_guess
    from winchocp.ocp.problem import build_problem
    from winchocp.ocp.solves import phase_split
    from winchocp.ocp.structure import uniform_fractions

    pr = build_problem("ex1", "time", None, None)
    guess = simulated_guess(pr)
    rows = []
    for n in sizes:
        arcs, durs = phase_split(pr, guess, n, "free")
        fr = uniform_fractions(arcs)
        row = dict(intervals=n)
        for der in ("assembled", "sx", "mx"):
            build, tr = _timed(lambda: collocation.Transcription("ex1", pr.option_key, "time", arcs,
                                                                 DEGREE, derivatives=der))
            prob = pr.prob()
            sol = tr.solve(prob, fr, tr.initial(guess, durs, fr, prob))
            row[der] = dict(build_s=build, solve_s=sol.solve_s, iterations=sol.iterations,
                            per_iteration_s=sol.solve_s / max(sol.iterations, 1))
        rows.append(row)
    return rows


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--quick", action="store_true", help="skip rockit and the 800-interval run")
    args = ap.parse_args(argv)
    refs = {"time": (ref_time(MMAX), ref_time(78.0)),
            "effort": (ref_effort(T_EFFORT), ref_effort(T_EFFORT, 78.0))}
    changed = {"time": 78.0, "effort": 78.0}
    out = {"N": N, "degree": DEGREE, "references": refs, "runs": []}
    try:
        import rockit  # noqa: F401
        have_rockit = not args.quick
    except ImportError:
        have_rockit = False
    print(f"case ex1, {N} Radau intervals of degree {DEGREE}, piecewise-constant torque; "
          f"references: T* = {refs['time'][0]:.12g} s, J*(T=8) = {refs['effort'][0]:.12g}")
    hdr = (f"{'objective':8} {'tool':22} {'first s':>8} {'re-solve s':>10} {'optimum':>16} "
           f"{'rel. error':>10} {'re-solve err':>10}")
    print(hdr)
    print("-" * len(hdr))
    for objective in ("time", "effort"):
        ref, ref2 = refs[objective]
        rows = run_winchocp(objective, changed[objective])
        opti = run_opti(objective, changed[objective])
        rows.append(("CasADi Opti", opti[0], opti[1], opti[2], opti[3], "re-solve: median of "
                     "%d from the Mmax 80 primal solution" % REPEAT))
        if have_rockit:
            rk = run_rockit(objective, changed[objective])
            rows.append(("rockit DirectColloc.", rk[0], rk[1], rk[2], rk[3],
                         "re-solve: median of %d, rockit's solve() after set_value" % REPEAT))
        for name, a, b, v, v2, note, *rest in rows:
            err, err2 = abs(v - ref) / ref, abs(v2 - ref2) / ref2
            print(f"{objective:8} {name:22} {a:8.3f} {b:10.3f} {v:16.12g} {err:10.2e} {err2:10.2e}")
            out["runs"].append(dict(objective=objective, tool=name, first_s=a, resolve_s=b,
                                    optimum=v, rel_error=err, resolve_optimum=v2,
                                    resolve_rel_error=err2, note=note))
            if name == "winchocp optimize()" and objective == "time":
                full = rest[0]
                print(f"{'':8} winchocp optimize(): switching time {full.switching_times}, "
                      f"verification {full.verification.to_dict()}")
    sizes = [50, 100, 200, 400] + ([] if args.quick else [800])
    print(f"\noptimize('ex1', 'time', intervals=n, refine=False) against the mesh size "
          f"(min of max({SCALING_REPEAT}, {SCALING_WORK}/n) runs, each from an empty cache; "
          f"'fine': the n-interval solve alone):")
    print(f"{'intervals':>9} {'wall s':>8} {'build s':>8} {'IPOPT s':>8} {'iters':>6} "
          f"{'fine s':>8} {'fine it':>7} {'fine ms/it':>10} {'re-solve s':>10} {'iters':>6} "
          f"{'us/it/interval':>14}")
    sc = scaling(sizes)
    for row in sc:
        per = row["fine_per_iteration_s"]
        print(f"{row['intervals']:9d} {row['wall_s']:8.3f} {row['build_s']:8.3f} "
              f"{row['solve_s']:8.3f} {row['iterations']:6d} {row['fine_solve_s']:8.3f} "
              f"{row['fine_iterations']:7d} {1e3 * per:10.2f} "
              f"{row['resolve_wall_s']:10.3f} {row['resolve_iterations']:6d} "
              f"{1e6 * per / row['intervals']:14.1f}")
    out["scaling"] = sc
    n0, n1 = sc[0], sc[-1]
    ratio = n1["intervals"] / n0["intervals"]
    growth = {"solve": (n1["solve_s"] / n0["solve_s"]) / ratio,
              "wall": (n1["wall_s"] / n0["wall_s"]) / ratio,
              "per_iteration": ((n1["solve_s"] / n1["iterations"])
                                / (n0["solve_s"] / n0["iterations"])) / ratio,
              "fine_per_iteration": (n1["fine_per_iteration_s"] / n0["fine_per_iteration_s"]) / ratio,
              "fine_solve": (n1["fine_solve_s"] / n0["fine_solve_s"]) / ratio,
              "iterations": n1["iterations"] / n0["iterations"],
              "fine_iterations": n1["fine_iterations"] / n0["fine_iterations"]}
    print(f"growth {n0['intervals']} -> {n1['intervals']} intervals relative to linear: IPOPT "
          f"time {growth['solve']:.2f} (fine-mesh solve alone {growth['fine_solve']:.2f}), wall "
          f"time {growth['wall']:.2f}, time per IPOPT iteration {growth['per_iteration']:.2f} "
          f"(fine mesh {growth['fine_per_iteration']:.2f}); iterations x{growth['iterations']:.2f} "
          f"(fine mesh x{growth['fine_iterations']:.2f})")
    out["growth_relative_to_linear"] = growth
    print("\nderivative paths of the NLP, one uniform 'time' solve from the guess: build s, "
          "IPOPT ms per iteration")
    print(f"{'intervals':>9} " + " ".join(f"{d + ' build':>15} {d + ' ms/it':>15}"
                                         for d in ("assembled", "sx", "mx")))
    dp = derivative_paths(sizes)
    for row in dp:
        print(f"{row['intervals']:9d} " + " ".join(
            f"{row[d]['build_s']:15.3f} {1e3 * row[d]['per_iteration_s']:15.2f}"
            for d in ("assembled", "sx", "mx")))
    out["derivative_paths"] = dp
    res_dir = Path(__file__).resolve().parent / "results"
    res_dir.mkdir(exist_ok=True)
    write_atomic(res_dir / "bench_optimize.json", json.dumps(out, indent=2, default=float) + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
