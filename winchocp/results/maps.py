"""The result of an outcome map: :class:`OutcomeMap`."""
from __future__ import annotations

import csv
import io
import math
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any, Iterator

import numpy as np

from .base import Result, counted

#: the columns of :meth:`OutcomeMap.to_csv` after the two parameters
CSV_TAIL = ("outcome", "t_wind", "status", "message")


@dataclass(frozen=True, eq=False, repr=False)
class OutcomeMap(Result):
    """The outcome of constant-torque runs on a grid of two parameters, cell by cell.

    The grid is ``x`` (``x_name``, in ``x_unit``; nx values, increasing) by ``y``
    (``y_name``, ``y_unit``; ny values); every other parameter has its value in ``params``
    and every option in ``options``.  Cell ``[iy, ix]`` is the run at ``x[ix]``, ``y[iy]``:
    ``outcome[iy, ix]`` indexes ``labels`` (the terminal events of the model, then
    ``stalled`` and ``failed``; ``descriptions`` says what each means), ``statuses`` is the
    run status behind each label (a terminal event's name; ``t_end`` for ``stalled``;
    ``failed``), ``t_wind[iy, ix]`` the time (s) at which the run is fully wound (NaN where
    it is not) and ``messages[iy, ix]`` the run's message.  ``counts`` maps each label to its
    number of cells.

    ``threshold`` is None unless one axis is the torque ``M``; then it maps ``param`` (the
    other axis), ``values`` (its grid values), ``threshold`` (M* at each, N m; NaN where
    none is in reach) and ``error`` (why not, per value; empty where found).  Cells with
    ``M`` above the curve wind, those below do not (to the grid's resolution, and where
    t_end leaves the run time to wind).  ``note`` says why a map with an ``M`` axis has no
    curve (empty otherwise).

    ``status`` is ``complete`` (no cell failed) or ``failed_cells``; ``method``, ``rtol``,
    ``atol`` and ``t_end`` (s) are the simulation settings; ``elapsed`` the wall time (s).
    The arrays cannot be written and the mappings are read-only.
    """

    case: str
    params: Mapping[str, float]
    options: Mapping[str, Any]
    method: str
    x_name: str
    x_unit: str
    x: np.ndarray
    y_name: str
    y_unit: str
    y: np.ndarray
    labels: tuple[str, ...]
    descriptions: tuple[str, ...]
    statuses: tuple[str, ...]
    outcome: np.ndarray
    t_wind: np.ndarray
    messages: np.ndarray
    counts: Mapping[str, int]
    threshold: Mapping[str, Any] | None
    note: str
    status: str
    message: str
    t_end: float
    rtol: float
    atol: float
    elapsed: float = math.nan

    @property
    def success(self) -> bool:
        """True when every cell was simulated without failure (``status`` is ``complete``)."""
        return self.status == "complete"

    @property
    def shape(self) -> tuple[int, int]:
        """(ny, nx), the shape of :attr:`outcome`, :attr:`t_wind` and :attr:`messages`."""
        return self.outcome.shape

    def cell_labels(self) -> np.ndarray:
        """The label of every cell, an (ny, nx) array of strings."""
        return np.asarray(self.labels)[self.outcome]

    def cells(self) -> Iterator[tuple[float, float, str, float, str, str]]:
        """Every cell as ``(x, y, outcome label, t_wind, status, message)``, row by row (y
        outer, x inner), as in :meth:`to_csv`."""
        for iy, yv in enumerate(self.y):
            for ix, xv in enumerate(self.x):
                k = int(self.outcome[iy, ix])
                yield (float(xv), float(yv), self.labels[k], float(self.t_wind[iy, ix]), self.statuses[k],
                       str(self.messages[iy, ix]))

    def to_csv(self) -> str:
        """One row per cell (y outer, x inner) under the header ``X_NAME, Y_NAME, outcome,
        t_wind, status, message``: the parameter values and t_wind (s) with every digit
        (``repr``), t_wind empty where the run is not fully wound."""
        buf = io.StringIO()
        out = csv.writer(buf, lineterminator="\n")  # quotes messages with commas
        out.writerow((self.x_name, self.y_name) + CSV_TAIL)
        nx, ny = self.x.size, self.y.size
        xs = [repr(v) for v in self.x.tolist()] * ny
        ys = [text for v in self.y.tolist() for text in [repr(v)] * nx]
        codes = self.outcome.ravel().tolist()
        t_wind = [repr(t) if math.isfinite(t) else "" for t in self.t_wind.ravel().tolist()]
        out.writerows(zip(xs, ys, [self.labels[k] for k in codes], t_wind, [self.statuses[k] for k in codes],
                          self.messages.ravel().tolist()))
        return buf.getvalue()

    def _headline(self) -> list[str]:
        ny, nx = self.shape
        counts = ", ".join(f"{n} {label}" for label, n in self.counts.items() if n)
        return [f"{nx} x {ny} cells of {self.x_name} x {self.y_name}", counts]

    def summary(self) -> str:
        """A few human-readable lines."""
        ny, nx = self.shape
        lines = [f"case {self.case} ({self.method}): outcome map of {nx} x {ny} cells, "
                 f"{self.x_name} = {self.x[0]:g} .. {self.x[-1]:g} {self.x_unit}, "
                 f"{self.y_name} = {self.y[0]:g} .. {self.y[-1]:g} {self.y_unit} [{self.status}]"]
        for label, description in zip(self.labels, self.descriptions):
            lines.append(f"  {label:13s} {counted(self.counts[label], 'cell'):>14s}  {description}")
        wound = self.t_wind[np.isfinite(self.t_wind)]
        if wound.size:
            lines.append(f"  time to wind {wound.min():.6g} .. {wound.max():.6g} s")
        if self.threshold is not None:
            found = np.isfinite(self.threshold["threshold"])
            lines.append(f"  threshold curve M*({self.threshold['param']}): {int(found.sum())} of "
                         f"{found.size} values in reach")
        for text in (self.note, self.message):
            if text:
                lines.append(f"  {text}")
        return "\n".join(lines)
