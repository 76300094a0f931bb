"""Batch simulation speed: runs per second against batch size, for every case (issue 15).

Run: ``python benchmarks/bench_batch.py [--quick]`` (needs scipy; the compiled reference
needs numba: ``pip install "winchocp[bench]"``; not a test).

Per case, random parameters (fixed seeds) in ranges where every outcome of the case occurs:

- ex1: M in [45, 80] N m, Mb in [5, 20] kg (the issue's batch: fully wound, or running off
  at once below m g r = 49.05 N m);
- ex2: M in [-20, 80] N m, Mb in [5, 20] kg, x0 in [0, 75] m (winding through
  ground_cleared, paying out through ground_touched, rope_unwound, slack, t_end);
- ex3: M in [45, 60] N m, Mb in [5, 20] kg, gr in [0.005, 0.05] m (wound, stalled and run
  back, oscillating until t_end);
- ex4: M in [35, 50] N m, Mb in [5, 20] kg (wound with drum_reversed, stalled and run back).

All at rtol 1e-10, atol 1e-12, CVODES (``--method``), the case's default t_end and
n_points.  Batches of 10, 100, 1,000, 10,000 and 100,000 runs (--quick: 10, 100, 1,000),
the first N of one draw.  Side by side in one process, interleaved (A B C ..., A B C ...,
median of the repeats; up to 1,000 runs every path but LSODA is called once untimed first,
to build its integrators):

- ``simulate_many(..., engine="stacked")`` with ``keep="summary"`` and ``keep="trajectory"``
  (the stacked engine; "n/a" while ``simulate_many`` has no ``engine`` argument);
- ``engine="lockstep"`` (today's per-run path; without the argument where it does not
  exist), both keeps, up to 10,000 runs;
- a loop of scipy ``solve_ivp`` LSODA runs with the same events and the same output grid
  (``benchmarks/reference_odes.py``: right-hand sides and events written by hand from
  docs/model.md), up to 1,000 runs;
- trajectories are kept up to 10,000 runs (memory: ~235 KB a run at the peak);
- the compiled explicit reference, the physical limit: DOP853 in numba on the same
  hand-written ODEs (``benchmarks/dop853_numba.py``: scipy's coefficients and step control,
  events on the dense output), the batch in one call (compilation excluded).

Nothing is extrapolated: a path is reported only at the sizes it ran.  Ratios at 1,000 runs:
against lockstep with the same ``keep`` (LSODA and the limit: against lockstep with
``keep="trajectory"``), against LSODA, and the fraction of the limit
(runs/s / runs/s of the compiled reference, at every size).  Accuracy: on the first 200
runs of the 1,000-run batch, the largest event-time difference of each path against single
``winchocp.simulate`` runs at rtol 1e-12 (atol 1e-14), and the runs whose events (names and
counts) or status differ from them.  Self-check: the numba reference against scipy's DOP853
(``solve_ivp``) on 5 runs of each case at rtol 1e-10 (final times within 1e-9 s).

Targets (issue 15), printed PASS/FAIL: case 1, 1,000 runs: stacked >= 10x lockstep (same
keep) and >= 15x LSODA, every event within 1e-8 s of a single run at rtol 1e-12; cases 2-4:
stacked >= 5x lockstep; 20,000 runs of case 1 with ``keep="summary"`` add < 200 MB to the
peak memory (a fresh process: ``benchmarks/bench_memory.py``'s measurement; 5,000 runs
with --quick, not judged).  The table goes to stdout; a full run writes it atomically to
``benchmarks/results/bench_batch.txt`` and the figure (runs/s against batch size, log-log,
one line per path, one panel per case) to ``benchmarks/results/bench_batch.png``; --quick
writes nothing unless ``--out-dir`` is given (then ``bench_batch_quick.*`` there).
"""
from __future__ import annotations

import argparse
import collections
import inspect
import io
import os
import platform
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(ROOT / "benchmarks"))

import casadi  # noqa: E402
import scipy  # noqa: E402

import winchocp  # noqa: E402
from winchocp import get_model, simulate, simulate_many  # noqa: E402
from winchocp.fileio import write_atomic  # noqa: E402

import bench_memory  # noqa: E402
import reference_odes as ro  # noqa: E402
from bench_simulate import interleaved  # noqa: E402

try:
    import numba  # noqa: E402
    import dop853_numba as dn  # noqa: E402
except ImportError:  # the bench extra is not installed
    numba = dn = None

CASES = ("ex1", "ex2", "ex3", "ex4")
RANGES = {
    "ex1": {"M": (45.0, 80.0), "Mb": (5.0, 20.0)},
    "ex2": {"M": (-20.0, 80.0), "Mb": (5.0, 20.0), "x0": (0.0, 75.0)},
    "ex3": {"M": (45.0, 60.0), "Mb": (5.0, 20.0), "gr": (0.005, 0.05)},
    "ex4": {"M": (35.0, 50.0), "Mb": (5.0, 20.0)},
}
UNITS = {"M": "N m", "Mb": "kg", "x0": "m", "gr": "m"}
RTOL, ATOL = 1e-10, 1e-12
REF_RTOL, REF_ATOL = 1e-12, 1e-14
SIZES, QUICK_SIZES = (10, 100, 1_000, 10_000, 100_000), (10, 100, 1_000)
REPEATS = {10: 9, 100: 7, 1_000: 5, 10_000: 3, 100_000: 1}
QUICK_REPEATS = {10: 5, 100: 3, 1_000: 1}
AT = 1_000  # the size of the ratios, the accuracy sample and the targets
SAMPLE = 200
MAX_EVENTS = 64  # events kept per run by the compiled reference
STACKED = ("stacked, summary", "stacked, trajectory")
LOCKSTEP = ("lockstep, summary", "lockstep, trajectory")
LSODA, LIMIT = "scipy LSODA loop", "numba DOP853 (limit)"
PATHS = STACKED + LOCKSTEP + (LSODA, LIMIT)
#: the largest batch each path runs (the slow ones, and trajectories for their memory)
LARGEST = {"stacked, trajectory": 10_000, "lockstep, summary": 10_000, "lockstep, trajectory": 10_000,
           LSODA: 1_000}
HAS_ENGINE = "engine" in inspect.signature(simulate_many).parameters


def param_sets(case: str, n: int) -> list[dict]:
    """n random parameter sets of ``case`` (fixed seed per case)."""
    rng = np.random.default_rng(15 + CASES.index(case))
    cols = {name: rng.uniform(lo, hi, n) for name, (lo, hi) in RANGES[case].items()}
    return [{name: float(col[k]) for name, col in cols.items()} for k in range(n)]


def reduced(status: str, events) -> tuple[str, list]:
    """(status, [(name, t), ...]) of a run, whatever path produced it."""
    return status, [(e.name, e.t) if hasattr(e, "name") else (e[0], e[1]) for e in events]


class Batch:
    """One case's batch of N runs prepared for every path (inputs built outside the timing)."""

    def __init__(self, case: str, sets: list[dict], method: str, kernel):
        self.case, self.sets, self.method, self.kernel = case, sets, method, kernel
        self.model = get_model(case)
        resolved = [self.model.resolve(s) for s in sets]
        self.P = np.array([ro.vector(case, v, o) for v, o in resolved])
        self.modes = np.array([ro.start_mode(case, p) for p in self.P], dtype=np.int64)
        self.problems = [ro.make_problem(case, v, o) for v, o in resolved] if len(sets) <= LARGEST[LSODA] else None

    def runs(self, path: str):
        """The callable of ``path`` on this batch, or None where the path does not run."""
        n = len(self.sets)
        if n > LARGEST.get(path, n) or (path in STACKED and not HAS_ENGINE) or (path == LIMIT and dn is None):
            return None
        if path == LSODA:
            return lambda: [_lsoda(problem, y0, self.model.t_end) for problem, y0 in self.problems]
        if path == LIMIT:
            return lambda: self.kernel(self.P, self.modes, self.model.t_end, RTOL, ATOL, MAX_EVENTS)
        engine, keep = path.split(", ")
        extra = {"engine": engine} if HAS_ENGINE else {}
        return lambda: simulate_many(self.case, self.sets, method=self.method, rtol=RTOL, atol=ATOL, keep=keep,
                                     **extra)

    def outcomes(self, path: str, result) -> list[tuple[str, list]]:
        """Per run (status, events) from the result of ``path``."""
        if path == LSODA:
            return result
        if path == LIMIT:
            status, _, _, codes, times, counts, _ = result
            return [(dn.status_name(s), dn.events_of(c, t, k)) for s, c, t, k in zip(status, codes, times, counts)]
        return [reduced(r.status, r.events) for r in result]


def _lsoda(problem, y0, t_end) -> tuple[str, list]:
    try:
        out = ro.scipy_run(problem, y0, t_end, "LSODA", rtol=RTOL, atol=ATOL)
    except RuntimeError:
        return "failed", []
    return out[6], out[2]


def event_difference(ref: tuple[str, list], got: tuple[str, list]) -> float | None:
    """Largest event-time difference (s) of two runs, None if status or events differ."""
    if ref[0] != got[0]:
        return None
    times = [collections.defaultdict(list), collections.defaultdict(list)]
    for side, (_, events) in zip(times, (ref, got)):
        for name, t in events:
            side[name].append(t)
    if {k: len(v) for k, v in times[0].items()} != {k: len(v) for k, v in times[1].items()}:
        return None
    return max((abs(a - b) for name in times[0] for a, b in zip(times[0][name], times[1][name])), default=0.0)


def accuracy(reference: list, outcomes: list) -> tuple[float, int]:
    """(largest event-time difference over the matching runs, number of runs that differ)."""
    diffs = [event_difference(r, o) for r, o in zip(reference, outcomes)]
    matched = [d for d in diffs if d is not None]
    return max(matched, default=float("nan")), len(diffs) - len(matched)


def self_check(case: str, kernel, t_end: float) -> tuple[float, int]:
    """The numba reference against scipy's DOP853 on 5 runs at rtol 1e-10: (largest
    final-time difference, runs whose status or events differ)."""
    sets = param_sets(case, 5)
    batch = Batch(case, sets, "cvodes", kernel)
    result = kernel(batch.P, batch.modes, t_end, RTOL, ATOL, MAX_EVENTS)
    got, t_final = batch.outcomes(LIMIT, result), result[1]
    worst, differ = 0.0, 0
    for k, (problem, y0) in enumerate(batch.problems):
        out = ro.scipy_run(problem, y0, t_end, "DOP853", rtol=RTOL, atol=ATOL)
        worst = max(worst, abs(out[0] - t_final[k]))
        differ += event_difference((out[6], out[2]), got[k]) is None
    return worst, differ


def bench_case(case: str, sizes, repeats: dict, method: str, lines: list) -> dict:
    """Time every path at every size; returns the numbers the targets and the figure need."""
    model = get_model(case)
    kernel = None
    compile_s = float("nan")
    if dn is not None:
        t0 = time.perf_counter()
        kernel = dn.compile_case(case)
        Batch(case, param_sets(case, 2), method, kernel).runs(LIMIT)()  # compiles
        compile_s = time.perf_counter() - t0
    every = param_sets(case, max(sizes))
    rate = {p: {} for p in PATHS}
    kept: dict = {}
    for n in sizes:
        batch = Batch(case, every[:n], method, kernel)
        contenders = {}
        for path in PATHS:
            fun = batch.runs(path)
            if fun is None:
                continue
            if path != LSODA and n <= AT:
                fun()  # builds the integrators (and maps) of this size, untimed (stacks above
                # 1,024 runs are integrated 1,024 at a time: larger batches build nothing new)
            contenders[path] = (lambda f=fun, p=path: kept.__setitem__(p, f())) if n == AT else fun
        med = interleaved(contenders, repeats[n])
        for path, seconds in med.items():
            rate[path][n] = n / seconds
        if n == AT:
            at_batch = batch
    reference = [reduced(tr.status, tr.events) for tr in
                 (simulate(case, s, method=method, rtol=REF_RTOL, atol=REF_ATOL, raise_on_failure=False)
                  for s in every[:SAMPLE])]
    acc = {p: accuracy(reference, at_batch.outcomes(p, kept[p])[:SAMPLE]) for p in kept}
    check = self_check(case, kernel, model.t_end) if kernel is not None else None
    statuses = collections.Counter(o[0] for o in at_batch.outcomes(LOCKSTEP[0], kept[LOCKSTEP[0]]))
    steps = float(np.mean(kept[LIMIT][6])) if LIMIT in kept else float("nan")
    _table(case, sizes, rate, acc, statuses, steps, compile_s, check, lines)
    return {"rate": rate, "acc": acc, "check": check}


def _cell(value: float | None, fmt: str, width: int) -> str:
    return f"{'n/a':>{width}}" if value is None or value != value else f"{value:{width}{fmt}}"


def _table(case, sizes, rate, acc, statuses, steps, compile_s, check, lines):
    ranges = ", ".join(f"{k} in [{lo:g}, {hi:g}] {UNITS[k]}" for k, (lo, hi) in RANGES[case].items())
    lines.append(f"{case}: {ranges}; outcomes of the {AT:,} runs: "
                 + ", ".join(f"{k} {v}" for k, v in statuses.most_common()))
    lines.append(f"  {'':24}{'runs/s at a batch size of':^{10 * len(sizes)}} | {f'at {AT:,} runs':^28} | "
                 f"{f'{SAMPLE} runs vs single runs, rtol {REF_RTOL:g}':^30}")
    lines.append(f"  {'path':24}" + "".join(f"{n:>10,}" for n in sizes)
                 + f" | {'x lockstep':>10}{'x LSODA':>9}{'of limit':>9} | {'max|dt_ev|/s':>14}{'differ':>16}")
    limit = rate[LIMIT].get(AT)
    for path in PATHS:
        here = rate[path].get(AT)
        keep = path.split(", ")[1] if path in STACKED + LOCKSTEP else "trajectory"
        ratios = [None if here is None or d is None else here / d
                  for d in (rate[f"lockstep, {keep}"].get(AT), rate[LSODA].get(AT), limit)]
        dt, differ = acc.get(path, (None, None))
        lines.append(f"  {path:24}" + "".join(_cell(rate[path].get(n), ",.0f", 10) for n in sizes)
                     + f" | {_cell(ratios[0], '.2f', 10)}{_cell(ratios[1], '.2f', 9)}{_cell(ratios[2], '.3f', 9)}"
                     + f" | {_cell(dt, '.1e', 14)}{'n/a' if differ is None else f'{differ}/{SAMPLE}':>16}")
    for path in STACKED:
        lines.append(f"  fraction of the limit, {path}: " + ", ".join(
            f"{n:,}: " + _cell(None if n not in rate[path] or n not in rate[LIMIT] else rate[path][n] / rate[LIMIT][n],
                               ".3f", 0) for n in sizes))
    lines.append(f"  compiled reference: {steps:.1f} DOP853 steps a run on average, compiled in {compile_s:.1f} s; "
                 + ("self-check vs scipy DOP853 (5 runs, rtol 1e-10): n/a (no numba)" if check is None else
                    f"self-check vs scipy DOP853 (5 runs, rtol 1e-10): max|dt_final| {check[0]:.1e} s, "
                    f"{check[1]} differ: {'PASS' if check[0] <= 1e-9 and check[1] == 0 else 'FAIL'}"))
    lines.append("")


def _times(value: float | None) -> str:
    return "n/a" if value is None else f"{value:.2f}x"


def _verdict(ok: bool | None) -> str:
    return "n/a (simulate_many has no engine= yet)" if ok is None else ("PASS" if ok else "FAIL")


def targets(results: dict, memory: tuple | None, lines: list) -> None:
    lines.append(f"targets (issue 15), at {AT:,} runs:")

    def ratio(case, keep, against):
        num, den = results[case]["rate"][f"stacked, {keep}"].get(AT), results[case]["rate"][against].get(AT)
        return None if num is None or den is None else num / den

    for case, need in (("ex1", 10.0), ("ex2", 5.0), ("ex3", 5.0), ("ex4", 5.0)):
        if case not in results:
            continue
        r = {keep: ratio(case, keep, f"lockstep, {keep}") for keep in ("trajectory", "summary")}
        ok = None if None in r.values() else all(v >= need for v in r.values())
        lines.append(f"  {case}: stacked >= {need:g}x lockstep (same keep): " + ", ".join(
            f"{k} {_times(v)}" for k, v in r.items()) + f": {_verdict(ok)}")
    if "ex1" in results:
        r = ratio("ex1", "trajectory", LSODA)
        lines.append(f"  ex1: stacked (trajectory) >= 15x LSODA loop: {_times(r)}: "
                     f"{_verdict(None if r is None else r >= 15)}")
        found = [results["ex1"]["acc"].get(p) for p in STACKED]
        ok = None if None in found else all(d <= 1e-8 and n == 0 for d, n in found)
        lines.append(f"  ex1: stacked events within 1e-8 s of single runs at rtol {REF_RTOL:g} ({SAMPLE} runs): "
                     + "; ".join(f"{p}: n/a" if f is None else f"{p}: {f[0]:.1e} s, {f[1]} differ"
                                 for p, f in zip(STACKED, found))
                     + f": {_verdict(ok)}")
    if memory is not None:
        runs, added, engine = memory
        judged = runs >= 20_000
        lines.append(f"  ex1: {runs:,} runs keep='summary' ({engine}) add {added:.0f} MB to the peak memory "
                     f"(a fresh process), target < 200 MB for 20,000: "
                     + (("PASS" if added < 200 else "FAIL") if judged else "not judged (--quick)"))
    lines.append("")


def peak_memory(runs: int) -> tuple[int, float, str]:
    """(runs, MB added to the peak RSS, engine) of a keep="summary" batch in a fresh process."""
    if "engine" in inspect.signature(bench_memory.child).parameters:
        return runs, bench_memory.child(runs, "summary", engine="stacked")[0], "engine stacked"
    return runs, bench_memory.child(runs, "summary")[0], "engine='auto', the default" if HAS_ENGINE else "lockstep"


def figure(results: dict, sizes) -> bytes:
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    import matplotlib.ticker
    cases = [c for c in CASES if c in results]
    cols = 1 if len(cases) == 1 else 2
    fig, axes = plt.subplots((len(cases) + 1) // 2, cols, figsize=(5.5 * cols, 4.25 * ((len(cases) + 1) // 2)),
                             squeeze=False, constrained_layout=True)
    for ax in axes.ravel()[len(cases):]:
        ax.set_visible(False)
    for ax, case in zip(axes.ravel(), cases):
        for path, style in zip(PATHS, ("o-", "s-", "o--", "s--", "^:", "D-.")):
            points = sorted(results[case]["rate"][path].items())
            if points:
                ax.loglog(*zip(*points), style, label=path)
        ax.set_title(case)
        ax.set_xlabel("runs in the batch")
        ax.set_ylabel("runs per second")
        ax.set_xticks(sizes, [f"{n:,}" for n in sizes])
        ax.xaxis.set_minor_locator(matplotlib.ticker.NullLocator())
        ax.grid(True, which="both", alpha=0.3)
        ax.legend(fontsize=7)
    fig.suptitle(f"winchocp batches: runs/s against batch size (rtol {RTOL:g}, one process)")
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=110)
    plt.close(fig)
    return buf.getvalue()


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="batches of 10, 100, 1,000; fewer repeats; writes nothing")
    ap.add_argument("--method", default="cvodes", choices=("cvodes", "idas"))
    ap.add_argument("--cases", default=",".join(CASES), help="a subset, e.g. ex1,ex3 (a partial run writes nothing)")
    ap.add_argument("--out-dir", type=Path, default=None,
                    help="where the table and figure go (default: benchmarks/results/ for a full run)")
    args = ap.parse_args(argv)
    cases = [c for c in args.cases.split(",") if c]
    if any(c not in CASES for c in cases):
        ap.error(f"--cases: choose from {', '.join(CASES)}")
    sizes, repeats = (QUICK_SIZES, QUICK_REPEATS) if args.quick else (SIZES, REPEATS)
    full = not args.quick and cases == list(CASES)
    lines = [f"winchocp {winchocp.__version__} batch benchmark{' (--quick)' if args.quick else ''}: "
             f"python {platform.python_version()}, casadi {casadi.__version__}, scipy {scipy.__version__}, "
             f"numpy {np.__version__}, numba {numba.__version__ if numba else 'not installed'}, "
             f"{os.cpu_count()} cores, {platform.machine()}",
             f"method {args.method}, rtol {RTOL:g}, atol {ATOL:g}, one process; runs/s = runs / median wall time "
             f"of interleaved repeats ({', '.join(f'{n:,}: {r}' for n, r in repeats.items())}); "
             f"stacked engine: {'yes' if HAS_ENGINE else 'n/a (simulate_many has no engine= argument yet)'}", ""]
    t0 = time.perf_counter()
    results = {case: bench_case(case, sizes, repeats, args.method, lines) for case in cases}
    memory = peak_memory(5_000 if args.quick else 20_000) if "ex1" in cases else None
    targets(results, memory, lines)
    lines.append(f"(benchmark wall time {time.perf_counter() - t0:.0f} s)")
    text = "\n".join(lines) + "\n"
    sys.stdout.write(text)
    out_dir = args.out_dir or (ROOT / "benchmarks" / "results" if full else None)
    if out_dir is not None:
        stem = "bench_batch" if full else "bench_batch_quick"
        write_atomic(out_dir / f"{stem}.txt", text)
        write_atomic(out_dir / f"{stem}.png", figure(results, sizes))
        print(f"written to {out_dir / stem}.txt and .png", file=sys.stderr)
    return 0


if __name__ == "__main__":
    sys.exit(main())
