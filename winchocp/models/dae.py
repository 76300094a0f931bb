"""The symbolic DAE of a model for one option set.

From the drum residual of :meth:`Model.physics <winchocp.models.Model.physics>` this
module assembles the semi-explicit index-1 DAE (``docs/model.md``)

    x' = v,   v' = a(x, v, S, t; p),   0 = S - ms (a + g + f)

(``f`` is the momentum-flux force per unit hanging mass, nonzero only in case 2) and derives
the ODE form with ``S`` eliminated.  Both are symbolic; the functions built from them are
CasADi Functions, evaluated by the solvers.
"""
from __future__ import annotations

from functools import cached_property
from typing import Any, Mapping

import casadi as ca

from ..numerics import buffered
from .model import Model, Symbols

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
        # has_energy: the work of M alone balances kinetic + potential (the balance the
        # simulation reports); a case with impacts also declares their power, "dissipation"
        # (W), which the balance needs integrated: has_dissipation
        self.has_dissipation = ph.dissipation is not None
        self.has_energy = ph.kinetic is not None and not self.has_dissipation
        if ph.kinetic is not None:
            outputs["kinetic"] = sub_a(ph.kinetic)
            outputs["potential"] = sub_a(ph.potential)
        if self.has_dissipation:
            outputs["dissipation"] = sub_a(ph.dissipation)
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
