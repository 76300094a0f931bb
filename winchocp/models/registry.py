"""The registry of models: the four cases of the paper, and any model registered from outside.

:func:`register_model` adds a :class:`~winchocp.models.Model` subclass (or instance) under its
``name`` and ``aliases``; every solver then finds it by name through :func:`get_model`.
What a model declares is described in :mod:`winchocp.models.model` and ``docs/model.md``.
"""
from __future__ import annotations

from types import MappingProxyType

from ..errors import ParameterError, unknown_name
from .model import Model

_MODELS: dict[str, Model] = {}
_ALIASES: dict[str, Model] = {}
#: Read-only view of the registered models by name.
MODELS = MappingProxyType(_MODELS)


def register_model(model: "type[Model] | Model", *, replace: bool = False) -> Model:
    """Register a model class (instantiated without arguments) or instance; returns the
    registered instance.  Its ``name`` and ``aliases`` (case-insensitive) must not be taken
    by another model unless ``replace``."""
    if isinstance(model, type) and issubclass(model, Model):
        model = model()
    if not isinstance(model, Model):
        raise ParameterError("model", f"{model!r} is not a Model subclass or instance",
                             "a subclass of winchocp.models.Model")
    if not isinstance(model.name, str) or not model.name.strip():
        raise ParameterError("model", f"{type(model).__name__} has no name", "a non-empty name string")
    keys = [k.strip().lower() for k in (model.name, *model.aliases)]
    for key in keys:
        owner = _ALIASES.get(key)
        if owner is not None and owner.name != model.name and not replace:
            raise ParameterError("model", f"the name {key!r} is taken by case {owner.name}",
                                 "a name or alias no other model uses")
    if model.name in _MODELS and not replace:
        raise ParameterError("model", f"case {model.name} is registered already",
                             "a new name, or replace=True")
    old = _MODELS.get(model.name)
    if old is not None:
        for key in [k for k, m in _ALIASES.items() if m is old]:
            del _ALIASES[key]
    _MODELS[model.name] = model
    for key in keys:
        _ALIASES[key] = model
    return model


def unregister_model(name: str) -> None:
    """Remove a registered model (by name) and its aliases."""
    model = _MODELS.pop(get_model(name).name)
    for key in [k for k, m in _ALIASES.items() if m is model]:
        del _ALIASES[key]


def get_model(case: "str | Model") -> Model:
    """The model for a case name (``ex1``..``ex4``) or alias; a Model is returned as is."""
    if isinstance(case, Model):
        return case
    key = str(case).strip().lower()
    if key not in _ALIASES:
        raise unknown_name("case", str(case), _ALIASES)
    return _ALIASES[key]
