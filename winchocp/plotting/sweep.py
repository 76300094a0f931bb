"""Figure of a threshold sweep.  matplotlib is imported inside the function only."""
from __future__ import annotations

import math
from pathlib import Path

from ..fileio import save_figure
from .simulation import pyplot


def plot_sweep(rows: list[dict], case: str, param: str, path: Path, unit: str = "") -> Path:
    """PNG: M* and the static maximum of the gravity torque against the parameter."""
    plt = pyplot()
    xs = [r[param] for r in rows]
    fig, ax = plt.subplots(figsize=(7, 4.2))
    ax.plot(xs, [r.get("threshold", math.nan) for r in rows], "o-", ms=3, label="threshold torque M*")
    ax.plot(xs, [r.get("static_max", math.nan) for r in rows], "--", label=r"static max$_x$ $m_s\,g\,r$")
    ax.plot(xs, [r.get("static_torque", math.nan) for r in rows], ":", label=r"$m_s(x_0)\,g\,r(x_0)$")
    ax.set_xlabel(f"{param} ({unit})" if unit else param)
    ax.set_ylabel("torque (N m)")
    ax.set_title(f"{case}: threshold torque vs {param}")
    ax.grid(alpha=0.3)
    ax.legend()
    fig.tight_layout()
    try:
        return save_figure(fig, path)
    finally:
        plt.close(fig)
