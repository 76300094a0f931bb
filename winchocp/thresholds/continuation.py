"""Continuation of the threshold torque along one parameter: :func:`sweep`
(:mod:`winchocp.thresholds`)."""
from __future__ import annotations

import math
from typing import Any, Callable, Iterable, Mapping

from .. import checks, interrupts
from ..errors import InfeasibleError, IntegrationError, ParameterError, unknown_name
from ..models import get_model
from .driver import threshold, threshold_inputs


@interrupts.surfaced
def sweep(case, param: str, values, params: Mapping[str, Any] | None = None, *,
          progress: Callable | None = None, max_torque: float | None = None) -> list[dict]:
    """Thresholds along ``values`` of the physical parameter ``param`` (continuation: each
    solve starts from the last); one row (a dict) per value: the value, ``threshold``,
    ``static_max``, ``static_torque``, ``method``, ``touching_x``, ``iterations``,
    ``integrations``, ``error`` and ``dM/dp`` for every parameter p.  ``params``: the other
    parameters and options.  ``progress(i, n, row)`` is called after each value.
    ``max_torque`` (N m): the upper end of every solve's search range, as in
    :func:`threshold` (default: per value, as there).

    A value without a threshold in reach gives a row with ``threshold`` NaN and the reason
    in ``error``; the next solve then starts cold.  Bad input (for any of the values) raises
    before the first solve.
    """
    model = get_model(case)
    params = checks.mapping("params", params, "{'gr': 0.02}")
    if isinstance(values, (str, bytes, Mapping)) or not isinstance(values, Iterable):
        raise ParameterError("values", f"{type(values).__name__} is not a sequence of values",
                             "a list or array of numbers")
    values = list(values)  # read once (it may be a generator)
    if progress is not None and not callable(progress):
        raise ParameterError("progress", f"{type(progress).__name__} is not callable", "progress(i, n, row)")
    _check_swept(model, param, params)
    for v in values:  # all bad input is reported before the first solve
        threshold_inputs(model, {**params, param: v})
    rows, last = [], None
    for i, v in enumerate(values):
        row = {param: float(v)}
        try:
            res = threshold(model, {**params, param: v}, verify=False, start=last, max_torque=max_torque)
            last = res
            row.update(threshold=res.threshold, static_max=res.static_max,
                       static_torque=res.static_torque, method=res.method,
                       touching_x=res.touching["x"], iterations=res.iterations,
                       integrations=res.integrations, error="")
            row.update({f"dM/d{k}": s for k, s in res.sensitivities.items()})
        except (InfeasibleError, IntegrationError) as err:  # a row that says why; the sweep goes on
            last = None
            row.update(threshold=math.nan, error=" ".join(str(err).split()))
        rows.append(row)
        if progress:
            progress(i + 1, len(values), row)
    return rows


def _check_swept(model, param: str, params: Mapping[str, Any]) -> None:
    """ParameterError unless ``param`` is a numeric parameter of ``model`` that a sweep can
    vary (not M, the unknown, nor v0) and is not also set in ``params``."""
    sweepable = [n for n in model.parameter_map if n not in ("M", "v0")]
    if param in model.option_map:
        raise ParameterError("param", f"{param!r} is an option, not a numeric parameter", ", ".join(sweepable))
    if param in ("M", "v0"):
        why = "the unknown of the threshold" if param == "M" else "the threshold starts from rest"
        raise ParameterError("param", f"{param} cannot be swept ({why})", ", ".join(sweepable))
    if param not in model.parameter_map:
        raise unknown_name(f"sweep parameter of case {model.name}", param, sweepable)
    if param in params:
        raise ParameterError("params", f"{param} is the swept parameter; it cannot also be set",
                             f"{param} only as the swept values")
