"""Figures of one run: its shares and balance, its panels (drawn for every experiment)."""

from __future__ import annotations

from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from analysis import plots
from analysis.figures.choice import describe_run, format_w0
from analysis.figures.registry import MissingRunError, register_run_figure
from analysis.frames import ROUNDING_RTOL, energy_budget, energy_shares
from analysis.loaders import load_ledger, load_runs, load_totals

if TYPE_CHECKING:
    from matplotlib.figure import Figure


def _the_run(root: Path, run_id: str):
    """The runs row of ``run_id`` and the name its figures give it (its experiment, else
    its system); MissingRunError when the store has no such completed run."""
    runs = load_runs(root, run_ids=[run_id])
    if runs.empty:
        raise MissingRunError(f"no completed run {run_id} in {root}")
    run = runs.iloc[0]
    return run, (run["experiment"] if isinstance(run.get("experiment"), str) else run["system"])


@register_run_figure("shares")
def draw_run_shares(*, root: Path, run_id: str) -> "Figure":
    """Energy shares and balance of one run (:func:`analysis.plots.plot_energy_shares`)."""
    run, name = _the_run(root, run_id)
    totals = load_totals(root, run_ids=[run_id])
    shares = energy_shares(totals, measure="horizon")
    transient = energy_shares(totals, measure="transient")
    # Aggregates without a whole-transient total (NaN) just get no marker.
    has_transient = bool(np.isfinite(transient["share"].astype(float)).any())
    return plots.plot_energy_shares(
        shares=shares, budget=energy_budget(shares), transient=transient if has_transient else None,
        initial_energy=float(run["initial_energy_J"]),
        title=f"Where the initial energy went: {name}, {format_w0(run)} over {run['horizon_s']:g} s",
        caption=describe_run(run) + f" \u00b7 |energy| < {ROUNDING_RTOL:g} W(0) is rounding, drawn as 0",
    )


@register_run_figure("panels")
def draw_run_panels(*, root: Path, run_id: str) -> "Figure":
    """Power and energy of every primitive of one run (:func:`analysis.plots.plot_primitive_panels`)."""
    run, name = _the_run(root, run_id)
    ledger = load_ledger(root, run_ids=[run_id])
    return plots.plot_primitive_panels(ledger=ledger, title=f"Power and energy of every primitive: {name}",
                                       caption=describe_run(run))
