"""Figure of a source with a buffer beside it (docs/studies.md "Supply analysis")."""

from __future__ import annotations

from typing import Mapping

import math
import numpy as np
import pandas as pd
from matplotlib.figure import Figure

from analysis.plots.style import align_zeros, choose_scale, finish_figure, format_quantity, style_context


def plot_supply(*, trace: pd.DataFrame, summary: Mapping, title: str, caption: str | None = None) -> Figure:
    """A source with a buffer beside it: its power, the buffer's state of charge, the
    external supply (docs/studies.md "Supply analysis").

    Parameters
    ----------
    trace : pandas.DataFrame
        One source's ``supply_trace`` rows: ``time_s`` [s], ``source_power_W`` [W]
        (positive out of the source), ``buffer_energy_J`` [J], ``external_power_W`` [W],
        ``external_energy_J`` [J].
    summary : mapping
        Its ``supply`` row (``external_energy_no_buffer_J``, ``external_energy_J``,
        ``min_buffer_J``, ``capacity_J``, ``efficiency``, ...).
    title, caption : str

    Returns
    -------
    matplotlib.figure.Figure
        Three rows sharing time: the source's power (out of the source above zero,
        into it below, shaded), the buffer's stored energy (its capacity dashed when
        bounded), the external supply's power and cumulative energy without and with
        the buffer (power on the left axis, energy on the right, their zeros level).
    """
    t = trace["time_s"].to_numpy(dtype=float)
    p = trace["source_power_W"].to_numpy(dtype=float)
    b = trace["buffer_energy_J"].to_numpy(dtype=float)
    ext = trace["external_power_W"].to_numpy(dtype=float)
    ext_j = trace["external_energy_J"].to_numpy(dtype=float)
    dt = np.diff(t, prepend=t[:1])
    # Without a buffer the external supply delivers every positive part (sampled
    # trapezoids, drawn only; the table's figures are exact).
    pos = np.clip(p, 0.0, None)
    no_buffer = np.concatenate([[0.0], np.cumsum(0.5 * (pos[1:] + pos[:-1]) * dt[1:])])
    with style_context():
        fig = Figure(figsize=(9.0, 8.5), layout="constrained")
        axes = fig.subplots(3, 1, sharex=True)
        fp, up = choose_scale(p, unit="W")
        axes[0].plot(t, p * fp, color="#333333", lw=1.0)
        axes[0].fill_between(t, p * fp, 0.0, where=p > 0, color="#d62728", alpha=0.35, lw=0,
                             label="out of the source (supplied)")
        axes[0].fill_between(t, p * fp, 0.0, where=p < 0, color="#2ca02c", alpha=0.35, lw=0,
                             label="into the source (absorbed)")
        axes[0].axhline(0.0, color="black", lw=0.8)
        axes[0].set_ylabel(f"source power [{up}]")
        axes[0].legend(loc="best", fontsize=9)
        fb, ub = choose_scale(np.concatenate([b, [summary.get("min_buffer_J") or 0.0]]), unit="J")
        axes[1].plot(t, b * fb, color="#1f77b4", lw=1.4, label="buffer's stored energy")
        capacity = summary.get("capacity_J")
        if capacity is not None and math.isfinite(capacity):
            axes[1].axhline(capacity * fb, color="#1f77b4", ls="--", lw=1.0, label="capacity")
        axes[1].axhline((summary.get("min_buffer_J") or 0.0) * fb, color="#ff7f0e", ls=":", lw=1.2,
                        label=f"smallest buffer that saves all: {format_quantity(summary.get('min_buffer_J'), unit='J')}")
        axes[1].set_ylabel(f"state of charge [{ub}]")
        axes[1].legend(loc="best", fontsize=9)
        # The external supply without the buffer delivers every positive part of the
        # source's power: drawn beside the power with it, in one unit for both.
        fe, ue = choose_scale(np.concatenate([ext, pos]), unit="W")
        axes[2].plot(t, pos * fe, color="#d62728", lw=1.0, ls="--", alpha=0.8, label="external power, no buffer")
        axes[2].plot(t, ext * fe, color="#9467bd", lw=1.0, label="external power with the buffer")
        axes[2].set_ylabel(f"external power [{ue}]")
        twin = axes[2].twinx()
        fj, uj = choose_scale(np.concatenate([no_buffer, ext_j]), unit="J")
        twin.plot(t, no_buffer * fj, color="#d62728", lw=1.8, ls="-.", label="external energy, no buffer")
        twin.plot(t, ext_j * fj, color="#9467bd", lw=1.8, ls="-.", alpha=0.6, label="external energy, with the buffer")
        twin.set_ylabel(f"external energy [{uj}] (dash-dot)")
        twin.grid(False)
        # Both axes read from one zero line.
        align_zeros(axes[2], twin)
        axes[2].axhline(0.0, color="black", lw=0.8)
        handles = axes[2].get_legend_handles_labels()[0] + twin.get_legend_handles_labels()[0]
        axes[2].legend(handles=handles, loc="center right", fontsize=9)
        axes[2].set_xlabel("time [s]")
        finish_figure(fig, title=title, caption=caption)
    return fig
