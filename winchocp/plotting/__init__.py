"""Figures: simulated runs and the paper's figures, optimal hoists, threshold sweeps, outcome
maps.

matplotlib (with the Agg backend) is imported only when a figure is drawn.
"""
from __future__ import annotations

from .maps import plot_outcome_map
from .optimal import plot_optimal
from .simulation import axis_label, plot_figure, plot_trajectory, series
from .sweep import plot_sweep

__all__ = ["axis_label", "plot_figure", "plot_optimal", "plot_outcome_map", "plot_sweep", "plot_trajectory",
           "series"]
