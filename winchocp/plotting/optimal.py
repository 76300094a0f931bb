"""Figures of optimal hoisting profiles.  matplotlib is imported inside the functions only."""
from __future__ import annotations

from pathlib import Path

import numpy as np

from ..fileio import save_figure
from .simulation import pyplot

#: shading of the arcs by kind
ARC_COLORS = {"taut": "tab:red", "speed": "tab:green", "upper": "tab:blue", "lower": "tab:olive"}
ARC_ALPHA = {"taut": 0.12, "speed": 0.12, "upper": 0.08, "lower": 0.15}
ARC_LABELS = {"speed": "|v| = v_max arc", "upper": "M = +bound", "lower": "M = -bound"}


def _taut_label(margin: float) -> str:
    """The boundary arc of the taut-rope constraint: S = 0 only for a zero margin."""
    return "S = 0 arc (S/ms = 0)" if margin == 0 else f"taut arc (S/ms = taut_margin = {margin:g} N/kg)"


def plot_optimal(result, path, samples: int = 600) -> Path:
    """Four panels against t -- torque M, wound length x, speed v, tension S (with S/ms) --
    the boundary arcs of the taut-rope constraint shaded, switching times marked.  Returns
    the path of the PNG written."""
    plt = pyplot()
    T = result.T
    tf = np.linspace(0.0, T, samples)
    x, v, S, taut = (result.sample(n, tf) for n in ("x", "v", "S", "taut"))
    fig, axes = plt.subplots(4, 1, figsize=(8.5, 9.0), sharex=True)
    axM, axx, axv, axS = axes
    # the torque arc by arc: steps where it is piecewise constant, the curve elsewhere
    d1 = result.mesh.degree + 1
    start = 0
    for kind, _mode, t0, t1, n in result.arcs:
        sl = slice(start, start + n * d1)
        start += n * d1
        if kind in ("free", "upper", "lower"):
            axM.step(result.t[sl][::d1].tolist() + [t1], result.M[sl][::d1].tolist()
                     + [result.M[sl][-1]], where="post", lw=1.3, color="k")
        else:
            ta = np.linspace(t0, t1, max(20, samples // 4))
            axM.plot(ta, result.sample("M", ta), lw=1.3, color="k")
    Mmax = result.params.get("Mmax")
    if Mmax is not None:
        for sgn in (1, -1):
            axM.axhline(sgn * Mmax, color="0.5", ls="--", lw=0.8)
    axM.set_ylabel("M, torque [N m]")
    axx.plot(tf, x, lw=1.4)
    axx.axhline(result.params.get("target", result.params.get("l", np.nan)), color="0.5",
                ls="--", lw=0.8)
    axx.set_ylabel("x, wound length [m]")
    axv.plot(tf, v, lw=1.4)
    if result.params.get("v_max") is not None:
        axv.axhline(result.params["v_max"], color="0.5", ls="--", lw=0.8)
    axv.set_ylabel("v [m/s]")
    margin = float(result.params.get("taut_margin") or 0.0)
    lines = axS.plot(tf, S, lw=1.4, label="S [N]")
    axS.axhline(0.0, color="0.5", ls="--", lw=0.8)
    axS.set_ylabel("S, rope tension [N]")
    axT = axS.twinx()
    lines += axT.plot(tf, taut, lw=1.0, color="tab:orange", ls="-.", label="S/ms [N/kg]")
    if margin != 0:
        lines.append(axT.axhline(margin, color="tab:orange", ls=":", lw=0.8,
                                 label=f"S/ms = taut_margin = {margin:g} N/kg"))
    axT.set_ylabel("S/ms [N/kg]", color="tab:orange")
    axS.legend(lines, [ln.get_label() for ln in lines], loc="best", fontsize=7)
    seen = set()
    for kind, _mode, t0, t1, _n in result.arcs:
        if kind not in ARC_COLORS:
            continue
        label = _taut_label(margin) if kind == "taut" else ARC_LABELS[kind]
        for ax in axes:
            ax.axvspan(t0, t1, color=ARC_COLORS[kind], alpha=ARC_ALPHA[kind], lw=0,
                       label=label if (ax is axM and kind not in seen) else None)
        seen.add(kind)
    marks = [(result.switching_times, dict(color="0.4", lw=0.7, ls=":"), "switching time"),
             (result.mode_switch_times, dict(color="tab:brown", lw=0.7, ls="-."),
              "phase switch (x = l - h)")]
    for times, style, label in marks:
        for k, ts in enumerate(times):
            for ax in axes:
                ax.axvline(ts, label=label if (ax is axM and k == 0) else None, **style)
    for ax in axes:
        ax.grid(alpha=0.3)
    if axM.get_legend_handles_labels()[0]:
        axM.legend(loc="best", fontsize=7)
    axS.set_xlabel("t [s]")
    ver = result.verification
    sw = ", ".join(f"{s:.6g}" for s in result.switching_times) or "none"
    fig.suptitle(
        f"case {result.case}, objective {result.objective}: {result.status}, T = {T:.8g} s, "
        f"objective = {result.objective_value:.8g}\nswitching times {sw} s; re-simulation "
        f"x_error {ver.x_error:.1e} m, v_error {ver.v_error:.1e} m/s, path violation "
        f"{ver.max_path_violation:.1e}", fontsize=9)
    fig.tight_layout()
    try:
        return save_figure(fig, path)
    finally:
        plt.close(fig)
