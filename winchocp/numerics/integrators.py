"""The one factory of the package's SUNDIALS integrators, cached.

Every solver builds its integrators here: the simulation's stretch integrators, the
threshold kernel's CVODES with variational equations, the verification of an optimal
hoist.  An integrator runs over a scaled time in [0, 1] from 0 (the caller maps it onto its
interval through parameters), so that one built integrator serves every interval.
"""
from __future__ import annotations

from typing import Callable, Hashable, Sequence

import casadi as ca
import numpy as np

from ..caching import BoundedCache
from .buffers import forget
from .methods import Method, get_method

# (owner, Function) per key: the entry keeps its owner alive, so that no other object can
# take the id() a key was made with; evicted Functions leave their buffers with them
_CACHE = BoundedCache("integrators", 192, on_evict=lambda entry: forget(entry[1]))


def integrator(name: str, method: str | Method, spec: dict | Callable[[], dict], grid: int | Sequence[float],
               rtol: float, atol: float, *, key: Hashable = (), owner: object = None,
               **options) -> ca.Function:
    """The CasADi integrator ``name`` of ``spec`` with ``method``'s options (cached).

    ``spec``: the problem dict (``t``, ``x``, ``z``, ``p``, ``ode``, ``alg``), or a function
    of no arguments returning it, called only when the integrator is built.  ``grid``: the
    output times in [0, 1], or an int n for the n equidistant times 1/n, ..., 1.  ``rtol``,
    ``atol``: the tolerances; ``options`` (e.g. ``max_num_steps``) are added to or replace
    :meth:`Method.options`.  The integrator is cached by name, ``key``, method, tolerances,
    grid and options: ``key`` must say what else ``spec`` depends on.  With ``owner``, an
    object whose ``id()`` is in ``key``, the entry holds the owner and is used only for that
    very object.
    """
    method = get_method(method)
    times = int(grid) if isinstance(grid, (int, np.integer)) else tuple(float(t) for t in grid)
    cache_key = (name, key, method, rtol, atol, times, tuple(sorted(options.items())))
    hit = _CACHE.get(cache_key)
    if hit is None or hit[0] is not owner:
        if hit is not None:  # made for another object that had the same id()
            forget(hit[1])
        problem = spec() if callable(spec) else spec
        tout = np.linspace(0.0, 1.0, times + 1)[1:] if isinstance(times, int) else list(times)
        opts = {**method.options(rtol, atol), **options}
        hit = _CACHE.put(cache_key, (owner, ca.integrator(name, method.name, problem, 0.0, tout, opts)))
    return hit[1]


integrator.cache = _CACHE
