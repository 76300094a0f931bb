"""``winchocp simulate`` and ``winchocp cases``."""
from __future__ import annotations

import json
import sys
from pathlib import Path

from . import add_integration_arguments, add_set_argument, emit_json, figure_folder, out_folder, parse_sets


def register(sub) -> None:
    p = sub.add_parser("simulate", help="simulate one case with IDAS or CVODES",
                       description="Simulate a case from its initial state until a terminal "
                       "event (fully_wound, rope_unwound, slack) or t_end.")
    p.add_argument("case", help="ex1, ex2, ex3, ex4 (or circumferential, ground, radial, regulated)")
    add_set_argument(p)
    add_integration_arguments(p, "end time in s (default: per case)")
    p.add_argument("--json", action="store_true", help="print one JSON object on stdout")
    p.add_argument("--out", type=out_folder, default=None,
                   help="write the trajectory CSV (columns: see the README) and the JSON into DIR")
    p.add_argument("--plot", action="store_true", help="write PNG plots (into --out, else .)")
    p.set_defaults(func=run_simulate)

    c = sub.add_parser("cases", help="list cases, parameters, options and events")
    c.add_argument("--json", action="store_true", help="machine-readable listing")
    c.set_defaults(func=run_cases)


def run_simulate(args) -> int:
    from ..fileio import output_set, write_atomic
    from ..simulation import simulate

    if args.plot:
        figure_folder(args.out)
    traj = simulate(args.case, parse_sets(args.sets), method=args.method, t_end=args.t_end,
                    rtol=args.rtol, atol=args.atol)
    report = traj.report()
    with output_set():  # the CSV, JSON and PNG appear together, or none of them
        if args.out is not None:
            write_atomic(args.out / f"{traj.case}_trajectory.csv", traj.to_csv())
            write_atomic(args.out / f"{traj.case}_simulation.json", json.dumps(report, indent=2) + "\n")
        if args.plot:
            from ..plotting import plot_trajectory

            path = plot_trajectory(traj, (args.out or Path(".")) / f"{traj.case}_trajectory.png")
    if args.plot and not args.json:
        print(f"plot written to {path}")
    if args.json:
        emit_json(report)
    else:
        print(traj.summary())
        if args.out is not None:
            print(f"trajectory and summary written to {args.out}/")
    return 0


def case_listing() -> list[dict]:
    """Every case with its parameters, options, events and defaults (``winchocp cases``)."""
    from ..models import MODELS

    extra = _problem_defaults()
    out = []
    for m in MODELS.values():
        out.append({
            "case": m.name, "aliases": list(m.aliases), "title": m.title,
            "equations": m.equations, "t_end": m.t_end, "modes": list(m.modes),
            "parameters": [{"name": p.name, "unit": p.unit, "default": p.default,
                            "range": p.allowed, "description": p.description}
                           for p in m.parameters],
            "options": [{"name": o.name, "choices": list(o.choices), "default": o.default,
                         "description": o.description, "paper": o.paper, "validated": o.validated,
                         "why": o.why, "marks": o.marks} for o in m.options],
            "events": [{"name": e.name, "action": e.action, "description": e.description}
                       for e in m.events],
            **extra.get(m.name, {}),
        })
    return out


def _problem_defaults() -> dict:
    """The optimal-control parameters (set with --set in ``winchocp optimize``) per case."""
    from ..models import MODELS
    from ..ocp import ocp_parameters

    return {name: {"optimal_control": ocp_parameters(name)} for name in MODELS}


def run_cases(args) -> int:
    listing = case_listing()
    if args.json:
        emit_json(listing)
        return 0
    w = sys.stdout.write
    width = max(len(p["range"]) for c in listing for p in c["parameters"])
    for c in listing:
        alias = f" (aliases: {', '.join(c['aliases'])})" if c["aliases"] else ""
        w(f"{c['case']}{alias}: {c['title']}, paper eq. {c['equations']}; default t_end = {c['t_end']:g} s\n")
        if len(c["modes"]) > 1:  # the `mode` column of a trajectory
            w("  phases (mode): " + ", ".join(f"{k} = {name}" for k, name in enumerate(c["modes"])) + "\n")
        for p in c["parameters"]:
            w(f"  {p['name']:6s} {p['default']:<9g} {p['unit']:6s} {p['range']:{width}s} {p['description']}\n")
        for o in c["options"]:
            choices = "|".join(str(x).lower() if isinstance(x, bool) else str(x) for x in o["choices"])
            default = str(o["default"]).lower() if isinstance(o["default"], bool) else o["default"]
            w(f"  option {o['name']} = {choices} (default {default}): {o['description']}\n")
            if o["marks"]:  # which value is the paper's, which is validated, and why
                w(f"         {o['marks']}\n")
        w("  events: " + ", ".join(f"{e['name']} ({e['action']})" for e in c["events"]) + "\n")
        for p in c.get("optimal_control", ()):
            default = "none" if p["default"] is None else f"{p['default']:g}"
            w(f"  ocp    {p['name']:12s} {default:<9s} {p['unit']:6s} {p['description']}\n")
        w("\n")
    return 0
