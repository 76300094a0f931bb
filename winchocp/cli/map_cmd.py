"""``winchocp map``: how constant-torque runs end on a grid of two parameters
(:func:`winchocp.outcome_map`), as a PNG heat map, a CSV and a JSON.

While the map runs, every finished chunk of cells is kept in ``DIR/.map-partial/``; an
interrupted map (Ctrl-C, SIGTERM, a lost cluster) leaves that folder and nothing else, and
``--resume`` finishes it from there.  When the map is done its three files appear together
and the partial folder is removed.
"""
from __future__ import annotations

import contextlib
import shutil

from ..errors import ParameterError
from . import add_integration_arguments, add_set_argument, out_folder, parse_sets, say, show_progress

#: the folder inside --out that keeps the finished chunks of an unfinished map
PARTIAL = ".map-partial"
#: what a finished map writes into --out
OUTPUTS = ("map.png", "map.csv", "map.json")
_AXIS = "NAME=LO:HI:N, e.g. M=40:80:41"
#: the Python argument of an error -> the flag to change
_FLAGS = {"params": "--set", "grid": "--x/--y", "checkpoint": "--resume", "scheduler": "--scheduler"}


def register(sub) -> None:
    p = sub.add_parser("map", help="outcome of constant-torque runs on a grid of two parameters",
                       description="Simulate a constant-torque run at every cell of a grid of two parameters and "
                       "classify how it ends (fully_wound, rope_unwound, stalled, slack, failed), with the time "
                       "to wind; with M as an axis, the threshold torque M* along the other. Writes map.png, "
                       "map.csv and map.json into --out.")
    p.add_argument("case", help="ex1, ex2, ex3, ex4 (or an alias)")
    p.add_argument("--x", required=True, metavar="NAME=LO:HI:N",
                   help="horizontal axis: N >= 2 values of parameter NAME from LO to HI, e.g. M=40:80:41")
    p.add_argument("--y", required=True, metavar="NAME=LO:HI:N", help="vertical axis, e.g. gr=0.005:0.06:56")
    add_set_argument(p)
    add_integration_arguments(p, "end time of every run in s (default: per case)")
    p.add_argument("--scheduler", default=None, metavar="ADDRESS",
                   help="run the cells on a Dask cluster, e.g. tcp://10.0.0.5:8786 (needs winchocp[distributed])")
    p.add_argument("--chunk-size", type=int, default=None, metavar="N",
                   help="cells simulated and kept together (default: winchocp.studies.CHUNK_CELLS, 1000); an "
                   "interrupted map loses at most the chunks under way")
    p.add_argument("--resume", action="store_true",
                   help=f"finish the interrupted map whose finished chunks are in DIR/{PARTIAL}")
    p.add_argument("--out", type=out_folder, required=True, metavar="DIR",
                   help=f"output folder: {', '.join(OUTPUTS)}")
    p.set_defaults(func=run_map)


def parse_axis(flag: str, text: str) -> tuple[str, float, float, int]:
    """``"M=40:80:41"`` -> ``("M", 40.0, 80.0, 41)``; ParameterError named ``flag`` for
    anything else (the values are checked by :func:`winchocp.outcome_map`)."""
    name, sep, rest = text.partition("=")
    parts = [p.strip() for p in rest.split(":")]
    if not sep or not name.strip() or len(parts) != 3 or not all(parts):
        raise ParameterError(flag, f"{text!r} is not NAME=LO:HI:N", _AXIS)
    ends = []
    for what, part in zip(("LO", "HI"), parts):
        try:
            ends.append(float(part) if part.isascii() else None)  # ASCII digits, as --set takes
        except ValueError:
            ends.append(None)
        if ends[-1] is None:
            raise ParameterError(flag, f"{what} = {part!r} in {text!r} is not a number", _AXIS)
    if not (parts[2].isascii() and parts[2].isdigit()):
        raise ParameterError(flag, f"N = {parts[2]!r} in {text!r} is not a whole number of values", _AXIS)
    return name.strip(), ends[0], ends[1], int(parts[2])


def _bar(cells: int, width: int = 30):
    """``progress(done, total)`` drawing a bar on stderr: cells, then the threshold curve."""
    def show(done: int, total: int) -> None:
        filled = int(width * done / total)
        what = f"{min(done, cells):,}/{cells:,} cells"
        if done > cells:
            what += f", threshold curve {done - cells}/{total - cells}"
        show_progress(f"[{'#' * filled}{'.' * (width - filled)}] {what} ", final=done == total)
    return show


def _partial_folder(args):
    """``DIR/.map-partial``, checked: an unfinished map there is finished with --resume
    only (it is never overwritten silently); --resume without one starts the map."""
    partial = args.out / PARTIAL
    if partial.exists() and not args.resume:
        raise ParameterError("--resume", f"{partial} holds the finished chunks of an unfinished map",
                             "--resume to finish it, or remove the folder to start again")
    return partial


def _computed(args, partial):
    from ..studies import outcome_map

    x, y = parse_axis("--x", args.x), parse_axis("--y", args.y)
    params = parse_sets(args.sets)
    try:
        with contextlib.ExitStack() as stack:
            executor = None
            if args.scheduler is not None:
                from ..simulation import cluster_executor

                executor = stack.enter_context(cluster_executor(args.scheduler))
            return outcome_map(args.case, x, y, params, method=args.method, rtol=args.rtol, atol=args.atol,
                               t_end=args.t_end, executor=executor, progress=_bar(x[3] * y[3]), checkpoint=partial,
                               **({} if args.chunk_size is None else {"chunk_size": args.chunk_size}))
    except ParameterError as err:  # name the flag to change, not the Python argument
        flag = _FLAGS.get(err.name)
        if flag is None:
            raise
        raise ParameterError(flag, err.message, err.allowed) from None


def run_map(args) -> int:
    from ..fileio import output_set, write_atomic
    from ..plotting import plot_outcome_map

    partial = _partial_folder(args)
    result = _computed(args, partial)
    with output_set():  # the PNG, CSV and JSON appear together, or none of them
        write_atomic(args.out / "map.csv", result.to_csv())
        write_atomic(args.out / "map.json", result.to_json() + "\n")
        plot_outcome_map(result, args.out / "map.png")
    shutil.rmtree(partial, ignore_errors=True)
    print(result.summary())
    print(f"map written to {args.out}/ ({', '.join(OUTPUTS)})")
    if result.message:
        say(f"winchocp: {result.message}")
    if result.note:
        say(f"winchocp: {result.note}")
    return 0
