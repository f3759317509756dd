"""Figures of the SMD studies: feedback designs against the damping ratio, mean powers under noise."""

from __future__ import annotations

import numpy as np
import pandas as pd
from matplotlib.figure import Figure

from analysis.plots.style import DESIGN_STYLES, FALLBACK_COLORS, choose_scale, color_for, finish_figure, style_context
from analysis.signals import sign_crossings


def plot_design_sweep(
    *,
    frame: pd.DataFrame,
    title: str,
    caption: str | None = None,
    parameter: str = "zeta",
    parameter_label: str = "damping ratio \u03b6 [-]",
) -> Figure:
    """Feedback designs against a parameter, one column per initial condition.

    Parameters
    ----------
    frame : pandas.DataFrame
        One row per run: ``design``, ``parameter``, ``ic_label`` (the column title,
        e.g. the actual x0 and W(0)), ``damper_share``, ``source_share`` [-] (signed:
        a source's negative share is energy it absorbed), ``peak_force_N`` [N] and
        ``peak_source_power_W`` [W].
    title, caption : str
        Figure title and small print.
    parameter : str
        Column along the x axis.
    parameter_label : str
        Its axis label with the unit.

    Returns
    -------
    matplotlib.figure.Figure
        Four rows (damper share, source share, peak force, peak source power), one
        line per design with one marker per run. Each row is in one unit across its
        columns (a decimal prefix chosen from the whole row: mW in one column and W in
        the other would not compare at a glance), its ticks written in that unit
        (no offset or power-of-ten multiplier on the axis).
    """
    from matplotlib.ticker import ScalarFormatter

    with style_context():
        columns = list(dict.fromkeys(frame["ic_label"]))
        designs = list(dict.fromkeys(frame["design"]))
        force, force_unit = choose_scale(frame["peak_force_N"].to_numpy(dtype=float), unit="N")
        power, power_unit = choose_scale(frame["peak_source_power_W"].to_numpy(dtype=float), unit="W")
        rows = (("damper_share", "damper: share of W(0) [%]", 100.0),
                ("source_share", "source: share of W(0) [%]\n(negative: absorbed)", 100.0),
                ("peak_force_N", f"peak |force| [{force_unit}]", force),
                ("peak_source_power_W", f"peak source power [{power_unit}]", power))
        fig = Figure(figsize=(6.2 * len(columns) + 1.5, 10.5), layout="constrained")
        axes = np.atleast_2d(fig.subplots(len(rows), len(columns), sharex=True, squeeze=False))
        for j, column in enumerate(columns):
            part = frame[frame["ic_label"] == column]
            for i, (key, label, factor) in enumerate(rows):
                ax = axes[i, j]
                for k, design in enumerate(designs):
                    line = part[part["design"] == design].sort_values(parameter)
                    style = DESIGN_STYLES.get(design, {"color": FALLBACK_COLORS[k % len(FALLBACK_COLORS)],
                                                       "marker": "o", "ms": 5, "lw": 1.4})
                    ax.plot(line[parameter].to_numpy(dtype=float), line[key].to_numpy(dtype=float) * factor,
                            label=design, **style)
                if key.endswith("share"):
                    ax.axhline(0.0, color="black", lw=0.8)
                ax.set_ylabel(label)
                plain = ScalarFormatter(useOffset=False)
                plain.set_scientific(False)
                ax.yaxis.set_major_formatter(plain)
                if i == 0:
                    ax.set_title(column, loc="left")
            axes[-1, j].set_xlabel(parameter_label)
        axes[0, 0].legend(loc="upper left", title="design", fontsize=9)
        finish_figure(fig, title=title, caption=caption)
    return fig


def plot_mean_power_sweep(*, frame: pd.DataFrame, parameter: str, title: str, caption: str | None = None) -> Figure:
    """Mean powers against a swept parameter, and the sources' share of the injected power.

    Parameters
    ----------
    frame : pandas.DataFrame
        One row per sweep point, sorted by ``parameter``: ``injected_power_W``,
        ``dissipated_mean_power_W``, ``source_mean_power_W`` [W] (docs/concepts.md's sign: positive
        out of a source).
    parameter : str
        The x column (``zeta``).
    """
    with style_context():
        fig = Figure(figsize=(10, 7.5), layout="constrained")
        top, bottom = fig.subplots(2, 1, sharex=True)
        x = frame[parameter].to_numpy(float)
        scale, unit = choose_scale(frame["injected_power_W"].to_numpy(float), unit="W")
        for column, label, color in (("injected_power_W", "injected by the disturbance", "#555555"),
                                     ("dissipated_mean_power_W", "into the damper", color_for("damper")),
                                     ("source_mean_power_W", "out of the force source", color_for("force"))):
            top.plot(x, frame[column].to_numpy(float) * scale, marker="o", ms=3, label=label, color=color)
        top.axhline(0.0, color="#999999", lw=0.8)
        top.set_ylabel(f"mean power [{unit}]")
        top.legend(loc="best", fontsize=9)
        share = frame["source_mean_power_W"].to_numpy(float) / frame["injected_power_W"].to_numpy(float)
        bottom.plot(x, 100 * share, marker="o", ms=3, color=color_for("force"))
        bottom.axhline(0.0, color="#999999", lw=0.8)
        bottom.set_ylabel("source supply / injected [%]")
        bottom.set_xlabel(parameter)
        crossings = sign_crossings(x, share)
        if not crossings:
            side = "absorbs" if np.all(share <= 0) else "supplies" if np.all(share >= 0) else "changes"
            bottom.text(0.99, 0.03, f"no sign change over the sweep: the source {side} on average at every point",
                        transform=bottom.transAxes, ha="right", fontsize=9, color="#aa3333")
        for where in crossings:
            for ax in (top, bottom):
                ax.axvline(where, color="#aa3333", ls=":", lw=1.2)
            bottom.annotate(f"sign change near {parameter} = {where:.3g}", (where, 0.0), xytext=(6, 10),
                            textcoords="offset points", fontsize=9, color="#aa3333")
        bottom.text(0.01, 0.03, "below 0: the source absorbs on average", transform=bottom.transAxes, fontsize=8,
                    color="#444444")
        finish_figure(fig, title=title, caption=caption)
    return fig
