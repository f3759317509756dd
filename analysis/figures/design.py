"""Figures of design studies: trade-off fronts."""

from __future__ import annotations

from pathlib import Path
from typing import TYPE_CHECKING

from analysis import plots
from analysis.figures.choice import experiment_hint
from analysis.figures.registry import MissingRunError, register_figure
from analysis.loaders import load_front, load_runs

if TYPE_CHECKING:
    from matplotlib.figure import Figure


def _draw_front(*, root: Path, experiment: str, what: str, parameter_label: str) -> "Figure":
    """The newest front of ``experiment`` (its runs' sweep)."""
    runs = load_runs(root, columns=["run_id", "experiment", "sweep_id", "created_utc"])
    runs = runs[runs["experiment"] == experiment]
    if runs.empty:
        raise MissingRunError(experiment_hint((experiment,)))
    front_id = runs.sort_values("created_utc").iloc[-1]["sweep_id"]
    front = load_front(root, front_id=front_id)
    if front.empty:
        raise MissingRunError(experiment_hint((experiment,)))
    ref = front[front["reference"]]
    placed = ""
    if not ref.empty:
        r = ref.iloc[0]
        placed = (f" The thesis' design: {r['objective_x']} {r['x_value']:.4g}, {r['objective_y']} "
                  f"{plots.format_quantity(r['y_value'], unit='J')}, "
                  f"{'on' if r['pareto'] else 'off'} the front.")
    caption = (f"Front {front_id}: {len(front)} candidates of {', '.join(front['parameters'].iloc[0])}, "
               f"{int(front['pareto'].sum())} Pareto-optimal (both minimised).{placed}")
    return plots.plot_front(front=front, title=f"Trade-off front: {what}", x_label="1 % energy settling time",
                            y_label="external supply energy (gross supplied)", parameter_label=parameter_label,
                            caption=caption)


@register_figure("front_smd_lqr", title="SMD dlqr family: settling time against external supply energy")
def draw_front_smd_lqr(*, root: Path) -> "Figure":
    """The newest ``front_smd_lqr`` front."""
    return _draw_front(root=root, experiment="front_smd_lqr", what="SMD dlqr (Q = I), R from 0.01 to 100",
                       parameter_label="R [1/N^2]")


@register_figure("front_bpe", title="BPE turns ratio N: settling time against the op-amp's external energy")
def draw_front_bpe(*, root: Path) -> "Figure":
    """The newest ``front_bpe`` front."""
    return _draw_front(root=root, experiment="front_bpe", what="BPE turns ratio N from -40 to -1",
                       parameter_label="turns ratio N [-]")
