"""The restart memory of one NLP: the numbers, mesh and solution of its last successful
solve, from which a re-solve with nearby numbers restarts IPOPT and a repeated one returns
without a solve."""
from __future__ import annotations

from typing import Any, Mapping, Sequence

import numpy as np

from .parts import Solution

#: A cached NLP restarts from its last solution when no number of the problem changed by
#: more than this (relative); otherwise from the initial guess.
RESTART_CHANGE = 0.1

#: the numbers of a problem that its solution depends on, besides the physical parameters
_NUMBERS = ("Mmax", "x0", "v0", "taut_margin", "target", "T", "v_max", "dM_max")


def problem_numbers(prob: Mapping[str, Any]) -> np.ndarray:
    """The numbers of a problem dict as one vector (NaN for an absent bound)."""
    vals = [np.nan if prob.get(k) is None else float(prob[k]) for k in _NUMBERS]
    return np.concatenate([vals, np.asarray(prob["phys"], float)])


def flat_fractions(fracs: Sequence[np.ndarray]) -> np.ndarray:
    """The mesh fractions of all arcs as one vector."""
    return np.concatenate([np.asarray(f, float).ravel() for f in fracs])


class RestartMemory:
    """(problem numbers, mesh fractions, solution) of the last successful solve of an NLP."""

    def __init__(self):
        self.last: tuple[np.ndarray, np.ndarray, Solution] | None = None

    def remember(self, prob: Mapping[str, Any], fracs: Sequence[np.ndarray], sol: Solution) -> None:
        self.last = (problem_numbers(prob), flat_fractions(fracs), sol)

    def restart_point(self, prob: Mapping[str, Any], rel: float = RESTART_CHANGE) -> Solution | None:
        """The last solution if it was solved for numbers within ``rel`` (relative) of
        ``prob``'s: a starting point for IPOPT closer than any guess (a re-solve after a
        small parameter change); None otherwise."""
        if self.last is None:
            return None
        old, _, sol = self.last
        new = problem_numbers(prob)
        if not np.array_equal(np.isnan(old), np.isnan(new)):
            return None
        ok = ~np.isnan(new)
        change = np.abs(new[ok] - old[ok]) / np.maximum(np.abs(old[ok]), 1e-3)
        return sol if change.size == 0 or change.max() <= rel else None

    def same_problem(self, prob: Mapping[str, Any], fracs: Sequence[np.ndarray]) -> Solution | None:
        """The last solution if it was solved for exactly these numbers on exactly this mesh:
        a repeated call then returns the same answer, bit for bit, without a solve (a restart
        from it would wander within the tolerance: 7774.896288 then 7774.896325 for case 1
        ``effort``)."""
        if self.last is None:
            return None
        old, old_fracs, sol = self.last
        new = problem_numbers(prob)
        flat = flat_fractions(fracs)
        same = (np.array_equal(old, new, equal_nan=True) and old_fracs.shape == flat.shape
                and np.array_equal(old_fracs, flat))
        return sol if same else None
