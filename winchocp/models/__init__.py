"""The four cases of the paper; :func:`get_model` finds one by name or alias."""
from __future__ import annotations

from ..errors import unknown_name
from .base import DAE, EventSpec, Model, Option, Parameter, Physics, Symbols
from .circumferential import Circumferential
from .ground import Ground
from .radial import Radial
from .regulated import Regulated

MODELS: dict[str, Model] = {m.name: m for m in (Circumferential(), Ground(), Radial(), Regulated())}
_ALIASES = {alias: m for m in MODELS.values() for alias in (m.name, *m.aliases)}


def get_model(case: "str | Model") -> Model:
    """The model for a case name (``ex1``..``ex4``) or alias; a Model is returned as is."""
    if isinstance(case, Model):
        return case
    key = str(case).strip().lower()
    if key not in _ALIASES:
        raise unknown_name("case", str(case), _ALIASES)
    return _ALIASES[key]


__all__ = ["DAE", "EventSpec", "MODELS", "Model", "Option", "Parameter", "Physics", "Symbols",
           "get_model"]
