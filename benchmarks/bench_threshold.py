"""Threshold torque: Newton on a regular characterisation vs bisection on simulations.

Run: ``python benchmarks/bench_threshold.py [--tol 1e-10] [--cases ex1,ex3,...]``.

For each case, side by side in one run:

* ours: ``winchocp.threshold`` (threshold + dM*/dp for every physical parameter), its
  integrator calls, the calls and time spent on the sensitivities alone, wall time;
* bisection: ``winchocp.simulate`` (CVODES, the same tolerances) at the midpoint of a bracket
  [ms(x0) g r, 2 max_x ms g r] (doubled until it winds) until the bracket is narrower than ``tol`` M* -- the way the
  paper's numbers were found (40.25 fails, 40.254 winds).  A run "winds" iff its status is
  ``fully_wound``; a run that reaches t_end without stalling is extended (x10, up to 1e6 s).
  Its sensitivities would need two more bisections per parameter (central differences),
  so their cost is reported as 2 n_p times the bisection.

Targets (issue 3): <= 12 integrator calls per threshold, >= 5x faster than bisection, and
the sensitivities for all parameters costing no more than two extra solves.
"""
from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import importlib

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))  # the checkout, as the other benchmarks
import winchocp  # noqa: E402
from winchocp import simulate  # noqa: E402

search = importlib.import_module("winchocp.thresholds.search")  # the characterisations' shared integration

CASES = {
    "ex1": ("ex1", {}),
    "ex2": ("ex2", {}),
    "ex3 gr=0.02": ("ex3", {"gr": 0.02}),
    "ex3 gr=0.044": ("ex3", {"gr": 0.044}),
    "ex3 annulus": ("ex3", {"gr": 0.044, "inertia": "annulus"}),
    "ex4": ("ex4", {}),
}


def winds(case, params, M, t_end):
    """(wound?, integrator calls) of one simulation decision at torque M."""
    calls = 0
    while True:
        tr = simulate(case, {**params, "M": M}, method="cvodes", t_end=t_end, rtol=1e-10,
                      atol=1e-12, raise_on_failure=False)
        calls += tr.stats.integrator_calls
        stalled = any(e.name == "stalled" for e in tr.events)
        if tr.status != "t_end" or stalled or t_end >= 1e6:
            return tr.status == "fully_wound", calls
        t_end *= 10


def bisection(case, params, lo, hi, tol, t_end):
    sims = calls = 0
    while hi - lo > tol * hi:
        mid = 0.5 * (lo + hi)
        ok, c = winds(case, params, mid, t_end)
        sims, calls = sims + 1, calls + c
        lo, hi = (lo, mid) if ok else (mid, hi)
    return hi, sims, calls


def ours(case, params):
    """Threshold with sensitivities; integrator calls and time of the sensitivity calls alone."""
    spent = {"calls": 0, "time": 0.0}
    original = search.Search.integrate

    def timed(self, dirs, *args, **kw):
        t0 = time.perf_counter()
        try:
            return original(self, dirs, *args, **kw)
        finally:
            if dirs == "full":
                spent["calls"] += 1
                spent["time"] += time.perf_counter() - t0

    search.Search.integrate = timed
    try:
        winchocp.threshold(case, params, verify=False)  # builds and caches the integrators
        spent.update(calls=0, time=0.0)
        t0 = time.perf_counter()
        res = winchocp.threshold(case, params, verify=False)
        return res, time.perf_counter() - t0, spent
    finally:
        search.Search.integrate = original


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--tol", type=float, default=1e-10, help="relative bracket width (default 1e-10)")
    ap.add_argument("--cases", default=",".join(CASES), help="comma-separated keys of CASES")
    args = ap.parse_args()
    head = (f"{'case':14s} {'M* (ours)':>18s} {'calls':>5s} {'sens calls':>10s} {'t ours':>8s} "
            f"{'sens/solve':>10s} | {'M* (bisection)':>18s} {'sims':>5s} {'calls':>6s} {'t bisect':>9s} "
            f"{'speed-up':>8s} {'w/ sens':>8s}")
    print(head)
    print("-" * len(head))
    for key in args.cases.split(","):
        case, params = CASES[key.strip()]
        res, t_ours, spent = ours(case, params)
        t_sens = spent["time"]
        # bracket: the static torque never winds; twice the static maximum always does
        model_t_end = winchocp.get_model(case).t_end
        simulate(case, {**params, "M": res.static_max}, method="cvodes", t_end=model_t_end)  # caches
        t0 = time.perf_counter()
        lo, hi = res.static_torque * (1 - 1e-12), 2 * res.static_max
        while not winds(case, params, hi, 5 * model_t_end)[0]:  # the bracket (counted in the time)
            lo, hi = hi, 2 * hi
        Mb, sims, calls = bisection(case, params, lo, hi, args.tol, 5 * model_t_end)
        t_bis = time.perf_counter() - t0
        n_p = len(res.sensitivities)
        print(f"{key:14s} {res.threshold:18.12f} {res.integrations:5d} {spent['calls']:10d} "
              f"{t_ours:8.4f} {t_sens / max(t_ours - t_sens, 1e-12):10.2f} | {Mb:18.12f} {sims:5d} "
              f"{calls:6d} {t_bis:9.3f} {t_bis / t_ours:8.1f} {(2 * n_p + 1) * t_bis / t_ours:8.0f}")
        if abs(Mb - res.threshold) > 2 * args.tol * res.threshold:
            print(f"{'':14s} note: bisection differs by {(Mb - res.threshold) / res.threshold:.2e} (relative)")
    print("\ncalls: integrator calls (one CVODES run each; ours include the sensitivity run);"
          "\nsens/solve: time of the sensitivity run / time of the rest of the threshold solve;"
          "\nspeed-up: bisection time / our time (threshold + all sensitivities);"
          "\nw/ sens: the same if bisection also had to give dM*/dp by central differences.")


if __name__ == "__main__":
    main()
