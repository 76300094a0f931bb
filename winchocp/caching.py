"""Bounded caches of built CasADi objects (integrators, NLPs, kernels, replays).

Each cache keeps at most ``maxsize`` entries and forgets the least recently used one, so
that a study over many tolerances or meshes does not grow memory without end (an
integrator or an NLP holds megabytes).  :func:`clear_caches` empties all of them.
"""
from __future__ import annotations

import functools
from collections import OrderedDict
from typing import Any, Callable, Hashable

_REGISTRY: list["BoundedCache"] = []


class BoundedCache:
    """A least-recently-used mapping of at most ``maxsize`` entries.

    ``on_evict(value)`` is called for an entry that leaves (by eviction or :meth:`clear`),
    e.g. to drop the buffers bound to a Function.
    """

    def __init__(self, name: str, maxsize: int, on_evict: Callable[[Any], None] | None = None):
        self.name, self.maxsize, self.on_evict = name, int(maxsize), on_evict
        self._data: OrderedDict = OrderedDict()
        _REGISTRY.append(self)

    def get(self, key: Hashable, default: Any = None) -> Any:
        """The value of ``key``, now the most recently used entry (``default`` if none)."""
        try:
            self._data.move_to_end(key)
        except KeyError:
            return default
        return self._data[key]

    def put(self, key: Hashable, value: Any) -> Any:
        """Store ``value`` (evicting the oldest entry if full); returns ``value``."""
        self._data[key] = value
        self._data.move_to_end(key)
        while len(self._data) > self.maxsize:
            _, old = self._data.popitem(last=False)
            if self.on_evict is not None:
                self.on_evict(old)
        return value

    def clear(self) -> None:
        while self._data:
            _, old = self._data.popitem(last=False)
            if self.on_evict is not None:
                self.on_evict(old)

    def pop(self, key: Hashable, default: Any = None) -> Any:
        """Remove the entry of ``key`` and return its value (``default`` if there is none);
        ``on_evict`` is not called: the caller has the value."""
        return self._data.pop(key, default)

    def items(self) -> list:
        """The (key, value) pairs, least recently used first (a copy)."""
        return list(self._data.items())

    def values(self) -> list:
        return list(self._data.values())

    def __len__(self) -> int:
        return len(self._data)

    def __contains__(self, key: Hashable) -> bool:
        return key in self._data


def memoized(name: str, maxsize: int):
    """Decorator: remember a function's results by its (hashable) positional arguments in a
    :class:`BoundedCache` of ``maxsize`` entries, cleared by :func:`clear_caches`.  The
    cache is the wrapper's ``cache`` attribute."""
    def decorate(function: Callable) -> Callable:
        cache = BoundedCache(name, maxsize)
        missing = object()

        @functools.wraps(function)
        def wrapper(*args):
            value = cache.get(args, missing)
            if value is missing:
                value = cache.put(args, function(*args))
            return value

        wrapper.cache = cache
        return wrapper
    return decorate


def clear_caches() -> None:
    """Forget every built integrator, NLP, threshold kernel and replay (they are rebuilt on
    the next use)."""
    for cache in _REGISTRY:
        cache.clear()


def cache_sizes() -> dict[str, int]:
    """Entries per cache, by name."""
    return {cache.name: len(cache) for cache in _REGISTRY}
