"""The numbers of one problem for a :class:`~winchocp.ocp.transcription.Transcription`: the
bounds of its unknowns and constraints, and its parameter vector."""
from __future__ import annotations

from typing import Any, Mapping, Sequence

import numpy as np

from .arcs import start_torque_block, torque_block


def nlp_bounds(tr, prob: Mapping[str, Any]) -> tuple:
    """lbw, ubw, lbg, ubg of ``tr``'s NLP for a problem dict (keys: see
    :meth:`winchocp.ocp.problem.Problem.prob`)."""
    W, G = tr.W, tr.G
    inf = np.inf
    lbw, ubw = np.full(tr.nw, -inf), np.full(tr.nw, inf)
    lbg, ubg = np.zeros(tr.ng), np.zeros(tr.ng)
    Mmax = prob["Mmax"]
    lbw[W.slice("Xinit")] = ubw[W.slice("Xinit")] = [prob["x0"], prob["v0"]]
    vmax = prob.get("v_max") or inf
    margin = prob["taut_margin"]
    xlo, xhi = prob["x_lo"], prob["x_hi"]
    if tr.objective == "peak":
        lbw[W.slice("peak")], ubw[W.slice("peak")] = 0.0, Mmax
    for ia, arc in enumerate(tr.arcs):
        nd = arc.intervals * tr.degree
        s = G.slice(f"dur{ia}")
        lbg[s], ubg[s] = prob["d_min"], prob["d_max"]
        s = W.slice(f"t{ia}")
        lbw[s], ubw[s] = 0.0, inf
        s = W.slice(f"X{ia}")
        lbw[s], ubw[s] = np.tile([xlo, -vmax], nd), np.tile([xhi, vmax], nd)
        for name in (torque_block(ia), start_torque_block(ia)):
            if W.has(name):
                s = W.slice(name)
                lbw[s], ubw[s] = -Mmax, Mmax
        for name in (f"taut{ia}", f"taut0_{ia}"):
            s = G.slice(name)
            lbg[s], ubg[s] = arc.spec.taut_bounds(margin)
        if G.has(f"guard{ia}"):
            s = G.slice(f"guard{ia}")
            lbg[s], ubg[s] = (-inf, 0.0) if arc.mode == 0 else (0.0, inf)
        for name in (f"peak{{}}{ia}", f"rate{{}}{ia}"):
            if G.has(name.format("_hi")):
                _below_and_above(lbg, ubg, G, name)
    # terminal state
    s = W.slice(f"X{len(tr.arcs) - 1}")
    lbw[s.stop - 2: s.stop] = ubw[s.stop - 2: s.stop] = [prob["target"], 0.0]
    if G.has("rate_hi"):
        _below_and_above(lbg, ubg, G, "rate{}")
    if tr.objective != "time":
        s = W.slice(f"t{len(tr.arcs) - 1}")
        lbw[s.stop - 1] = ubw[s.stop - 1] = prob["T"]
    return lbw, ubw, lbg, ubg


def _below_and_above(lbg: np.ndarray, ubg: np.ndarray, G, pattern: str) -> None:
    """The two sides of a bound written as differences: ``pattern`` with ``_hi`` <= 0 and
    with ``_lo`` >= 0."""
    s = G.slice(pattern.format("_hi"))
    lbg[s], ubg[s] = -np.inf, 0.0
    s = G.slice(pattern.format("_lo"))
    lbg[s], ubg[s] = 0.0, np.inf


def nlp_parameters(tr, prob: Mapping[str, Any], fracs: Sequence[np.ndarray]) -> np.ndarray:
    """The parameter vector of ``tr``'s NLP: physical parameters, Mmax, the objective's
    scale, dM_max and each arc's mesh fractions (normalised to sum 1)."""
    P = tr.P
    p = np.zeros(tr.np)
    p[P.slice("phys")] = prob["phys"]
    p[P.slice("Mmax")] = prob["Mmax"]
    p[P.slice("obj_scale")] = prob["obj_scale"]
    if P.has("dM_max"):
        p[P.slice("dM_max")] = prob["dM_max"]
    for ia, fr in enumerate(fracs):
        fr = np.asarray(fr, float)
        p[P.slice(f"frac{ia}")] = fr / fr.sum()
    return p
