"""The SMD figures: thesis Figs. 4.1 to 4.4, the design sweep, the noise sweep."""

from __future__ import annotations

import logging
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np
import pandas as pd

from analysis import plots
from analysis.crossover import crossover_from_sweep
from analysis.figures.choice import describe_run, find_sweep, format_x0, multirun_hint, pick_run, sweep_caption
from analysis.figures.registry import MissingRunError, register_figure
from analysis.frames import order_primitives, primitive_kinds, sweep_frame
from analysis.loaders import load_ledger, load_runs, load_totals
from analysis.selection import (latest_experiment_sweep, read_config_value, select_latest_sweep, sweep_members,
                                swept_parameters)

if TYPE_CHECKING:
    from matplotlib.figure import Figure


log = logging.getLogger(__name__)


def _x0_text(run: pd.Series) -> str:
    text = format_x0(run)
    return f" from {text}" if run.get("system") == "smd" and text else ""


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


@register_figure("fig4_2", title="SMD power and energy without damping (zeta = 0)")
def draw_fig4_2(*, root: Path) -> "Figure":
    """Thesis Fig. 4.2 from the latest ``fig4_2`` run."""
    return _draw_smd_power_energy(root=root, experiment="fig4_2", figure="4.2",
                                  what="SMD power and energy with no damping")


#: The sweep that makes Fig. 4.3 (31 damping ratios, 0 to 1.5).
FIG4_3_COMMAND = "python -m pipeline -m +experiment=zeta_sweep"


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
    members, sweep = find_sweep(root, experiment="place_vs_lqr", system="smd", parameter="controller", min_points=2)
    totals = load_totals(root, run_ids=members["run_id"])
    frame = place_vs_lqr_frame(members, totals)
    caption = (f"{sweep_caption(sweep, members, swept_parameters(members))} \u00b7 shares over the whole transient "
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


@register_figure("zeta_sweep_noise", title="SMD under white noise: mean power of damper and source against zeta")
def draw_zeta_sweep_noise(*, root: Path) -> "Figure":
    """The ``zeta_sweep_noise`` study: the stationary mean powers of every point of its
    newest sweep (the runs' ``injected_power_W``, ``dissipated_mean_power_W`` and
    ``source_mean_power_W``), the source's sign change marked (linear between points)."""
    runs = load_runs(root, system="smd")
    sweep = latest_experiment_sweep(runs, "zeta_sweep_noise") if not runs.empty else None
    if sweep is None:
        raise MissingRunError(multirun_hint("zeta_sweep_noise"))
    members = sweep_members(runs, sweep).sort_values("zeta")
    first = members.iloc[0]
    s0 = read_config_value(first, "disturbance.s0_N2_s_per_rad")
    worst = float(members["mean_power_residual_rel"].max())
    caption = (f"{sweep_caption(sweep, members, ['system.zeta'])} \u00b7 white-noise force on the mass, two-sided "
               f"S0 = {s0} N^2 s/rad over angular frequency (autocorrelation 2 pi S0 delta(tau)) \u00b7 "
               f"{first['controller']} between samples of {first['period_s']:g} s, the noise acting throughout \u00b7 "
               f"exact stationary means (Lyapunov / Van Loan), worst balance residual {worst:.1e} of the injected "
               f"power \u00b7 sign of the source: positive out of it (docs, Concepts)")
    return plots.plot_mean_power_sweep(frame=members, parameter="zeta",
                                       title=f"SMD under white noise: where the mean power goes "
                                             f"({len(members)} damping ratios)", caption=caption)
