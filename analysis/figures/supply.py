"""Figures of runs made with ``supply.enabled``: a source with a buffer beside it."""

from __future__ import annotations

from pathlib import Path
from typing import TYPE_CHECKING, Callable, Sequence

import numpy as np
import pandas as pd

from analysis import plots
from analysis.figures.choice import describe_run, opamp_model
from analysis.figures.registry import MissingRunError, register_figure
from analysis.loaders import load_runs, load_supply, load_supply_trace

if TYPE_CHECKING:
    from matplotlib.figure import Figure


def _has_supply(run: pd.Series) -> bool:
    return bool(run.get("supply.enabled")) is True


def _draw_supply(*, root: Path, experiments: Sequence[str], primitive: str | None, what: str,
                 predicate: Callable[[pd.Series], bool] | None = None, hint: str) -> "Figure":
    """A run's source with its buffer (docs/studies.md "Supply analysis"): the latest run of
    ``experiments`` made with ``supply.enabled``."""
    # Only a run of these experiments made with the analysis (pick_run's predicate is a
    # fallback to any run, which would draw another experiment's run).
    runs = load_runs(root)
    runs = runs[runs["experiment"].isin(list(experiments))]
    runs = runs[[_has_supply(r) and (predicate is None or predicate(r)) for _, r in runs.iterrows()]]
    if runs.empty:
        raise MissingRunError(hint)
    run = runs.sort_values("created_utc").iloc[-1]
    summary = load_supply(root, run_ids=[run["run_id"]])
    if primitive:
        summary = summary[summary["primitive"] == primitive]
    if summary.empty:
        raise MissingRunError(hint)
    row = summary.iloc[0]
    trace = load_supply_trace(root, run_ids=[run["run_id"]], primitives=[row["primitive"]])
    capacity = row["capacity_J"]
    buffer = "an unbounded buffer" if not np.isfinite(capacity) else f"a buffer of {plots.format_quantity(capacity, unit='J')}"
    caption = (f"{describe_run(run)}. {row['primitive']}: external energy "
               f"{plots.format_quantity(row['external_energy_no_buffer_J'], unit='J')} without a buffer, "
               f"{plots.format_quantity(row['external_energy_J'], unit='J')} with {buffer} "
               f"(round trip {100 * row['efficiency']:.0f} %): saves "
               f"{plots.format_quantity(row['saved_energy_J'], unit='J')}; the smallest buffer that saves all it can "
               f"holds {plots.format_quantity(row['min_buffer_J'], unit='J')}. Peak external power "
               f"{plots.format_quantity(row['peak_power_no_buffer_W'], unit='W')} without, "
               f"{plots.format_quantity(row['peak_external_power_W'], unit='W')} with the buffer (exact between samples).")
    return plots.plot_supply(trace=trace, summary=row.to_dict(), title=f"Supply with a buffer: {what}",
                             caption=caption)


def _supply_hint(args: str) -> str:
    return f"run `python -m pipeline {args}` first"


@register_figure("supply_fig4_1", title="SMD Fig. 4.1 case: the force source with a buffer beside it")
def draw_supply_fig4_1(*, root: Path) -> "Figure":
    """Fig. 4.1's run with ``supply.enabled``: how much a buffer saves."""
    return _draw_supply(root=root, experiments=("fig4_1",), primitive="force", what="SMD, Fig. 4.1 case",
                        hint=_supply_hint("+experiment=fig4_1 supply.enabled=true supply.efficiency=0.81"))


@register_figure("supply_fig4_4", title="SMD Fig. 4.4 case: the force source with a buffer beside it")
def draw_supply_fig4_4(*, root: Path) -> "Figure":
    """Fig. 4.4's run with ``supply.enabled``."""
    return _draw_supply(root=root, experiments=("fig4_4",), primitive="force", what="SMD, Fig. 4.4 case",
                        hint=_supply_hint("+experiment=fig4_4 supply.enabled=true supply.efficiency=0.81"))


@register_figure("supply_bpe_variable_source",
                 title="BPE closed loop, variable-source op-amp: its internal source with a buffer")
def draw_supply_bpe_variable_source(*, root: Path) -> "Figure":
    """The ``supply_bpe`` run with the variable-source op-amp model."""
    return _draw_supply(root=root, experiments=("supply_bpe",), primitive="opamp_source",
                        what="BPE, variable-source op-amp (N = -5)",
                        predicate=lambda r: opamp_model(r) in (None, "variable_source"),
                        hint=_supply_hint("+experiment=supply_bpe system/opamp=variable_source"))


@register_figure("supply_bpe_constant_source",
                 title="BPE closed loop, constant-source op-amp: its rails with a buffer")
def draw_supply_bpe_constant_source(*, root: Path) -> "Figure":
    """The ``supply_bpe`` run with the constant-source op-amp model (its rails)."""
    return _draw_supply(root=root, experiments=("supply_bpe",), primitive="opamp_rails",
                        what="BPE, constant-source op-amp rails (N = -5)",
                        predicate=lambda r: opamp_model(r) == "constant_source",
                        hint=_supply_hint("+experiment=supply_bpe system/opamp=constant_source"))
