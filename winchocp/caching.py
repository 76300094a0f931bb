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
_CLEARERS: list[Callable[[], None]] = []  # functools.lru_cache functions' cache_clear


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
        value = self._data.get(key, default)
        if key in self._data:
            self._data.move_to_end(key)
        return value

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
    for clear in _CLEARERS:
        clear()


def cleared_with_the_others(function):
    """Decorator for a ``functools.lru_cache`` function: :func:`clear_caches` clears it too."""
    _CLEARERS.append(function.cache_clear)
    return function


def also_clear(clear: Callable[[], None]) -> None:
    """Have :func:`clear_caches` call ``clear()`` too (e.g. a module's dict of buffers)."""
    _CLEARERS.append(clear)


def cache_sizes() -> dict[str, int]:
    """Entries per cache, by name."""
    return {cache.name: len(cache) for cache in _REGISTRY}
