"""Figure of an outcome map (:class:`~winchocp.results.OutcomeMap`).  matplotlib is imported
inside the function only."""
from __future__ import annotations

from pathlib import Path

import numpy as np

from ..fileio import save_figure
from .simulation import LABELS, pyplot

#: the colour of each outcome the cases share; a model's own terminal events take the next
#: free colours of matplotlib's ``tab10``
COLOURS = {"fully_wound": "#2ca02c", "rope_unwound": "#d62728", "stalled": "#1f77b4", "slack": "#ff7f0e",
           "failed": "#000000"}
_SPARE = ("#9467bd", "#8c564b", "#e377c2", "#bcbd22", "#17becf", "#7f7f7f")
NOT_WOUND = "0.85"  #: the grey of the cells without a time to wind


def _colours(labels) -> list[str]:
    spare = iter(_SPARE * (1 + len(labels) // len(_SPARE)))
    return [COLOURS.get(label) or next(spare) for label in labels]


def _label(name: str, unit: str) -> str:
    return LABELS.get(name, f"{name} [{unit}]" if unit else name)


def _extent(x: np.ndarray, y: np.ndarray) -> list[float]:
    """Cell edges half a step beyond the first and last values (the grids are uniform)."""
    dx, dy = (x[-1] - x[0]) / (x.size - 1), (y[-1] - y[0]) / (y.size - 1)
    return [x[0] - dx / 2, x[-1] + dx / 2, y[0] - dy / 2, y[-1] + dy / 2]


def _overlay(ax, result) -> list:
    """The threshold curve on ``ax`` (M on whichever axis it is); the line, or nothing."""
    curve = result.threshold
    if curve is None:
        return []
    along, torque = np.asarray(curve["values"]), np.asarray(curve["threshold"])
    xy = (torque, along) if result.x_name == "M" else (along, torque)
    return ax.plot(*xy, color="black", lw=1.6, ls="--", label="threshold torque M* (sweep)")


def _time_norm(wind):
    """A logarithmic colour scale for times to wind spanning more than a factor of 3 (they
    grow without bound towards the threshold), else a linear one."""
    from matplotlib.colors import LogNorm, Normalize

    if wind.count() and wind.min() > 0 and wind.max() > 3 * wind.min():
        return LogNorm(wind.min(), wind.max())
    return Normalize()


def plot_outcome_map(result, path) -> Path:
    """PNG of an outcome map: the outcome of every cell in categorical colours with a
    legend (each outcome present and its number of cells), and the time to wind (s) beside
    it (grey where the rope is not wound); the threshold curve M* overlaid on both where
    the torque ``M`` is an axis.  Returns the path written."""
    from matplotlib.colors import BoundaryNorm, ListedColormap, LogNorm
    from matplotlib.patches import Patch
    from matplotlib.ticker import FuncFormatter, LogLocator, NullFormatter

    plt = pyplot()
    x, y = np.asarray(result.x), np.asarray(result.y)
    extent = _extent(x, y)
    colours = _colours(result.labels)
    fig, (left, right) = plt.subplots(1, 2, figsize=(13, 5.2), sharey=True)
    try:
        n = len(result.labels)
        left.imshow(result.outcome, origin="lower", extent=extent, aspect="auto", interpolation="nearest",
                    cmap=ListedColormap(colours), norm=BoundaryNorm(np.arange(n + 1) - 0.5, n))
        handles = [Patch(facecolor=c, edgecolor="0.3", label=f"{label.replace('_', ' ')} "
                         f"({result.counts[label]:,} cells)")
                   for label, c in zip(result.labels, colours) if result.counts[label]]
        handles += _overlay(left, result)
        left.legend(handles=handles, loc="upper left", bbox_to_anchor=(0.0, -0.14), ncol=2, fontsize=9,
                    frameon=False)
        left.set_title(f"{result.case}: how a constant-torque run ends")
        wind = np.ma.masked_invalid(result.t_wind)
        cmap = plt.get_cmap("viridis").with_extremes(bad=NOT_WOUND)
        image = right.imshow(wind, origin="lower", extent=extent, aspect="auto", interpolation="nearest",
                             cmap=cmap, norm=_time_norm(wind))
        bar = fig.colorbar(image, ax=right, label="time to wind the rope [s]")
        if isinstance(image.norm, LogNorm):  # plain numbers at 1, 2, 3, 5, 7 times the powers of ten
            bar.ax.yaxis.set_major_locator(LogLocator(subs=(1.0, 2.0, 3.0, 5.0, 7.0)))
            bar.ax.yaxis.set_major_formatter(FuncFormatter(lambda v, _: f"{v:g}"))
            bar.ax.yaxis.set_minor_formatter(NullFormatter())
        _overlay(right, result)
        right.set_title(f"time to wind (grey: not wound by t_end = {result.t_end:g} s)")
        for ax in (left, right):
            ax.set_xlabel(_label(result.x_name, result.x_unit))
            ax.set_xlim(extent[0], extent[1])
            ax.set_ylim(extent[2], extent[3])
        left.set_ylabel(_label(result.y_name, result.y_unit))
        fig.tight_layout()
        return save_figure(fig, path)
    finally:
        plt.close(fig)
