"""Figures of simulated runs.  matplotlib is imported here only, inside the functions."""
from __future__ import annotations

from pathlib import Path
from typing import Sequence

from ..fileio import save_figure

#: axis labels of the quantities a figure can show
LABELS = {
    "t": "t [s]", "x": "x, wound length [m]", "v": "v [m/s]", "S": "S, rope tension [N]",
    "omega": "ω, drum angular velocity [rad/s]", "r": "r, drum radius [m]",
    "ms": "hanging rope mass [kg]", "mb": "wound rope mass [kg]", "a": "a [m/s²]",
    "taut": "S/ms [N/kg]", "M": "M, torque [N m]",
}


def axis_label(name: str) -> str:
    """The axis label of a quantity (its name where none is written)."""
    return LABELS.get(name, name)


def pyplot():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def series(traj, name: str):
    """A quantity of a trajectory by name (a field, or one of its ``extra`` outputs)."""
    if name in traj.extra:
        return traj.extra[name]
    return getattr(traj, name)


def _mark_events(ax, traj, skip: Sequence[str] = ("t_end",)):
    for e in traj.events:
        if e.name not in skip:
            ax.axvline(e.t, color="0.6", lw=0.7, ls=":")
            ax.annotate(e.name, (e.t, 1.0), xycoords=("data", "axes fraction"), rotation=90,
                        va="top", ha="right", fontsize=7, color="0.35")


def _changed_parameters(traj) -> str:
    """The torque and every parameter that differs from the paper's data, for a title."""
    from ..models import get_model

    defaults = get_model(traj.case).defaults()
    M = traj.params.get("M")
    parts = ["M = " + ("a schedule" if M is None else f"{M:g} N m")]
    parts += [f"{k} = {v:g}" for k, v in traj.params.items()
              if k != "M" and isinstance(v, float) and defaults.get(k) != v]
    return ", ".join(parts)


def plot_trajectory(traj, path) -> Path:
    """Four panels against t: x, v, S and omega, with the events marked."""
    plt = pyplot()
    fig, axes = plt.subplots(2, 2, figsize=(10, 6.5), sharex=True)
    for ax, name in zip(axes.flat, ("x", "v", "S", "omega")):
        ax.plot(traj.t, series(traj, name), lw=1.4)
        ax.set_ylabel(axis_label(name))
        ax.grid(alpha=0.3)
        _mark_events(ax, traj)
    for ax in axes[1]:
        ax.set_xlabel(axis_label("t"))
    opts = ", ".join(f"{k}={v}" for k, v in traj.options.items())
    fig.suptitle(f"case {traj.case} ({traj.method}{', ' + opts if opts else ''}): {traj.status} "
                 f"at t = {traj.t_final:.4g} s\n{_changed_parameters(traj)}", fontsize=10)
    fig.tight_layout()
    out = save_figure(fig, path)
    plt.close(fig)
    return out


def plot_figure(spec, trajectories, path) -> Path:
    """A paper figure: every run of ``spec`` (a :class:`~winchocp.casefiles.FigureSpec`)
    with every quantity in ``spec.y`` against ``spec.x``."""
    plt = pyplot()
    fig, ax = plt.subplots(figsize=(7.5, 4.6))
    for run, traj in zip(spec.runs, trajectories):
        for k, name in enumerate(spec.y):
            style = run.style if len(spec.y) == 1 else spec.styles[k % len(spec.styles)]
            label = run.label if len(spec.y) == 1 else f"{axis_label(name).split(',')[0]} ({run.label})"
            ax.plot(series(traj, spec.x), series(traj, name), style, lw=1.5, label=label)
    ax.set_xlabel(axis_label(spec.x))
    ax.set_ylabel(spec.ylabel or axis_label(spec.y[0]))
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8)
    ax.set_title(f"Fig. {spec.figure}: {spec.title}", fontsize=10)
    if spec.caption:  # the case file's caption, under the axes
        import textwrap

        fig.text(0.5, 0.01, textwrap.fill(spec.caption, 100), ha="center", va="bottom", fontsize=8,
                 color="0.3")
        fig.tight_layout(rect=(0.0, 0.06, 1.0, 1.0))
    else:
        fig.tight_layout()
    out = save_figure(fig, path)
    plt.close(fig)
    return out
