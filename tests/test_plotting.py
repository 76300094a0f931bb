"""What the figures say: titles and legends name what is drawn (an audit found unexplained
lines, a legend-less S panel and a taut arc labelled S = 0 with a non-zero margin)."""
from __future__ import annotations

import pytest

import winchocp
from winchocp.plotting import optimal as plotting_optimal, simulation as plotting


def _captured(monkeypatch, module):
    """Replace the module's save_figure: keep the legend texts and titles of the figure."""
    seen = {}

    def save(fig, path):
        seen["legends"] = [[t.get_text() for t in ax.get_legend().get_texts()]
                           for ax in fig.axes if ax.get_legend() is not None]
        seen["title"] = fig._suptitle.get_text() if fig._suptitle is not None else ""
        return path
    monkeypatch.setattr(module, "save_figure", save)
    return seen


def test_simulation_title_names_the_torque_and_changed_parameters(monkeypatch, tmp_path):
    seen = _captured(monkeypatch, plotting)
    traj = winchocp.simulate("ex1", {"M": 50.0, "l": 25.0}, method="cvodes")
    plotting.plot_trajectory(traj, tmp_path / "x.png")
    assert "M = 50 N m" in seen["title"]
    assert "l = 25" in seen["title"]
    assert "m = " not in seen["title"]  # unchanged parameters are not listed


@pytest.mark.parametrize("margin, expected", [(0.0, "S = 0 arc (S/ms = 0)"),
                                              (2.0, "taut arc (S/ms = taut_margin = 2 N/kg)")])
def test_taut_arc_label_follows_the_margin(margin, expected):
    assert plotting_optimal._taut_label(margin) == expected


def test_optimal_figure_legends_explain_every_line(monkeypatch, tmp_path):
    seen = _captured(monkeypatch, plotting_optimal)
    res = winchocp.optimize("ex2", "time", intervals=40)
    assert res.mode_switch_times and res.switching_times
    plotting_optimal.plot_optimal(res, tmp_path / "o.png")
    labels = [text for legend in seen["legends"] for text in legend]
    for expected in ("M = +bound", "M = -bound", "switching time", "phase switch (x = l - h)",
                     "S [N]", "S/ms [N/kg]"):
        assert expected in labels, (expected, labels)
