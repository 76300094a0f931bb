"""Regression snapshot: every number of a fixed set of public-API calls, and their comparison.

Run: ``python benchmarks/snapshot.py --out FILE.json`` to take a snapshot, and
``python benchmarks/snapshot.py --compare OLD.json NEW.json [--rtol 1e-12]`` to compare two.

A snapshot uses only the public interface -- ``import winchocp`` and the command line -- so
that the same script measures two versions of the package whatever their module layout:
the package is whichever ``import winchocp`` finds (its file is printed on stderr at the
start and kept in the snapshot's ``meta``; to snapshot another checkout, put it first on
``PYTHONPATH``).  The calls, in this order:

* ``simulate``: every case ``ex1`` .. ``ex4`` with its defaults and with each non-default
  value of each option (one option varied at a time), each with ``method="idas"`` and
  ``"cvodes"``; and case 1 with a piecewise-constant torque schedule (``torque=``);
* ``simulate_many``: a batch of five torques of case 1, and a batch of case 3 mixing
  option values (runs of different option sets in one call), with both methods;
* ``threshold``: every case with the default options and with each non-default option
  value;
* ``optimize``: every case and objective (``time``, ``effort``, ``peak``) at the defaults,
  each after ``winchocp.clear_caches()`` (a result that does not depend on the calls before
  it), and one re-solve from the cached NLPs (case 1 ``effort``, T 8 -> 8.4 s);
* ``winchocp reproduce`` (``python -m winchocp reproduce --out DIR`` in a fresh empty
  folder, so that it reads the case files installed with the package): its exit code, the
  key numbers of ``key_numbers.json``, the lines of ``key_numbers.txt`` and a SHA-256 of
  every file written.

Of a trajectory the snapshot keeps its status and message, t_final, the final x, v, S,
omega and r, every event (name, t, x, v), max_alg_residual, energy_balance_error, the
solver statistics, the number of output points and, of every array (``extra`` included),
the values at 0, len//4, len//2, 3*len//4 and -1 and the sum.  Of a threshold every field of
the result but its wall time; of an optimum every scalar, the switching and mode-switch
times, the arcs, the mesh, the verification, the tolerances, the history of solves (without
their times) and samples of the grid arrays as for a trajectory.  Wall times are left out
(they differ run to run); they are kept, per section, in ``meta`` only, which the
comparison ignores.

The snapshot is one JSON object ``{"meta": {...}, "values": {key: value}}``, written
atomically (a temporary file, then renamed); keys are paths such as
``simulate/ex3/inertia=annulus/cvodes/t_final``, values numbers, strings, booleans or null
(non-finite floats are written as the strings ``NaN``, ``Infinity``, ``-Infinity`` and read
back as floats).  A call that raises records ``.../error`` (the exception's type and
message) instead of its numbers, and the snapshot goes on.

``--compare`` compares the values key by key: numbers must agree to the relative ``--rtol``
(default 1e-12; an absolute floor of 1e-300; NaN equals NaN), strings, booleans and null
must be identical, and a key present in one snapshot only is a difference.  Each difference
is printed on one line with its key and both values, then ``N compared, M differ``; the
exit code is 0 if nothing differs, 1 otherwise, and 2 for bad arguments or an unreadable
snapshot.  A snapshot takes about half a minute on two cores.
"""
from __future__ import annotations

from collections.abc import Mapping

import argparse
import hashlib
import json
import math
import os
import platform
import subprocess
import sys
import tempfile
import time
from pathlib import Path

CASES = ("ex1", "ex2", "ex3", "ex4")
METHODS = ("idas", "cvodes")
OBJECTIVES = ("time", "effort", "peak")
#: the batch of ``simulate_many``: torques (N m) of case 1, around its threshold 49.05 N m
BATCH_TORQUES = (49.1, 50.0, 55.0, 65.0, 80.0)
#: a batch of case 3 whose runs have different option sets
MIXED_BATCH = ({"M": 52.0}, {"M": 52.0, "bending": False}, {"M": 60.0, "inertia": "annulus"},
               {"M": 60.0, "inertia": "paper-components", "bending": False})
#: a piecewise-constant torque schedule of case 1: (t_breaks in s, torques in N m)
SCHEDULE = ((0.0, 2.0, 4.0, 6.0), (80.0, 45.0, 60.0))
#: the re-solve from cached NLPs: case 1 effort at the default T, then at this T (s)
RESOLVE_T = 8.4
#: fields of results that are wall times: left out of the values
TIMINGS = frozenset({"elapsed", "solve_s", "ipopt_s"})
DEFAULT_RTOL = 1e-12
ABS_FLOOR = 1e-300
REPRODUCE_TIMEOUT = 1800.0  # s
_NONFINITE = {"NaN": math.nan, "Infinity": math.inf, "-Infinity": -math.inf}


# -- recording ------------------------------------------------------------------------------
class Snapshot:
    """The flat mapping of values being taken, with the wall time of each section."""

    def __init__(self):
        self.values: dict = {}
        self.errors: list[str] = []
        self.seconds: dict = {}

    def put(self, key: str, value) -> None:
        if key in self.values:
            raise KeyError(f"key recorded twice: {key}")
        self.values[key] = _scalar(value)

    def tree(self, prefix: str, value) -> None:
        """Record a nested value: mappings by key, sequences by index (with ``len``)."""
        if isinstance(value, Mapping):  # a dict, or a result's read-only mapping
            for k, v in value.items():
                if str(k) not in TIMINGS:
                    self.tree(f"{prefix}/{k}", v)
        elif isinstance(value, (list, tuple)) or _is_array(value):
            items = list(value)
            self.put(f"{prefix}/len", len(items))
            for i, v in enumerate(items):
                self.tree(f"{prefix}/{i}", v)
        else:
            self.put(prefix, value)

    def guarded(self, prefix: str, record, *args) -> None:
        """Run ``record(prefix, *args)``; an exception is recorded as ``prefix/error``."""
        try:
            record(self, prefix, *args)
        except Exception as err:  # noqa: BLE001 - a broken call is a result too
            text = f"{type(err).__name__}: {' '.join(str(err).split())}"
            self.put(f"{prefix}/error", text)
            self.errors.append(f"{prefix}: {text}")


def _is_array(value) -> bool:
    return hasattr(value, "shape") and hasattr(value, "tolist") and getattr(value, "ndim", 0) > 0


def _scalar(value):
    """A JSON scalar: numpy scalars as Python numbers; anything else as its str."""
    if value is None or isinstance(value, (bool, str)):
        return value
    if hasattr(value, "item") and not _is_array(value):  # numpy scalar
        value = value.item()
    if isinstance(value, bool):
        return value
    if isinstance(value, int):
        return int(value)
    if isinstance(value, float):
        return float(value)
    return str(value)


def _samples(snap: Snapshot, prefix: str, name: str, array) -> None:
    """Values of a 1-D array at 0, len//4, len//2, 3*len//4, -1, and its sum."""
    import numpy as np

    a = np.asarray(array)
    n = a.shape[0] if a.ndim else 0
    snap.put(f"{prefix}/{name}/len", n)
    if n == 0:
        return
    for label, i in (("0", 0), ("len//4", n // 4), ("len//2", n // 2), ("3*len//4", 3 * n // 4), ("-1", n - 1)):
        snap.put(f"{prefix}/{name}[{label}]", a[i])
    snap.put(f"{prefix}/sum({name})", np.sum(a.astype(float)))


def _option_text(value) -> str:
    return str(value).lower() if isinstance(value, bool) else str(value)


def _params_text(params: dict) -> str:
    return ",".join(f"{k}={v:g}" if isinstance(v, float) else f"{k}={_option_text(v)}"
                    for k, v in params.items()) or "default"


def variants(winchocp, case: str) -> list[tuple[str, dict]]:
    """(label, options): the defaults, then each non-default value of each option alone."""
    out = [("default", {})]
    for option in winchocp.get_model(case).options:
        for choice in option.choices:
            if choice != option.default:
                out.append((f"{option.name}={_option_text(choice)}", {option.name: choice}))
    return out


# -- what is kept of each result ------------------------------------------------------------
TRAJECTORY_ARRAYS = ("t", "x", "v", "S", "omega", "r", "ms", "mb", "a", "taut", "mode")


def trajectory(snap: Snapshot, prefix: str, tr) -> None:
    snap.put(f"{prefix}/status", tr.status)
    snap.put(f"{prefix}/message", tr.message)
    snap.put(f"{prefix}/t_final", tr.t_final)
    for name in ("x", "v", "S", "omega", "r"):
        snap.put(f"{prefix}/{name}_final", tr.final[name])
    snap.put(f"{prefix}/n_points", len(tr.t))
    snap.put(f"{prefix}/events/len", len(tr.events))
    for k, e in enumerate(tr.events):
        for field in ("name", "t", "x", "v"):
            snap.put(f"{prefix}/events/{k}/{field}", getattr(e, field))
    snap.put(f"{prefix}/max_alg_residual", tr.max_alg_residual)
    snap.put(f"{prefix}/energy_balance_error", tr.energy_balance_error)
    for field, value in tr.stats.to_dict().items():
        snap.put(f"{prefix}/stats/{field}", value)
    snap.put(f"{prefix}/rtol", tr.rtol)
    snap.put(f"{prefix}/atol", tr.atol)
    snap.tree(f"{prefix}/params", tr.params)
    snap.tree(f"{prefix}/options", tr.options)
    for name in TRAJECTORY_ARRAYS:
        _samples(snap, prefix, name, getattr(tr, name))
    snap.put(f"{prefix}/extra", ",".join(sorted(tr.extra)))
    for name in sorted(tr.extra):
        _samples(snap, prefix, f"extra/{name}", tr.extra[name])


def threshold_result(snap: Snapshot, prefix: str, res) -> None:
    for field in ("threshold", "method", "status", "message", "characterisation", "iterations",
                  "integrations", "static_torque", "static_max", "residual", "error_estimate",
                  "horizon", "rtol", "atol"):
        snap.put(f"{prefix}/{field}", getattr(res, field))
    for field in ("sensitivities", "touching", "verified", "touching_sensitivities", "params", "options"):
        snap.tree(f"{prefix}/{field}", dict(getattr(res, field)))
    snap.tree(f"{prefix}/history", res.history)


OPTIMAL_ARRAYS = ("t", "x", "v", "S", "M", "omega", "r", "taut", "mode")


def optimal_result(snap: Snapshot, prefix: str, res) -> None:
    for field in ("status", "T", "objective_value", "iterations", "converged", "message"):
        snap.put(f"{prefix}/{field}", getattr(res, field))
    snap.tree(f"{prefix}/switching_times", res.switching_times)
    snap.tree(f"{prefix}/mode_switch_times", res.mode_switch_times)
    snap.tree(f"{prefix}/verification", res.verification.to_dict())
    snap.tree(f"{prefix}/mesh", res.mesh.to_dict())
    snap.tree(f"{prefix}/tolerances", dict(res.tolerances))
    snap.put(f"{prefix}/arcs/len", len(res.arcs))
    for k, (kind, mode, t0, t1, n) in enumerate(res.arcs):
        for field, value in (("kind", kind), ("mode", mode), ("t_start", t0), ("t_end", t1), ("intervals", n)):
            snap.put(f"{prefix}/arcs/{k}/{field}", value)
    snap.tree(f"{prefix}/history", [dict(h) for h in res.history])
    snap.tree(f"{prefix}/params", dict(res.params))
    snap.tree(f"{prefix}/options", dict(res.options))
    for name in OPTIMAL_ARRAYS:
        _samples(snap, prefix, name, getattr(res, name))


# -- the calls ------------------------------------------------------------------------------
def run_simulate(snap: Snapshot, winchocp) -> None:
    for case in CASES:
        for label, options in variants(winchocp, case):
            for method in METHODS:
                snap.guarded(f"simulate/{case}/{label}/{method}", lambda s, p, c=case, o=options, m=method:
                             trajectory(s, p, winchocp.simulate(c, o, method=m, raise_on_failure=False)))
    for method in METHODS:
        snap.guarded(f"simulate/ex1/torque_schedule/{method}", lambda s, p, m=method: trajectory(
            s, p, winchocp.simulate("ex1", {}, method=m, torque=SCHEDULE, raise_on_failure=False)))


def _batch(snap: Snapshot, prefix: str, winchocp, case: str, param_sets, method: str) -> None:
    trajs = winchocp.simulate_many(case, param_sets, method=method)
    snap.put(f"{prefix}/len", len(trajs))
    for k, (params, tr) in enumerate(zip(param_sets, trajs)):
        trajectory(snap, f"{prefix}/{k}:{_params_text(params)}", tr)


def run_simulate_many(snap: Snapshot, winchocp) -> None:
    for method in METHODS:
        snap.guarded(f"simulate_many/ex1/torques/{method}", _batch, winchocp, "ex1",
                     [{"M": M} for M in BATCH_TORQUES], method)
        snap.guarded(f"simulate_many/ex3/mixed_options/{method}", _batch, winchocp, "ex3",
                     [dict(p) for p in MIXED_BATCH], method)


def run_threshold(snap: Snapshot, winchocp) -> None:
    for case in CASES:
        for label, options in variants(winchocp, case):
            snap.guarded(f"threshold/{case}/{label}", lambda s, p, c=case, o=options:
                         threshold_result(s, p, winchocp.threshold(c, {}, o)))


def run_optimize(snap: Snapshot, winchocp) -> None:
    for case in CASES:
        for objective in OBJECTIVES:
            def one(s, p, c=case, o=objective):
                winchocp.clear_caches()
                t0 = time.perf_counter()
                optimal_result(s, p, winchocp.optimize(c, o, {}))
                snap.seconds[f"optimize/{c}/{o}"] = round(time.perf_counter() - t0, 3)
            snap.guarded(f"optimize/{case}/{objective}", one)

    def resolve(s, p):
        winchocp.clear_caches()
        first = winchocp.optimize("ex1", "effort", {})
        optimal_result(s, f"{p}/first", first)
        optimal_result(s, f"{p}/T={RESOLVE_T:g}", winchocp.optimize("ex1", "effort", {"T": RESOLVE_T}))
    snap.guarded("optimize_resolve/ex1/effort", resolve)
    winchocp.clear_caches()


def run_reproduce(snap: Snapshot, winchocp) -> None:
    snap.guarded("reproduce", _reproduce, winchocp)


def _reproduce(snap: Snapshot, prefix: str, winchocp) -> None:
    """``python -m winchocp reproduce`` in an empty folder, on the package imported here."""
    root = str(Path(winchocp.__file__).resolve().parents[1])  # the folder holding the package
    env = dict(os.environ)
    env["PYTHONPATH"] = os.pathsep.join([root] + [p for p in env.get("PYTHONPATH", "").split(os.pathsep) if p])
    with tempfile.TemporaryDirectory(prefix="winchocp-snapshot-") as work:
        probe = subprocess.run([sys.executable, "-c", "import winchocp; print(winchocp.__file__)"],
                               cwd=work, env=env, capture_output=True, text=True, timeout=120)
        found = probe.stdout.strip()
        if probe.returncode != 0 or Path(found).resolve() != Path(winchocp.__file__).resolve():
            raise RuntimeError(f"the subprocess imports winchocp from {found or probe.stderr.strip()!r}, "
                               f"not from {winchocp.__file__}")
        out = Path(work) / "out"
        proc = subprocess.run([sys.executable, "-m", "winchocp", "reproduce", "--out", str(out)], cwd=work,
                              env=env, capture_output=True, text=True, timeout=REPRODUCE_TIMEOUT)
        snap.put(f"{prefix}/returncode", proc.returncode)
        if proc.returncode != 0:
            tail = " | ".join(proc.stderr.strip().splitlines()[-3:])
            snap.errors.append(f"{prefix}: exit code {proc.returncode}: {tail}")
        files = sorted(p.name for p in out.iterdir()) if out.is_dir() else []
        snap.put(f"{prefix}/files", ",".join(files))
        for name in files:
            snap.put(f"{prefix}/sha256/{name}", hashlib.sha256((out / name).read_bytes()).hexdigest())
        if "key_numbers.json" not in files:
            raise RuntimeError("no key_numbers.json written")
        table = json.loads((out / "key_numbers.json").read_text())
        text = (out / "key_numbers.txt").read_text() if "key_numbers.txt" in files else ""
        snap.put(f"{prefix}/stdout_is_table", proc.stdout.strip() == text.strip())
        lines = text.splitlines()
    snap.put(f"{prefix}/simulations/len", len(table["simulations"]))
    runs: dict = {}
    for row in table["simulations"]:
        j = runs[row["figure"]] = runs.get(row["figure"], -1) + 1
        p = f"{prefix}/simulations/fig{row['figure']}/run{j}"
        for field, value in row.items():
            if field != "figure":
                snap.tree(f"{p}/{field}", value)
    snap.put(f"{prefix}/optimal/len", len(table["optimal"]))
    for row in table["optimal"]:
        for field, value in row.items():
            if field != "figure":
                snap.tree(f"{prefix}/optimal/fig{row['figure']}/{field}", value)
    snap.put(f"{prefix}/table/len", len(lines))
    for k, line in enumerate(lines):
        snap.put(f"{prefix}/table/{k:02d}", line)


SECTIONS = (("simulate", run_simulate), ("simulate_many", run_simulate_many), ("threshold", run_threshold),
            ("optimize", run_optimize), ("reproduce", run_reproduce))


def take(out: Path) -> int:
    started = time.perf_counter()
    import winchocp

    print(f"snapshot of winchocp {winchocp.__version__} from {winchocp.__file__}", file=sys.stderr, flush=True)
    snap = Snapshot()
    for name, section in SECTIONS:
        t0 = time.perf_counter()
        section(snap, winchocp)
        snap.seconds[name] = round(time.perf_counter() - t0, 3)
        print(f"  {name}: {snap.seconds[name]:.1f} s, {len(snap.values)} values so far", file=sys.stderr, flush=True)
    total = time.perf_counter() - started
    meta = {"winchocp_file": winchocp.__file__, "winchocp_version": winchocp.__version__,
            "python": sys.version.split()[0], "platform": platform.platform(), "versions": _versions(),
            "created": time.strftime("%Y-%m-%dT%H:%M:%S%z"), "seconds": dict(snap.seconds, total=round(total, 3)),
            "errors": snap.errors}
    write_atomic(out, json.dumps({"meta": meta, "values": _encode(snap.values)}, indent=1, allow_nan=False) + "\n")
    for line in snap.errors:
        print(f"  error: {line}", file=sys.stderr)
    print(f"{len(snap.values)} values written to {out} in {total:.1f} s"
          + (f" ({len(snap.errors)} errors)" if snap.errors else ""), file=sys.stderr)
    return 0


def _versions() -> dict:
    from importlib import metadata

    out = {}
    for dist in ("casadi", "numpy", "matplotlib"):
        try:
            out[dist] = metadata.version(dist)
        except metadata.PackageNotFoundError:
            out[dist] = None
    return out


def write_atomic(path: Path, text: str) -> None:
    """Write ``text`` to ``path`` through a temporary file in the same folder and a rename."""
    path = Path(path)
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent)
    try:
        umask = os.umask(0)
        os.umask(umask)
        os.chmod(tmp, 0o666 & ~umask)  # as a file opened for writing (mkstemp makes it private)
        with os.fdopen(fd, "w") as fh:
            fh.write(text)
            fh.flush()
            os.fsync(fh.fileno())
        os.replace(tmp, path)
    except BaseException:
        os.unlink(tmp)
        raise


def _encode(values: dict) -> dict:
    return {k: (("NaN" if math.isnan(v) else "Infinity" if v > 0 else "-Infinity")
                if isinstance(v, float) and not math.isfinite(v) else v) for k, v in values.items()}


# -- comparison -----------------------------------------------------------------------------
class SnapshotError(Exception):
    pass


def load(path: str) -> dict:
    try:
        with open(path) as fh:
            data = json.load(fh)
    except OSError as err:
        raise SnapshotError(f"{path}: {err.strerror or err}") from None
    except ValueError as err:
        raise SnapshotError(f"{path}: not JSON ({err})") from None
    if not isinstance(data, dict) or not isinstance(data.get("values"), dict):
        raise SnapshotError(f"{path}: not a snapshot (no 'values' mapping)")
    return {k: _NONFINITE.get(v, v) if isinstance(v, str) else v for k, v in data["values"].items()}


def _is_number(v) -> bool:
    return isinstance(v, (int, float)) and not isinstance(v, bool)


def same(a, b, rtol: float) -> bool:
    if _is_number(a) and _is_number(b):
        a, b = float(a), float(b)
        if math.isnan(a) or math.isnan(b):
            return math.isnan(a) and math.isnan(b)
        if math.isinf(a) or math.isinf(b):
            return a == b
        return abs(a - b) <= max(rtol * max(abs(a), abs(b)), ABS_FLOOR)
    return type(a) is type(b) and a == b


def _show(v) -> str:
    return repr(v) if _is_number(v) else json.dumps(v)


def compare(old_path: str, new_path: str, rtol: float) -> int:
    old, new = load(old_path), load(new_path)
    keys = list(old) + [k for k in new if k not in old]
    differ = 0
    for key in keys:
        if key not in new:
            print(f"{key}: {_show(old[key])} -> missing in {new_path}")
        elif key not in old:
            print(f"{key}: missing in {old_path} -> {_show(new[key])}")
        elif same(old[key], new[key], rtol):
            continue
        else:
            a, b = old[key], new[key]
            rel = ""
            if _is_number(a) and _is_number(b) and math.isfinite(a) and math.isfinite(b) and max(abs(a), abs(b)) > 0:
                rel = f" (relative {abs(a - b) / max(abs(a), abs(b)):.2e})"
            print(f"{key}: {_show(a)} -> {_show(b)}{rel}")
        differ += 1
    print(f"{len(keys)} compared, {differ} differ")
    return 1 if differ else 0


# -- command line ---------------------------------------------------------------------------
def _rtol(text: str) -> float:
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r} is not a number") from None
    if not (math.isfinite(value) and value >= 0):
        raise argparse.ArgumentTypeError(f"{text!r}: expected a finite number >= 0")
    return value


class _Parser(argparse.ArgumentParser):
    def error(self, message: str):  # noqa: D401 - argparse API: one line, exit code 2
        self.exit(2, f"{self.prog}: error: {message}\n")


def main(argv=None) -> int:
    ap = _Parser(prog="snapshot.py", description=__doc__.split("\n")[0])
    mode = ap.add_mutually_exclusive_group(required=True)
    mode.add_argument("--out", metavar="FILE.json", help="take a snapshot and write it to FILE.json")
    mode.add_argument("--compare", nargs=2, metavar=("OLD.json", "NEW.json"), help="compare two snapshots")
    ap.add_argument("--rtol", type=_rtol, default=None,
                    help=f"relative tolerance of --compare on numbers (default {DEFAULT_RTOL:g})")
    args = ap.parse_args(argv)
    if args.compare:
        try:
            return compare(*args.compare, DEFAULT_RTOL if args.rtol is None else args.rtol)
        except SnapshotError as err:
            print(f"{ap.prog}: error: {err}", file=sys.stderr)
            return 2
    if args.rtol is not None:
        ap.error("--rtol applies to --compare only")
    out = Path(args.out)
    if out.is_dir() or not out.parent.is_dir():
        ap.error(f"--out {args.out}: " + ("is a folder" if out.is_dir() else "its folder does not exist"))
    return take(out)


if __name__ == "__main__":
    sys.exit(main())
