"""Memory and speed of ``simulate_many(..., keep="summary")`` against ``keep="trajectory"``.

Run: ``python benchmarks/bench_memory.py [--quick]`` (not a test).

The batch: case 1, CVODES at rtol 1e-10, random torques M in [45, 80] N m and wound masses
Mb in [5, 20] kg (fixed seed).

1. Memory, each measurement in a fresh process (the peak RSS of a process only grows, so
   one measurement would hide the next): 20,000 runs (5,000 with --quick) with
   ``keep="summary"`` and with ``keep="trajectory"``; the rise of the peak RSS
   (``resource.getrusage(RUSAGE_SELF).ru_maxrss``) over the call, after a warm-up that
   builds the integrators; per run, what the result list holds (tracemalloc, on a separate
   run of 5,000) and its pickle.  Target: ``keep="summary"`` adds < 200 MB for 20,000 runs
   and < 10 KB a run.
2. Speed, side by side in one process, interleaved (A B C ..., A B C ..., median of the
   repeats): 1,000 runs (400 with --quick) with ``keep="trajectory"`` (one batch) and with
   ``keep="summary"`` at several chunk sizes (``winchocp.simulation.driver.CHUNK_RUNS``).
   Target: the default chunk size loses no more than a few per cent of runs/s.  Wall times
   on a shared machine vary by +-30%; the ratio of medians of interleaved repeats is what
   counts (instruction counts, see DEVELOPERS.md, are steadier).

The table goes to stdout and, atomically, to ``benchmarks/results/bench_memory.txt``.
"""
from __future__ import annotations

import argparse
import os
import platform
import statistics
import subprocess
import sys
import textwrap
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

import winchocp  # noqa: E402
from winchocp.fileio import write_atomic  # noqa: E402
from winchocp.simulation import driver  # noqa: E402

RTOL = 1e-10

_CHILD = textwrap.dedent("""
    import pickle, resource, sys, time, tracemalloc
    sys.path.insert(0, {root!r})
    import numpy as np
    import winchocp
    runs, keep, trace = int(sys.argv[1]), sys.argv[2], sys.argv[3] == "trace"
    rng = np.random.default_rng(2024)
    sets = [{{"M": float(M), "Mb": float(mb)}} for M, mb in zip(rng.uniform(45, 80, runs), rng.uniform(5, 20, runs))]
    winchocp.simulate_many("ex1", sets[:100], method="cvodes", rtol={rtol!r}, keep=keep)  # build, warm up
    before = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
    if trace:
        tracemalloc.start()
    t0 = time.perf_counter()
    out = winchocp.simulate_many("ex1", sets, method="cvodes", rtol={rtol!r}, keep=keep)
    seconds = time.perf_counter() - t0
    held = tracemalloc.get_traced_memory()[0] if trace else 0
    after = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
    pickled = len(pickle.dumps(out[:1000]))
    print((after - before) / 1024, seconds, held / runs, pickled / min(runs, 1000))
""").format(root=str(ROOT), rtol=RTOL)


def child(runs: int, keep: str, trace: bool = False) -> tuple[float, float, float, float]:
    """(MB added to the peak RSS, s, bytes held a run, bytes pickled a run) of one batch in a
    fresh process."""
    env = dict(os.environ, PYTHONHASHSEED="0")
    done = subprocess.run([sys.executable, "-c", _CHILD, str(runs), keep, "trace" if trace else "-"],
                          capture_output=True, text=True, env=env, check=True)
    added, seconds, held, pickled = map(float, done.stdout.split())
    return added, seconds, held, pickled


def memory(runs: int) -> list[str]:
    lines = [f"1. memory: {runs} runs of case 1 (CVODES, rtol {RTOL:g}), each in a fresh process",
             f"   {'keep':<12}{'peak added':>12}{'per run':>10}{'held/run':>10}{'pickle/run':>12}{'runs/s':>8}"]
    for keep in ("summary", "trajectory"):
        added, seconds, _, pickled = child(runs, keep)
        held = child(min(runs, 5000), keep, trace=True)[2]
        lines.append(f"   {keep:<12}{added:>9.0f} MB{added * 1024 / runs:>7.1f} KB{held / 1024:>7.1f} KB"
                     f"{pickled / 1024:>9.2f} KB{runs / seconds:>8.0f}")
    return lines


def speed(runs: int, repeats: int, sizes: list[int]) -> list[str]:
    rng = np.random.default_rng(7)
    sets = [{"M": float(M), "Mb": float(mb)} for M, mb in zip(rng.uniform(45, 80, runs), rng.uniform(5, 20, runs))]
    default = driver.CHUNK_RUNS
    winchocp.simulate_many("ex1", sets, method="cvodes", rtol=RTOL)  # builds the integrators and maps
    configs = [("trajectory", None)] + [("summary", c) for c in sizes]
    times: dict = {c: [] for c in configs}
    for _ in range(repeats):
        for keep, size in configs:
            driver.CHUNK_RUNS = size or default
            t0 = time.perf_counter()
            winchocp.simulate_many("ex1", sets, method="cvodes", rtol=RTOL, keep=keep)
            times[(keep, size)].append(time.perf_counter() - t0)
    driver.CHUNK_RUNS = default
    base = statistics.median(times[configs[0]])
    lines = [f"2. speed: {runs} runs of case 1, interleaved, median of {repeats}",
             f"   {'keep':<12}{'chunk':>7}{'median s':>10}{'runs/s':>8}{'vs trajectory':>15}"]
    for keep, size in configs:
        med = statistics.median(times[(keep, size)])
        mark = " (default)" if size == default else ""
        lines.append(f"   {keep:<12}{size or runs:>7}{med:>10.3f}{runs / med:>8.0f}{base / med:>14.3f}x{mark}")
    return lines


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true", help="fewer runs and repeats")
    args = parser.parse_args()
    runs, speed_runs, repeats = (5000, 400, 3) if args.quick else (20000, 1000, 7)
    lines = [f"bench_memory ({'quick' if args.quick else 'full'}): python {platform.python_version()}, "
             f"{os.cpu_count()} cores, chunk size {driver.CHUNK_RUNS}", ""]
    lines += memory(runs) + [""]
    lines += speed(speed_runs, repeats, sorted({100, 250, 500, 1000, driver.CHUNK_RUNS}))
    text = "\n".join(lines) + "\n"
    print(text, end="")
    if not args.quick:
        write_atomic(ROOT / "benchmarks" / "results" / "bench_memory.txt", text)


if __name__ == "__main__":
    main()
