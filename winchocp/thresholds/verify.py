"""The verification simulations of a threshold torque (:mod:`winchocp.thresholds`): runs at
M*(1 - REL), which must not wind the rope, and M*(1 + REL), which must."""
from __future__ import annotations

import math

import numpy as np

REL = 1e-6  #: relative torque offset of the two verification simulations


def verification_runs(model, values: dict, options: dict, M: float, t_est: float = math.nan) -> tuple[dict, str]:
    """Statuses of simulations at M*(1 - REL) and M*(1 + REL) (M* = ``M``, N m), and a note
    on why.

    Each run goes until a terminal event; ``t_end`` (twice the estimated passage time
    ``t_est`` (s) plus a model span, else 5 model spans) is extended x10, x100 unless the run
    below has already stalled (v crossed 0: it oscillates about a stable equilibrium).
    """
    from ..simulation import simulate

    out, notes = {}, []
    base = 2 * t_est + model.t_end if math.isfinite(t_est) else 5 * model.t_end
    for key, f in (("below", 1 - REL), ("above", 1 + REL)):
        for k in (1, 10, 100):
            traj = simulate(model.name, {**values, **options, "M": M * f}, method="cvodes",
                            t_end=base * k, rtol=1e-10, atol=1e-12, raise_on_failure=False)
            stalls = sum(e.name == "stalled" for e in traj.events)
            if traj.status != "t_end" or (key == "below" and stalls):
                break
        out[key] = traj.status
        note = f"{key}: {traj.status} at t = {traj.t_final:.4g} s, x_max = {np.max(traj.x):.6g} m"
        notes.append(note + (f", stalled {stalls}x" if stalls else ""))
    return out, "; ".join(notes)
