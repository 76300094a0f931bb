"""The models: the four cases of the paper as symbolic DAEs, and the contract a new drum
follows (:class:`Model`; see ``docs/model.md``).

:func:`get_model` finds a model by name or alias; :func:`register_model` adds one.
"""
from __future__ import annotations

from .circumferential import Circumferential
from .dae import DAE
from .ground import Ground
from .model import EventSpec, Model, Physics, Symbols, hanging_rope
from .parameters import Option, Parameter, common_parameters
from .radial import Radial
from .registry import MODELS, get_model, register_model, unregister_model
from .regulated import Regulated

for _cls in (Circumferential, Ground, Radial, Regulated):
    register_model(_cls)

__all__ = ["DAE", "EventSpec", "MODELS", "Model", "Option", "Parameter", "Physics", "Symbols",
           "common_parameters", "get_model", "hanging_rope", "register_model", "unregister_model"]
