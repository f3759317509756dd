"""Where a source's net energy changes sign along a parameter, from a stored sweep
(thesis Fig. 4.3).

In the SMD under dlqr (Q = I, R = 1), the force source absorbs net energy at low
damping ratio and adds net energy at high damping ratio (the thesis: about zeta = 0.7).
With the sign convention of docs/concepts.md (positive out of a source) that point is the zero
of the source's net energy as a function of zeta.

:func:`crossover_from_sweep` interpolates linearly between the two sweep points that
bracket the first sign change, from runs already in the store. Its refinement by
Brent's method on the exact energy builds and executes studies, so it is a computation
over the pipeline, not a reading of the store:
:func:`pipeline.study.crossover.crossover_by_root`. Both return a
:class:`~pipeline.study.crossover.Crossover` (reached here through the store's API,
:mod:`pipeline.io.results`).

Which energy (``measure``): ``"horizon"``, the energy over the simulated horizon
(totals ``energy_end_J``; the thesis' figure), or ``"transient"``, the exact
whole-transient energy (totals ``energy_total_J``; NaN for unstable or saturating
loops). See :data:`MEASURE_COLUMNS`.
"""

from __future__ import annotations

import logging

import numpy as np
import pandas as pd

from pipeline.io.results import MEASURE_COLUMNS, Crossover

log = logging.getLogger(__name__)


def crossover_from_sweep(
    frame: pd.DataFrame,
    *,
    parameter: str = "zeta",
    value: str = "force",
    measure: str | None = None,
) -> Crossover:
    """First sign change of ``frame[value]`` along ``frame[parameter]``, interpolated.

    Parameters
    ----------
    frame : pandas.DataFrame
        One row per parameter value, e.g. from :func:`analysis.frames.sweep_frame`,
        shape (K, ...), K >= 2.
    parameter : str
        Column of the parameter, e.g. ``zeta`` [-].
    value : str
        Column of the energy that changes sign [J] (``sweep_frame`` names it after
        the primitive, e.g. ``force``).
    measure : str, optional
        Label for the result (default: the column ``sweep_frame`` read,
        ``frame.attrs["value"]``, mapped back to ``horizon``/``transient``).

    Returns
    -------
    Crossover
        ``method="sweep_interpolation"``; ``lower``/``upper`` are the bracketing
        sweep points (equal, when a sweep point is exactly zero).

    Raises
    ------
    ValueError
        If fewer than two finite points, or the values never change sign.
    """
    for col in (parameter, value):
        if col not in frame.columns:
            raise KeyError(f"sweep frame has no column {col!r}; columns: {', '.join(map(str, frame.columns))}")
    data = frame[[parameter, value]].astype(float)
    data = data[np.isfinite(data[parameter]) & np.isfinite(data[value])].sort_values(parameter)
    if len(data) < 2:
        raise ValueError(f"need at least two finite sweep points of {value!r} to find a crossover")
    params = data[parameter].to_numpy()
    values = data[value].to_numpy()
    if measure is None:
        column = frame.attrs.get("value", value)
        measure = {v: k for k, v in MEASURE_COLUMNS.items()}.get(column, column)
    signs = np.sign(values)
    nonzero = np.nonzero(signs)[0]
    if nonzero.size == 0:
        raise ValueError(f"{value!r} is zero at every sweep point; no sign change to find")
    changes = [k for k in range(nonzero.size - 1) if signs[nonzero[k]] != signs[nonzero[k + 1]]]
    if not changes:
        raise ValueError(
            f"{value!r} does not change sign over {parameter} = {params[0]:g} .. {params[-1]:g} "
            f"(from {values[0]:.4g} to {values[-1]:.4g}); widen the sweep"
        )
    if len(changes) > 1:
        log.warning("%s changes sign %d times along %s; reporting the first", value, len(changes), parameter)
    i, j = int(nonzero[changes[0]]), int(nonzero[changes[0] + 1])
    if j > i + 1:
        # A sweep point lands exactly on the zero: that point is the crossover.
        k = i + 1
        estimate, lower, upper, v_lo, v_hi = params[k], params[k], params[k], 0.0, 0.0
    else:
        lower, upper, v_lo, v_hi = params[i], params[j], values[i], values[j]
        estimate = lower + (upper - lower) * (-v_lo) / (v_hi - v_lo)
    return Crossover(
        parameter=parameter,
        primitive=value,
        measure=str(measure),
        method="sweep_interpolation",
        estimate=float(estimate),
        lower=float(lower),
        upper=float(upper),
        value_lower=float(v_lo),
        value_upper=float(v_hi),
        direction="rising" if values[j] > values[i] else "falling",
        evaluations=int(len(data)),
    )


__all__ = ["Crossover", "MEASURE_COLUMNS", "crossover_from_sweep"]
