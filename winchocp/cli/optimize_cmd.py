"""``winchocp optimize``: time-optimal, minimum-effort and minimum-peak hoisting profiles."""
from __future__ import annotations

import sys
from pathlib import Path

from . import add_set_argument, emit_json, figure_folder, out_folder, parse_sets, say


def register(sub) -> None:
    p = sub.add_parser(
        "optimize", help="optimal torque profile (direct collocation + IPOPT)",
        description="Solve an optimal hoisting problem on the case's DAE: 'time' (min T), "
        "'effort' (min integral of M^2 over a fixed T) or 'peak' (min max |M| over a fixed T), "
        "with |M| <= Mmax, S/ms >= taut_margin and 0 <= x <= l.  Problem parameters Mmax, T, "
        "target, taut_margin, v_max, dM_max are given with --set like model parameters.  The "
        "arc structure is detected, the switching times are solved for, the mesh is refined, "
        "and the optimal control is re-simulated with IDAS.  Defaults: Mmax = 80 N m, "
        "taut_margin = 0 N/kg, target = l, from rest at x0; T of effort and peak per case, v_max "
        "and dM_max none ('winchocp cases' lists them).  Exit 0 for an optimal result, and for an "
        "unverified one (--no-refine, --no-verify: a line on stderr says what was not checked); exit 1, "
        "writing no file, where a check failed or IPOPT did not converge.")
    p.add_argument("case", help="ex1, ex2, ex3, ex4 (or an alias)")
    p.add_argument("--objective", type=str.lower, choices=("time", "effort", "peak"), default="time",
                   help="what to minimise (default time; any letter case)")
    add_set_argument(p)
    p.add_argument("--intervals", type=int, default=100,
                   help="collocation intervals of the first, uniform mesh (default 100)")
    p.add_argument("--degree", type=int, default=3, help="Radau IIA degree (default 3)")
    p.add_argument("--control", type=str.lower, choices=("constant", "linear"), default="constant",
                   help="torque on interior arcs: piecewise constant (default) or continuous "
                   "piecewise linear")
    p.add_argument("--sensitivities", action="store_true",
                   help="also give the derivative of the optimum (T*, J* or the peak) in every parameter "
                   "of the case and of the problem, one line each with its unit (with --json: the "
                   "field 'sensitivities')")
    p.add_argument("--no-refine", dest="refine", action="store_false",
                   help="solve the first, uniform mesh only (no arc structure, no refinement): the "
                   "result is 'unverified'")
    p.add_argument("--no-verify", dest="verify", action="store_false",
                   help="skip the IDAS re-simulation of the optimal control: the result is 'unverified'")
    p.add_argument("--json", action="store_true", help="print one JSON object on stdout")
    p.add_argument("--out", type=out_folder, default=None,
                   help="folder for optimal_CASE_OBJECTIVE.json (with the trajectory) and the "
                   "figure of --plot")
    p.add_argument("--plot", action="store_true",
                   help="write optimal_CASE_OBJECTIVE.png (M, x, v, S against t) to --out (default .)")
    p.set_defaults(func=run_optimize)


def run_optimize(args) -> int:
    import json

    from ..fileio import output_set, write_atomic
    from ..ocp import optimize
    from ..plotting import plot_optimal

    if args.plot:
        figure_folder(args.out)
    res = optimize(args.case, args.objective, params=parse_sets(args.sets),
                   intervals=args.intervals, degree=args.degree, control=args.control,
                   refine=args.refine, verify_result=args.verify, sensitivities=args.sensitivities)
    stem = f"optimal_{res.case}_{res.objective}"
    written = []
    # an unverified result is what was asked for (--no-refine, --no-verify), not a failure
    usable = res.status in ("optimal", "unverified")
    with output_set():  # the JSON and the PNG appear together, or neither (nor for a failure)
        if args.out is not None and usable:
            written.append(write_atomic(args.out / f"{stem}.json",
                                        json.dumps(res.to_dict(trajectory=True), indent=2) + "\n"))
        if args.plot and usable:
            written.append(plot_optimal(res, (args.out or Path(".")) / f"{stem}.png"))
    if args.json:
        emit_json(res.to_dict())
        for path in written:
            print(f"wrote {path}", file=sys.stderr)
    else:
        print(res.summary())
        for path in written:
            print(f"wrote {path}")
    if res.status == "unverified":  # exit 0, and what was not checked on stderr
        skipped = [what for what, done in (("not refined (--no-refine)", args.refine),
                                           ("not re-simulated (--no-verify)", args.verify)) if not done]
        say(f"winchocp: not verified: {', '.join(skipped)}")
    elif not usable:  # exit 1, why on stderr, and no file
        say(f"winchocp: not optimal ({res.status}): {' '.join((res.message or 'see the summary').split())}; "
            "nothing written")
        return 1
    return 0
