"""What every result shares: :class:`Result` (``success``, ``status``, ``message``,
``to_dict()``, ``to_json()``, a short ``repr``), :class:`Record` (frozen dataclasses whose
arrays and mappings cannot be changed either: :mod:`winchocp.results.frozen`), and their
serialisation (:func:`jsonable`)."""
from __future__ import annotations

import dataclasses
import json
import math
from collections.abc import Mapping
from typing import Any

import numpy as np

from .frozen import freeze


def jsonable(value: Any) -> Any:
    """Convert numpy arrays/scalars, dataclasses and non-finite floats to JSON values."""
    if dataclasses.is_dataclass(value) and not isinstance(value, type):
        if hasattr(value, "to_dict"):
            return value.to_dict()
        return {f.name: jsonable(getattr(value, f.name)) for f in dataclasses.fields(value)}
    if isinstance(value, Mapping):  # dicts and the ReadOnlyDicts of the results
        return {str(k): jsonable(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [jsonable(v) for v in value]
    if isinstance(value, np.ndarray):
        return jsonable(value.tolist())
    if isinstance(value, (np.floating, float)):
        value = float(value)
        return value if math.isfinite(value) else None
    if isinstance(value, (np.integer,)):
        return int(value)
    if isinstance(value, np.bool_):
        return bool(value)
    return value


#: the field names of each Record class, read once
_FIELD_NAMES: dict[type, tuple[str, ...]] = {}


class Record:
    """A frozen dataclass with ``to_dict`` / ``to_json`` whose values cannot be changed
    either: frozen means the numbers as well, not only the attributes (a writable ``res.M``
    would let ``res.M[:] = 0`` change what ``torque_schedule()`` returns, a writable
    ``tr.params`` the report).  On construction every field goes through
    :func:`~winchocp.results.frozen.freeze`: arrays are copied once into memory numpy will
    not write (an array that is already so, e.g. a slice of a frozen buffer, is kept),
    mappings become :class:`~winchocp.results.frozen.ReadOnlyDict`, lists tuples, through
    nested mappings, lists and tuples.  The arrays given are not changed."""

    def __post_init__(self) -> None:
        names = _FIELD_NAMES.get(type(self))
        if names is None:
            names = _FIELD_NAMES[type(self)] = tuple(f.name for f in dataclasses.fields(self))
        for name in names:
            value = getattr(self, name)
            frozen = freeze(value)
            if frozen is not value:
                object.__setattr__(self, name, frozen)

    def __setstate__(self, state: dict) -> None:  # pickle, copy.deepcopy: frozen again
        self.__dict__.update(state)
        self.__post_init__()

    def to_dict(self) -> dict:
        """Every field as a JSON value (arrays as lists, non-finite numbers as None)."""
        return {f.name: jsonable(getattr(self, f.name)) for f in dataclasses.fields(self)}

    def to_json(self, indent: int | None = None, **flags: Any) -> str:
        """:meth:`to_dict` as a JSON string (``flags`` are passed on to it)."""
        return json.dumps(self.to_dict(**flags), indent=indent)


class Result(Record):
    """The base of :class:`~winchocp.Trajectory`, :class:`~winchocp.ThresholdResult` and
    :class:`~winchocp.OptimalResult`.

    Every result has the fields ``case`` (the case name), ``status`` (a short word: the
    terminal event of a simulation, ``verified`` for a threshold, ``optimal`` for an optimal
    control, or the reason it is not) and ``message`` (one human-readable sentence, possibly
    empty); the property :attr:`success` says whether ``status`` is the good outcome.
    :meth:`to_dict` / :meth:`to_json` give JSON values; ``repr()`` is one line (case, status,
    the headline number, events, points), :meth:`summary` a few lines.  A subclass sets
    :meth:`_headline`, and passes ``repr=False`` to its dataclass decorator so that this
    ``__repr__`` is not replaced by the generated one (which prints every array).
    """

    case: str
    status: str
    message: str

    @property
    def success(self) -> bool:  # pragma: no cover - every result class overrides it
        """Whether ``status`` is the good outcome of the computation."""
        raise NotImplementedError

    def _headline(self) -> list[str]:  # pragma: no cover - every result class overrides it
        """The parts of the one-line ``repr`` after the status."""
        raise NotImplementedError

    def summary(self) -> str:  # pragma: no cover - every result class overrides it
        """A few human-readable lines."""
        raise NotImplementedError

    def __repr__(self) -> str:
        parts = ", ".join(self._headline())
        return f"<{type(self).__name__} {self.case}: {self.status}{', ' if parts else ''}{parts}>"


def counted(n: int, word: str) -> str:
    """``"1 event"``, ``"3 events"``: ``n`` and ``word``, plural unless n is 1."""
    return f"{n} {word}{'' if n == 1 else 's'}"
