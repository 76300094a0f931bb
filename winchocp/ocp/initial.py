"""The initial point of a :class:`~winchocp.ocp.transcription.Transcription`'s NLP from a
guess of the trajectory."""
from __future__ import annotations

from typing import Any, Callable, Mapping, Sequence

import numpy as np


def tensions(tr, t, x, v, M, mode: int, prob: Mapping[str, Any]) -> np.ndarray:
    """The rope tension S (N) consistent with states x (m), v (m/s) and torques M (N m) at
    times t (s), in ``mode``."""
    F = tr.F
    P = np.tile(np.append(np.asarray(prob["phys"], float), float(mode))[:, None], (1, t.size))
    P[F.i_M, :] = M
    return np.asarray(F.tension.map(t.size)(t[None, :], np.vstack([x, v]), 0.0, P)).ravel()


def initial_point(tr, guess: Callable, durations: Sequence[float], fracs: Sequence[np.ndarray],
                  prob: Mapping[str, Any]) -> np.ndarray:
    """An initial point from ``guess(t) -> (x, v, S, M)`` sampled at every node, for arcs of
    ``durations`` (s) on meshes ``fracs``; the torque unknowns are the arc kinds' (within
    the bound), the tensions consistent with the sampled states and the torques."""
    W = tr.W
    w0 = np.zeros(tr.nw)
    w0[W.slice("Xinit")] = [prob["x0"], prob["v0"]]
    t_arc = 0.0
    tau = tr.tau
    d = tr.degree
    Mb = prob["Mmax"]
    if tr.objective == "peak":
        Mb = float(prob.get("peak_guess", prob["Mmax"]))
        w0[W.slice("peak")] = Mb
    for ia, arc in enumerate(tr.arcs):
        n = arc.intervals
        fr = np.asarray(fracs[ia], float)
        fr = fr / fr.sum()
        Dur = float(durations[ia])
        b = t_arc + Dur * np.concatenate([[0.0], np.cumsum(fr)])
        h = np.diff(b)
        tc = (b[:-1, None] + h[:, None] * tau[None, 1:]).ravel()
        t0s = b[:-1]
        xc, vc, _, Mc_guess = guess(tc)
        x0s, v0s, _, M0_guess = guess(t0s)
        unknowns, Mc, M0 = arc.spec.initial_torque(ia, n, d, Mb, guess, b, tau, (Mc_guess, M0_guess))
        for name, values in unknowns.items():
            w0[W.slice(name)] = values
        w0[W.slice(f"t{ia}")] = b[1:]
        w0[W.slice(f"X{ia}")] = np.column_stack([xc, vc]).ravel()
        w0[W.slice(f"S{ia}")] = tensions(tr, tc, xc, vc, Mc, arc.mode, prob)
        w0[W.slice(f"S0_{ia}")] = tensions(tr, t0s, x0s, v0s, M0, arc.mode, prob)
        t_arc += Dur
    return w0
