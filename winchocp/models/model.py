"""The model contract: what one case declares, and the symbols it writes its physics with.

A case module subclasses :class:`Model`, declares its parameters, options and extra events,
and implements :meth:`Model.physics`, which returns the drum equation of the case as a
residual ``D(a, S) = 0`` together with the rope masses, radius and angular velocity.
:class:`~winchocp.models.dae.DAE` turns that statement into the DAE of the case
(``docs/model.md``).  Nothing here calls a solver.
"""
from __future__ import annotations

from dataclasses import dataclass, field
from functools import cached_property
from types import MappingProxyType
from typing import TYPE_CHECKING, Any, Callable, Mapping

import numpy as np

from ..checks import mapping
from ..errors import ParameterError, unknown_name
from .parameters import Option, Parameter

if TYPE_CHECKING:
    from .dae import DAE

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
    (``docs/model.md``, "Events").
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

    ``ms``, ``mb``: hanging and wound mass (kg); ``r``: the radius at which the rope leaves
    the drum (m); ``omega``: the drum's angular velocity (rad/s).  ``drum`` is the drum
    equation as a residual linear in ``a`` and ``S``; ``f`` the rope force per unit hanging
    mass beyond gravity and inertia (momentum flux, N/kg); ``kinetic``/``potential`` the
    mechanical energy (J) where the case declares it; ``dissipation`` the power (W, >= 0)
    lost at the impacts of the case (the pick-up and landing of case 2), so that the work
    of M is the change of ``kinetic + potential`` plus the integral of ``dissipation``;
    ``extra`` further named outputs.
    """

    ms: Any
    mb: Any
    r: Any
    omega: Any
    drum: Any
    f: Any = 0.0
    kinetic: Any = None
    potential: Any = None
    dissipation: Any = None
    extra: Mapping[str, Any] = field(default_factory=dict)


class Model:
    """Base class of the cases.  Subclasses set the class attributes and ``physics``.

    A new drum is a subclass registered with :func:`~winchocp.models.register_model`: its
    ``name`` (and ``aliases``), ``parameters`` (each with unit, default, range and
    description; the solvers expect the torque ``M``, the rope length ``l``, the gravity
    ``g`` and the initial state ``x0``, ``v0``), ``options``, ``modes`` and
    ``extra_events``, the default ``t_end``, the optimal-control data ``ocp_T`` and
    ``holding_torque_hint``, and :meth:`physics`.  The equations it states are described in
    ``docs/model.md``.
    """

    name: str = ""
    aliases: tuple[str, ...] = ()
    title: str = ""
    equations: str = ""  #: the paper's equation numbers
    parameters: tuple[Parameter, ...] = ()
    options: tuple[Option, ...] = ()
    modes: tuple[str, ...] = ("wound",)
    extra_events: tuple[EventSpec, ...] = ()
    t_end: float = 10.0  #: default simulated span, s
    #: default final time (s) of the ``effort`` and ``peak`` optimal-control problems; None:
    #: twice the minimum hoisting time at the default torque bound
    ocp_T: float | None = None
    #: what the holding torque at x0 is for this case, e.g. ``"m g r"`` (named in messages)
    holding_torque_hint: str = ""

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
    def parameter_map(self) -> Mapping[str, Parameter]:
        """The declared parameters by name, read-only (a view of a dict of its own; not
        pickled with the model, built again on first use)."""
        return MappingProxyType({p.name: p for p in self.parameters})

    @cached_property
    def option_map(self) -> Mapping[str, Option]:
        """The declared options by name, read-only (as :attr:`parameter_map`)."""
        return MappingProxyType({o.name: o for o in self.options})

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

    def switch_position(self, values: Mapping[str, float]) -> float | None:
        """For multi-mode models, the wound length x (m) at which :meth:`mode_guard`
        vanishes (case 2: l - h, where the rope end leaves the ground); None otherwise."""
        return None

    def p_vector(self, values: Mapping[str, float], mode: int = 0, M: float | None = None) -> list[float]:
        """The DAE parameter vector: the physical parameters in :attr:`physical` order, then
        the mode.  ``M`` (N m), if given, replaces ``values["M"]``."""
        out = [float(values[n]) for n in self.physical] + [float(mode)]
        if M is not None:
            out[self.physical.index("M")] = float(M)
        return out

    def p_matrix(self, values: Mapping[str, float], M, mode: int = 0) -> np.ndarray:
        """Parameter columns (P, N) for N torques ``M`` (N m; an array, or a number for one
        column): :meth:`p_vector` with the torque row replaced."""
        M = np.atleast_1d(np.asarray(M, dtype=float)).ravel()
        P = np.tile(np.asarray(self.p_vector(values, mode), dtype=float)[:, None], (1, M.size))
        P[self.physical.index("M"), :] = M
        return P

    # -- the symbolic DAE --------------------------------------------------------------------
    def dae(self, options: Mapping[str, Any] | None = None) -> "DAE":
        """The DAE for an option set, built once and cached."""
        from .dae import DAE

        key = self.option_key(options)
        cache = self.__dict__.setdefault("_dae_cache", {})
        if key not in cache:
            cache[key] = DAE(self, dict(key))
        return cache[key]

    def __reduce_ex__(self, protocol):
        """A registered case unpickles as the registered instance (its built DAEs and
        integrators stay in use); any other instance by its state (below)."""
        from .registry import MODELS, get_model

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


def hanging_rope(s: Symbols) -> tuple:
    """Linear density rho, hanging mass ms = m (1 - x/l) and wound mass mb = m x/l (kg) of a
    rope that hangs freely from the drum (cases 1, 3, 4; case 2 before the ground is cleared
    differs)."""
    rho = s.p["m"] / s.p["l"]
    return rho, s.p["m"] - rho * s.x, rho * s.x
