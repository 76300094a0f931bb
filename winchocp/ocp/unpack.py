"""The numbers of one NLP solution, arc by arc (:class:`~winchocp.ocp.parts.ArcSolution`)."""
from __future__ import annotations

from typing import Any, Mapping, Sequence

import numpy as np

from .parts import ArcSolution


def unpack_solution(tr, w: np.ndarray, fracs: Sequence[np.ndarray], prob: Mapping[str, Any]) -> list[ArcSolution]:
    """The arcs of the NLP solution ``w`` of ``tr``: states, tensions and torques at the
    nodes (the torques as each arc kind represents them) and S/ms there."""
    W, d, F, tau = tr.W, tr.degree, tr.F, tr.tau
    out = []
    t_arc = 0.0
    x_prev = W.get(w, "Xinit")
    Mb = float(W.get(w, "peak")[0, 0]) if tr.objective == "peak" else prob["Mmax"]
    for ia, arc in enumerate(tr.arcs):
        n = arc.intervals
        fr = np.asarray(fracs[ia], float)
        fr = fr / fr.sum()
        Dur = float(W.get(w, f"t{ia}")[0, -1]) - t_arc
        Xc = W.get(w, f"X{ia}")
        Xall = np.hstack([x_prev, Xc])
        Sc = W.get(w, f"S{ia}").reshape(n, d)
        S0 = W.get(w, f"S0_{ia}").reshape(n, 1)
        Mn = arc.spec.node_torques(W, w, ia, n, tau, Mb)
        sol = ArcSolution(arc=arc, t0=t_arc, duration=Dur, frac=fr, X=Xall,
                          S=np.hstack([S0, Sc]), M=Mn, taut=np.zeros((n, d + 1)))
        tn = sol.node_times(tau).ravel()
        xs = sol.node_states(d).reshape(2, -1)
        pm = np.tile(np.asarray(prob["phys"], float)[:, None], (1, tn.size))
        pm[F.i_M, :] = Mn.ravel()
        pm = np.vstack([pm, np.full((1, tn.size), arc.mode)])
        taut = np.asarray(F.point.map(tn.size)(tn[None, :], xs, sol.S.ravel()[None, :], pm)[2])
        sol.taut = taut.reshape(n, d + 1)
        out.append(sol)
        x_prev = Xc[:, -1:]
        t_arc += Dur
    return out
