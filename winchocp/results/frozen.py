"""Values that cannot be changed by accident: the arrays and mappings a result holds.

:func:`frozen_array` gives an array whose memory is an immutable ``bytes`` object, so that
numpy refuses both item assignment and ``flags.writeable = True`` (a plain read-only flag
can be set back).  :class:`ReadOnlyDict` is a mapping with no way to change it, picklable
(``types.MappingProxyType`` is not).  :func:`freeze` applies both through nested mappings,
lists and tuples.
"""
from __future__ import annotations

from collections.abc import Mapping
from typing import Any, Iterator

import numpy as np


def is_frozen_array(a: np.ndarray) -> bool:
    """Whether numpy will never let ``a`` be written: ``a`` and every array it views are
    read-only, and the memory at the end of that chain is a ``bytes`` object."""
    base: Any = a
    while isinstance(base, np.ndarray):
        if base.flags.writeable:
            return False
        base = base.base
    return isinstance(base, bytes)


def frozen_array(a: np.ndarray) -> np.ndarray:
    """``a`` as an array that cannot be made writeable again: ``a`` itself if it is one
    already (a view of a frozen array is), else one copy of its data into ``bytes`` viewed
    with the same dtype and shape.  Object arrays, which numpy cannot view in bytes, become
    a read-only copy (their elements stay what they are)."""
    if is_frozen_array(a):
        return a
    if a.dtype.hasobject:
        out = np.array(a, copy=True)
        out.flags.writeable = False
        return out
    out = np.frombuffer(a.tobytes(), dtype=a.dtype)
    return out if a.ndim == 1 else out.reshape(a.shape)


#: types :func:`freeze` returns at once (the values most fields hold)
_ATOMS = frozenset({float, int, str, bool, type(None), np.float64, np.int64, np.bool_})


def freeze(value: Any) -> Any:
    """``value`` with every array frozen (:func:`frozen_array`), every mapping a
    :class:`ReadOnlyDict` and every list a tuple, through nested mappings, lists and tuples.
    Anything else (numbers, strings, None, frozen dataclasses, other objects) is returned as
    is, and so is a tuple none of whose items changes."""
    kind = type(value)
    if kind in _ATOMS or kind is ReadOnlyDict:
        return value
    if isinstance(value, np.ndarray):
        return frozen_array(value)
    if kind is dict or isinstance(value, Mapping):
        return ReadOnlyDict(value)
    if isinstance(value, list):
        return tuple(freeze(v) for v in value)
    if kind is tuple:
        items = tuple(freeze(v) for v in value)
        return value if all(a is b for a, b in zip(items, value)) else items
    return value


class ReadOnlyDict(Mapping):
    """A mapping that cannot be changed: the dict fields of the results.

    Built like a dict (``ReadOnlyDict(mapping_or_pairs, **items)``), with the values frozen
    (:func:`freeze`: nested dicts become ReadOnlyDicts, arrays cannot be written, lists
    become tuples).  It reads like a dict (``[]``, ``get``, ``keys``, ``items``, ``values``,
    ``in``, iteration in insertion order, ``len``), compares equal to a dict with the same
    items, prints like one, and pickles and copies as a ReadOnlyDict.  Item assignment and
    ``del`` raise ``TypeError``; it has no ``update``, ``pop``, ``popitem``, ``clear`` or
    ``setdefault`` (``AttributeError``).  :meth:`copy` and ``|`` return a plain dict to
    change.  Unhashable, as a dict is.
    """

    __slots__ = ("_data",)
    __hash__ = None  # type: ignore[assignment]

    def __init__(self, *args: Any, **kwargs: Any) -> None:
        items = args[0] if len(args) == 1 and not kwargs and type(args[0]) is dict else dict(*args, **kwargs)
        object.__setattr__(self, "_data", {k: freeze(v) for k, v in items.items()})

    def __getitem__(self, key: Any) -> Any:
        return self._data[key]

    def __iter__(self) -> Iterator:
        return iter(self._data)

    def __len__(self) -> int:
        return len(self._data)

    def __contains__(self, key: object) -> bool:
        return key in self._data

    def __reversed__(self) -> Iterator:
        return reversed(self._data)

    def get(self, key: Any, default: Any = None) -> Any:
        return self._data.get(key, default)

    def keys(self):
        return self._data.keys()

    def items(self):
        return self._data.items()

    def values(self):
        return self._data.values()

    def __eq__(self, other: object) -> bool:
        if isinstance(other, ReadOnlyDict):
            return self._data == other._data
        if isinstance(other, Mapping):
            return self._data == (other if isinstance(other, dict) else dict(other))
        return NotImplemented

    def __repr__(self) -> str:
        return repr(self._data)

    def copy(self) -> dict:
        """A plain (changeable) dict of the same items; nested values stay frozen."""
        return dict(self._data)

    def __or__(self, other: Any) -> dict:
        if not isinstance(other, Mapping):
            return NotImplemented
        return {**self._data, **other}

    def __ror__(self, other: Any) -> dict:
        if not isinstance(other, Mapping):
            return NotImplemented
        return {**other, **self._data}

    def __setitem__(self, key: Any, value: Any) -> None:
        raise TypeError(f"{type(self).__name__} is read-only (copy it to a dict to change it)")

    def __delitem__(self, key: Any) -> None:
        raise TypeError(f"{type(self).__name__} is read-only (copy it to a dict to change it)")

    def __setattr__(self, name: str, value: Any) -> None:
        raise AttributeError(f"{type(self).__name__} is read-only")

    def __delattr__(self, name: str) -> None:
        raise AttributeError(f"{type(self).__name__} is read-only")

    def __reduce__(self) -> tuple:
        return type(self), (self._data,)
