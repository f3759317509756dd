"""The thesis' figures, regenerated from runs already in the store.

``python -m analysis.figures [--store outputs/store] [--out outputs/figures]`` draws
every figure in :data:`FIGURES` whose runs exist and writes ``<out>/<name>.png``; for
a figure whose run is missing it says which experiment makes it and skips it. It
exits with status 1 when nothing could be drawn or a figure failed with an error
(a bug; the other figures are still written), 0 otherwise. It never simulates nor
builds a model: every figure reads the store, the model figures too (root loci
``fig4_7``/``fig4_8`` and mode shapes ``figB_1``: the ``root_locus``,
``open_loop_poles`` and ``mode_shapes`` stage tables every BPE run writes).

Which run a figure shows: the latest run (``created_utc``) whose ``experiment``
column names the figure (preferring runs outside a sweep), else the latest run that
fits the figure's description (e.g. an open-loop BPE run). Figs. 4.10, 4.12, 4.13 and
4.14 are one study under four names (:data:`SECTION_4_2_EXPERIMENTS`): the four read
one run, the latest of that study. ``fig4_3`` shows the latest sweep whose runs vary
``zeta``; the model figures the latest BPE run (closed loop for the root loci) with the
thesis' model (:data:`THESIS_MODEL`), such as the default study. Every figure names
its run id(s) in its caption, and each run's actual initial state (``x0``).

The sweep studies each have a figure of the whole sweep (:data:`SWEEP_STUDY_FIGURES`):
``n_sweep`` (the BPE loop across the turns ratio N, with its stability limits),
``place_vs_lqr`` (designs x damping ratio x initial condition), ``ic_sweep`` and
``ic_sweep_bpe`` (a source's share over the initial conditions, with its bounds over
every initial state from the allocation table). They read the newest sweep of their
experiment, else the newest sweep over their parameter.

Besides, two figures are drawn for each experiment in the store: for the latest run
of an experiment with single runs (and for the newest run, ``<kind>_latest``, when no
experiment names it, or for the runs named with ``--run``, ``<kind>_<run_id>``)
``shares_<name>``, each primitive's share of the initial energy and the balance, and
``panels_<name>``, power and energy of every primitive in small multiples
(:data:`RUN_FIGURES`); for an experiment that is a sweep the same two over all of its
points (:data:`SWEEP_FIGURES`): a heat map of every primitive's share at every point,
and panels with one line per point. Energies below ``ROUNDING_RTOL`` (1e-12) of a
run's initial energy are rounding and drawn as 0.

To add a figure, decorate a function ``draw(*, root) -> Figure`` with
:func:`register_figure`; raise :class:`MissingRunError` with a hint when its run is
not in the store.
"""

from __future__ import annotations

import argparse
import json
import logging
import math
import os
import sys
import uuid
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Callable, Sequence

import numpy as np
import pandas as pd

from analysis import plots
from analysis.crossover import crossover_from_sweep
from analysis.frames import (ROUNDING_RTOL, energy_budget, energy_shares, order_primitives, pivot_ledger,
                             primitive_kinds, resample_quadratic, share_bounds, sweep_frame)
from analysis.loaders import (load_energy_allocation, load_front, load_ledger, load_mean_power, load_mode_shapes,
                              load_open_loop_poles, load_root_locus, load_runs, load_states, load_supply,
                              load_supply_trace, load_totals)
from analysis.selection import (latest_experiment_sweep, read_config, read_config_value, read_poles,
                                select_latest_run, select_latest_sweep, sweep_members, swept_parameters, x0_key)
from pipeline.io.schema import DEFAULT_STORE_ROOT, StoreError

if TYPE_CHECKING:
    from matplotlib.figure import Figure

log = logging.getLogger(__name__)

DEFAULT_STORE = Path(DEFAULT_STORE_ROOT)
DEFAULT_OUT = Path("outputs/figures")

#: Rating of the thesis' 741 op-amp [W] (section 4.2, Franco 1988), used when a run's

#: Experiments whose runs the BPE figures can be drawn from, in order of preference.
BPE_OPEN_LOOP_EXPERIMENTS = ("fig4_5", "fig4_6", "fig4_9")
BPE_CLOSED_LOOP_EXPERIMENTS = ("fig4_10", "fig4_11", "fig4_12", "fig4_13", "fig4_14")
BPE_CONSTANT_SOURCE_EXPERIMENTS = ("fig4_15",)

#: Primitive names that may carry the constant-source ("black box", Fig. 3.5) op-amp
#: power when a run evaluates both op-amp models; the first present is used.
CONSTANT_SOURCE_PRIMITIVES = ("opamp_constant_source", "opamp_black_box")

#: The sweep that makes Fig. 4.3 (31 damping ratios, 0 to 1.5).
FIG4_3_COMMAND = "python -m pipeline -m +experiment=zeta_sweep"


class MissingRunError(LookupError):
    """The store has no run a figure needs; the message says how to make one."""


@dataclass(frozen=True)
class FigureSpec:
    """One entry of the figure registry.

    Parameters
    ----------
    name : str
        File stem, e.g. ``fig4_1``.
    title : str
        What the figure shows (for ``--list``).
    draw : callable
        ``draw(*, root: Path) -> matplotlib.figure.Figure``; raises
        :class:`MissingRunError` when its run is not in the store.
    """

    name: str
    title: str
    draw: Callable[..., "Figure"]


#: name -> figure; filled by :func:`register_figure`.
FIGURES: dict[str, FigureSpec] = {}


def register_figure(name: str, *, title: str) -> Callable:
    """Decorator adding ``draw(*, root) -> Figure`` to :data:`FIGURES` as ``name``."""

    def wrap(func: Callable) -> Callable:
        FIGURES[name] = FigureSpec(name=name, title=title, draw=func)
        return func

    return wrap


# --------------------------------------------------------------------- run choice
def experiment_hint(experiments: Sequence[str]) -> str:
    """How to make a run of the first of ``experiments`` (every experiment a figure
    names has its ``conf/experiment/<name>.yaml``: tests/test_analysis_figures.py)."""
    return f"run `python -m pipeline +experiment={experiments[0]}` first"


def pick_run(
    root: Path,
    *,
    experiments: Sequence[str],
    predicate: Callable[[pd.Series], bool] | None = None,
    hint: str | None = None,
) -> pd.Series:
    """The runs row a figure is drawn from (see the module docstring).

    Raises
    ------
    MissingRunError
        With ``hint`` (default: :func:`experiment_hint`).
    """
    runs = load_runs(root)
    row = select_latest_run(runs, experiments=experiments, predicate=predicate)
    if row is None:
        raise MissingRunError(hint or experiment_hint(experiments))
    return row


def describe_run(run: pd.Series) -> str:
    """One line naming a run and its settings, for captions (the actual x0, not the
    name of the ``ic`` option it started from: a sweep over ``ic.x0`` keeps the name)."""
    parts = [f"run {run['run_id']}"]
    if isinstance(run.get("experiment"), str):
        parts.append(f"experiment {run['experiment']}")
    parts.append(f"{run['system']}, controller {run['controller']}")
    x0 = format_x0(run)
    if x0:
        parts.append(x0)
    zeta = run.get("zeta")
    if zeta is not None and not (isinstance(zeta, float) and math.isnan(zeta)):
        parts.append(f"\u03b6 = {zeta:g}")
    ratio = run.get("n_ratio")
    if ratio is not None and not (isinstance(ratio, float) and math.isnan(ratio)):
        parts.append(f"N = {ratio:g}")
    if isinstance(run.get("opamp_model"), str):
        parts.append(f"op-amp {run['opamp_model']}")
    parts.append(f"{int(run['samples'])} samples over {run['horizon_s']:g} s")
    if run.get("status") != "ok":
        parts.append(f"status {run.get('status')}")
    return " \u00b7 ".join(parts)


def _state_symbols(run: pd.Series, size: int) -> list[tuple[str, str]] | None:
    """(symbol, SI unit) of each entry of a run's plant state, when its system is known."""
    system = run.get("system")
    if system == "smd" and size == 2:
        return [("x", "m"), ("v", "m/s")]
    if system == "chain" and size % 2 == 0:
        half = size // 2
        return [(f"x{i + 1}", "m") for i in range(half)] + [(f"v{i + 1}", "m/s") for i in range(half)]
    modes = run.get("n_modes")
    if system == "bpe" and modes is not None and np.isfinite(modes) and 2 * int(modes) <= size:
        m = int(modes)
        return ([(f"q{i + 1}", "m") for i in range(m)] + [(f"q\u0307{i + 1}", "m/s") for i in range(m)]
                + [(f"v{i + 1}", "V") for i in range(size - 2 * m)])
    return None


def format_x0(run: pd.Series, *, prefix: bool = True, rest: bool = True) -> str:
    """The initial state a run started from, from its ``x0`` column.

    Parameters
    ----------
    run : pandas.Series
        One row of the runs table.
    prefix : bool
        Start with ``x0 = `` / ``x0: ``.
    rest : bool
        Say ``(other states 0)`` when entries were left out.

    Returns
    -------
    str
        ``x0 = (0.1 m, 0 m/s)`` for the SMD; for a larger state its non-zero entries,
        ``x0: q1 = 12.5 mm (other states 0)`` (BPE: modal displacements q, velocities
        q\u0307, voltages v; chain: positions x, velocities v); ``""`` without an x0.
    """
    x0 = run.get("x0")
    if x0 is None or (isinstance(x0, float) and math.isnan(x0)):
        return ""
    values = np.ravel(np.asarray(x0, dtype=float))
    if values.size == 0:
        return ""
    symbols = _state_symbols(run, values.size)
    if symbols is None:
        return ("x0 = " if prefix else "") + f"({x0_key(values)})"
    if values.size == 2:
        text = ", ".join(f"{v:g} {unit}" for v, (_, unit) in zip(values, symbols))
        return ("x0 = " if prefix else "") + f"({text})"
    shown = [f"{sym} = {plots.format_quantity(float(v), unit=unit)}" for v, (sym, unit) in zip(values, symbols) if v]
    if not shown:
        return ("x0 = " if prefix else "") + "0"
    note = " (other states 0)" if rest and len(shown) < values.size else ""
    return ("x0: " if prefix else "") + ", ".join(shown) + note


#: Suffix of a state name -> its unit, for axis labels (``position_m`` -> ``position [m]``).
_STATE_UNITS = (("_m_per_s", "m/s"), ("_V", "V"), ("_m", "m"))


def state_label(name: str) -> str:
    """An axis label for a state name of the store (``modal_velocity_1_m_per_s`` ->
    ``modal velocity 1 [m/s]``)."""
    for suffix, unit in _STATE_UNITS:
        if name.endswith(suffix):
            return f"{name[:-len(suffix)].replace('_', ' ')} [{unit}]"
    return name.replace("_", " ")


def _x0_text(run: pd.Series) -> str:
    text = format_x0(run)
    return f" from {text}" if run.get("system") == "smd" and text else ""


def _is_bpe(run: pd.Series, *, loop: str) -> bool:
    if run.get("system") != "bpe":
        return False
    return read_config_value(run, "system.loop", "closed") == loop


def _opamp_model(run: pd.Series) -> str | None:
    model = run.get("opamp_model")
    if isinstance(model, str):
        return model
    return read_config_value(run, "system.opamp.model")


# --------------------------------------------------------------------- SMD figures
def _draw_smd_power_energy(*, root: Path, experiment: str, figure: str, what: str) -> "Figure":
    run = pick_run(root, experiments=(experiment,))
    ledger = load_ledger(root, run_ids=[run["run_id"]])
    kinds = primitive_kinds(ledger)
    shown = [p for p in order_primitives(ledger) if kinds[p] in ("dissipator", "source")]
    sources = [p for p in shown if kinds[p] == "source"]
    return plots.plot_power_energy(
        ledger=ledger,
        primitives=shown,
        title=f"Thesis Fig. {figure}: {what}{_x0_text(run)}",
        caption=describe_run(run),
        annotate_sign_change=sources,
    )


@register_figure("fig4_1", title="SMD power and energy of damper and source, zeta = 0.15, x0 = (0.1, 0)")
def draw_fig4_1(*, root: Path) -> "Figure":
    """Thesis Fig. 4.1 from the latest ``fig4_1`` run."""
    return _draw_smd_power_energy(root=root, experiment="fig4_1", figure="4.1",
                                  what="SMD power and energy under dlqr")


# --------------------------------------------------------------------- supply (issue 17)
#: Figures of runs made with ``supply.enabled`` and of design fronts: a default store
#: has none, so they are skipped with the command that makes their runs
#: (tests/test_supply.py and tests/test_design.py draw them).
SUPPLY_AND_DESIGN_FIGURES = ("supply_fig4_1", "supply_fig4_4", "supply_bpe_variable_source",
                             "supply_bpe_constant_source", "front_smd_lqr", "front_bpe")


def _has_supply(run: pd.Series) -> bool:
    return bool(run.get("supply.enabled")) is True


def _draw_supply(*, root: Path, experiments: Sequence[str], primitive: str | None, what: str,
                 predicate: Callable[[pd.Series], bool] | None = None, hint: str) -> "Figure":
    """A run's source with its buffer (README "Supply analysis"): the latest run of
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
                        predicate=lambda r: _opamp_model(r) in (None, "variable_source"),
                        hint=_supply_hint("+experiment=supply_bpe system/opamp=variable_source"))


@register_figure("supply_bpe_constant_source",
                 title="BPE closed loop, constant-source op-amp: its rails with a buffer")
def draw_supply_bpe_constant_source(*, root: Path) -> "Figure":
    """The ``supply_bpe`` run with the constant-source op-amp model (its rails)."""
    return _draw_supply(root=root, experiments=("supply_bpe",), primitive="opamp_rails",
                        what="BPE, constant-source op-amp rails (N = -5)",
                        predicate=lambda r: _opamp_model(r) == "constant_source",
                        hint=_supply_hint("+experiment=supply_bpe system/opamp=constant_source"))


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


@register_figure("fig4_2", title="SMD power and energy without damping (zeta = 0)")
def draw_fig4_2(*, root: Path) -> "Figure":
    """Thesis Fig. 4.2 from the latest ``fig4_2`` run."""
    return _draw_smd_power_energy(root=root, experiment="fig4_2", figure="4.2",
                                  what="SMD power and energy with no damping")


@register_figure("fig4_3", title="SMD energy of damper and source against damping ratio, crossover marked")
def draw_fig4_3(*, root: Path) -> "Figure":
    """Thesis Fig. 4.3 from the latest SMD sweep over ``zeta`` (energies over 0-4 s)."""
    runs = load_runs(root, system="smd")
    sweep = select_latest_sweep(runs, parameter="zeta", system="smd", prefer_experiment="zeta_sweep")
    if sweep is None:
        raise MissingRunError(f"no SMD sweep over zeta in the store; run `{FIG4_3_COMMAND}` first")
    members = runs[runs["sweep_id"] == sweep]
    totals = load_totals(root, run_ids=members["run_id"])
    kinds = primitive_kinds(totals)
    shown = [p for p in order_primitives(totals) if kinds[p] in ("dissipator", "source")]
    sources = [p for p in shown if kinds[p] == "source"]
    if not sources:
        raise MissingRunError(f"sweep {sweep} has no source primitive to find a crossover of")
    source = sources[0]
    horizon = sweep_frame(members, totals, parameter="zeta", primitive=shown, value="energy_end_J")
    transient = sweep_frame(members, totals, parameter="zeta", primitive=shown, value="energy_total_J")
    try:
        cross = crossover_from_sweep(horizon, parameter="zeta", value=source)
    except ValueError as exc:
        log.warning("fig4_3: %s", exc)
        cross = None
    w0 = members["initial_energy_J"].unique()
    first = members.iloc[0]
    caption = (f"sweep {sweep}: {len(horizon)} runs ({members['run_id'].iloc[0]} .. {members['run_id'].iloc[-1]}), "
               f"\u03b6 = {horizon['zeta'].min():g} .. {horizon['zeta'].max():g} \u00b7 {first['system']}, "
               f"controller {first['controller']}, {format_x0(first)} \u00b7 {int(first['samples'])} samples over "
               f"{first['horizon_s']:g} s")
    if cross is not None:
        caption += (f" \u00b7 crossover between sweep points \u03b6 = {cross.lower:g} and {cross.upper:g} "
                    "(the thesis: about 0.7)")
    return plots.plot_sweep(
        frame=horizon,
        parameter="zeta",
        primitives=shown,
        title=f"Thesis Fig. 4.3: SMD energy against damping ratio (over {first['horizon_s']:g} s)",
        caption=caption,
        parameter_label="damping ratio \u03b6 [-]",
        parameter_symbol="\u03b6",
        crossover=cross,
        transient=transient,
        initial_energy=float(w0[0]) if len(w0) == 1 else None,
        regions=(f"{source} absorbs net energy", f"{source} adds net energy"),
    )


@register_figure("fig4_4", title="SMD power and energy from x0 = (-1, -0.5)")
def draw_fig4_4(*, root: Path) -> "Figure":
    """Thesis Fig. 4.4 from the latest ``fig4_4`` run."""
    return _draw_smd_power_energy(root=root, experiment="fig4_4", figure="4.4",
                                  what="SMD power and energy under dlqr")


# --------------------------------------------------------------------- BPE figures
def _open_loop_run(root: Path, name: str) -> pd.Series:
    order = (name, *[e for e in BPE_OPEN_LOOP_EXPERIMENTS if e != name])
    return pick_run(root, experiments=order, predicate=lambda r: _is_bpe(r, loop="open"),
                    hint=experiment_hint(order) + " (an open-loop BPE run, system.loop=open)")


def _closed_loop_run(root: Path, name: str) -> pd.Series:
    order = (name, *[e for e in BPE_CLOSED_LOOP_EXPERIMENTS if e != name])
    return pick_run(
        root, experiments=order,
        predicate=lambda r: _is_bpe(r, loop="closed") and _opamp_model(r) in (None, "variable_source"),
        hint=experiment_hint(order) + " (a closed-loop BPE run)",
    )


@register_figure("fig4_5", title="Open-loop BPE: energy dissipated by beam damping and stored energy")
def draw_fig4_5(*, root: Path) -> "Figure":
    """Thesis Fig. 4.5: energy transfer in the open-loop BPE system."""
    run = _open_loop_run(root, "fig4_5")
    ledger = load_ledger(root, run_ids=[run["run_id"]])
    return plots.plot_energy_balance(ledger=ledger, title="Thesis Fig. 4.5: energy transfer in the open-loop BPE system",
                                     caption=describe_run(run))


#: Largest misfit at the samples (relative to the peak) with which a resampled power
#: counts as exact (:func:`analysis.frames.resample_quadratic`).
DENSE_FIT_RTOL = 1e-9

#: Points per period of the fastest component in a densely resampled zoom.
DENSE_POINTS_PER_PERIOD = 24


def dense_zoom(run: pd.Series, power: pd.Series, *, zoom_s: float) -> tuple[tuple[np.ndarray, np.ndarray] | None, str]:
    """A run's power between its samples over ``[0, zoom_s]``, and a sentence saying how.

    The loop's closed-loop poles (the runs row's ``design_json``) give the exponents of
    every power (:func:`analysis.frames.resample_quadratic`): the stored samples fix
    the coefficients, so the zoom is the exact response, not a new simulation.

    Parameters
    ----------
    run : pandas.Series
        The runs row.
    power : pandas.Series
        Its power at the samples [W], indexed by ``time_s`` [s].
    zoom_s : float
        Window from ``t = 0`` [s].

    Returns
    -------
    dense : (ndarray, ndarray) or None
        ``(times [s], power [W])``, or None when the samples are all there is.
    note : str
        For the caption: how the zoom was drawn, or why only from the samples.
    """
    t = power.index.to_numpy()
    step = float(t[1] - t[0])
    nyquist = 0.5 / step
    poles = read_poles(run)
    if poles.size == 0 or bool(run.get("sampled_loop")):
        why = "the run names no closed-loop poles" if poles.size == 0 else "the loop is sampled (a held input)"
        return None, (f"the zoom shows the {t.size} samples only ({why}, so its power between samples is not a "
                      f"known sum of exponentials); components above {nyquist:.4g} Hz are aliased")
    slow = poles[poles.real * step > -30.0]
    fastest = float(2 * np.abs(slow.imag).max() / (2 * np.pi)) if slow.size else 0.0
    count = max(2001, int(zoom_s * fastest * DENSE_POINTS_PER_PERIOD) + 1)
    times = np.linspace(t[0], t[0] + zoom_s, count)
    values, residual = resample_quadratic(time_s=t, values=power.to_numpy(), poles=poles, times=times)
    if not residual <= DENSE_FIT_RTOL:
        return None, (f"the zoom shows the {t.size} samples only: the power is not a sum of exponentials of the "
                      f"run's poles to {DENSE_FIT_RTOL:g} (misfit {residual:.2g} of its peak), so it cannot be "
                      f"resampled exactly; components above {nyquist:.4g} Hz are aliased")
    return (times, values), (
        f"the zoom is the exact power at {count} points, from the stored run alone (no new simulation): the power "
        f"of a linear loop is a sum of exponentials at the pairwise sums of its {poles.size} closed-loop poles "
        f"(design_json), fitted to the {t.size} stored samples (misfit {residual:.1g} of its peak); its fastest "
        f"component, {fastest:.4g} Hz (twice the highest mode), lies above the samples' Nyquist rate of "
        f"{nyquist:.4g} Hz, where the samples alone alias it (dots)")


@register_figure("fig4_6", title="Open-loop BPE: power into beam damping (with an exact, dense zoom)")
def draw_fig4_6(*, root: Path) -> "Figure":
    """Thesis Fig. 4.6: power flow in the open-loop BPE system; the zoom resampled
    between the samples (:func:`dense_zoom`)."""
    run = _open_loop_run(root, "fig4_6")
    ledger = load_ledger(root, run_ids=[run["run_id"]])
    power = pivot_ledger(ledger, value="power_W", primitives=["beam_damping"])["beam_damping"]
    zoom_s = min(0.25, float(power.index[-1]))
    dense, note = dense_zoom(run, power, zoom_s=zoom_s)
    return plots.plot_power_zoom(ledger=ledger, primitive="beam_damping", zoom_s=zoom_s, dense=dense,
                                 detail_s=min(0.03, zoom_s),
                                 title="Thesis Fig. 4.6: power flow into beam damping, open-loop BPE system",
                                 caption=f"{describe_run(run)} \u00b7 {note}")


def _settling(run: pd.Series, states: pd.DataFrame, channel: str) -> tuple[float, float, bool] | None:
    """5 % settling as BEAM2.M: the time of the last sample with r1 >= 0.05 r1(0)."""
    series = states[states["channel"].astype(str) == channel].sort_values("time_s")
    values = series["value"].to_numpy()
    times = series["time_s"].to_numpy()
    if values.size < 3 or values[0] == 0:
        return None
    stored = run.get("settling_time_5pct_s")
    above = np.nonzero(values >= 0.05 * values[0])[0]
    last = int(above[-1]) if above.size else 0
    settled = last < values.size - 2
    time_s = float(stored) if stored is not None and np.isfinite(stored) else float(times[last])
    return time_s, float(values[0]), settled


def _draw_modal(*, root: Path, run: pd.Series, title: str) -> "Figure":
    states = load_states(root, run_ids=[run["run_id"]])
    channels = [c for c in dict.fromkeys(states["channel"].astype(str)) if c.startswith("modal_displacement_")]
    if not channels:
        raise MissingRunError(f"run {run['run_id']} has no modal_displacement_* channels")
    labels = {c: f"mode {c.split('_')[2]}" for c in channels}
    return plots.plot_channels(states=states, channels=channels, title=title, caption=describe_run(run),
                               labels=labels, settling=_settling(run, states, channels[0]))


@register_figure("fig4_9", title="Open-loop BPE: modal displacements")
def draw_fig4_9(*, root: Path) -> "Figure":
    """Thesis Fig. 4.9: open-loop modal displacement response."""
    run = _open_loop_run(root, "fig4_9")
    return _draw_modal(root=root, run=run, title="Thesis Fig. 4.9: open-loop modal displacements of the piezostructure")


#: Figs. 4.10, 4.12, 4.13 and 4.14 plot one study: their experiments compose the same
#: configuration (the closed loop at N = -5 from section 4.2's initial condition), each
#: figure a different primitive of it.
SECTION_4_2_EXPERIMENTS = ("fig4_10", "fig4_12", "fig4_13", "fig4_14")

#: Configuration keys that do not change what a run computes.
_NOT_STUDY_KEYS = ("experiment", "store", "recording", "sweep_id")


def study_key(run: pd.Series) -> str:
    """A run's configuration without where it was written and under which name (two
    runs with equal keys are the same study)."""
    config = {k: v for k, v in read_config(run).items() if k not in _NOT_STUDY_KEYS}
    return json.dumps(config, sort_keys=True, default=str)


def _section_4_2_run(root: Path, name: str) -> tuple[pd.Series, str]:
    """The run Fig. ``name`` reads, and a caption note when the four figures share it.

    The figure's own run (:func:`_closed_loop_run`) is replaced by the latest single
    run of any of :data:`SECTION_4_2_EXPERIMENTS` that is the same study, so that the
    four figures show one run; a run made with other settings keeps its own figure.
    """
    own = _closed_loop_run(root, name)
    runs = load_runs(root, experiment=list(SECTION_4_2_EXPERIMENTS))
    runs = runs[runs["sweep_id"].isna()]
    key = study_key(own)
    same = runs[[study_key(row) == key for _, row in runs.iterrows()]]
    if same.empty or set(same["experiment"]) == {name}:
        # Only this figure's own runs are this study: nothing is shared.
        return own, ""
    chosen = same.iloc[-1]
    names = ", ".join(dict.fromkeys(same["experiment"]))
    return chosen, (f"Figs. 4.10, 4.12, 4.13 and 4.14 show one study (conf/experiment/fig4_10, fig4_12, fig4_13 "
                    f"and fig4_14.yaml compose the same configuration): all four read this run, the latest of "
                    f"that study in the store (runs under {names})")


def _with_note(caption: str, note: str) -> str:
    return f"{caption} \u00b7 {note}" if note else caption


@register_figure("fig4_10", title="Closed-loop BPE: stored energy and energy that left storage")
def draw_fig4_10(*, root: Path) -> "Figure":
    """Thesis Fig. 4.10: total energy transfer in the closed-loop BPE system."""
    run, note = _section_4_2_run(root, "fig4_10")
    ledger = load_ledger(root, run_ids=[run["run_id"]])
    return plots.plot_energy_balance(ledger=ledger,
                                     title="Thesis Fig. 4.10: total energy transfer in the closed-loop BPE system",
                                     caption=_with_note(describe_run(run), note))


@register_figure("fig4_11", title="Closed-loop BPE: modal displacements")
def draw_fig4_11(*, root: Path) -> "Figure":
    """Thesis Fig. 4.11: closed-loop modal displacement response."""
    run = _closed_loop_run(root, "fig4_11")
    return _draw_modal(root=root, run=run,
                       title="Thesis Fig. 4.11: closed-loop modal displacements of the piezostructure")


def _draw_bpe_primitive(*, root: Path, name: str, primitive: str, title: str,
                        time_limit: float | None = None, rating: bool = False, run: pd.Series | None = None) -> "Figure":
    note = ""
    if run is None:
        run, note = _section_4_2_run(root, name)
    ledger = load_ledger(root, run_ids=[run["run_id"]])
    if primitive not in set(ledger["primitive"].astype(str)):
        raise MissingRunError(f"run {run['run_id']} has no primitive {primitive!r}")
    limit = None
    if rating:
        # The rating the run was checked against, from its own configuration.
        value = read_config_value(run, "system.opamp.power_rating")
        limit = None if value is None else (float(value), f"op-amp rating {value:g} W")
    # W(t) would dwarf a single primitive's energy; the beam's figures show it.
    return plots.plot_power_energy(ledger=ledger, primitives=[primitive], title=title,
                                   caption=_with_note(describe_run(run), note),
                                   show_stored=False, time_limit=time_limit, power_limit=limit)


@register_figure("fig4_12", title="Closed-loop BPE: power and energy of the op-amp internal source")
def draw_fig4_12(*, root: Path) -> "Figure":
    """Thesis Fig. 4.12 (variable-source op-amp model, Fig. 3.4)."""
    return _draw_bpe_primitive(root=root, name="fig4_12", primitive="opamp_source",
                               title="Thesis Fig. 4.12: power and energy of the op-amp internal source")


@register_figure("fig4_13", title="Closed-loop BPE: power and energy of the op-amp output resistor")
def draw_fig4_13(*, root: Path) -> "Figure":
    """Thesis Fig. 4.13."""
    return _draw_bpe_primitive(root=root, name="fig4_13", primitive="output_resistor",
                               title="Thesis Fig. 4.13: power and energy of the op-amp output resistor")


@register_figure("fig4_14", title="Closed-loop BPE: total op-amp power (variable-source model), first 2 s")
def draw_fig4_14(*, root: Path) -> "Figure":
    """Thesis Fig. 4.14: R_o + R_i - source power over the first two seconds."""
    return _draw_bpe_primitive(root=root, name="fig4_14", primitive="opamp", time_limit=2.0, rating=True,
                               title="Thesis Fig. 4.14: total op-amp power, variable-source model (Fig. 3.4)")


@register_figure("fig4_15", title="Closed-loop BPE: total op-amp power (constant-source model), first 2 s")
def draw_fig4_15(*, root: Path) -> "Figure":
    """Thesis Fig. 4.15: op-amp power of the constant-source ("black box") model."""
    runs = load_runs(root, system="bpe")
    run = select_latest_run(runs, experiments=BPE_CONSTANT_SOURCE_EXPERIMENTS,
                            predicate=lambda r: _is_bpe(r, loop="closed") and _opamp_model(r) == "constant_source")
    candidates = [] if run is None else [run]
    # A run evaluates both op-amp models when it carries the constant-source power as
    # a primitive of its own; the latest closed-loop run will do then.
    candidates += [runs.iloc[i] for i in range(len(runs) - 1, -1, -1) if _is_bpe(runs.iloc[i], loop="closed")]
    for row in candidates:
        names = set(load_totals(root, run_ids=[row["run_id"]], columns=["primitive"])["primitive"].astype(str))
        found = [p for p in CONSTANT_SOURCE_PRIMITIVES if p in names]
        if found:
            run, primitive = row, found[0]
            break
        if _opamp_model(row) == "constant_source" and "opamp" in names:
            run, primitive = row, "opamp"
            break
    else:
        raise MissingRunError(experiment_hint(BPE_CONSTANT_SOURCE_EXPERIMENTS)
                              + " (a closed-loop BPE run with the constant-source op-amp power)")
    return _draw_bpe_primitive(root=root, name="fig4_15", primitive=primitive, time_limit=2.0, rating=True, run=run,
                               title="Thesis Fig. 4.15: total op-amp power, constant-source model (Fig. 3.5)")


# --------------------------------------------------------------------- model figures
#: The thesis' model of Figs. 4.7, 4.8 and B.1 as the runs table shows it (BEAM1.M's
#: stiffness, four modes, 1 % modal damping); a run's other parameters are the
#: defaults unless it overrides them (:func:`_keeps_thesis_model`).
THESIS_MODEL = {"n_modes": 4, "stiffness_form": "thesis", "zeta": 0.01}

#: Overrides that leave the model of those figures alone: the turns ratio is the root
#: locus' own axis, and the op-amp model and the stage settings do not enter it.
MODEL_NEUTRAL_OVERRIDES = ("system.circuit.n_ratio", "system/opamp", "system.opamp.", "system.stages.")

#: The command whose run the model figures read (the default study is the thesis' loop).
MODEL_FIGURES_COMMAND = "python -m pipeline"


def _keeps_thesis_model(run: pd.Series) -> bool:
    """A single BPE run (not a sweep point) with :data:`THESIS_MODEL` and no override
    of the model's parameters."""
    if run.get("system") != "bpe" or isinstance(run.get("sweep_id"), str):
        return False
    for column, value in THESIS_MODEL.items():
        have = run.get(column)
        if have is None or (isinstance(value, float) and not math.isclose(float(have), value)) or (
                not isinstance(value, float) and have != value):
            return False
    for override in run.get("overrides") if run.get("overrides") is not None else ():
        key, _, value = str(override).lstrip("+~").partition("=")
        if key == "system" and value != "bpe":
            return False
        if key.startswith(("system.", "system/")) and not key.startswith(MODEL_NEUTRAL_OVERRIDES):
            return False
    return True


def _model_run(root: Path, *, closed: bool) -> pd.Series:
    """The latest BPE run with the thesis' model (closed loop only, when ``closed``)."""
    runs = load_runs(root, system="bpe")
    row = select_latest_run(
        runs, predicate=lambda r: _keeps_thesis_model(r) and (not closed or _is_bpe(r, loop="closed")))
    if row is None:
        loop = "a closed-loop BPE run" if closed else "a BPE run"
        raise MissingRunError(f"run `{MODEL_FIGURES_COMMAND}` first ({loop} with the thesis' model: "
                              f"{', '.join(f'{k} = {v}' for k, v in THESIS_MODEL.items())}, not in a sweep)")
    return row


def _stage_table(frame: pd.DataFrame, *, run: pd.Series, table: str) -> pd.DataFrame:
    if frame.empty:
        raise MissingRunError(f"run {run['run_id']} has no {table} table (stored before runs wrote it, or "
                              f"with its stage turned off); run `{MODEL_FIGURES_COMMAND}` to make one")
    return frame


def _complex(frame: pd.DataFrame) -> np.ndarray:
    return frame["real_per_s"].to_numpy() + 1j * frame["imag_rad_per_s"].to_numpy()


def locus_arrays(locus: pd.DataFrame, *, sign: float) -> tuple[np.ndarray, np.ndarray]:
    """One side of a run's ``root_locus`` table as arrays, nearest N = 0 first.

    Parameters
    ----------
    locus : pandas.DataFrame
        The ``root_locus`` rows of one run (:func:`analysis.loaders.load_root_locus`).
    sign : float
        ``+1`` for N > 0, ``-1`` for N < 0.

    Returns
    -------
    ratios : ndarray, shape (G,)
        Turns ratios N on that side, by growing ``|N|`` [-].
    poles : ndarray of complex, shape (G, n)
        Closed-loop poles at each ratio [1/s].
    """
    side = locus[np.sign(locus["n_ratio"].to_numpy()) == np.sign(sign)].copy()
    side["abs_n"] = side["n_ratio"].abs()
    side = side.sort_values(["abs_n", "pole"], kind="stable")
    ratios = side["n_ratio"].drop_duplicates().to_numpy()
    if ratios.size == 0 or len(side) % ratios.size:
        raise ValueError(f"root locus has {len(side)} rows for {ratios.size} turns ratios on the side N {sign:+g}")
    return ratios, _complex(side).reshape(ratios.size, -1)


def _draw_root_locus(*, root: Path, sign: float, figure: str, thesis_range: str) -> "Figure":
    run = _model_run(root, closed=True)
    run_id = run["run_id"]
    locus = _stage_table(load_root_locus(root, run_ids=[run_id]), run=run, table="root_locus")
    open_loop = _stage_table(load_open_loop_poles(root, run_ids=[run_id]), run=run, table="open_loop_poles")
    ratios, poles = locus_arrays(locus, sign=sign)
    limit = run.get("stability_limit_positive" if sign > 0 else "stability_limit_negative")
    limit = float(limit) if limit is not None and np.isfinite(limit) else None
    side = "positive" if sign > 0 else "negative"
    limit_text = f"unstable beyond N = {limit:.4g}" if limit is not None else "no stability limit stored"
    return plots.plot_root_locus(
        ratios=ratios, poles=poles, open_loop=_complex(open_loop.sort_values("pole")), unstable_at=limit,
        title=f"Thesis Fig. {figure}: root locus of V/V1 for {side} turns ratio N",
        caption=(f"{describe_run(run)} \u00b7 the run's root_locus table: N = {ratios[0]:g} .. {ratios[-1]:g} "
                 f"({ratios.size} ratios, with the stability limit; {thesis_range}); {limit_text}; "
                 f"open-loop poles from its open_loop_poles table; the fastest pole "
                 f"({poles.real.min():.2g} 1/s) lies off the axes"),
    )


@register_figure("fig4_7", title="BPE root locus over positive turns ratio N (from a run's root_locus table)")
def draw_fig4_7(*, root: Path) -> "Figure":
    """Thesis Fig. 4.7: the stored locus over N > 0 (to +30 by default; the loop turns
    unstable near N = 25)."""
    return _draw_root_locus(root=root, sign=1.0, figure="4.7",
                            thesis_range="the thesis plots N = 1 .. 40; runs store the locus to "
                                         "system.stages.root_locus_n's upper end")


@register_figure("fig4_8", title="BPE root locus over negative turns ratio N (from a run's root_locus table)")
def draw_fig4_8(*, root: Path) -> "Figure":
    """Thesis Fig. 4.8: the stored locus over N < 0 (to -260 by default, past BEAM2.M's
    -250 and the limit near -249)."""
    return _draw_root_locus(root=root, sign=-1.0, figure="4.8", thesis_range="BEAM2.M plots N = -1 .. -250")


@register_figure("figB_1", title="Cantilever mode shapes of a run's model, piezo pairs shaded")
def draw_figB_1(*, root: Path) -> "Figure":
    """Appendix B, Fig. B.1: a run's ``mode_shapes`` table, its patches (runs row) shaded."""
    run = _model_run(root, closed=False)
    frame = _stage_table(load_mode_shapes(root, run_ids=[run["run_id"]]), run=run, table="mode_shapes")
    frame = frame.sort_values(["mode", "x_m"], kind="stable")
    modes = frame["mode"].drop_duplicates().to_numpy()
    x = frame.loc[frame["mode"] == modes[0], "x_m"].to_numpy()
    shapes = frame["shape"].to_numpy().reshape(modes.size, x.size).T
    roles = {run.get("actuator_patch"): "actuator", run.get("sensor_patch"): "sensor"}
    names = run.get("patch_names")
    starts, ends = run.get("patch_start_m"), run.get("patch_end_m")
    patches = []
    if names is not None and starts is not None and ends is not None:
        for k, (name, start, end) in enumerate(zip(names, starts, ends)):
            role = roles.get(k + 1)
            patches.append((float(start), float(end), f"{name} ({role})" if role else str(name)))
    length = run.get("beam_length_m")
    length_text = f"{float(length):.4g} m" if length is not None and np.isfinite(length) else f"{x[-1]:.4g} m"
    return plots.plot_mode_shapes(
        x=x, shapes=shapes, patches=patches,
        title=f"Thesis Fig. B.1: first {modes.size} mode shapes of the cantilevered beam",
        caption=(f"{describe_run(run)} \u00b7 clamped at x = 0, free at x = l = {length_text}; \u03c8\u2099(l) = \u00b12; "
                 f"the run's mode_shapes table ({x.size} points per mode), patches from its runs row"),
    )


# --------------------------------------------------------------------- sweep studies
#: Short names of swept keys in point labels (others: their last dotted part).
PARAMETER_SYMBOLS = {"system.circuit.n_ratio": "N", "system.zeta": "\u03b6", "controller.design": "",
                     "ic.mode": "mode"}


def _multirun_hint(experiment: str) -> str:
    return f"run `python -m pipeline -m +experiment={experiment}` first"


def point_label(run: pd.Series, parameters: Sequence[str]) -> str:
    """A sweep point named by its swept values (``N = -5``, ``dlqr · \u03b6 = 0.5 · x0 = (0.1 m, 0 m/s)``)."""
    parts = []
    for key in parameters:
        if key == "x0":
            parts.append(format_x0(run, rest=False))
            continue
        value = run.get(key)
        symbol = PARAMETER_SYMBOLS.get(key, key.rsplit(".", 1)[-1])
        text = f"{value:g}" if isinstance(value, (float, np.floating)) else str(value)
        parts.append(f"{symbol} = {text}" if symbol else text)
    return " \u00b7 ".join(parts) if parts else str(run["run_id"])


def _sweep_caption(sweep: str, members: pd.DataFrame, parameters: Sequence[str]) -> str:
    first = members.iloc[0]
    varies = ", ".join(parameters) if parameters else "nothing (repeated runs)"
    statuses = ", ".join(f"{count} {status}" for status, count in members["status"].value_counts().items())
    return (f"sweep {sweep}: {len(members)} runs ({members['run_id'].iloc[0]} .. {members['run_id'].iloc[-1]}), "
            f"varying {varies} \u00b7 {first['system']}, {int(first['samples'])} samples over "
            f"{first['horizon_s']:g} s \u00b7 status: {statuses}")


def _find_sweep(root: Path, *, experiment: str, system: str, parameter: str, min_points: int = 3
                ) -> tuple[pd.DataFrame, str]:
    """The runs of the newest sweep of ``experiment``, else the newest sweep of ``system``
    over ``parameter`` (a runs column); raises :class:`MissingRunError`."""
    runs = load_runs(root, system=system)
    if runs.empty:
        raise MissingRunError(_multirun_hint(experiment))
    runs = runs.assign(x0_text=runs["x0"].map(x0_key))
    sweep = latest_experiment_sweep(runs, experiment) or select_latest_sweep(
        runs, parameter=parameter, system=system, min_points=min_points)
    if sweep is None:
        raise MissingRunError(_multirun_hint(experiment) + f" (a {system} sweep over {parameter})")
    return sweep_members(runs, sweep), sweep


def _slowest_pole(run: pd.Series) -> complex:
    poles = read_poles(run)
    return complex(poles[np.argmax(poles.real)]) if poles.size else complex(np.nan, np.nan)


def n_sweep_frame(members: pd.DataFrame, totals: pd.DataFrame) -> pd.DataFrame:
    """One row per turns ratio of a BPE sweep: the columns of :func:`analysis.plots.plot_turns_ratio_sweep`."""
    energy = totals.assign(primitive=totals["primitive"].astype(str), run_id=totals["run_id"].astype(str)).pivot(
        index="run_id", columns="primitive", values="energy_end_J")
    rows = []
    for _, run in members.iterrows():
        pole = _slowest_pole(run)
        row = energy.loc[str(run["run_id"])] if str(run["run_id"]) in energy.index else pd.Series(dtype=float)
        rows.append({
            "run_id": run["run_id"], "n_ratio": float(run["n_ratio"]), "stable": bool(run["stable"]),
            "status": run["status"],
            "settling_5pct_s": run.get("settling_time_5pct_s"), "settling_1pct_s": run.get("settling_time_1pct_s"),
            "slowest_damping": -pole.real / abs(pole), "slowest_decay_per_s": -pole.real,
            "opamp_source_J": row.get("opamp_source", np.nan), "opamp_J": row.get("opamp", np.nan),
            "opamp_constant_source_J": row.get("opamp_constant_source", np.nan),
            "opamp_peak_power_W": run.get("opamp_peak_power_W"),
            "opamp_cs_peak_power_W": run.get("opamp_cs_peak_power_W"),
            "actuator_peak_voltage_V": run.get("actuator_peak_voltage_V"),
        })
    frame = pd.DataFrame(rows).sort_values("n_ratio", kind="stable").reset_index(drop=True)
    return frame.astype({c: float for c in frame.columns if c not in ("run_id", "stable", "status")})


def stability_limits(members: pd.DataFrame) -> tuple[float | None, float | None]:
    """The negative and positive turns ratios beyond which a sweep's loop is unstable.

    From the runs' ``stability_limit_negative`` / ``_positive`` columns (each BPE run
    finds them by root-finding on its loop's poles); the sweep's runs share one model,
    so they agree, and the first run's are taken (a warning when they do not agree).
    """
    limits = []
    for column in ("stability_limit_negative", "stability_limit_positive"):
        values = members[column].to_numpy(dtype=float) if column in members.columns else np.array([np.nan])
        finite = values[np.isfinite(values)]
        if finite.size and not np.allclose(finite, finite[0], rtol=1e-9):
            log.warning("the sweep's runs disagree on %s (%s); the first is drawn", column, finite)
        limits.append(float(finite[0]) if finite.size else None)
    return limits[0], limits[1]


@register_figure("n_sweep", title="BPE across the turns ratio N: settling, damping, op-amp energy and peaks, limits")
def draw_n_sweep(*, root: Path) -> "Figure":
    """The ``n_sweep`` study: every turns ratio of the newest BPE sweep over N."""
    members, sweep = _find_sweep(root, experiment="n_sweep", system="bpe", parameter="n_ratio")
    totals = load_totals(root, run_ids=members["run_id"], primitives=["opamp_source", "opamp", "opamp_constant_source"])
    frame = n_sweep_frame(members, totals)
    first = members.iloc[0]
    limits = stability_limits(members)
    rating = read_config_value(first, "system.opamp.power_rating")
    voltage_limits, actuator = first.get("patch_voltage_limits_V"), first.get("actuator_patch")
    voltage = None
    if voltage_limits is not None and actuator is not None and np.isfinite(actuator):
        voltage = float(np.asarray(voltage_limits, dtype=float)[int(actuator) - 1])
    limit_text = ", ".join(f"N = {v:.5g}" for v in limits if v is not None) or "none stored"
    caption = (f"{_sweep_caption(sweep, members, ['system.circuit.n_ratio'])} \u00b7 {format_x0(first)} \u00b7 "
               f"stability limits {limit_text} (the runs' stability_limit_* columns, by root-finding on the loop's "
               f"poles) \u00b7 settling: 5 % of the first modal displacement and 1 % of the stored energy, exact "
               f"between samples \u00b7 the slowest pole: the closed-loop pole nearest the imaginary axis "
               f"(design_json) "
               f"\u00b7 op-amp energies over the horizon (totals)")
    return plots.plot_turns_ratio_sweep(
        frame=frame, stability_limits=limits, horizon_s=float(first["horizon_s"]),
        power_rating=None if rating is None else float(rating), voltage_limit=voltage,
        title=f"The BPE loop across the turns ratio N ({len(frame)} runs, N = {frame['n_ratio'].min():g} .. "
              f"{frame['n_ratio'].max():g})",
        caption=caption,
    )


@register_figure("zeta_sweep_noise", title="SMD under white noise: mean power of damper and source against zeta")
def draw_zeta_sweep_noise(*, root: Path) -> "Figure":
    """The ``zeta_sweep_noise`` study: the stationary mean powers of every point of its
    newest sweep (the runs' ``injected_power_W``, ``dissipated_mean_power_W`` and
    ``source_mean_power_W``), the source's sign change marked (linear between points)."""
    runs = load_runs(root, system="smd")
    sweep = latest_experiment_sweep(runs, "zeta_sweep_noise") if not runs.empty else None
    if sweep is None:
        raise MissingRunError(_multirun_hint("zeta_sweep_noise"))
    members = sweep_members(runs, sweep).sort_values("zeta")
    first = members.iloc[0]
    s0 = read_config_value(first, "disturbance.s0_N2_s_per_rad")
    worst = float(members["mean_power_residual_rel"].max())
    caption = (f"{_sweep_caption(sweep, members, ['system.zeta'])} \u00b7 white-noise force on the mass, two-sided "
               f"S0 = {s0} N^2 s/rad over angular frequency (autocorrelation 2 pi S0 delta(tau)) \u00b7 "
               f"{first['controller']} between samples of {first['period_s']:g} s, the noise acting throughout \u00b7 "
               f"exact stationary means (Lyapunov / Van Loan), worst balance residual {worst:.1e} of the injected "
               f"power \u00b7 sign of the source: positive out of it (README)")
    return plots.plot_mean_power_sweep(frame=members, parameter="zeta",
                                       title=f"SMD under white noise: where the mean power goes "
                                             f"({len(members)} damping ratios)", caption=caption)


@register_figure("bpe_tip_harmonic", title="BPE under a harmonic tip force: mean power spectrum of R_f, R_o, source")
def draw_bpe_tip_harmonic(*, root: Path) -> "Figure":
    """The ``bpe_tip_harmonic`` study: its run's ``mean_power`` rows over frequency, the
    open-loop natural frequencies (``natural_frequencies_Hz``) marked."""
    run = pick_run(root, experiments=["bpe_tip_harmonic"])
    frame = load_mean_power(root, run_ids=[run["run_id"]])
    if frame.empty:
        raise MissingRunError("the run has no mean_power rows; " + experiment_hint(["bpe_tip_harmonic"]))
    modes = run.get("natural_frequencies_Hz")
    modes = [] if modes is None else [float(m) for m in modes]
    amplitude = read_config_value(run, "disturbance.amplitude_N")
    worst = float(run["mean_power_residual_rel"])
    caption = (f"{describe_run(run)} \u00b7 {amplitude} N cos(2 pi f t) at the tip, "
               f"{frame['frequency_Hz'].nunique()} frequencies \u00b7 exact steady-state means, worst balance "
               f"residual {worst:.1e} of the injected power \u00b7 dashed: the source absorbs (drawn at -P) \u00b7 "
               f"dotted: open-loop natural frequencies")
    return plots.plot_mean_power_spectrum(
        frame=frame, primitives=["feedback_resistor", "output_resistor", "opamp_source", "beam_damping"],
        modes_Hz=modes, title="BPE loop (N = {:g}) under a tip force: mean power against frequency".format(
            float(run.get("n_ratio", float("nan")))), caption=caption)


def place_vs_lqr_frame(members: pd.DataFrame, totals: pd.DataFrame) -> pd.DataFrame:
    """One row per run of an SMD design sweep: the columns of :func:`analysis.plots.plot_design_sweep`.

    Shares are whole-transient (``share_total_of_initial``: the complete split of
    W(0)), falling back to the horizon's share where a run has no whole-transient total.
    """
    kinds = primitive_kinds(totals)
    damper = next((p for p in order_primitives(totals) if kinds[p] == "dissipator"), None)
    source = next((p for p in order_primitives(totals) if kinds[p] == "source"), None)
    if damper is None or source is None:
        raise MissingRunError("the sweep has no dissipator or no source primitive")
    t = totals.assign(primitive=totals["primitive"].astype(str), run_id=totals["run_id"].astype(str))
    share = t.pivot(index="run_id", columns="primitive", values="share_total_of_initial")
    share = share.fillna(t.pivot(index="run_id", columns="primitive", values="share_of_initial"))
    peak = t.pivot(index="run_id", columns="primitive", values="peak_power_W")
    rows = []
    for _, run in members.iterrows():
        rid = str(run["run_id"])
        w0 = plots.format_quantity(float(run["initial_energy_J"]), unit="J")
        rows.append({"run_id": rid, "design": run["controller"], "zeta": float(run["zeta"]),
                     "ic_label": f"{format_x0(run)}, W(0) = {w0}",
                     "damper_share": share.loc[rid, damper], "source_share": share.loc[rid, source],
                     "peak_force_N": float(run["peak_input"]), "peak_source_power_W": peak.loc[rid, source]})
    return pd.DataFrame(rows)


@register_figure("place_vs_lqr", title="SMD designs x damping ratio: damper/source split, peak force and source power")
def draw_place_vs_lqr(*, root: Path) -> "Figure":
    """The ``place_vs_lqr`` study: designs x zeta x both thesis initial conditions."""
    members, sweep = _find_sweep(root, experiment="place_vs_lqr", system="smd", parameter="controller", min_points=2)
    totals = load_totals(root, run_ids=members["run_id"])
    frame = place_vs_lqr_frame(members, totals)
    caption = (f"{_sweep_caption(sweep, members, swept_parameters(members))} \u00b7 shares over the whole transient "
               f"(t \u2192 \u221e: damper share = 1 + source share) \u00b7 peak |force|: the runs' peak_input; peak "
               f"source power: the force's totals peak_power_W, exact between samples")
    pairs = frame.pivot_table(index=["zeta", "ic_label"], columns="design", values="source_share")
    if {"dlqr", "lqr"} <= set(pairs.columns):
        gap = float(np.nanmax(np.abs(pairs["dlqr"] - pairs["lqr"])))
        if gap < 0.02:
            caption += (f" \u00b7 dlqr (wide, hollow) lies under lqr: the sampled and the continuous LQR differ by at "
                        f"most {100 * gap:.2g} % of W(0) at this sample period")
    return plots.plot_design_sweep(
        frame=frame, caption=caption,
        title=f"SMD feedback designs against the damping ratio ({len(frame)} runs, "
              f"{frame['design'].nunique()} designs, {frame['ic_label'].nunique()} initial conditions)",
    )


def _ic_sweep_figure(*, root: Path, experiment: str, system: str) -> "Figure":
    members, sweep = _find_sweep(root, experiment=experiment, system=system, parameter="x0_text", min_points=2)
    totals = load_totals(root, run_ids=members["run_id"])
    kinds = primitive_kinds(totals)
    source = next((p for p in order_primitives(totals) if kinds[p] == "source"), None)
    if source is None:
        raise MissingRunError(f"sweep {sweep} has no source primitive")
    with_allocation = None
    for _, run in members.iloc[::-1].iterrows():
        try:
            allocation = load_energy_allocation(root, run_id=str(run["run_id"]))
        except LookupError:
            continue
        with_allocation = run
        break
    if with_allocation is None:
        raise MissingRunError(f"no run of sweep {sweep} has an allocation table (only stable runs have one)")
    bounds = share_bounds(allocation, primitive=source)
    t = totals[totals["primitive"].astype(str) == source]
    t = t.set_index(t["run_id"].astype(str))
    points = pd.DataFrame({
        "label": [format_x0(r, prefix=False, rest=False) for _, r in members.iterrows()],
        "share": [float(t.loc[str(r), "share_total_of_initial"]) for r in members["run_id"]],
        "x0": list(members["x0"]),
    })
    plane = None
    names = list(bounds.state_names)
    if allocation.n_states == 2:
        xy = np.stack(points["x0"].to_numpy())
        reach = 1.25 * max(float(np.abs(xy).max()), 1e-12)
        grid = np.linspace(-reach, reach, 161)
        gx, gy = np.meshgrid(grid, grid)
        states = np.column_stack([gx.ravel(), gy.ravel()])
        share = allocation.shares(states)[:, allocation.index(source)].reshape(gx.shape)
        plane = (grid, grid, share)
    names = [state_label(n) for n in names]
    meanings = {"max": "most supplied by the source" if bounds.max_share > 0 else "least absorbed by the source",
                "min": "most absorbed by the source" if bounds.min_share < 0 else "least supplied by the source"}
    caption = (f"{_sweep_caption(sweep, members, ['x0'])} \u00b7 shares over the whole transient (totals "
               f"share_total_of_initial) \u00b7 bounds over every initial state from run {with_allocation['run_id']}'s "
               f"allocation table: the eigenproblem W v = \u03bb E v of the {source}'s energy matrix W and the "
               f"stored-energy matrix E ({100 * bounds.max_share:.4g} %: {meanings['max']}; "
               f"{100 * bounds.min_share:.4g} %: {meanings['min']})")
    label = "SMD" if system == "smd" else "BPE"
    return plots.plot_initial_condition_shares(
        points=points, bounds=bounds, plane=plane, state_labels=names, caption=caption,
        title=f"{label}: the {source}'s share of the initial energy over {len(points)} initial conditions, "
              f"and its bounds over all",
    )


@register_figure("ic_sweep", title="SMD initial conditions: the source's share, its bounds and extreme x0s")
def draw_ic_sweep(*, root: Path) -> "Figure":
    """The ``ic_sweep`` study: the force's share from each x0, and over every x0."""
    return _ic_sweep_figure(root=root, experiment="ic_sweep", system="smd")


@register_figure("ic_sweep_bpe", title="BPE modal initial conditions: the op-amp source's share and its bounds")
def draw_ic_sweep_bpe(*, root: Path) -> "Figure":
    """The ``ic_sweep_bpe`` study: the op-amp source's share from each modal x0, and over every x0."""
    return _ic_sweep_figure(root=root, experiment="ic_sweep_bpe", system="bpe")


#: The registered figures that each show one sweep study (drawn from its multirun).
SWEEP_STUDY_FIGURES = ("n_sweep", "place_vs_lqr", "ic_sweep", "ic_sweep_bpe")

#: The disturbance studies' figures (issue 16): mean powers, read from the runs table
#: and the mean_power table of their experiments' runs.
DISTURBANCE_FIGURES = ("zeta_sweep_noise", "bpe_tip_harmonic")


def draw_sweep_shares(*, root: Path, sweep_id: str) -> "Figure":
    """Every primitive's share of W(0) at every point of a sweep (:func:`analysis.plots.plot_sweep_shares`)."""
    members = sweep_members(load_runs(root, sweep_id=sweep_id), sweep_id)
    if members.empty:
        raise MissingRunError(f"no completed run of sweep {sweep_id} in {root}")
    parameters = swept_parameters(members)
    totals = load_totals(root, run_ids=members["run_id"])
    totals = totals.assign(primitive=totals["primitive"].astype(str), run_id=totals["run_id"].astype(str))
    w0 = members.set_index(members["run_id"].astype(str))["initial_energy_J"].astype(float)
    rounding = totals["energy_end_J"].abs().to_numpy() < ROUNDING_RTOL * w0.reindex(totals["run_id"]).to_numpy()
    totals["share"] = np.where(rounding, 0.0, totals["share_of_initial"].to_numpy(dtype=float))
    wide = totals.pivot(index="primitive", columns="run_id", values="share")
    ids = [str(r) for r in members["run_id"]]
    wide = wide.reindex(index=order_primitives(totals), columns=ids)
    wide.columns = [point_label(r, parameters) for _, r in members.iterrows()]
    name = members["experiment"].dropna().iloc[0] if members["experiment"].notna().any() else members["system"].iloc[0]
    return plots.plot_sweep_shares(
        shares=wide, kinds=primitive_kinds(totals), parameter_label=", ".join(parameters) or "run",
        title=f"Where the initial energy went, across the sweep: {name} ({len(members)} runs, over "
              f"{members['horizon_s'].iloc[0]:g} s)",
        caption=(f"{_sweep_caption(sweep_id, members, parameters)} \u00b7 each cell: a primitive's energy over the "
                 f"horizon as a share of its run's W(0) (totals share_of_initial; "
                 f"|energy| < {ROUNDING_RTOL:g} W(0) is rounding, written 0)"),
    )


def draw_sweep_panels(*, root: Path, sweep_id: str) -> "Figure":
    """Power and energy of every primitive at every point of a sweep (:func:`analysis.plots.plot_sweep_panels`)."""
    members = sweep_members(load_runs(root, sweep_id=sweep_id), sweep_id)
    if members.empty:
        raise MissingRunError(f"no completed run of sweep {sweep_id} in {root}")
    parameters = swept_parameters(members)
    ledger = load_ledger(root, run_ids=members["run_id"])
    labels = {str(r["run_id"]): point_label(r, parameters) for _, r in members.iterrows()}
    w0 = {str(r): float(e) for r, e in zip(members["run_id"], members["initial_energy_J"])}
    name = members["experiment"].dropna().iloc[0] if members["experiment"].notna().any() else members["system"].iloc[0]
    first = parameters[0] if parameters else None
    key = None
    if first is not None:
        key = {str(r["run_id"]): (format_x0(r, rest=False) if first == "x0" else
                                  float(r[first]) if isinstance(r[first], (float, np.floating)) else str(r[first]))
               for _, r in members.iterrows()}
    return plots.plot_sweep_panels(ledger=ledger, labels=labels, initial_energy=w0, colour_key=key,
                                   colour_title=PARAMETER_SYMBOLS.get(first, first) or first or "",
                                   title=f"Power and energy of every primitive across the sweep: {name}",
                                   caption=_sweep_caption(sweep_id, members, parameters))


# --------------------------------------------------------------------- per-run figures
def draw_run_shares(*, root: Path, run_id: str) -> "Figure":
    """Energy shares and balance of one run (:func:`analysis.plots.plot_energy_shares`)."""
    runs = load_runs(root, run_ids=[run_id])
    if runs.empty:
        raise MissingRunError(f"no completed run {run_id} in {root}")
    run = runs.iloc[0]
    totals = load_totals(root, run_ids=[run_id])
    shares = energy_shares(totals, measure="horizon")
    transient = energy_shares(totals, measure="transient")
    # Aggregates without a whole-transient total (NaN) just get no marker.
    has_transient = bool(np.isfinite(transient["share"].astype(float)).any())
    name = run["experiment"] if isinstance(run.get("experiment"), str) else run["system"]
    return plots.plot_energy_shares(
        shares=shares, budget=energy_budget(shares), transient=transient if has_transient else None,
        initial_energy=float(run["initial_energy_J"]),
        title=f"Where the initial energy went: {name}, {format_w0(run)} over {run['horizon_s']:g} s",
        caption=describe_run(run) + f" \u00b7 |energy| < {ROUNDING_RTOL:g} W(0) is rounding, drawn as 0",
    )


def draw_run_panels(*, root: Path, run_id: str) -> "Figure":
    """Power and energy of every primitive of one run (:func:`analysis.plots.plot_primitive_panels`)."""
    runs = load_runs(root, run_ids=[run_id])
    if runs.empty:
        raise MissingRunError(f"no completed run {run_id} in {root}")
    run = runs.iloc[0]
    ledger = load_ledger(root, run_ids=[run_id])
    name = run["experiment"] if isinstance(run.get("experiment"), str) else run["system"]
    return plots.plot_primitive_panels(ledger=ledger, title=f"Power and energy of every primitive: {name}",
                                       caption=describe_run(run))


def format_w0(run: pd.Series) -> str:
    """``W(0) = 5 mJ`` for a runs row."""
    return f"W(0) = {plots.format_quantity(float(run['initial_energy_J']), unit='J')}"


#: kind -> ``draw(*, root, run_id) -> Figure``, drawn as ``<kind>_<experiment or run id>.png``.
RUN_FIGURES: dict[str, Callable[..., "Figure"]] = {"shares": draw_run_shares, "panels": draw_run_panels}

#: kind -> ``draw(*, root, sweep_id) -> Figure``: the same kinds for an experiment that
#: is a sweep, over all of its points (``<kind>_<experiment>.png``).
SWEEP_FIGURES: dict[str, Callable[..., "Figure"]] = {"shares": draw_sweep_shares, "panels": draw_sweep_panels}


# --------------------------------------------------------------------- writing
@dataclass
class FigureReport:
    """What :func:`write_figures` did: files written and figures skipped (with why)."""

    written: dict[str, Path] = field(default_factory=dict)
    skipped: dict[str, str] = field(default_factory=dict)
    failed: dict[str, str] = field(default_factory=dict)

    def _draw(self, key: str, draw: Callable[[], "Figure"], path: Path) -> None:
        try:
            figure = draw()
        except (MissingRunError, StoreError) as exc:
            self.skipped[key] = str(exc)
            log.info("skipped %s: %s", key, exc)
            return
        except Exception as exc:  # one broken figure must not cost the others
            log.exception("figure %s failed", key)
            self.failed[key] = f"{type(exc).__name__}: {exc}"
            return
        self.written[key] = save_figure(figure, path)


def save_figure(figure: "Figure", path: Path) -> Path:
    """Write a figure as PNG atomically (a hidden temporary name, then rename)."""
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(f".{path.name}.{uuid.uuid4().hex[:8]}.tmp")
    try:
        figure.savefig(tmp, format="png")
        os.replace(tmp, path)
    finally:
        if tmp.exists():
            tmp.unlink()
    return path


@dataclass(frozen=True)
class Target:
    """What a per-run figure shows: one run (``kind = "run"``) or a whole sweep (``"sweep"``)."""

    kind: str
    id: str


def _run_figure_targets(root: Path, run_ids: Sequence[str] | None) -> dict[str, Target]:
    """Stem -> the run or sweep of the per-run figures to draw.

    An experiment with single runs gets its latest single run; one that only has sweep
    runs (a multirun such as ``n_sweep``) gets its latest sweep, all of its points.
    """
    if run_ids:
        return {run_id: Target("run", run_id) for run_id in run_ids}
    runs = load_runs(root, columns=["run_id", "created_utc", "experiment", "sweep_id"])
    targets: dict[str, Target] = {}
    for name in dict.fromkeys(runs["experiment"].dropna()):
        row = select_latest_run(runs, experiments=(name,))
        if row is None:
            continue
        if isinstance(row["sweep_id"], str):
            targets[str(name)] = Target("sweep", str(latest_experiment_sweep(runs, str(name))))
        else:
            targets[str(name)] = Target("run", str(row["run_id"]))
    if not runs.empty:
        newest = runs.iloc[-1]
        shown = {t.id for t in targets.values()}
        if isinstance(newest["sweep_id"], str) and newest["sweep_id"] not in shown and pd.isna(newest["experiment"]):
            # The newest sweep, when no experiment names it (e.g. `python -m pipeline -m system.zeta=...`).
            targets["latest"] = Target("sweep", str(newest["sweep_id"]))
        elif not isinstance(newest["sweep_id"], str) and str(newest["run_id"]) not in shown:
            # The newest run, when no experiment names it (e.g. a plain `python -m pipeline`).
            targets["latest"] = Target("run", str(newest["run_id"]))
    return targets


def write_figures(
    *,
    root: Path,
    out: Path,
    names: Sequence[str] | None = None,
    run_ids: Sequence[str] | None = None,
    per_run: bool = True,
) -> FigureReport:
    """Draw figures from the store and write them as ``<out>/<name>.png``.

    Parameters
    ----------
    root : Path
        Store root.
    out : Path
        Folder for the PNG files (created if missing).
    names : sequence of str, optional
        Registry entries to draw (default: all of :data:`FIGURES`).
    run_ids : sequence of str, optional
        Runs to draw per-run figures for (default: the latest run of each experiment).
    per_run : bool
        Draw the per-run figures (:data:`RUN_FIGURES`) at all.

    Returns
    -------
    FigureReport
    """
    report = FigureReport()
    wanted = list(FIGURES) if names is None else list(names)
    for name in wanted:
        if name not in FIGURES:
            raise KeyError(f"unknown figure {name!r}; known: {', '.join(FIGURES)}")
        spec = FIGURES[name]
        report._draw(name, lambda spec=spec: spec.draw(root=root), out / f"{name}.png")
    if per_run:
        try:
            targets = _run_figure_targets(root, run_ids)
        except StoreError as exc:
            targets = {}
            report.skipped["per-run figures"] = str(exc)
        for stem, target in targets.items():
            if target.kind == "sweep":
                for kind, draw in SWEEP_FIGURES.items():
                    key = f"{kind}_{stem}"
                    report._draw(key, lambda draw=draw, sweep_id=target.id: draw(root=root, sweep_id=sweep_id),
                                 out / f"{key}.png")
                continue
            for kind, draw in RUN_FIGURES.items():
                key = f"{kind}_{stem}"
                report._draw(key, lambda draw=draw, run_id=target.id: draw(root=root, run_id=run_id),
                             out / f"{key}.png")
    return report


def main(argv: Sequence[str] | None = None) -> int:
    """``python -m analysis.figures``: regenerate the figures; returns the exit status."""
    parser = argparse.ArgumentParser(prog="python -m analysis.figures", description=__doc__.split("\n\n")[0])
    parser.add_argument("--store", type=Path, default=DEFAULT_STORE, help="store root (default: %(default)s)")
    parser.add_argument("--out", type=Path, default=DEFAULT_OUT, help="output folder (default: %(default)s)")
    parser.add_argument("--only", nargs="+", metavar="NAME", help="draw only these figures (see --list)")
    parser.add_argument("--run", nargs="+", metavar="RUN_ID", dest="run_ids",
                        help="draw the per-run figures for these runs (default: latest run of each experiment)")
    parser.add_argument("--no-run-figures", action="store_true", help="skip the per-run figures")
    parser.add_argument("--list", action="store_true", help="list the figures and exit")
    args = parser.parse_args(argv)
    if args.list:
        for spec in FIGURES.values():
            print(f"{spec.name:<13} {spec.title}")
        print("per run: " + ", ".join(f"{k}_<experiment>" for k in RUN_FIGURES))
        return 0
    logging.basicConfig(level=logging.WARNING, format="%(levelname)s %(name)s: %(message)s")
    try:
        report = write_figures(root=args.store, out=args.out, names=args.only, run_ids=args.run_ids,
                               per_run=not args.no_run_figures)
    except KeyError as exc:
        print(f"error: {exc.args[0]}", file=sys.stderr)
        return 2
    for name, path in report.written.items():
        print(f"wrote   {path}")
    for name, reason in report.skipped.items():
        print(f"skipped {name}: {reason}")
    for name, reason in report.failed.items():
        print(f"FAILED  {name}: {reason}", file=sys.stderr)
    if not report.written:
        print("nothing could be drawn", file=sys.stderr)
        return 1
    return 1 if report.failed else 0


if __name__ == "__main__":
    raise SystemExit(main())
