"""``winchocp reproduce``: regenerate the paper's figures from the case files."""
from __future__ import annotations

import json
import sys
from pathlib import Path

from ..results import jsonable
from . import out_folder


def register(sub) -> None:
    p = sub.add_parser("reproduce", help="regenerate the paper's figures from cases/*.toml",
                       description="Simulate every case file (one per figure), write one PNG "
                       "per figure, one optimal-hoist figure per case (time-optimal) and two tables "
                       "of the key numbers: event times and final speeds of the simulations, and "
                       "T, switching times and re-simulation errors of the optima.")
    p.add_argument("--out", type=out_folder, required=True, help="output folder for PNGs and tables")
    p.add_argument("--cases", type=Path, default=None, help="folder of case files (default: ./cases if there is one, else the case files installed with the package)")
    p.add_argument("--only", action="append", default=[], metavar="STEM",
                   help="only this case file (name without .toml; repeatable)")
    p.set_defaults(func=run_reproduce)


def _key_numbers(spec, label, traj) -> dict:
    events = [{"name": e.name, "t": e.t, "t_error": e.t_error, "x": e.x, "v": e.v} for e in traj.events]
    return {"figure": spec.figure, "case": spec.case, "run": label, "status": traj.status,
            "t_final": traj.t_final, "t_final_error": traj.t_final_error,
            "x_final": float(traj.x[-1]), "v_final": float(traj.v[-1]),
            "v_max": float(traj.v.max()), "events": events}


def run_reproduce(args) -> int:
    from . import casefiles
    from ..fileio import output_set, write_atomic
    from ..plotting import plot_figure
    from ..simulation import simulate

    specs = casefiles.load_all(args.cases or casefiles.default_folder())
    if args.only:
        known = {s.stem for s in specs}
        missing = sorted(set(args.only) - known)
        if missing:
            from ..errors import unknown_name

            raise unknown_name("case file", missing[0], known)
        specs = [s for s in specs if s.stem in args.only]
    rows, optimal = [], []
    with output_set():  # every figure and table appears at the end, or none (on an error)
        for k, spec in enumerate(specs, 1):
            print(f"[{k}/{len(specs)}] Fig. {_flat(spec.figure)}: {_flat(spec.title)}", file=sys.stderr, flush=True)
            if spec.kind == "optimize":
                optimal.append(_optimal_figure(spec, args.out))
                continue
            trajs = [simulate(spec.case, run.params, method=spec.method, t_end=spec.t_end, error_estimate=True)
                     for run in spec.runs]
            plot_figure(spec, trajs, args.out / f"{spec.stem}.png")
            rows += [_key_numbers(spec, run.label, tr) for run, tr in zip(spec.runs, trajs)]
        table = _table(rows, optimal)
        write_atomic(args.out / "key_numbers.json",
                     json.dumps(jsonable({"simulations": rows, "optimal": optimal}), indent=2) + "\n")
        write_atomic(args.out / "key_numbers.txt", table)
    print(table)
    print(f"figures and tables written to {args.out}/", file=sys.stderr)
    failed = [o for o in optimal if o["status"] != "optimal"]
    for o in failed:
        print(f"winchocp: Fig. {_flat(o['figure'])} ({o['case']}, {o['objective']}): the optimum is not "
              f"verified optimal (status {o['status']})", file=sys.stderr)
    return 1 if failed else 0


def _flat(text: str) -> str:
    """A text of a case file on one line (a row of the table, a line on stderr)."""
    return " ".join(text.split())


def _optimal_figure(spec, out: Path) -> dict:
    from ..ocp import optimize
    from ..plotting import plot_optimal

    kwargs = {k: v for k, v in (("intervals", spec.intervals), ("degree", spec.degree)) if v}
    res = optimize(spec.case, objective=spec.objective, params=spec.params, **kwargs)
    plot_optimal(res, out / f"{spec.stem}.png")
    ver = res.verification
    return {"figure": spec.figure, "case": spec.case, "objective": spec.objective,
            "status": res.status, "T": res.T, "objective_value": res.objective_value,
            "switching_times": list(res.switching_times),
            "x_error": ver.x_error, "v_error": ver.v_error,
            "max_path_violation": ver.max_path_violation}


def _table(rows: list[dict], optimal: list[dict]) -> str:
    """The key numbers as text: one section for the simulations, one for the optima (each
    only if it has rows; the status column as wide as its longest entry).  Simulated times
    show the decimals their error estimate supports."""
    from ..simulation import supported_digits

    def sim(r, w):
        ev = ", ".join(f"{e['name']} {supported_digits(e['t'], e['t_error'], 6)}" for e in r["events"])
        return (f"{_flat(r['figure']):>4} {r['case']:4} {_flat(r['run'])[:34]:34} {r['status']:{w}} "
                f"{supported_digits(r['t_final'], r['t_final_error']):>12} {r['x_final']:10.5g} "
                f"{r['v_final']:13.5g}  {ev}")

    def opt(o, w):
        sw = ", ".join(f"{t:.6g}" for t in o["switching_times"])
        return (f"{_flat(o['figure']):>4} {o['case']:4} {o['objective']:9} {o['status']:{w}} "
                f"{o['T']:11.7g} {o['objective_value']:12.7g}  {sw}")

    sections = []
    for entries, width, head, line in (
            (rows, 13, lambda w: f"{'fig':>4} {'case':4} {'run':34} {'status':{w}} {'t_final/s':>12} "
             f"{'x_final/m':>10} {'v_final/(m/s)':>13}  events (t/s)", sim),
            (optimal, 10, lambda w: f"{'fig':>4} {'case':4} {'objective':9} {'status':{w}} {'T/s':>11} "
             f"{'objective':>12}  switching times (s)", opt)):
        if entries:
            w = max([width] + [len(e["status"]) for e in entries])
            sections.append("\n".join([head(w)] + [line(e, w) for e in entries]))
    return "\n\n".join(sections) + "\n"
