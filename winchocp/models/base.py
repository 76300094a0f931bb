"""The model contract: parameters, options, events and the symbolic DAE of one case.

A case module subclasses :class:`Model`, declares its parameters, options and extra events,
and implements :meth:`Model.physics`, which returns the drum equation of the case as a
residual ``D(a, S) = 0`` together with the rope masses, radius and angular velocity.  From
that single statement this module assembles the semi-explicit index-1 DAE (``physics.md``)

    x' = v,   v' = a(x, v, S, t; p),   0 = S - ms (a + g + f)

(``f`` is the momentum-flux force per unit hanging mass, nonzero only in case 2) and derives
the ODE form with ``S`` eliminated.  Both are symbolic; nothing here calls a solver.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field
from functools import cached_property
from typing import Any, Callable, Mapping

import casadi as ca
import numpy as np

from ..checks import as_float, mapping, shown
from ..errors import ParameterError, unknown_name
from ..fastcall import buffered

SPEED_OF_LIGHT = 299_792_458.0  #: m/s, the bound on any speed given to the models


@dataclass(frozen=True)
class Parameter:
    """A named model parameter with unit, paper default and valid range.

    ``role`` is ``"physical"`` for an entry of the DAE parameter vector (the torque ``M``
    included) and ``"initial"`` for an initial state (``x0``, ``v0``).  The range is the
    interval ``low .. high``, open at an end where ``*_open`` is true.
    """

    name: str
    unit: str
    default: float
    description: str
    low: float = -math.inf
    high: float = math.inf
    low_open: bool = True
    high_open: bool = True
    role: str = "physical"

    @property
    def allowed(self) -> str:
        if self.low == -math.inf and self.high == math.inf:
            return f"any finite number ({self.unit})"
        if self.low == 0 and self.high == math.inf:
            return f"a finite number {'>' if self.low_open else '>='} 0 ({self.unit})"
        lo = "(" if self.low_open else "["
        hi = ")" if self.high_open else "]"
        return f"a finite number in {lo}{self.low:g}, {self.high:g}{hi} ({self.unit})"

    def check(self, value: Any) -> float:
        """Return ``value`` as a float, or raise :class:`ParameterError` (a string is not a
        number: ``"5"`` is refused, as ``True`` is)."""
        value, given = as_float(value), value
        if value is None:
            raise ParameterError(self.name, f"{shown(given)} is not a number", self.allowed)
        bad = not math.isfinite(value)
        bad |= value < self.low or (self.low_open and value == self.low)
        bad |= value > self.high or (self.high_open and value == self.high)
        if bad:
            raise ParameterError(self.name, f"{value!r} is out of range", self.allowed)
        return value


@dataclass(frozen=True)
class Option:
    """A discrete modelling choice (one of ``choices``) that changes the equations."""

    name: str
    choices: tuple
    default: Any
    description: str

    @property
    def allowed(self) -> str:
        return " or ".join(_fmt_choice(c) for c in self.choices)

    def check(self, value: Any) -> Any:
        if isinstance(value, np.bool_):
            value = bool(value)
        if isinstance(value, str) and all(isinstance(c, bool) for c in self.choices):
            value = {"true": True, "false": False}.get(value.strip().lower(), value)
        for choice in self.choices:
            if value == choice and type(value) is type(choice):
                return choice
            if isinstance(value, str) and isinstance(choice, str) and value.strip().lower() == choice.lower():
                return choice  # names of choices are not case-sensitive (as true/false)
        raise ParameterError(self.name, f"{value!r} is not a valid choice", self.allowed)


def _fmt_choice(c: Any) -> str:
    return str(c).lower() if isinstance(c, bool) else str(c)


@dataclass(frozen=True)
class EventSpec:
    """A zero crossing of ``guard`` watched during simulation.

    ``direction``: -1 for a downward crossing, +1 upward.  ``action``: ``terminal`` ends the
    run (its name becomes the status), ``continue`` is only recorded, ``switch`` changes
    the model's mode to ``to_mode`` and goes on.  ``position``: the guard is x less a
    constant, so its rates are v and a: a crossing at which x would not move past the bound
    by the integration tolerance in the rest of the run is no event; with ``grazes``, neither
    is one that turns back within that tolerance.  ``speed``: the guard is v, its rate a: a
    crossing at which v would not change by its tolerance in the rest of the run is no event
    (see simulate._drop_grazes).
    """

    name: str
    direction: int
    action: str
    description: str
    guard: Callable[["Symbols", "Physics"], Any]
    to_mode: int | None = None
    position: bool = False
    grazes: bool = True
    speed: bool = False


@dataclass(frozen=True)
class Symbols:
    """The CasADi symbols a model writes its physics with."""

    t: Any
    x: Any
    v: Any
    a: Any
    S: Any
    mode: Any
    p: Mapping[str, Any]


@dataclass(frozen=True)
class Physics:
    """What a case returns from :meth:`Model.physics` (all CasADi expressions).

    ``drum`` is the drum equation as a residual linear in ``a`` and ``S``; ``f`` the rope
    force per unit hanging mass beyond gravity and inertia (momentum flux, N/kg);
    ``kinetic``/``potential`` the mechanical energy where the case conserves it.
    """

    ms: Any
    mb: Any
    r: Any
    omega: Any
    drum: Any
    f: Any = 0.0
    kinetic: Any = None
    potential: Any = None
    extra: Mapping[str, Any] = field(default_factory=dict)


class Model:
    """Base class of the four cases.  Subclasses set the class attributes and ``physics``."""

    name: str = ""
    aliases: tuple[str, ...] = ()
    title: str = ""
    equations: str = ""  #: the paper's equation numbers
    parameters: tuple[Parameter, ...] = ()
    options: tuple[Option, ...] = ()
    modes: tuple[str, ...] = ("wound",)
    extra_events: tuple[EventSpec, ...] = ()
    t_end: float = 10.0  #: default simulated span, s

    # -- declarations -------------------------------------------------------------------
    def physics(self, s: Symbols, options: Mapping[str, Any]) -> Physics:  # pragma: no cover
        raise NotImplementedError

    def check_relations(self, values: Mapping[str, float]) -> None:
        """Cross-parameter checks; the shared one is ``0 <= x0 <= l``."""
        if not 0.0 <= values["x0"] <= values["l"]:
            raise ParameterError("x0", f"{values['x0']!r} is outside the rope", f"0 <= x0 <= l = {values['l']:g} m")

    def mode_guard(self, s: Symbols, ph: Physics) -> Any:
        """For multi-mode models, a state function whose sign selects the mode (> 0: mode 1)."""
        return None

    @cached_property
    def events(self) -> tuple[EventSpec, ...]:
        common = (
            # (no graze rule for fully_wound: an optimal hoist replayed reaches l at rest by design)
            EventSpec("fully_wound", +1, "terminal", "x reaches l: the whole rope is on the drum",
                      lambda s, ph: s.x - s.p["l"], position=True, grazes=False),
            EventSpec("rope_unwound", -1, "terminal", "x reaches 0 while paying out",
                      lambda s, ph: s.x, position=True),
            EventSpec("stalled", -1, "continue", "v crosses 0 downward", lambda s, ph: s.v, speed=True),
            EventSpec("slack", -1, "terminal",
                      "tension per hanging mass S/ms crosses 0 downward (rigid-rope model invalid)",
                      lambda s, ph: s.a + s.p["g"] + ph.f),
        )
        return common + self.extra_events

    # -- parameter handling ---------------------------------------------------------------
    @cached_property
    def parameter_map(self) -> dict[str, Parameter]:
        return {p.name: p for p in self.parameters}

    @cached_property
    def option_map(self) -> dict[str, Option]:
        return {o.name: o for o in self.options}

    @cached_property
    def physical(self) -> tuple[str, ...]:
        """Names of the DAE parameter vector entries, in order (``mode`` follows them)."""
        return tuple(p.name for p in self.parameters if p.role == "physical")

    def defaults(self) -> dict[str, Any]:
        out: dict[str, Any] = {p.name: p.default for p in self.parameters}
        out.update({o.name: o.default for o in self.options})
        return out

    def resolve(self, params: Mapping[str, Any] | None = None, extra: Mapping[str, Any] | None = None,
                hidden: tuple[str, ...] = ()) -> tuple[dict[str, float], dict[str, Any]]:
        """Check user values against the declarations; return ``(values, options)``.

        ``extra`` maps further accepted names (e.g. an optimal-control bound) to checkers;
        those values are returned in ``values`` too.  Unknown names raise with a suggestion
        from the known ones, ``hidden`` left out (names the caller does not accept, e.g. M in
        the optimal-control problem, where the torque is the control).
        """
        params = mapping("params", params)
        values = {p.name: p.default for p in self.parameters}
        options = {o.name: o.default for o in self.options}
        extra = dict(extra or {})
        for key, value in params.items():
            if key in self.parameter_map:
                values[key] = self.parameter_map[key].check(value)
            elif key in self.option_map:
                options[key] = self.option_map[key].check(value)
            elif key in extra:
                values[key] = extra[key](value)
            else:
                known = [n for n in (*self.parameter_map, *self.option_map, *extra) if n not in hidden]
                raise unknown_name(f"parameter or option of case {self.name}", key, known)
        self.check_relations(values)
        return values, options

    def option_key(self, options: Mapping[str, Any] | None) -> tuple:
        merged = {o.name: o.default for o in self.options}
        for key, value in mapping("options", options, "{'bending': False}").items():
            if key not in self.option_map:
                raise unknown_name(f"option of case {self.name}", key, self.option_map)
            merged[key] = self.option_map[key].check(value)
        return tuple(sorted(merged.items()))

    def p_vector(self, values: Mapping[str, float], mode: int = 0) -> list[float]:
        return [float(values[n]) for n in self.physical] + [float(mode)]

    # -- the symbolic DAE --------------------------------------------------------------------
    def dae(self, options: Mapping[str, Any] | None = None) -> "DAE":
        """The DAE for an option set, built once and cached."""
        key = self.option_key(options)
        cache = self.__dict__.setdefault("_dae_cache", {})
        if key not in cache:
            cache[key] = DAE(self, dict(key))
        return cache[key]

    def __reduce_ex__(self, protocol):
        """A registered case unpickles as the registered instance (its built DAEs and
        integrators stay in use); any other instance by its state (below)."""
        from . import MODELS, get_model

        if MODELS.get(self.name) is self:
            return get_model, (self.name,)
        return object.__reduce_ex__(self, protocol)

    def __copy__(self):
        """A distinct instance (copying a registered case must not hand back the shared one)."""
        new = object.__new__(type(self))
        new.__dict__.update(self.__getstate__())
        return new

    def __deepcopy__(self, memo):
        import copy

        new = object.__new__(type(self))
        memo[id(self)] = new
        new.__dict__.update(copy.deepcopy(self.__getstate__(), memo))
        return new

    def __getstate__(self) -> dict:
        """Pickle without what is built on first use (the DAEs: CasADi SX cannot be pickled;
        cached properties, e.g. the events' guard lambdas), so that results holding their
        model travel to and from workers."""
        cached = {k for cls in type(self).__mro__ for k, v in vars(cls).items() if isinstance(v, cached_property)}
        return {k: v for k, v in self.__dict__.items() if k != "_dae_cache" and k not in cached}

    def __repr__(self) -> str:
        return f"<winchocp model {self.name}: {self.title}>"


class DAE:
    """The symbolic DAE of a model for one option set (see the module docstring).

    Attributes are CasADi SX: ``t``, ``x`` = [x, v], ``z`` = [S], ``p`` (physical
    parameters then ``mode``), ``ode``, ``alg``; ``outputs`` maps output names to
    expressions in (t, x, z, p); ``event_guards`` is the vector of event guard values.
    """

    def __init__(self, model: Model, options: dict[str, Any]):
        self.model = model
        self.options = options
        sx = ca.SX.sym
        p = {n: sx(n) for n in model.physical}
        self.t, self.S, self.mode = sx("t"), sx("S"), sx("mode")
        xs, vs, a = sx("x"), sx("v"), sx("a")
        s = Symbols(self.t, xs, vs, a, self.S, self.mode, p)
        ph = model.physics(s, options)
        self.x = ca.vertcat(xs, vs)
        self.z = self.S
        self.p = ca.vertcat(*p.values(), self.mode)
        self.p_names = model.physical + ("mode",)

        # drum residual D(a, S) is linear in a: a = -D(0, S) / dD/da
        d_a = ca.jacobian(ph.drum, a)
        if ca.depends_on(d_a, a):
            raise TypeError(f"{model.name}: drum equation must be linear in the acceleration a")
        acc = ca.simplify(-ca.substitute(ph.drum, a, 0) / d_a)
        self.alg = self.S - ph.ms * (acc + p["g"] + ph.f)
        self.ode = ca.vertcat(vs, acc)

        # S eliminated: alg is linear in S
        d_s = ca.jacobian(self.alg, self.S)
        s_explicit = -ca.substitute(self.alg, self.S, 0) / d_s
        self.S_explicit = s_explicit
        self.ode_explicit = ca.substitute(self.ode, self.S, s_explicit)

        def sub_a(expr):
            return ca.substitute(expr, a, acc)

        outputs = {
            "omega": sub_a(ph.omega), "r": sub_a(ph.r), "ms": sub_a(ph.ms), "mb": sub_a(ph.mb),
            "a": acc, "S": self.S, "taut": sub_a(s.a + p["g"] + ph.f),
            "power": sub_a(p["M"] * ph.omega),
        }
        self.has_energy = ph.kinetic is not None
        if self.has_energy:
            outputs["kinetic"] = sub_a(ph.kinetic)
            outputs["potential"] = sub_a(ph.potential)
        outputs.update({k: sub_a(v) for k, v in ph.extra.items()})
        self.outputs = outputs
        self.events = model.events
        self.event_guards = ca.vertcat(*[sub_a(e.guard(s, ph)) for e in self.events])
        guard = model.mode_guard(s, ph)
        self.mode_guard = None if guard is None else sub_a(guard)

    # -- numeric helpers (CasADi Functions, built once) -----------------------------------
    def _fun(self, name: str, expr, explicit: bool = False) -> ca.Function:
        """Function (t, x, z, p) -> expr; with ``explicit`` S is replaced by its elimination.
        Common subexpressions are merged first (the event function of case 4: 302 -> 170
        instructions), since these functions are evaluated on every output point."""
        if explicit:
            expr = ca.substitute(expr, self.S, self.S_explicit)
        expr = ca.cse(expr)
        return ca.Function(name, [self.t, self.x, self.z, self.p], [expr], ["t", "x", "z", "p"], [name])

    @cached_property
    def output_names(self) -> tuple[str, ...]:
        return tuple(self.outputs)

    @cached_property
    def output_function(self) -> ca.Function:
        """(t, x, z, p) -> column of all outputs, in ``output_names`` order."""
        return self._fun("outputs", ca.vertcat(*self.outputs.values()))

    @cached_property
    def _event_exprs(self) -> tuple:
        """Event guards, their time derivatives, x', x'' and the power, S eliminated."""
        def d_dt(expr):
            return ca.mtimes(ca.jacobian(expr, self.x), self.ode_explicit) + ca.jacobian(expr, self.t)

        g = ca.substitute(self.event_guards, self.S, self.S_explicit)
        power = ca.substitute(self.outputs["power"], self.S, self.S_explicit)
        return g, d_dt(g), self.ode_explicit, d_dt(self.ode_explicit), power

    @cached_property
    def guard_values_function(self) -> ca.Function:
        """(t, x, z, p) -> [event guards; their time derivatives] (z ignored): the grid scan."""
        g, dg, *_ = self._event_exprs
        return self._fun("guards", ca.vertcat(g, dg))

    @cached_property
    def event_function(self) -> ca.Function:
        """(t, x, z, p) -> [guards; their time derivatives; x'; x''; power] (z ignored).

        The derivatives let an event time found by Newton be reached by a Taylor step.
        """
        return self._fun("events", ca.vertcat(*self._event_exprs))

    @cached_property
    def assembly_function(self) -> ca.Function:
        """(t, x, z, p) -> [S; alg(S); outputs...] with S from the algebraic equation."""
        alg = ca.substitute(self.alg, self.S, self.S_explicit)
        outs = ca.substitute(ca.vertcat(*self.outputs.values()), self.S, self.S_explicit)
        return self._fun("assembly", ca.vertcat(self.S_explicit, alg, outs))

    @cached_property
    def tension_function(self) -> ca.Function:
        """(t, x, z, p) -> consistent S (z is ignored): the algebraic equation solved."""
        return self._fun("S0", self.S_explicit)

    @cached_property
    def alg_function(self) -> ca.Function:
        return self._fun("alg", self.alg)

    @cached_property
    def acceleration_function(self) -> ca.Function:
        """(t, x, z, p) -> a with S eliminated."""
        return self._fun("a0", self.ode_explicit[1])

    @cached_property
    def guard_function(self) -> ca.Function | None:
        return None if self.mode_guard is None else self._fun("mode_guard", self.mode_guard, True)

    def initial_mode(self, values: Mapping[str, float], x0: float, v0: float, heading) -> int:
        """The mode to start in: from the sign of the mode guard (> 0: mode 1); on the
        boundary from the sign of ``v0``, and from rest from ``heading()`` (> 0: the motion
        starts upwards; a callable, evaluated only when needed)."""
        if self.guard_function is None:
            return 0
        guard = float(buffered(self.guard_function)(0.0, [x0, v0], 0.0, self.model.p_vector(values, 0))[0][0, 0])
        if guard != 0.0:
            return int(guard > 0)
        if v0 != 0.0:
            return int(v0 > 0)
        return int(heading() > 0)

    def dict(self, explicit: bool = False) -> dict:
        """The CasADi DAE dict; ``explicit`` gives the ODE form with S eliminated."""
        if explicit:
            return {"t": self.t, "x": self.x, "p": self.p, "ode": self.ode_explicit}
        return {"t": self.t, "x": self.x, "z": self.z, "p": self.p, "ode": self.ode, "alg": self.alg}


def hanging_rope(s: Symbols) -> tuple:
    """Linear density rho, hanging mass ms = m (1 - x/l) and wound mass mb = m x/l (kg) of a
    rope that hangs freely from the drum (cases 1, 3, 4; case 2 before the ground is cleared
    differs)."""
    rho = s.p["m"] / s.p["l"]
    return rho, s.p["m"] - rho * s.x, rho * s.x


def common_parameters(**defaults: float) -> dict[str, Parameter]:
    """The parameters shared by the cases, with case-specific paper defaults."""
    pos = dict(low=0.0, low_open=True)
    table = {
        "M": Parameter("M", "N m", 0.0, "torque applied to the drum (control in an OCP)"),
        "l": Parameter("l", "m", 20.0, "total rope length", **pos),
        "m": Parameter("m", "kg", 20.0, "total rope mass (linear density m/l)", **pos),
        "Mb": Parameter("Mb", "kg", 10.0, "drum mass", **pos),
        "r": Parameter("r", "m", 0.25, "drum radius", **pos),
        "r0": Parameter("r0", "m", 0.25, "drum core radius", **pos),
        "g": Parameter("g", "m/s^2", 9.81, "gravitational acceleration", **pos),
        "x0": Parameter("x0", "m", 0.0, "initial wound length (0 <= x0 <= l)", low=0.0,
                        low_open=False, role="initial"),
        # bounded by the speed of light: the model is Newtonian, and near |v0| ~ 1e150 m/s
        # (v0^2 close to the double range) IDAS was seen never to return
        "v0": Parameter("v0", "m/s", 0.0, "initial winding speed", role="initial",
                        low=-SPEED_OF_LIGHT, high=SPEED_OF_LIGHT),
    }
    out = {}
    for name, value in defaults.items():
        base = table[name]
        out[name] = Parameter(**{**base.__dict__, "default": float(value)})
    return out
