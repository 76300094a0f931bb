"""The contract of an arc kind: how the torque is represented on one arc of the transcription.

An :class:`ArcKind` is stateless (one instance per kind, :data:`winchocp.ocp.arcs.ARC_KINDS`);
the symbols of one arc in the NLP are handed to it in an :class:`ArcSymbols`, and what its
torque expressions are made of comes back in an :class:`ArcTorque`.  Every method says what
the kind contributes to one stage of the method: the unknowns and equations of the NLP
(:mod:`winchocp.ocp.transcription`), its initial point and unpacking, the re-simulation
(:mod:`winchocp.ocp.verify`) and the sampling of the result (:mod:`winchocp.ocp.output`).
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any, Callable

import casadi as ca
import numpy as np


def torque_block(ia: int) -> str:
    """Name of the torque unknowns of arc ``ia`` in the NLP's vector of unknowns."""
    return f"U{ia}"


def start_torque_block(ia: int) -> str:
    """Name of the torque unknowns at the interval starts of arc ``ia`` (algebraic torque)."""
    return f"U0_{ia}"


@dataclass
class ArcSymbols:
    """The symbols of arc ``ia`` in the NLP that its kind writes its torque with.

    ``W`` and ``P``: the named blocks of the unknowns and parameters
    (:class:`~winchocp.ocp.blocks.NamedVector`); ``h`` (1 x n) the interval steps and ``D``
    the arc's duration (s, linear in the unknowns); ``Mb`` the bound torque (N m: ``Mmax``,
    or the peak unknown of the ``peak`` objective); ``tau`` the Radau nodes with 0 prepended
    and ``B`` their quadrature weights on [0, 1]; ``rate``: a torque-rate bound is imposed.
    """

    ia: int
    n: int
    d: int
    W: Any
    P: Any
    h: ca.MX
    D: ca.MX
    Mb: ca.MX
    tau: np.ndarray
    B: np.ndarray
    rate: bool = False


@dataclass
class ArcTorque:
    """The torque of one arc as NLP expressions: ``M0`` (1 x n) where each interval starts,
    ``Mc`` (1 x n d) at the Radau points; ``U`` the arc's torque unknowns where it has them
    as one block, ``M1`` (1 x n) the torque at the interval ends where it differs from the
    next start's (a continuous linear torque)."""

    M0: Any
    Mc: Any
    U: Any = None
    M1: Any = None


@dataclass
class TorqueChain:
    """What the torque constraints of one arc hand on to the next ones: the end value of a
    continuous linear torque (None after any other arc), and the piecewise-constant torque
    steps with their interval lengths, which a rate bound ties together across arcs."""

    linear_end: Any = None
    steps: list = field(default_factory=list)
    step_lengths: list = field(default_factory=list)

    def add_step_rate_constraints(self, G, P) -> None:
        """``|dM/dt| <= dM_max`` between neighbouring piecewise-constant steps: the change of
        the step over the distance of the interval midpoints (written without dividing)."""
        if not self.steps:
            return
        U_all, h_all = ca.horzcat(*self.steps), ca.horzcat(*self.step_lengths)
        if U_all.shape[1] > 1:
            N = U_all.shape[1]
            dU = U_all[:, 1:] - U_all[:, : N - 1]
            hm = 0.5 * (h_all[:, 1:] + h_all[:, : N - 1])
            G.add("rate_hi", dU - P["dM_max"] * hm)
            G.add("rate_lo", dU + P["dM_max"] * hm)


class ArcKind:
    """How the torque is represented on one kind of arc; the defaults are those of a torque
    given by a rule (bang or boundary arcs).

    Class attributes: ``name`` (the kind's name in results, JSON and history texts);
    ``interior`` (the torque is chosen freely, a candidate for structure detection and
    mesh equidistribution); ``sign`` (+1 / -1 on a bang arc at the upper / lower bound, 0
    otherwise); ``algebraic`` (the torque is an algebraic unknown at every node, fixed by an
    active constraint); ``piecewise_constant`` (one torque per interval: the objective
    converges at O(h^2)); ``integrator`` (the kind of IDAS integrator its re-simulation uses:
    ``fixed``, ``linear``, ``taut`` or ``speed``); ``extra_outputs`` (interval outputs,
    besides the collocation and taut-rope ones, that are equations on this arc).
    """

    name: str = ""
    interior: bool = False
    sign: float = 0.0
    algebraic: bool = False
    piecewise_constant: bool = False
    integrator: str = "fixed"
    extra_outputs: tuple[str, ...] = ()

    @property
    def bang(self) -> bool:
        """The torque sits at one of its bounds."""
        return self.sign != 0.0

    def __repr__(self) -> str:
        return f"<arc kind {self.name}>"

    # -- the NLP ----------------------------------------------------------------------------
    def allocate(self, W, ia: int, n: int, d: int) -> None:
        """Allocate the arc's torque unknowns in ``W`` (none by default)."""

    def torque(self, sym: ArcSymbols) -> ArcTorque:  # pragma: no cover - every kind has one
        """The torque at the interval starts and the Radau points."""
        raise NotImplementedError

    def peak_torques(self, sym: ArcSymbols, torque: ArcTorque):
        """The torque values bounded by the peak unknown of the ``peak`` objective, or None
        (a bang arc's torque is the peak itself)."""
        return None

    def effort(self, sym: ArcSymbols, torque: ArcTorque):  # pragma: no cover
        """The arc's share of the integral of M^2 (N^2 m^2 s)."""
        raise NotImplementedError

    def add_torque_constraints(self, G, sym: ArcSymbols, torque: ArcTorque, chain: TorqueChain) -> None:
        """Constraints between the arc's torque values and its neighbours' (rate bound,
        continuity); none by default, and a continuous torque chain ends here."""
        chain.linear_end = None

    def taut_bounds(self, margin: float) -> tuple[float, float]:
        """Bounds of S/ms at the arc's nodes (N/kg): the path constraint S/ms >= margin."""
        return margin, math.inf

    # -- numbers of the NLP -----------------------------------------------------------------
    def initial_torque(self, ia: int, n: int, d: int, Mb: float, guess: Callable, breaks: np.ndarray,
                       tau: np.ndarray, sampled: tuple[np.ndarray, np.ndarray]) -> tuple[dict, np.ndarray, np.ndarray]:
        """The initial values of the arc's torque unknowns (block name -> values) and the
        torque at the Radau points and interval starts they give, from ``guess(t) -> (x, v,
        S, M)``, the interval ``breaks`` (s) and the guess's torques ``sampled`` at the
        Radau points and the interval starts (N m)."""
        raise NotImplementedError  # pragma: no cover

    def node_torques(self, W, w: np.ndarray, ia: int, n: int, tau: np.ndarray, Mb: float) -> np.ndarray:
        """The torque (N m) at each interval's start and Radau points, n x (d + 1), from the
        NLP unknowns ``w``."""
        raise NotImplementedError  # pragma: no cover

    # -- re-simulation and sampling ---------------------------------------------------------
    def replay_pieces(self, a, Mb: float, substeps: int) -> list[tuple]:
        """The spans of the re-simulation of the solved arc ``a``: (duration s, torque value
        as :meth:`replay_inputs` takes it, output points); by default one span over the arc."""
        raise NotImplementedError  # pragma: no cover

    def replay_inputs(self, pr, explicit: Callable, mode: int, t0: float, dur: float, x_start: np.ndarray,
                      M_val) -> tuple[np.ndarray, np.ndarray]:
        """The initial algebraic values and the parameter vector of the IDAS integrator of
        kind :attr:`integrator` over one span (``explicit(t, x, p)``: the explicit-form
        outputs [S/ms, S, guard, d guard/dx, a] at one point)."""
        p = np.asarray(pr.model.p_vector(pr.values, mode, M=float(M_val)), float)
        S0 = float(explicit(t0, x_start, p)[1])
        return S0, np.concatenate([p, [t0, dur]])

    def replay_torque(self, M_val, result, points: int) -> np.ndarray:
        """The torque (N m) at the ``points`` + 1 outputs of a span (``result``: the
        integrator's outputs xf, zf)."""
        return np.full(points + 1, float(M_val))

    def sample_torque(self, M_nodes: np.ndarray, L: np.ndarray) -> float:
        """The torque inside an interval from its node values ``M_nodes`` (d + 1) and the
        Lagrange weights ``L`` of the point; by default constant over the interval."""
        return M_nodes[0]

    def mesh_density(self, a) -> np.ndarray:
        """Per interval of the solved arc ``a``: the density an equidistributed mesh follows,
        from the error ``h^3 |M'|^2`` of a piecewise-constant torque (``h ~ |M'|^-2/3``; M' from the
        torques at the interval starts)."""
        b = a.breaks
        mid = 0.5 * (b[:-1] + b[1:])
        return np.abs(np.gradient(a.M[:, 0], mid)) ** (2.0 / 3.0)
