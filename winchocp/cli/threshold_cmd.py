"""``winchocp threshold`` and ``winchocp sweep``: the threshold torque and its continuation."""
from __future__ import annotations

import csv
import io
import math

from ..errors import InfeasibleError, ParameterError
from . import add_set_argument, emit_json, out_folder, parse_sets, say, show_progress


def register(sub) -> None:
    p = sub.add_parser("threshold", help="smallest constant torque that winds the whole rope",
                       description="Compute the threshold torque M* (N m) from rest, dM*/dp for "
                       "every physical parameter, and verify it by simulation at M*(1 -+ 1e-6).")
    p.add_argument("case", help="ex1, ex2, ex3, ex4 (or an alias)")
    add_set_argument(p)
    _add_max_torque(p)
    p.add_argument("--json", action="store_true", help="print one JSON object on stdout")
    p.set_defaults(func=run_threshold)

    s = sub.add_parser("sweep", help="threshold torque along a parameter range (continuation)",
                       description="Compute M* for N values of one parameter, each solve warm-"
                       "started from the last; write CSV + PNG (M* and max_x ms g r vs the parameter).")
    s.add_argument("case", help="ex1, ex2, ex3, ex4 (or an alias)")
    s.add_argument("--param", required=True, help="the parameter to vary, e.g. gr")
    s.add_argument("--from", dest="start", required=True, type=float, help="first value")
    s.add_argument("--to", dest="stop", required=True, type=float, help="last value")
    s.add_argument("--num", required=True, type=int, help=f"number of values (1 .. {MAX_SWEEP})")
    add_set_argument(s)
    _add_max_torque(s)
    # (a string default goes through out_folder too: checked before any work)
    s.add_argument("--out", type=out_folder, default=".", help="output folder (default .)")
    s.set_defaults(func=run_sweep)


#: largest number of values of a sweep (each is a threshold solve)
MAX_SWEEP = 10_000


def _add_max_torque(p) -> None:
    p.add_argument("--max-torque", type=float, default=None, metavar="M",
                   help="upper end of the search range, N m (default: 100 times the static "
                   "maximum of the gravity torque; for case 4 also of the gravity torque after "
                   "the first Newton horizon)")


def run_threshold(args) -> int:
    from ..thresholds import threshold

    res = threshold(args.case, parse_sets(args.sets), max_torque=args.max_torque)
    if args.json:
        emit_json(res.report())
    else:
        print(res.summary())
    if res.status != "verified":  # exit 1, and why on stderr
        say(f"winchocp: threshold {res.status}: {' '.join(res.message.split())}")
        return 1
    return 0


def _progress(i: int, n: int, row: dict, width: int = 30) -> None:
    done = int(width * i / n)
    (name, value), m = next(iter(row.items())), row.get("threshold", math.nan)
    show_progress(f"[{'#' * done}{'.' * (width - done)}] {i}/{n}  {name} = {value:.6g}  M* = {m:.10g} N m ",
                  final=i == n)


def to_csv(rows: list[dict]) -> str:
    keys: list[str] = []
    for r in rows:
        keys += [k for k in r if k not in keys]
    buf = io.StringIO()
    out = csv.writer(buf, lineterminator="\n")  # quotes cells with commas, quotes or newlines
    out.writerow(keys)
    for r in rows:
        out.writerow([f"{v:.15g}" if isinstance(v, float) else str(v)
                      for v in (r.get(k, "") for k in keys)])
    return buf.getvalue()


def run_sweep(args) -> int:
    import numpy as np

    from ..fileio import output_set, write_atomic
    from ..models import get_model
    from ..plotting import plot_sweep
    from ..thresholds import sweep

    if not 1 <= args.num <= MAX_SWEEP:
        raise ParameterError("--num", f"{args.num} is not a number of sweep values", f"an integer in [1, {MAX_SWEEP}]")
    for flag, v in (("--from", args.start), ("--to", args.stop)):
        if not math.isfinite(v):
            raise ParameterError(flag, f"{v!r} is not finite", "a finite number")
    model = get_model(args.case)
    values = np.linspace(args.start, args.stop, args.num)
    try:
        rows = sweep(model, args.param, values, parse_sets(args.sets), progress=_progress,
                     max_torque=args.max_torque)
    except ParameterError as err:  # name the flag to change, not the Python argument
        flag = {"param": "--param", "params": "--set", "values": "--from/--to"}.get(err.name)
        if flag is None:
            raise
        raise ParameterError(flag, err.message, err.allowed) from None
    if all(not math.isfinite(r["threshold"]) for r in rows):
        raise InfeasibleError("M", f"no threshold in reach for any {args.param}: {rows[0]['error']}")
    stem = args.out / f"threshold_sweep_{model.name}_{args.param}"
    with output_set():  # the CSV and the PNG appear together, or neither
        csv = write_atomic(stem.with_suffix(".csv"), to_csv(rows))
        png = plot_sweep(rows, model.name, args.param, stem.with_suffix(".png"),
                         model.parameter_map[args.param].unit)
    missing = sum(not math.isfinite(r["threshold"]) for r in rows)
    note = f" ({missing} without a threshold in reach: see the error column)" if missing else ""
    print(f"{len(rows)} threshold{'' if len(rows) == 1 else 's'} written to {csv} and {png}{note}")
    return 0
