"""The kinds of arc of the transcription, one class each: how the torque is represented on
an arc and what that means for every stage of :func:`winchocp.optimize`.

========  ===================  ====================================================
name      class                torque
========  ===================  ====================================================
free      ConstantTorque       piecewise constant, one unknown per interval
linear    LinearTorque         continuous piecewise linear, one unknown per mesh point
upper     BangArc (sign +1)    M = +Mb (``Mmax``, or the peak of the ``peak`` objective)
lower     BangArc (sign -1)    M = -Mb
taut      TautArc              algebraic at every node, fixed by S/ms = taut_margin
speed     SpeedArc             algebraic at every node, fixed by a = 0 (``|v| = v_max``)
========  ===================  ====================================================

:data:`ARC_KINDS` maps the names (as results, JSON files and history texts show them) to the
kinds; :func:`arc_kind` looks one up.
"""
from __future__ import annotations

from types import MappingProxyType

from .bang import BangArc
from .base import ArcKind, ArcSymbols, ArcTorque, TorqueChain, start_torque_block, torque_block
from .boundary import BoundaryArc, SpeedArc, TautArc
from .interior import ConstantTorque, LinearTorque

#: name -> arc kind (read-only)
ARC_KINDS = MappingProxyType({kind.name: kind for kind in (
    ConstantTorque(), LinearTorque(), BangArc("upper", +1.0), BangArc("lower", -1.0), TautArc(), SpeedArc())})

#: ``control`` argument of :func:`winchocp.optimize` -> the kind of an interior arc
CONTROL_KINDS = MappingProxyType({"constant": ConstantTorque.name, "linear": LinearTorque.name})


def arc_kind(name: str) -> ArcKind:
    """The arc kind of a name (``free``, ``linear``, ``upper``, ``lower``, ``taut``, ``speed``)."""
    return ARC_KINDS[name]


__all__ = ["ARC_KINDS", "CONTROL_KINDS", "ArcKind", "ArcSymbols", "ArcTorque", "BangArc", "BoundaryArc",
           "ConstantTorque", "LinearTorque", "SpeedArc", "TautArc", "TorqueChain", "arc_kind",
           "start_torque_block", "torque_block"]
