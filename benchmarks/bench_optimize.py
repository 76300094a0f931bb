"""Work-precision benchmark of ``winchocp.optimize`` against CasADi Opti and rockit (issue 16).

Problems (paper data, Mmax = 80 N m, taut margin 0): case 1 ``time``, case 1 ``effort`` at
T = 15 s, case 3 ``time``, case 4 ``time``.  References: shooting on the known arc structure,
independent of winchocp's optimal-control code (:mod:`ocp_references`, ~1e-12 relative).

Tools, each swept over its accuracy knob from cheap to expensive:

- ``winchocp``: ``optimize(case, objective, tol=tol, max_intervals=25000)`` (the full method:
  structure, switching times, refinement, IDAS verification), tol from 1e-2 down to 1e-11;
  for ``effort`` also ``control="linear"`` (its piecewise-linear interior torque);
- ``Opti``: CasADi ``Opti`` with ``expand=True`` (IPOPT), Radau IIA direct collocation of
  degree 3 on N uniform intervals, written here (vectorised with ``Function.map``) on the
  package's DAE functions ``(t, x, z, p) -> ode, alg, taut`` of ``models.DAE`` (the
  equations of docs/model.md; S algebraic, piecewise-constant torque, S/ms >= 0, 0 <= x <= l);
- ``rockit``: rockit ``DirectCollocation(N, degree=3, scheme="radau")`` on the same DAE
  functions, ``expand=True``;

N doubling from 10.  A sweep stops at the first setting whose error is below the smallest
level, or whose first answer takes longer than the cap (``CAP_S``).

For each error level (1e-3 ... 1e-8 relative of T* or J*) a tool's time is that of the
cheapest setting of its sweep reaching it (chosen knowing the reference: the best case for
every tool), "not reached" if none within the cap.  Two times: *first answer* (fresh build:
``winchocp.clear_caches()`` / a new Opti / a new rockit Ocp, then the solve) and *re-solve*
(the built problem solved again: one solve with Mmax = 78 first, untimed, then the timed
solve at Mmax = 80 from it, so that every tool really iterates -- winchocp returns an
identical repeated call from its cache).  Each is the median of ``REPEAT`` measurements
taken interleaved over the tools (settings whose first answer exceeds ``LONG_S`` once).

Run: ``python benchmarks/bench_optimize.py [--quick]``.  A full run writes
``benchmarks/results/bench_optimize.{txt,json,png}`` (atomically, together); ``--quick``
(cap 5 s, one repeat, problems ex1 only) writes nothing.
"""
from __future__ import annotations

import argparse
import io
import json
import sys
import time
from contextlib import redirect_stdout
from pathlib import Path

import casadi as ca
import numpy as np

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE.parent))
sys.path.insert(0, str(HERE))

import winchocp  # noqa: E402
from winchocp import optimize  # noqa: E402
from winchocp.fileio import output_set, write_atomic  # noqa: E402
from winchocp.models import get_model  # noqa: E402

from ocp_references import references  # noqa: E402

MMAX, MMAX_OTHER = 80.0, 78.0
T_EFFORT = 15.0
DEGREE = 3
LEVELS = (1e-3, 1e-4, 1e-5, 1e-6, 1e-8)
PROBLEMS = (("ex1", "time"), ("ex1", "effort"), ("ex3", "time"), ("ex4", "time"))
T_GUESS = {"ex1": 3.4, "ex3": 3.5, "ex4": 2.8}
CAP_S, REPEAT, LONG_S = 60.0, 3, 10.0
TOLS = tuple(float(f"{10 ** (-k / 2):.0e}") for k in range(4, 23))       # 1e-2 ... 1e-11
INTERVALS = tuple(10 * 2 ** k for k in range(13))                          # 10 ... 40960
IPOPT = {"ipopt.print_level": 0, "print_time": False, "ipopt.sb": "yes", "ipopt.tol": 1e-12,
         "ipopt.max_iter": 3000, "expand": True}


def problem_params(case, objective, Mmax):
    return {"Mmax": Mmax, **({"T": T_EFFORT} if objective == "effort" else {})}


# -- winchocp ------------------------------------------------------------------------------
class Winchocp:
    knob = "tol"

    def __init__(self, control="constant"):
        self.control = control
        self.name = "winchocp" if control == "constant" else "winchocp linear"
        self.ladder = TOLS

    def applies(self, case, objective):
        return self.control == "constant" or objective == "effort"

    def _call(self, case, objective, tol, Mmax):
        return optimize(case, objective, params=problem_params(case, objective, Mmax), tol=tol,
                        max_intervals=25_000, control=self.control)

    def first(self, case, objective, tol):
        winchocp.clear_caches()
        t0 = time.perf_counter()
        res = self._call(case, objective, tol, MMAX)
        return time.perf_counter() - t0, res.objective_value, res.status

    def resolve(self, case, objective, tol):
        self._call(case, objective, tol, MMAX_OTHER)
        t0 = time.perf_counter()
        res = self._call(case, objective, tol, MMAX)
        return time.perf_counter() - t0, res.objective_value, res.status


# -- the DAE functions for Opti and rockit -------------------------------------------------
class Dae:
    """The case's DAE as CasADi Functions of (t, x, z, p) and its parameter vector."""

    def __init__(self, case):
        model = get_model(case)
        dae = model.dae({})
        values, _ = model.resolve({})
        self.p_num = model.p_vector(values, 0)
        self.i_M = list(dae.p_names).index("M")
        self.l = float(values["l"])
        args = [dae.t, dae.x, dae.z, dae.p]
        self.ode = ca.Function("ode", args, [dae.ode])
        self.alg = ca.Function("alg", args, [dae.alg])
        self.taut = ca.Function("taut", args, [dae.outputs["taut"]])
        self.time_dependent = bool(ca.depends_on(ca.vertcat(dae.ode, dae.alg, dae.outputs["taut"]),
                                                 dae.t))

    def p_rows(self, M):
        """Parameter matrix: one column per entry of the row ``M`` (torques)."""
        n = M.shape[1]
        return ca.vertcat(*[M if i == self.i_M else ca.DM.ones(1, n) * v
                            for i, v in enumerate(self.p_num)])


def radau_matrices(degree):
    """Radau IIA points tau (degree) and C[i, j]: the derivative at tau_j of the Lagrange
    basis polynomial i on (0, tau_1 .. tau_d)."""
    tau = np.append(0.0, ca.collocation_points(degree, "radau"))
    C = np.zeros((degree + 1, degree))
    for i in range(degree + 1):
        coef = np.poly1d([1.0])
        for k in range(degree + 1):
            if k != i:
                coef *= np.poly1d([1.0, -tau[k]]) / (tau[i] - tau[k])
        C[i, :] = np.polyder(coef)(tau[1:])
    return tau, C


class Opti:
    name, knob = "Opti", "N"
    ladder = INTERVALS

    def applies(self, case, objective):
        return True

    def build(self, case, objective, N):
        d = Dae(case)
        tau, C = radau_matrices(DEGREE)
        opti = ca.Opti()
        Mmax = opti.parameter()
        X = opti.variable(2, N * DEGREE + 1)
        S = opti.variable(1, N * DEGREE)
        U = opti.variable(1, N)
        T = opti.variable() if objective == "time" else T_EFFORT
        h = T / N
        # columns k*DEGREE + j - 1: interval k, point j (1 .. DEGREE)
        cols = [X[:, i: i + (N - 1) * DEGREE + 1: DEGREE] for i in range(DEGREE + 1)]   # 2 x N
        Xc = ca.reshape(ca.vertcat(*cols[1:]), 2, N * DEGREE)
        XP = ca.reshape(ca.vertcat(*[sum(C[i, j] * cols[i] for i in range(DEGREE + 1))
                                     for j in range(DEGREE)]), 2, N * DEGREE)
        kk = np.repeat(np.arange(N), DEGREE) + np.tile(tau[1:], N)
        tc = h * ca.DM(kk).T
        P = d.p_rows(ca.reshape(ca.repmat(U, DEGREE, 1), 1, N * DEGREE))
        n = N * DEGREE
        opti.subject_to(XP == h * d.ode.map(n)(tc, Xc, S, P))
        opti.subject_to(d.alg.map(n)(tc, Xc, S, P) == 0)
        opti.subject_to(d.taut.map(n)(tc, Xc, S, P) >= 0)
        opti.subject_to(X[:, 0] == 0)
        opti.subject_to(X[0, -1] == d.l)
        opti.subject_to(X[1, -1] == 0)
        opti.subject_to(opti.bounded(-Mmax, U, Mmax))
        opti.subject_to(opti.bounded(0, X[0, :], d.l))
        cost = T if objective == "time" else h * ca.sumsqr(U)
        if objective == "time":
            opti.subject_to(T >= 0.1)
        opti.minimize(cost)
        T0 = T_GUESS[case] if objective == "time" else T_EFFORT
        tt = np.linspace(0, 1, N * DEGREE + 1)
        opti.set_initial(X, np.vstack([d.l * tt, np.full_like(tt, d.l / T0)]))
        opti.set_initial(S, 100.0)
        opti.set_initial(U, 60.0)
        if objective == "time":
            opti.set_initial(T, T0)
        opti.solver("ipopt", dict(IPOPT))
        return opti, Mmax, cost

    def first(self, case, objective, N):
        t0 = time.perf_counter()
        opti, Mmax, cost = self.build(case, objective, N)
        opti.set_value(Mmax, MMAX)
        sol = _solve(opti)
        return time.perf_counter() - t0, _value(sol, cost), _stat(sol)

    def resolve(self, case, objective, N):
        opti, Mmax, cost = self.build(case, objective, N)
        opti.set_value(Mmax, MMAX_OTHER)
        sol = _solve(opti)
        opti.set_initial(sol.value_variables())
        opti.set_value(Mmax, MMAX)
        t0 = time.perf_counter()
        sol = _solve(opti)
        return time.perf_counter() - t0, _value(sol, cost), _stat(sol)


def _solve(opti):
    try:
        return opti.solve()
    except RuntimeError:
        return opti.debug


def _value(sol, expr):
    try:
        return float(sol.value(expr))
    except RuntimeError:
        return float("nan")


def _stat(sol):
    try:
        return sol.stats()["return_status"]
    except (RuntimeError, KeyError, AttributeError):
        return "failed"


class Rockit:
    name, knob = "rockit", "N"
    ladder = INTERVALS

    def applies(self, case, objective):
        return True

    def build(self, case, objective, N):
        from rockit import DirectCollocation, FreeTime, Ocp

        d = Dae(case)
        T0 = T_GUESS[case] if objective == "time" else T_EFFORT
        ocp = Ocp(T=FreeTime(T0)) if objective == "time" else Ocp(T=T_EFFORT)
        x, v, S, M = ocp.state(), ocp.state(), ocp.algebraic(), ocp.control()
        Mmax = ocp.parameter()
        X, P = ca.vertcat(x, v), d.p_rows(M)
        t = ocp.t if d.time_dependent else 0     # rockit refuses a t that the DAE ignores
        ode = d.ode(t, X, S, P)
        ocp.set_der(x, ode[0])
        ocp.set_der(v, ode[1])
        ocp.add_alg(d.alg(t, X, S, P))
        ocp.subject_to(ocp.at_t0(x) == 0)
        ocp.subject_to(ocp.at_t0(v) == 0)
        ocp.subject_to(ocp.at_tf(x) == d.l)
        ocp.subject_to(ocp.at_tf(v) == 0)
        ocp.subject_to(-Mmax <= (M <= Mmax))
        ocp.subject_to(d.taut(t, X, S, P) >= 0)
        ocp.subject_to(0 <= (x <= d.l))
        ocp.add_objective(ocp.T if objective == "time" else ocp.integral(M**2))
        ocp.set_initial(x, d.l * ocp.t / T0)      # rockit 0.6.7: a guess as an expression of t
        ocp.set_initial(v, d.l / T0)
        ocp.set_initial(S, 100.0)
        ocp.set_initial(M, 60.0)
        ocp.solver("ipopt", dict(IPOPT))
        ocp.method(DirectCollocation(N=N, degree=DEGREE, scheme="radau"))
        return ocp, Mmax

    def _solve(self, ocp):
        try:
            sol = ocp.solve()
        except RuntimeError:
            sol = ocp.non_converged_solution
        return sol, _value(sol, ocp.objective), _stat_rockit(sol)

    def first(self, case, objective, N):
        t0 = time.perf_counter()
        with redirect_stdout(io.StringIO()):
            ocp, Mmax = self.build(case, objective, N)
            ocp.set_value(Mmax, MMAX)
            _, val, st = self._solve(ocp)
        return time.perf_counter() - t0, val, st

    def resolve(self, case, objective, N):
        with redirect_stdout(io.StringIO()):
            ocp, Mmax = self.build(case, objective, N)
            ocp.set_value(Mmax, MMAX_OTHER)
            sol, _, _ = self._solve(ocp)
            # warm start from that solution through rockit's Opti (its solve() does not)
            opti = ocp._method.opti
            w = np.nan_to_num(np.asarray(sol.sol.sol.value(opti.x), float).ravel())
            ca.Opti.set_initial(opti, opti.x, w)
            ocp.set_value(Mmax, MMAX)
            t0 = time.perf_counter()
            _, val, st = self._solve(ocp)
        return time.perf_counter() - t0, val, st


def _stat_rockit(sol):
    try:
        return sol.stats["return_status"]
    except (AttributeError, KeyError, TypeError, RuntimeError):
        return "?"


# -- the sweep, the choice per level, the repeats ------------------------------------------
def relative_error(value, ref):
    return abs(value - ref) / abs(ref) if np.isfinite(value) else float("inf")


def sweep(tool, case, objective, ref, cap, log):
    """One first answer and one re-solve per setting, from cheap to expensive, until the
    smallest level is reached or a first answer exceeds ``cap``: list of row dicts."""
    rows = []
    for setting in tool.ladder:
        t1, v1, st1 = tool.first(case, objective, setting)
        t2, v2, st2 = tool.resolve(case, objective, setting)
        row = dict(setting=setting, first=[t1], resolve=[t2], error=relative_error(v1, ref),
                   resolve_error=relative_error(v2, ref), value=v1, status=st1,
                   resolve_status=st2)
        rows.append(row)
        log(f"    {tool.name:15} {tool.knob}={setting:<8g} first {t1:8.3f} s  re-solve {t2:8.3f} s"
            f"  error {row['error']:.2e} / {row['resolve_error']:.2e}  [{st1}]")
        if max(row["error"], row["resolve_error"]) <= min(LEVELS) or t1 > cap:
            break
        if len(rows) >= 2:         # skip a setting predicted to exceed the cap
            growth = max(1.0, t1 / rows[-2]["first"][0])
            if t1 * growth > cap:
                row["stopped"] = f"next setting predicted at {t1 * growth:.0f} s > cap"
                log(f"    {tool.name:15} stopped: {row['stopped']}")
                break
    return rows


def choose(rows, level, cap):
    """The cheapest row whose first answer and re-solve both reach ``level`` within ``cap``."""
    for row in rows:
        if max(row["error"], row["resolve_error"]) <= level:
            return row if min(row["first"]) <= cap else None
    return None


def repeat_chosen(tools, sweeps, repeat):
    """Further measurements of every chosen row, interleaved over the tools (rows whose first
    answer exceeds LONG_S are measured once)."""
    for _ in range(repeat - 1):
        for key, tool in tools:
            for row in sweeps[key]["chosen_rows"]:
                if row["first"][0] > LONG_S:
                    continue
                case, objective = key[1], key[2]
                row["first"].append(tool.first(case, objective, row["setting"])[0])
                row["resolve"].append(tool.resolve(case, objective, row["setting"])[0])


def median(xs):
    return float(np.median(xs))


# -- output ---------------------------------------------------------------------------------
def table(problems, tools, sweeps, refs):
    lines = []
    for case, objective in problems:
        ref = refs[(case, objective)]
        label = f"{case} {objective}" + (f" (T = {T_EFFORT:g} s)" if objective == "effort" else "")
        lines.append(f"\n{label}: reference {ref:.13g}")
        lines.append(f"{'tool':16} {'level':>6} {'setting':>12} {'error':>9} {'first s':>9} "
                     f"{'ratio':>7} {'re-solve s':>10} {'ratio':>7}")
        for level in LEVELS:
            base = sweeps.get(("winchocp", case, objective), {}).get("levels", {}).get(level)
            for tool in tools:
                entry = sweeps.get((tool.name, case, objective))
                if entry is None:
                    continue
                got = entry["levels"][level]
                if got is None:
                    lines.append(f"{tool.name:16} {level:6.0e} {'not reached':>12}")
                    continue
                r1 = got["first_s"] / base["first_s"] if base else float("nan")
                r2 = got["resolve_s"] / base["resolve_s"] if base else float("nan")
                lines.append(f"{tool.name:16} {level:6.0e} {tool.knob + '=' + format(got['setting'], 'g'):>12} "
                             f"{got['error']:9.1e} {got['first_s']:9.3f} {r1:7.2f} "
                             f"{got['resolve_s']:10.3f} {r2:7.2f}")
    return lines


def _own(sweeps, names, case, objective, level, kind):
    """The fastest of the winchocp variants ``names`` reaching ``level`` (None if none)."""
    got = [sweeps[(n, case, objective)]["levels"][level] for n in names
           if (n, case, objective) in sweeps]
    got = [g for g in got if g is not None]
    return min(got, key=lambda g: g[kind]) if got else None


def targets(problems, tools, sweeps, names=("winchocp",)):
    """Issue 16: at levels <= 1e-4 winchocp (the fastest of the variants ``names``) faster
    than every other tool (first answer and re-solve); at 1e-3 within 1.5x of the fastest."""
    lines, ok_all = [], True
    for case, objective in problems:
        for level in LEVELS:
            for kind in ("first_s", "resolve_s"):
                own = _own(sweeps, names, case, objective, level, kind)
                others = [sweeps[(t.name, case, objective)]["levels"][level] for t in tools
                          if not t.name.startswith("winchocp") and (t.name, case, objective) in sweeps]
                times = [o[kind] for o in others if o is not None]
                if own is None:
                    ok, why = False, "winchocp did not reach it"
                elif level >= 1e-3:
                    best = min(times + [own[kind]])
                    ok, why = own[kind] <= 1.5 * best, f"{own[kind]:.3f} s, fastest {best:.3f} s"
                else:
                    best = min(times) if times else float("inf")
                    ok, why = own[kind] < best, (f"{own[kind]:.3f} s, fastest other "
                                                 f"{best:.3f} s" if times else
                                                 f"{own[kind]:.3f} s, no other tool reached it")
                ok_all &= ok
                name = "first answer" if kind == "first_s" else "re-solve"
                lines.append(f"{'PASS' if ok else 'FAIL'}  {case} {objective:6} {level:.0e} "
                             f"{name:12}: {why}")
    return lines, ok_all


def plot(problems, tools, sweeps) -> bytes:
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, len(problems), figsize=(4.2 * len(problems), 4.0), squeeze=False)
    colors = {"winchocp": "C0", "winchocp linear": "C3", "Opti": "C1", "rockit": "C2"}
    for ax, (case, objective) in zip(axes[0], problems):
        for tool in tools:
            entry = sweeps.get((tool.name, case, objective))
            if entry is None:
                continue
            rows = entry["rows"]
            err = [max(r["error"], r["resolve_error"], 1e-16) for r in rows]
            for kind, style in (("first", "-"), ("resolve", "--")):
                ax.loglog(err, [median(r[kind]) for r in rows], style, marker="o", ms=3,
                          color=colors[tool.name],
                          label=f"{tool.name} {'first answer' if kind == 'first' else 're-solve'}")
        for level in LEVELS:
            ax.axvline(level, color="0.85", lw=0.8, zorder=0)
        ax.invert_xaxis()
        ax.set_xlabel("relative error of the optimum")
        ax.set_title(f"{case} {objective}" + (f" (T = {T_EFFORT:g} s)" if objective == "effort" else ""))
        ax.grid(True, which="major", alpha=0.3)
    axes[0][0].set_ylabel("wall time (s)")
    axes[0][-1].legend(fontsize=7, loc="upper left")
    fig.tight_layout()
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=110)
    plt.close(fig)
    return buf.getvalue()


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--quick", action="store_true",
                    help="case 1 only, cap 5 s, one repeat; writes no file")
    args = ap.parse_args(argv)
    problems = PROBLEMS[:2] if args.quick else PROBLEMS
    cap, repeat = (5.0, 1) if args.quick else (CAP_S, REPEAT)
    tools = [Winchocp(), Winchocp("linear"), Opti(), Rockit()]
    out_lines = []

    def log(msg):
        print(msg, flush=True)

    t_start = time.perf_counter()
    refs = references(T_EFFORT, problems)
    optimize("ex1", "time")                      # imports and lazy loading, untimed
    sweeps, order = {}, []
    for case, objective in problems:
        log(f"sweep {case} {objective}")
        for tool in tools:
            if tool.applies(case, objective):
                key = (tool.name, case, objective)
                sweeps[key] = dict(rows=sweep(tool, case, objective, refs[(case, objective)], cap,
                                              log))
                order.append((key, tool))
    for key, _ in order:
        chosen = {lv: choose(sweeps[key]["rows"], lv, cap) for lv in LEVELS}
        sweeps[key]["chosen_rows"] = list({id(r): r for r in chosen.values() if r}.values())
        sweeps[key]["chosen"] = chosen
    repeat_chosen(order, sweeps, repeat)
    for key, _ in order:
        sweeps[key]["levels"] = {
            lv: None if r is None else dict(setting=r["setting"], error=max(r["error"], r["resolve_error"]),
                                            first_s=median(r["first"]), resolve_s=median(r["resolve"]),
                                            repeats=len(r["first"]), status=r["status"])
            for lv, r in sweeps[key]["chosen"].items()}
    head = [f"work-precision, Mmax {MMAX:g} N m, Radau degree {DEGREE}; time per level: the "
            f"cheapest setting reaching it, median of up to {repeat} (cap {cap:g} s); ratios "
            f"to winchocp; {'QUICK run' if args.quick else 'full run'}"]
    out_lines = head + table(problems, tools, sweeps, refs)
    tl, ok = targets(problems, tools, sweeps)
    tl2, ok2 = targets(problems, tools, sweeps, ("winchocp", "winchocp linear"))
    out_lines += (["", "issue 16 targets, winchocp with its default control (piecewise constant):"]
                  + tl + ["", "the same, winchocp's faster of control='constant' and 'linear' "
                          "(effort):"] + tl2 + [f"total {time.perf_counter() - t_start:.0f} s"])
    print("\n".join(out_lines))
    data = dict(references={f"{c} {o}": v for (c, o), v in refs.items()}, levels=LEVELS,
                cap_s=cap, repeat=repeat, all_targets_pass=ok, all_targets_pass_best_variant=ok2,
                runs=[dict(tool=k[0], case=k[1], objective=k[2], knob=t.knob, sweep=sweeps[k]["rows"],
                           levels={f"{lv:.0e}": sweeps[k]["levels"][lv] for lv in LEVELS})
                      for k, t in order])
    text = json.dumps(data, indent=1, default=float) + "\n"
    png = plot(problems, tools, sweeps)
    if args.quick:                  # built (so that the code runs) but not written
        return 0
    res = HERE / "results"
    with output_set():
        write_atomic(res / "bench_optimize.txt", "\n".join(out_lines) + "\n")
        write_atomic(res / "bench_optimize.json", text)
        write_atomic(res / "bench_optimize.png", png)
    return 0


if __name__ == "__main__":
    sys.exit(main())
