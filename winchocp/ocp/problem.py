"""The optimal-control problem as the user states it: parameters, defaults and checks.

:func:`_setup` turns ``optimize``'s arguments into a checked :class:`Problem` (the model,
its DAE functions, the parameter values, bounds and targets) and explains infeasible
requests before any NLP is built: a torque bound at or below the holding torque, a target
outside [0, l], an initial speed above ``v_max``.
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any, Mapping

import numpy as np

from .parts import OBJECTIVES, dae_functions
from .. import checks
from ..errors import InfeasibleError, ParameterError
from ..models import get_model

#: Torque bound used when ``Mmax`` is not given (N m), for every case.
DEFAULT_MMAX = 80.0
#: Final time of ``effort`` and ``peak`` when ``T`` is not given (s); feasible at the paper's
#: data and ``Mmax`` = 80 (the minimum times are about 3.33, 7.70, 3.64 and 2.20 s).
DEFAULT_T = {"ex1": 8.0, "ex2": 15.0, "ex3": 6.0, "ex4": 5.0}


# ---------------------------------------------------------------------------------------
# parameters of the optimal-control problem
# ---------------------------------------------------------------------------------------
def _number(name: str, low: float = -math.inf, low_open: bool = True, allowed: str = "",
            high: float = math.inf):
    def check(value: Any) -> float:
        return checks.number(name, value, low, high, low_open=low_open, high_open=True, allowed=allowed)
    return check


#: the longest phase (s) the transcription allows (a bound of its duration variables)
MAX_DURATION = 1e4

#: name -> (unit, default, description, checker)
OCP_PARAMETERS = {
    # (an upper end: Mmax = 1e300 overflowed the objective's scale Mmax^2 T)
    "Mmax": ("N m", DEFAULT_MMAX, "torque bound, |M| <= Mmax",
             _number("Mmax", 0.0, True, "a number with 0 < Mmax < 1e100 N m", high=1e100)),
    "T": ("s", None, "final time of objectives effort and peak (default per case)",
          _number("T", 0.0, True, "a finite number > 0 s")),
    "target": ("m", None, "final wound length x(T) (default l, the whole rope)",
               _number("target", allowed="a finite number in [0, l] m")),
    "taut_margin": ("N/kg", 0.0, "path constraint S/ms >= taut_margin (tension per hanging mass)",
                    _number("taut_margin", 0.0, False, "a finite number >= 0 N/kg")),
    "v_max": ("m/s", None, "optional speed bound |v| <= v_max",
              _number("v_max", 0.0, True, "a finite number > 0 m/s")),
    "dM_max": ("N m/s", None, "optional torque-rate bound (piecewise-constant steps over the "
               "distance of interval midpoints)",
               _number("dM_max", 0.0, True, "a finite number > 0 N m/s")),
}


def check_request(case, objective: str, params: Mapping[str, Any] | None = None) -> None:
    """Check an optimal-control request as :func:`winchocp.optimize` does (names, ranges,
    relations, feasibility); raises ParameterError or InfeasibleError, returns nothing."""
    _setup(case, objective, params, None)


def ocp_parameters(case: str | None = None) -> list[dict]:
    """The optimal-control parameters with unit, default and description (``winchocp cases``)."""
    out = []
    for name, (unit, default, text, _) in OCP_PARAMETERS.items():
        if name == "T" and case is not None:
            default = DEFAULT_T[get_model(case).name]
        if name == "target" and case is not None:
            default = get_model(case).defaults()["l"]
        out.append(dict(name=name, unit=unit, default=default, description=text))
    return out


def default_T(case: str) -> float:
    """The default final time of ``effort`` and ``peak`` for a case (s)."""
    return DEFAULT_T[get_model(case).name]


@dataclass
class Problem:
    """A checked optimal-control request (internal)."""

    case: str
    model: Any
    objective: str
    values: dict
    options: dict
    option_key: tuple
    Mmax: float
    T: float | None
    target: float
    margin: float
    v_max: float | None
    dM_max: float | None
    modes: tuple
    M_hold: float

    @property
    def F(self):
        return dae_functions(self.case, self.option_key)

    @property
    def phys(self) -> list[float]:
        return self.model.p_vector(self.values, 0)[:-1]

    def prob(self, **over) -> dict:
        v = self.values
        out = dict(Mmax=self.Mmax, x0=v["x0"], v0=v["v0"], taut_margin=self.margin,
                   x_lo=0.0, x_hi=v["l"], d_min=1e-9, d_max=MAX_DURATION, target=self.target,
                   phys=self.phys, v_max=self.v_max, dM_max=self.dM_max, T=self.T,
                   obj_scale={"time": 1.0, "effort": self.Mmax**2 * (self.T or 1.0),
                              "peak": self.Mmax}[self.objective])
        out.update(over)
        return out

    def model_params(self, **over) -> dict:
        """Model parameters and options (the torque ``M`` only if given in ``over``)."""
        out = {k: v for k, v in self.values.items() if k != "M"}
        out.update(self.options)
        out.update(over)
        return out


def _torque_response(model, dae, values, mode: int, t: float, x: float, v: float):
    """(a at M = 0, da/dM): the acceleration is affine in the torque for every case."""
    f = dae.acceleration_function
    a0 = float(f(t, [x, v], 0.0, model.p_vector(dict(values, M=0.0), mode)))
    a1 = float(f(t, [x, v], 0.0, model.p_vector(dict(values, M=1.0), mode)))
    return a0, a1 - a0


def _holding_torque(model, dae, values, mode: int, x: float) -> float:
    """The torque (N m) that holds the rope at rest at x (t = 0): a(M) = 0."""
    a0, dadM = _torque_response(model, dae, values, mode, 0.0, x, 0.0)
    hold = -a0 / dadM if dadM > 0 else math.nan
    if not math.isfinite(hold):  # g = 1e30: da/dM = 1 N m changes nothing in double precision
        raise InfeasibleError("Mmax", "the torque that holds the rope cannot be resolved in double "
                              "precision for these parameter values")
    return hold


def _check_reachable(model, values, options, Mmax: float, target: float) -> None:
    """Raise :class:`InfeasibleError` if the full torque Mmax, held from the start, stalls
    below ``target``: no torque bounded by Mmax then reaches it.  The acceleration grows with
    the torque, so by the comparison theorem full torque gives the largest kinetic energy at
    every drum angle where the equations do not depend on t (cases 1-3: a scalar ODE in the
    angle), and the largest x(t) where they do (case 4, whose acceleration also grows with
    x: a cooperative system).  Beyond the holding torque at x0 this catches a gravity torque
    that grows along the hoist (case 3's maximum, case 4's threshold)."""
    from ..simulation import simulate

    run = simulate(model.name, {**values, **options, "M": Mmax}, method="cvodes",
                   t_end=4.0 * model.t_end, raise_on_failure=False)
    top = max(float(run.x.max()), max((e.x for e in run.events), default=-math.inf))
    falls = (run.event("stalled") is not None or run.status == "rope_unwound"
             or (run.status == "t_end" and run.v[-1] <= 0.0))
    never_turned = run.event("stalled") is None and top <= values["x0"]  # v < 0 all the way down
    if top < target and falls and run.status == "rope_unwound" and values["v0"] < 0.0 and never_turned:
        raise InfeasibleError("v0", f"v0 = {values['v0']:g} m/s pays the rope out faster than Mmax = "
                              f"{Mmax:g} N m can stop it: held from the start, full torque still lets "
                              f"the rope run off the drum (x reaches 0 at t = {run.t_final:.6g} s)")
    if top < target and falls:
        raise InfeasibleError("Mmax", f"Mmax = {Mmax:g} N m held from the start stalls at x = "
                              f"{max(top, values['x0']):.6g} m, below the target {target:g} m; no "
                              "torque bounded by Mmax hoists higher (full torque does best)")


def _check_no_crossing(model, values, options, Mmax: float, xs: float) -> None:
    """Case 2 with x0 and the target on the same side of x = l - h is solved as one phase.
    An initial speed that carries the rope end across l - h before the hardest braking
    within Mmax can stop it needs the sequence there and back, which is not modelled:
    refused with the reason."""
    from ..simulation import simulate

    v0 = values["v0"]
    run = simulate(model.name, {**values, **options, "M": -math.copysign(Mmax, v0)}, method="cvodes",
                   t_end=model.t_end, raise_on_failure=False)
    switches = [e for e in run.events if e.name in ("ground_cleared", "ground_touched")]
    turned = np.flatnonzero(run.v * v0 <= 0.0)   # braked to a stop (v changes sign)
    t_stop = float(run.t[turned[0]]) if turned.size else math.inf
    if switches and switches[0].t < t_stop:
        raise InfeasibleError("v0", f"v0 = {v0:g} m/s carries the rope across x = l - h = {xs:g} m "
                              f"before a torque of {Mmax:g} N m can stop it, so the hoist would cross "
                              "it and come back; optimize models at most one crossing (ground, then "
                              "hanging, or back): start slower or farther from l - h")


def _check_durations(T: float | None, v_max: float | None, distance: float, phases: int) -> None:
    """A hoist the transcription cannot hold (each phase lasts at most MAX_DURATION), and a
    T shorter than the distance takes at v_max, are refused by name."""
    longest = phases * MAX_DURATION
    if T is not None and T > longest:
        raise ParameterError("T", f"{T:g} s is longer than the transcription allows ({phases} phase(s) of at "
                             f"most {MAX_DURATION:g} s)", f"0 < T <= {longest:g} s")
    if v_max is None:
        return
    at_least = distance / v_max  # no faster than v_max: the hoist lasts at least this long
    if at_least > longest:
        raise InfeasibleError("v_max", f"at v_max = {v_max:g} m/s the {distance:g} m to the target take at "
                              f"least {at_least:.6g} s, beyond the longest hoist the transcription allows "
                              f"({phases} phase(s) of at most {MAX_DURATION:g} s)")
    if T is not None and at_least > T:
        raise InfeasibleError("T", f"T = {T:g} s is shorter than the {at_least:.6g} s that the {distance:g} m "
                              f"to the target take at v_max = {v_max:g} m/s")


def _setup(case, objective, params, bounds) -> Problem:
    if objective not in OBJECTIVES:
        raise ParameterError("objective", f"{objective!r} is not an objective", " or ".join(OBJECTIVES))
    model = get_model(case)
    merged = checks.mapping("params", params, "{'Mmax': 80}")
    for key, value in checks.mapping("bounds", bounds, "{'v_max': 2.0}").items():
        if key not in OCP_PARAMETERS:
            raise ParameterError(key, "not a bound of the optimal-control problem",
                                 ", ".join(OCP_PARAMETERS))
        if key in merged:
            raise ParameterError(key, "given both in params and in bounds")
        merged[key] = value
    if "M" in merged:
        raise ParameterError("M", "the torque is the control of the optimal-control problem; "
                             "bound it with Mmax", "Mmax, T, target, taut_margin, v_max, dM_max")
    extra = {name: spec[3] for name, spec in OCP_PARAMETERS.items()}
    values, options = model.resolve(merged, extra=extra, hidden=("M",))
    ocp = {name: values.pop(name) for name in list(values) if name in OCP_PARAMETERS}
    l = values["l"]
    target = ocp.get("target", l)
    if not 0.0 <= target <= l:
        raise ParameterError("target", f"{target!r} is outside the rope", f"0 <= target <= l = {l:g} m")
    Mmax = ocp.get("Mmax", DEFAULT_MMAX)
    margin = ocp.get("taut_margin", 0.0)
    v_max, dM_max = ocp.get("v_max"), ocp.get("dM_max")
    x0, v0 = values["x0"], values["v0"]
    if objective == "time":
        if "T" in ocp:
            raise ParameterError("T", "the final time is the objective of 'time'; T applies to "
                                 "effort and peak")
        if target == x0 and v0 == 0.0:
            raise ParameterError("target", f"equals x0 = {x0:g} m with v0 = 0: nothing to hoist",
                                 f"a target other than x0, in [0, {l:g}] m")
        T = None
    else:
        T = ocp.get("T", DEFAULT_T[model.name])
    dae = model.dae(options)
    g = values["g"]
    if margin >= g:
        raise InfeasibleError("taut_margin", f"S/ms >= {margin:g} N/kg >= g = {g:g} m/s^2 forbids "
                              "any deceleration of the hanging rope (a = S/ms - g >= 0): it "
                              "cannot be brought to rest")
    if v_max is not None and abs(v0) > v_max:
        raise InfeasibleError("v_max", f"the initial speed |v0| = {abs(v0):g} m/s exceeds "
                              f"v_max = {v_max:g} m/s")
    mode0 = dae.initial_mode(values, x0, v0, lambda: target - x0)
    M_hold = _holding_torque(model, dae, values, mode0, x0)
    if target > x0 and v0 <= 0.0 and Mmax <= M_hold * (1 + 1e-12):   # round-off of m g r
        extra_txt = {"ex1": " (m g r for case 1)", "ex2": " (m h g r / l for case 2)",
                     "ex3": " (ms g r(x0) for case 3)", "ex4": " (ms g r0 for case 4)"}
        raise InfeasibleError("Mmax", f"Mmax = {Mmax:g} N m does not exceed the torque needed to "
                              f"hold the rope at x0 = {x0:g} m, {M_hold:.6g} N m"
                              f"{extra_txt.get(model.name, '')}: the rope cannot be lifted")
    if target < x0 or (target == x0 and v0 != 0.0):
        # paying out and coming to rest at the target needs a > 0 somewhere at or below it
        # (arriving from above, or turning back up below it): a torque above the smallest
        # holding torque on [0, target] (at t = 0; in case 4 it only grows with t)
        xs_ = np.unique(np.append(np.linspace(0.0, target, 41), target))
        holds = []
        for xq in xs_:
            mode_q = dae.initial_mode(dict(values, x0=xq), xq, 0.0, lambda: -1.0)
            holds.append(_holding_torque(model, dae, values, mode_q, xq))
        k = int(np.argmin(holds))
        if Mmax <= holds[k] * (1 + 1e-12):
            raise InfeasibleError("Mmax", f"Mmax = {Mmax:g} N m does not exceed the torque that holds "
                                  f"the rope anywhere at or below the target x = {target:g} m (the "
                                  f"least, at x = {xs_[k]:.6g} m: {holds[k]:.6g} N m): a rope paid "
                                  "out to there cannot be brought to rest")
    if (x0 == 0.0 and v0 < 0.0) or (x0 == l and v0 > 0.0):
        raise InfeasibleError("v0", f"v0 = {v0:g} m/s at x0 = {x0:g} m leaves the rope's range at "
                              f"once (0 <= x <= l = {l:g} m), whatever the torque")
    if target > x0:
        _check_reachable(model, values, options, Mmax, target)
    modes = [mode0]
    if dae.guard_function is not None:
        xs = values["l"] - values["h"]     # case 2: the rope end leaves the ground at l - h
        if mode0 == 0 and target > xs:
            modes.append(1)
        elif mode0 == 1 and target < xs:
            modes.append(0)
        if v0 != 0.0 and len(modes) == 1:
            _check_no_crossing(model, values, options, Mmax, xs)
    _check_durations(T, v_max, abs(target - x0), len(modes))
    return Problem(case=model.name, model=model, objective=objective, values=values,
                   options=options, option_key=model.option_key(options), Mmax=Mmax, T=T,
                   target=target, margin=margin, v_max=v_max, dM_max=dM_max, modes=tuple(modes),
                   M_hold=M_hold)


