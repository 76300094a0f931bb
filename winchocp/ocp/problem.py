"""The optimal-control problem as the user states it: parameters, defaults and checks.

:func:`build_problem` turns ``optimize``'s arguments into a checked :class:`Problem` (the model,
its DAE functions, the parameter values, bounds and targets) and explains infeasible
requests before any NLP is built: a torque bound at or below the holding torque, a target
outside [0, l], an initial speed above ``v_max``.  A torque bound that would accelerate the
rope by more than :data:`MAX_ACCELERATION` g at the start is refused
(:func:`_check_torque_scale`).
"""
from __future__ import annotations

import math
from dataclasses import dataclass, replace
from typing import Any, Iterator, Mapping

import numpy as np

from .parts import OBJECTIVES, dae_functions
from .. import checks
from ..errors import InfeasibleError, ParameterError
from ..models import MODELS, get_model

#: Torque bound used when ``Mmax`` is not given (N m), for every case.
DEFAULT_MMAX = 80.0


class _DeclaredFinalTimes(Mapping):
    """The default final times (s) of ``effort`` and ``peak`` of the registered models that
    declare one (:attr:`winchocp.models.Model.ocp_T`), by case name; read-only, and always
    those of the models registered now."""

    def __getitem__(self, name: str) -> float:
        T = MODELS[name].ocp_T
        if T is None:
            raise KeyError(name)
        return T

    def __iter__(self) -> Iterator[str]:
        return (name for name, model in MODELS.items() if model.ocp_T is not None)

    def __len__(self) -> int:
        return sum(1 for _ in self)

    def __repr__(self) -> str:
        return repr(dict(self))


#: Final time of ``effort`` and ``peak`` when ``T`` is not given (s), per case that declares
#: one; a model without one gets twice its minimum hoisting time (:func:`default_T`).
DEFAULT_T: Mapping[str, float] = _DeclaredFinalTimes()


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

#: largest acceleration, in units of the model's g, that a torque of Mmax may give the rope at
#: the start (x0, t = 0) on top of gravity's: Mmax <= MAX_ACCELERATION g / (da/dM)
MAX_ACCELERATION = 20.0

#: name -> (unit, default, description, checker)
OCP_PARAMETERS = {
    # (an upper end: Mmax = 1e300 overflows the objective's scale Mmax^2 T)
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
    build_problem(case, objective, params, None)


def ocp_parameters(case: str | None = None) -> list[dict]:
    """The optimal-control parameters with unit, default and description (``winchocp cases``)."""
    out = []
    for name, (unit, default, text, _) in OCP_PARAMETERS.items():
        if name == "T" and case is not None:
            default = default_T(case)
        if name == "target" and case is not None:
            default = get_model(case).defaults()["l"]
        out.append(dict(name=name, unit=unit, default=default, description=text))
    return out


def default_T(case: str) -> float | None:
    """The default final time of ``effort`` and ``peak`` for a case (s), as its model
    declares it; None for a model that declares none: :func:`winchocp.optimize` then takes
    twice the minimum hoisting time of the problem (at its ``Mmax``, target and bounds)."""
    return get_model(case).ocp_T


@dataclass
class Problem:
    """A checked optimal-control request (:func:`build_problem`): the model, parameter
    values and options, the bounds (N m, N/kg, m/s, N m/s), the target (m), the final time
    (s; None for ``time``), the mode of each phase and the holding torque at x0 (N m);
    ``target_follows_l``: no target was given, so the target is the rope length l (the
    whole rope is hoisted, whatever l)."""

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
    target_follows_l: bool = False

    @property
    def F(self):
        return dae_functions(self.case, self.option_key)

    @property
    def phys(self) -> list[float]:
        return self.model.p_vector(self.values, 0)[:-1]

    def prob(self, **over) -> dict:
        """The numbers of the problem as the transcription takes them (``over`` replaces some)."""
        v = self.values
        out = dict(Mmax=self.Mmax, x0=v["x0"], v0=v["v0"], taut_margin=self.margin,
                   x_lo=0.0, x_hi=v["l"], d_min=1e-9, d_max=MAX_DURATION, target=self.target,
                   phys=self.phys, v_max=self.v_max, dM_max=self.dM_max, T=self.T,
                   obj_scale={"time": 1.0, "effort": self.Mmax**2 * (self.T or 1.0),
                              "peak": self.Mmax}[self.objective])
        out.update(over)
        return out

    def bound_torque(self, sol) -> float:
        """The torque bound (N m): Mmax, or the peak of solution ``sol`` for the ``peak``
        objective."""
        return sol.peak if self.objective == "peak" else self.Mmax

    def p_columns(self, M, mode: int) -> np.ndarray:
        """DAE parameter columns, one per torque in ``M`` (N m; a number: one column)."""
        return self.model.p_matrix(self.values, M, mode)

    def with_final_time(self, T: float) -> "Problem":
        """The same problem with the fixed final time ``T`` (s), checked against the longest
        hoist the transcription holds."""
        _check_durations(T, self.v_max, abs(self.target - self.values["x0"]), len(self.modes))
        return replace(self, T=T)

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


def _check_torque_scale(model, dae, values, mode: int, Mmax: float, M_hold: float) -> None:
    """Refuse a torque bound that accelerates the rope at the start (x0, v0, t = 0) by more
    than :data:`MAX_ACCELERATION` times the model's g (Mmax da/dM, m/s^2; da/dM does not
    depend on the torque).

    The time-optimal hoist is full torque, then the arc where the rope coasts up with S = 0
    (decelerating at g), so the full-torque arc lasts about g / (Mmax da/dM) of the coast.
    Towards 100 g it shrinks to one interval of the default first mesh (100 intervals): the
    arc structure is misread and the fallback refines a chattering torque whose
    re-simulation fails slowly (case 1: 79 g solves in 2 s, 119 g does not finish in 90 s;
    Mmax = 1e4 N m, 163 g, took 227 s to end unverified; with g = 0.1 m/s^2 the default 80
    N m are 128 g and do not finish in 200 s), and IPOPT needs hundreds of iterations from
    ~50 g (case 3: 272 at 56 g, 623 at 85 g).  At 20 g every case (x0 = 0, 10 and 19.9 m)
    solves ``time`` in 1-5 s with status optimal, and the minimum time of cases 1, 3 and 4
    is within 3 % of that at a 6 times larger bound: more torque only sharpens a kick that
    no winch gives a hanging rope, where the rigid rope of the model has lost its meaning.
    The scale is the acceleration, not a multiple of the holding torque: near x = l the
    holding torque vanishes while the drum still has to be accelerated (case 1 at x0 = 19.9
    m and the default 80 N m, 326 times its holding torque but 1.3 g, solves in 4 s).
    """
    x0, v0, g = values["x0"], values["v0"], values["g"]
    _, dadM = _torque_response(model, dae, values, mode, 0.0, x0, v0)
    limit = MAX_ACCELERATION * g / dadM
    scale = 10.0 ** (5 - math.floor(math.log10(limit)))
    limit = math.floor(limit * scale) / scale   # rounded down to the 6 digits the message shows
    if Mmax > limit:
        raise ParameterError("Mmax", f"{Mmax:g} N m accelerates the rope at x0 = {x0:g} m by {Mmax * dadM:.4g} "
                             f"m/s^2 = {Mmax * dadM / g:.3g} g (g = {g:g} m/s^2), more than {MAX_ACCELERATION:g} g: "
                             "the hoist degenerates to a kick that the model and the first mesh do not resolve",
                             f"Mmax <= {limit:.6g} N m (an acceleration of {MAX_ACCELERATION:g} g at x0; the "
                             f"torque that holds the rope there is {M_hold:.6g} N m)")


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
    """A model with two modes, x0 and the target on the same side of the switch position
    ``xs`` (m), is solved as one phase.  An initial speed that carries the rope across
    ``xs`` before the hardest braking within Mmax can stop it needs the sequence there and
    back, which is not modelled: refused with the reason."""
    from ..simulation import simulate

    v0 = values["v0"]
    run = simulate(model.name, {**values, **options, "M": -math.copysign(Mmax, v0)}, method="cvodes",
                   t_end=model.t_end, raise_on_failure=False)
    mode_switches = {e.name for e in model.events if e.action == "switch"}
    switches = [e for e in run.events if e.name in mode_switches]
    turned = np.flatnonzero(run.v * v0 <= 0.0)   # braked to a stop (v changes sign)
    t_stop = float(run.t[turned[0]]) if turned.size else math.inf
    if switches and switches[0].t < t_stop:
        first, second = model.modes[:2]
        raise InfeasibleError("v0", f"v0 = {v0:g} m/s carries the rope across the mode switch at x = "
                              f"{xs:g} m before a torque of {Mmax:g} N m can stop it, so the hoist would "
                              f"cross it and come back; optimize models at most one crossing ({first}, then "
                              f"{second}, or back): start slower or farther from x = {xs:g} m")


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


def _merged_request(params, bounds) -> dict:
    """``params`` and ``bounds`` as one mapping; a name in both, a bound that is none and
    the torque ``M`` are refused."""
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
    return merged


def _final_time(model, objective: str, ocp: Mapping[str, Any], target: float, values) -> float | None:
    """The fixed final time (s): T, else the model's :attr:`~winchocp.models.Model.ocp_T`
    (None: resolved by :func:`winchocp.optimize`); None for ``time``, where T is refused."""
    x0, v0, l = values["x0"], values["v0"], values["l"]
    if objective != "time":
        return ocp.get("T", model.ocp_T)
    if "T" in ocp:
        raise ParameterError("T", "the final time is the objective of 'time'; T applies to "
                             "effort and peak")
    if target == x0 and v0 == 0.0:
        raise ParameterError("target", f"equals x0 = {x0:g} m with v0 = 0: nothing to hoist",
                             f"a target other than x0, in [0, {l:g}] m")
    return None


def _check_start(values, margin: float, v_max: float | None) -> None:
    """A taut-rope margin that forbids braking, and a start beyond the speed bound."""
    g, v0 = values["g"], values["v0"]
    if margin >= g:
        raise InfeasibleError("taut_margin", f"S/ms >= {margin:g} N/kg >= g = {g:g} m/s^2 forbids "
                              "any deceleration of the hanging rope (a = S/ms - g >= 0): it "
                              "cannot be brought to rest")
    if v_max is not None and abs(v0) > v_max:
        raise InfeasibleError("v_max", f"the initial speed |v0| = {abs(v0):g} m/s exceeds "
                              f"v_max = {v_max:g} m/s")


def _check_holding(model, dae, values, Mmax: float, target: float, M_hold: float) -> None:
    """Mmax must exceed the holding torque at x0 to lift, and somewhere at or below the
    target to pay out and come to rest there."""
    x0, v0 = values["x0"], values["v0"]
    if target > x0 and v0 <= 0.0 and Mmax <= M_hold * (1 + 1e-12):   # round-off of m g r
        hint = model.holding_torque_hint
        hint = f" ({hint} for case {model.name})" if hint else ""
        raise InfeasibleError("Mmax", f"Mmax = {Mmax:g} N m does not exceed the torque needed to "
                              f"hold the rope at x0 = {x0:g} m, {M_hold:.6g} N m"
                              f"{hint}: the rope cannot be lifted")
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


def _phases(model, dae, values, options, Mmax: float, target: float, mode0: int) -> list[int]:
    """The model mode of each phase: a second one where the hoist crosses the switch
    position of a model with two modes (:meth:`~winchocp.models.Model.switch_position`)."""
    modes = [mode0]
    if dae.guard_function is None:
        return modes
    xs = model.switch_position(values)
    if mode0 == 0 and target > xs:
        modes.append(1)
    elif mode0 == 1 and target < xs:
        modes.append(0)
    if values["v0"] != 0.0 and len(modes) == 1:
        _check_no_crossing(model, values, options, Mmax, xs)
    return modes


def build_problem(case, objective: str, params, bounds) -> Problem:
    """The checked :class:`Problem` of :func:`winchocp.optimize`'s arguments ``case``,
    ``objective``, ``params`` and ``bounds``; raises ParameterError or InfeasibleError."""
    if objective not in OBJECTIVES:
        raise ParameterError("objective", f"{objective!r} is not an objective", " or ".join(OBJECTIVES))
    model = get_model(case)
    merged = _merged_request(params, bounds)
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
    T = _final_time(model, objective, ocp, target, values)
    dae = model.dae(options)
    _check_start(values, margin, v_max)
    mode0 = dae.initial_mode(values, x0, v0, lambda: target - x0)
    M_hold = _holding_torque(model, dae, values, mode0, x0)
    _check_torque_scale(model, dae, values, mode0, Mmax, M_hold)
    _check_holding(model, dae, values, Mmax, target, M_hold)
    if (x0 == 0.0 and v0 < 0.0) or (x0 == l and v0 > 0.0):
        raise InfeasibleError("v0", f"v0 = {v0:g} m/s at x0 = {x0:g} m leaves the rope's range at "
                              f"once (0 <= x <= l = {l:g} m), whatever the torque")
    if target > x0:
        _check_reachable(model, values, options, Mmax, target)
    modes = _phases(model, dae, values, options, Mmax, target, mode0)
    _check_durations(T, v_max, abs(target - x0), len(modes))
    return Problem(case=model.name, model=model, objective=objective, values=values,
                   options=options, option_key=model.option_key(options), Mmax=Mmax, T=T,
                   target=target, margin=margin, v_max=v_max, dM_max=dM_max, modes=tuple(modes),
                   M_hold=M_hold, target_follows_l="target" not in ocp)
