"""Simulation speed: winchocp (IDAS, CVODES) against scipy solve_ivp (LSODA, Radau).

Run: ``python benchmarks/bench_simulate.py [--quick]`` (needs scipy; not a test).

Side by side in one process, interleaved (A B C D, A B C D, ...), median of the repeats:

1. per case, paper data, rtol = 1e-10, atol = 1e-12 everywhere: ``winchocp.simulate`` with
   method idas and cvodes (integrators built by a warm-up run first, then reused) against
   ``solve_ivp`` LSODA and Radau with a hand-written right-hand side (plain Python/numpy,
   written from docs/model.md in ``benchmarks/reference_odes.py``, not taken from the
   package) and the same events (the
   terminal fully_wound / rope_unwound / slack, and the recorded stalled / drum_reversed;
   case 2 restarts at ground_cleared as the package does).  scipy is given the same output
   grid (``t_eval``).  Radau gets no Jacobian (finite differences), as a user would write it.
   Answers are checked: t_final and the final speed of every method agree with the LSODA
   run to a stated tolerance.
2. a batch of runs (1,000; 200 with --quick) of case 1 with random torques and rope/drum
   masses: one ``winchocp.simulate_many`` call against a loop of LSODA runs (and, for
   information, against a loop of single ``simulate`` calls), serially and on two worker
   processes (``workers=2``); the gain of two processes over one on the machine itself is
   measured alongside, since shared machines rarely give two free cores.
3. per-run cost against the number of output points: ``n_points`` 100, 400, 1600.

After section 1, what CasADi's timing of every integrator callback costs on this machine:
CasADi wraps each callback (right-hand side, Jacobian) in two calls of the C library's
clock(), a system call, whatever ``record_time`` says; clock() is timed here through
ctypes and multiplied by the callbacks SUNDIALS counted.  Information only: the target is
measured on the whole run.

The result is the time ratio (scipy time / winchocp time; > 1 means winchocp is faster).
Absolute times are shown for information only.  Integrator statistics: steps and right-hand
side evaluations from ``Trajectory.stats`` (single runs; a mapped batch call reports none),
``nfev``/``njev``/``nlu`` for scipy.  Targets (issue 2): >= 3x LSODA per run, >= 5x for the
batch, a per-run cost flat in n_points.  The table goes to stdout and, atomically, to
``benchmarks/results/bench_simulate.txt``.
"""
from __future__ import annotations

import argparse
import math
import os
import platform
import statistics
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

import casadi  # noqa: E402
import scipy  # noqa: E402

import winchocp  # noqa: E402
from winchocp import get_model, simulate, simulate_many  # noqa: E402
from winchocp.fileio import write_atomic  # noqa: E402

sys.path.insert(0, str(ROOT / "benchmarks"))
from reference_odes import make_problem, scipy_run  # noqa: E402  (right-hand sides from docs/model.md)

RTOL, ATOL = 1e-10, 1e-12
#: reference answer (not timed): DOP853 at rtol 1e-13, atol 1e-15 on the same right-hand side
REF_RTOL, REF_ATOL = 1e-13, 1e-15
#: agreement required between every method and the reference (t_final in s; v_final: 10x that,
#: in m/s).  Case 4
#: at M = 40.254 sits just above its threshold torque (40.25 does not wind): the global error
#: is amplified by orders of magnitude (plain SUNDIALS IDAS at rtol 1e-10 is off by ~4e-5 s).
TOLERANCE = {"ex1": 1e-6, "ex2": 1e-6, "ex3": 1e-6, "ex4": 2e-4}


# -- timing helpers -----------------------------------------------------------------------------
def _burn(n: int) -> int:
    total = 0
    for i in range(n):
        total += i * i
    return total


def two_core_speedup(n: int = 2_000_000, repeats: int = 3) -> float:
    """How much two processes gain over one on this (shared) machine: best of ``repeats``."""
    import multiprocessing
    best = 0.0
    ctx = multiprocessing.get_context("fork" if "fork" in multiprocessing.get_all_start_methods() else None)
    with ctx.Pool(2) as pool:
        pool.map(_burn, [1, 1])
        for _ in range(repeats):
            t0 = time.perf_counter()
            _burn(n), _burn(n)
            serial = time.perf_counter() - t0
            t0 = time.perf_counter()
            pool.map(_burn, [n, n])
            best = max(best, serial / (time.perf_counter() - t0))
    return best



def clock_call_cost(n: int = 20_000, repeats: int = 5) -> float:
    """Seconds one call of the C library's clock() costs on this machine: through ctypes,
    less a ctypes call of labs() (best of ``repeats``).  CasADi times every callback of an
    integrator with two clock() calls (FStats::tic/toc in OracleFunction::calc_function,
    whatever record_time says); clock() reads CLOCK_PROCESS_CPUTIME_ID, a system call that the
    vDSO does not serve."""
    import ctypes
    import ctypes.util
    libc = ctypes.CDLL(ctypes.util.find_library("c"))
    libc.clock.restype, libc.labs.restype = ctypes.c_long, ctypes.c_long
    clock, labs = libc.clock, libc.labs
    best = math.inf
    for _ in range(repeats):
        t0 = time.perf_counter()
        for _ in range(n):
            clock()
        t1 = time.perf_counter()
        for _ in range(n):
            labs(-1)
        t2 = time.perf_counter()
        best = min(best, ((t1 - t0) - (t2 - t1)) / n)
    return max(best, 0.0)


def interleaved(contenders: dict, repeats: int) -> dict:
    """Median wall time of each callable, timed A B C, A B C, ... ."""
    times = {k: [] for k in contenders}
    for _ in range(repeats):
        for name, fun in contenders.items():
            t0 = time.perf_counter()
            fun()
            times[name].append(time.perf_counter() - t0)
    return {k: statistics.median(v) for k, v in times.items()}


def fmt_ms(seconds: float) -> str:
    return f"{1e3 * seconds:9.3f}"


# -- the benchmark ------------------------------------------------------------------------------
def bench_cases(lines, repeats):
    lines.append(f"1. single runs, paper data, rtol = {RTOL:g}, atol = {ATOL:g}; ratio = scipy time / "
                 f"winchocp time (median of {repeats}, interleaved)")
    lines.append(f"|dt|, |dv|: t_final and final v against the reference (DOP853, rtol {REF_RTOL:g}, "
                 f"atol {REF_ATOL:g}, not timed)")
    lines.append(f"{'case':4} {'method':7} {'status':12} {'t_final/s':>16} {'|dt|/s':>9} {'|dv|':>9} "
                 f"{'steps':>6} {'rhs':>7} {'jac/lu':>7} {'ms/run':>9}  (ms: information only)")
    summary, runs_stats = [], {}
    for case in ("ex1", "ex2", "ex3", "ex4"):
        model = get_model(case)
        values, options = model.resolve({})
        phases, y0 = make_problem(case, values, options)
        t_end = model.t_end
        ours = {m: simulate(case, method=m, rtol=RTOL, atol=ATOL) for m in ("idas", "cvodes")}  # warm-up
        theirs = {m: scipy_run(phases, y0, t_end, m) for m in ("LSODA", "Radau")}
        ref = scipy_run(phases, y0, t_end, "DOP853", rtol=REF_RTOL, atol=REF_ATOL)
        ref_t, ref_y = ref[0], ref[1]
        contenders = {
            "idas": lambda c=case: simulate(c, method="idas", rtol=RTOL, atol=ATOL),
            "cvodes": lambda c=case: simulate(c, method="cvodes", rtol=RTOL, atol=ATOL),
            "LSODA": lambda: scipy_run(phases, y0, t_end, "LSODA"),
            "Radau": lambda: scipy_run(phases, y0, t_end, "Radau"),
        }
        med = interleaved(contenders, repeats)
        tol = TOLERANCE[case]
        ok_all = True
        for name in ("idas", "cvodes"):
            tr = ours[name]
            dt, dv = abs(tr.t_final - ref_t), abs(tr.final["v"] - ref_y[1])
            ok = tr.status == ref[6] and dt <= tol and dv <= tol * 10
            ok_all &= ok
            lines.append(f"{case:4} {name:7} {tr.status:12} {tr.t_final:16.10f} {dt:9.1e} {dv:9.1e} "
                         f"{tr.stats.steps:6d} {tr.stats.rhs_evals:7d} {tr.stats.jac_evals:7d} "
                         f"{fmt_ms(med[name])}  {'ok' if ok else 'DISAGREES'}")
        for name in ("LSODA", "Radau"):
            t_f, y_f, evs, nfev, njev, nlu, status = theirs[name]
            dt, dv = abs(t_f - ref_t), abs(y_f[1] - ref_y[1])
            ok = status == ref[6] and dt <= tol and dv <= tol * 10
            ok_all &= ok
            lines.append(f"{case:4} {name:7} {status:12} {t_f:16.10f} {dt:9.1e} {dv:9.1e} {'-':>6} "
                         f"{nfev:7d} {f'{njev}/{nlu}':>7} {fmt_ms(med[name])}  {'ok' if ok else 'DISAGREES'}")
        # the recorded events agree too
        ev_ours = [(e.name, e.t) for e in ours["cvodes"].events]
        ev_ref = ref[2]
        names_ok = sorted(n for n, _ in ev_ours) == sorted(n for n, _ in ev_ref)
        dt_ev = max((abs(a[1] - b[1]) for a, b in zip(sorted(ev_ours), sorted(ev_ref))), default=0.0)
        lines.append(f"     events {', '.join(n for n, _ in ev_ours)}: names {'agree' if names_ok else 'DIFFER'}"
                     f", max |dt| vs reference {dt_ev:.1e} s; agreement tolerance {tol:g} s "
                     f"(v: {10 * tol:g} m/s)")
        summary.append((case, med, ok_all and names_ok))
        runs_stats[case] = {m: tr.stats for m, tr in ours.items()}
        lines.append("")
    lines.append(f"{'case':4} {'LSODA/idas':>11} {'LSODA/cvodes':>13} {'Radau/idas':>11} "
                 f"{'Radau/cvodes':>13} {'idas/cvodes':>12}  answers")
    for case, med, ok in summary:
        lines.append(f"{case:4} {med['LSODA'] / med['idas']:11.2f} {med['LSODA'] / med['cvodes']:13.2f} "
                     f"{med['Radau'] / med['idas']:11.2f} {med['Radau'] / med['cvodes']:13.2f} "
                     f"{med['idas'] / med['cvodes']:12.2f}  {'agree' if ok else 'DISAGREE'}")
    worst = {m: min(med["LSODA"] / med[m] for _, med, _ in summary) for m in ("idas", "cvodes")}
    lines.append("target >= 3x LSODA per run (smallest ratio over the cases): " + ", ".join(
        f"{m} {r:.2f} {'met' if r >= 3 else 'NOT met'}" for m, r in worst.items()))
    lines.append("")
    # what CasADi's timing of every callback costs here (information, not part of the target)
    cost = clock_call_cost()
    lines.append(f"CasADi's callback timer: one clock() costs {1e6 * cost:.2f} us on this machine (ctypes, "
                 "less a labs() call); CasADi makes two per callback of an integrator")
    lines.append(f"{'case':4} {'method':7} {'callbacks':>9} {'timer ms':>9} {'ms/run':>9} {'share':>6} "
                 f"{'LSODA/(run - timer)':>20}  (callbacks: rhs + Jacobian evaluations of the grid "
                 "integrations; the event location's few are not counted)")
    for case, med, _ in summary:
        for name in ("idas", "cvodes"):
            st = runs_stats[case][name]
            calls = st.rhs_evals + st.jac_evals
            tax = 2 * calls * cost
            lines.append(f"{case:4} {name:7} {calls:9d} {1e3 * tax:9.3f} {fmt_ms(med[name])} "
                         f"{tax / med[name]:6.0%} {med['LSODA'] / max(med[name] - tax, 1e-12):20.2f}")
    lines.append("")


def bench_batch(lines, n_runs, repeats):
    rng = np.random.default_rng(2024)
    model = get_model("ex1")
    base, _ = model.resolve({})
    m = rng.uniform(15.0, 25.0, n_runs)
    Mb = rng.uniform(5.0, 15.0, n_runs)
    M = m * base["g"] * base["r"] * rng.uniform(1.02, 1.5, n_runs)  # all above the threshold m g r
    sets = [{"M": float(a), "m": float(b), "Mb": float(c)} for a, b, c in zip(M, m, Mb)]
    problems = [make_problem("ex1", {**base, **s}) for s in sets]

    results = {}

    def ours(method, workers=1):
        key = method if workers == 1 else f"{method}, {workers} workers"
        results[key] = simulate_many("ex1", sets, method=method, rtol=RTOL, atol=ATOL, workers=workers)

    def lsoda():
        results["LSODA"] = [scipy_run(ph, y0, model.t_end, "LSODA") for ph, y0 in problems]

    def one_by_one():
        results["cvodes, one by one"] = [simulate("ex1", s, method="cvodes", rtol=RTOL, atol=ATOL)
                                         for s in sets]

    simulate_many("ex1", sets[:8], method="idas", rtol=RTOL, atol=ATOL)  # warm-up
    simulate_many("ex1", sets[:8], method="cvodes", rtol=RTOL, atol=ATOL)
    med = interleaved({"idas": lambda: ours("idas"), "cvodes": lambda: ours("cvodes"),
                       "idas, 2 workers": lambda: ours("idas", 2), "cvodes, 2 workers": lambda: ours("cvodes", 2),
                       "LSODA": lsoda, "cvodes, one by one": one_by_one}, repeats)
    ref_t = np.array([r[0] for r in results["LSODA"]])
    ref_status = [r[6] for r in results["LSODA"]]
    lines.append(f"2. batch: {n_runs} runs of ex1, random M, m, Mb (all winding), simulate_many vs a loop "
                 f"of solve_ivp LSODA (median of {repeats}, interleaved)")
    lines.append(f"{'method':18} {'ms/run':>9} {'LSODA/ours':>11} {'max|dt_final|/s':>16} {'status agree':>13} "
                 f"{'mean rhs/run':>13}")
    nfev = np.mean([r[3] for r in results["LSODA"]])
    ratios = {}
    for name in ("idas", "cvodes", "idas, 2 workers", "cvodes, 2 workers", "cvodes, one by one"):
        trs = results[name]
        dt = float(np.max(np.abs(np.array([t.t_final for t in trs]) - ref_t)))
        agree = sum(t.status == s for t, s in zip(trs, ref_status))
        ratios[name] = med["LSODA"] / med[name]
        lines.append(f"{name:18} {fmt_ms(med[name] / n_runs)} {ratios[name]:11.2f} {dt:16.1e} "
                     f"{agree:>6d}/{n_runs:<6d} {'n/a':>13}")
    lines.append(f"{'LSODA':18} {fmt_ms(med['LSODA'] / n_runs)} {1.0:11.2f} {0.0:16.1e} {'-':>13} {nfev:13.0f}")
    lines.append(f"simulate_many vs simulate one by one (cvodes): {med['cvodes, one by one'] / med['cvodes']:.2f}x")
    lines.append(f"this machine, two processes of a pure-Python loop against one after the other: "
                 f"{two_core_speedup():.2f}x (2.00 = two free cores)")
    lines.append("target >= 5x LSODA for the batch: " + ", ".join(
        f"{m} {ratios[m]:.2f} {'met' if ratios[m] >= 5 else 'NOT met'}"
        for m in ("idas", "cvodes", "idas, 2 workers", "cvodes, 2 workers")))
    lines.append("")


def bench_points(lines, repeats):
    lines.append(f"3. per-run cost vs output points (simulate, n_points per t_end; median of {repeats}, "
                 "interleaved); ratio = time(n) / time(100)")
    lines.append(f"{'case':4} {'method':7} {'points@100':>10} {'points@1600':>11} {'400/100':>8} "
                 f"{'1600/100':>9} {'steps@100':>9} {'steps@1600':>10}")
    worst = 0.0
    for case in ("ex1", "ex2", "ex3", "ex4"):
        for method in ("idas", "cvodes"):
            runs = {n: simulate(case, method=method, rtol=RTOL, atol=ATOL, n_points=n) for n in (100, 400, 1600)}
            med = interleaved({n: (lambda n=n: simulate(case, method=method, rtol=RTOL, atol=ATOL, n_points=n))
                               for n in (100, 400, 1600)}, repeats)
            worst = max(worst, med[1600] / med[100])
            lines.append(f"{case:4} {method:7} {runs[100].t.size:10d} {runs[1600].t.size:11d} "
                         f"{med[400] / med[100]:8.2f} {med[1600] / med[100]:9.2f} "
                         f"{runs[100].stats.steps:9d} {runs[1600].stats.steps:10d}")
    lines.append(f"largest time(1600)/time(100): {worst:.2f} (1.0 = flat; the grid is output only)")
    lines.append("")


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="fewer repeats, 200 batch runs")
    ap.add_argument("--out", type=Path, default=ROOT / "benchmarks" / "results" / "bench_simulate.txt")
    args = ap.parse_args(argv)
    repeats = 5 if args.quick else 15
    lines = [f"winchocp {winchocp.__version__} simulate benchmark{' (--quick)' if args.quick else ''}: "
             f"python {platform.python_version()}, casadi {casadi.__version__}, scipy {scipy.__version__}, "
             f"numpy {np.__version__}, {os.cpu_count()} cores, {platform.machine()}",
             ""]
    t0 = time.perf_counter()
    bench_cases(lines, repeats)
    bench_batch(lines, 200 if args.quick else 1000, 1 if args.quick else 3)
    bench_points(lines, repeats)
    lines.append(f"(benchmark wall time {time.perf_counter() - t0:.0f} s)")
    text = "\n".join(lines) + "\n"
    sys.stdout.write(text)
    write_atomic(args.out, text)
    print(f"written to {args.out}", file=sys.stderr)
    return 0


if __name__ == "__main__":
    sys.exit(main())
