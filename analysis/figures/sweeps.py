"""Figures of whole sweeps: the initial-condition studies, and the shares and panels of
every experiment that is a sweep."""

from __future__ import annotations

from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np
import pandas as pd

from analysis import plots
from analysis.figures.choice import PARAMETER_SYMBOLS, find_sweep, format_x0, point_label, state_label, sweep_caption
from analysis.figures.registry import MissingRunError, register_figure, register_sweep_figure
from analysis.frames import ROUNDING_RTOL, order_primitives, primitive_kinds, share_bounds
from analysis.loaders import load_energy_allocation, load_ledger, load_runs, load_totals
from analysis.selection import sweep_members, swept_parameters

if TYPE_CHECKING:
    from matplotlib.figure import Figure


def _ic_sweep_figure(*, root: Path, experiment: str, system: str) -> "Figure":
    members, sweep = find_sweep(root, experiment=experiment, system=system, parameter="x0_text", min_points=2)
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
    # The study's question: when power flows into or out of the source, from each x0.
    ledger = load_ledger(root, run_ids=members["run_id"], primitives=[source],
                         columns=["run_id", "time_s", "power_W", "primitive", "sample"])
    ledger = ledger.assign(run_id=ledger["run_id"].astype(str)).sort_values(["run_id", "sample"], kind="stable")
    by_run = {run: frame for run, frame in ledger.groupby("run_id", sort=False)}
    flows = []
    for label, (_, run) in zip(points["label"], members.iterrows()):
        rid = str(run["run_id"])
        frame = by_run.get(rid)
        if frame is None or frame.empty:
            continue
        flows.append({"label": label, "time_s": frame["time_s"].to_numpy(), "power_W": frame["power_W"].to_numpy(),
                      "sign_changes": int(t.loc[rid, "sign_changes"]), "supplied_J": float(t.loc[rid, "gross_supplied_J"]),
                      "absorbed_J": float(t.loc[rid, "gross_absorbed_J"])})
    meanings = {"max": "most supplied by the source" if bounds.max_share > 0 else "least absorbed by the source",
                "min": "most absorbed by the source" if bounds.min_share < 0 else "least supplied by the source"}
    caption = (f"{sweep_caption(sweep, members, ['x0'])} \u00b7 shares over the whole transient (totals "
               f"share_total_of_initial) \u00b7 bounds over every initial state from run {with_allocation['run_id']}'s "
               f"allocation table: the eigenproblem W v = \u03bb E v of the {source}'s energy matrix W and the "
               f"stored-energy matrix E ({100 * bounds.max_share:.4g} %: {meanings['max']}; "
               f"{100 * bounds.min_share:.4g} %: {meanings['min']})")
    label = "SMD" if system == "smd" else "BPE"
    return plots.plot_initial_condition_shares(
        points=points, bounds=bounds, plane=plane, state_labels=names, caption=caption, flows=flows or None,
        title=f"{label}: when the {source} supplies and absorbs from {len(points)} initial conditions, its share "
              f"of the initial energy, and its bounds over all",
    )


@register_figure("ic_sweep", title="SMD initial conditions: the source's share, its bounds and extreme x0s")
def draw_ic_sweep(*, root: Path) -> "Figure":
    """The ``ic_sweep`` study: the force's share from each x0, and over every x0."""
    return _ic_sweep_figure(root=root, experiment="ic_sweep", system="smd")


@register_figure("ic_sweep_bpe", title="BPE modal initial conditions: the op-amp source's share and its bounds")
def draw_ic_sweep_bpe(*, root: Path) -> "Figure":
    """The ``ic_sweep_bpe`` study: the op-amp source's share from each modal x0, and over every x0."""
    return _ic_sweep_figure(root=root, experiment="ic_sweep_bpe", system="bpe")


@register_sweep_figure("shares")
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
        caption=(f"{sweep_caption(sweep_id, members, parameters)} \u00b7 each cell: a primitive's energy over the "
                 f"horizon as a share of its run's W(0) (totals share_of_initial; "
                 f"|energy| < {ROUNDING_RTOL:g} W(0) is rounding, written 0)"),
    )


@register_sweep_figure("panels")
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
                                   caption=sweep_caption(sweep_id, members, parameters))
