"""Figures of the BPE loop: root locus, mode shapes, the turns-ratio sweep, the mean power spectrum."""

from __future__ import annotations

from typing import Sequence

import math
import numpy as np
import pandas as pd
from matplotlib.figure import Figure
from matplotlib.lines import Line2D

from analysis.plots.style import color_for, finish_figure, label_for, style_context, symlog_x_ticks, thin_tick_labels


def plot_root_locus(
    *,
    ratios: np.ndarray,
    poles: np.ndarray,
    title: str,
    caption: str | None = None,
    limits: tuple[float, float, float, float] = (-50.0, 10.0, -5000.0, 5000.0),
    open_loop: np.ndarray | None = None,
    unstable_at: float | None = None,
    zoom_imag: float = 800.0,
) -> Figure:
    """Closed-loop poles for a range of loop gains (Fig. 4.7/4.8).

    Parameters
    ----------
    ratios : ndarray, shape (G,)
        Gains (transformer turns ratio N) [-].
    poles : ndarray of complex, shape (G, n)
        Poles for each gain [1/s].
    title, caption : str
        Figure title and small print.
    limits : (float, float, float, float)
        Axis limits (real min, real max, imaginary min, imaginary max) [1/s]
        (BEAM2.M's ``[-50 10 -5000 5000]``).
    open_loop : ndarray of complex, optional
        Open-loop poles, marked with crosses [1/s].
    unstable_at : float, optional
        Gain at which the loop turns unstable, named in the colour bar's label.
    zoom_imag : float
        Upper imaginary limit of the zoomed panel (upper half plane) [rad/s].

    Returns
    -------
    matplotlib.figure.Figure
        Left: the axes of BEAM2.M; right: the upper half plane up to ``zoom_imag``.
    """
    with style_context():
        fig = Figure(figsize=(13, 6.5), layout="constrained")
        ax_all, ax_zoom = fig.subplots(1, 2, width_ratios=(1, 1.25))
        g = np.repeat(np.abs(ratios)[:, None], poles.shape[1], axis=1)
        # BEAM2.M's view, then the two lowest modes, which are the ones that move.
        views = ((ax_all, limits, "BEAM2.M's axes"),
                 (ax_zoom, (limits[0], limits[1], -0.03 * zoom_imag, zoom_imag),
                  f"zoom on the upper half plane, up to {zoom_imag:g} rad/s"))
        for ax, (re0, re1, im0, im1), label in views:
            inside = (poles.real >= re0) & (poles.real <= re1) & (poles.imag >= im0) & (poles.imag <= im1)
            sc = ax.scatter(poles.real[inside], poles.imag[inside], c=g[inside], s=7, cmap="viridis",
                            vmin=float(np.abs(ratios).min()), vmax=float(np.abs(ratios).max()))
            if open_loop is not None:
                ax.plot(open_loop.real, open_loop.imag, ls="none", marker="x", ms=9, mew=2, color="#d62728",
                        label="open-loop poles (BEAM2O.M)")
            ax.axvline(0.0, color="black", lw=0.8)
            ax.axhline(0.0, color="black", lw=0.8)
            ax.set_xlim(re0, re1)
            ax.set_ylim(im0, im1)
            ax.set_xlabel("real part [1/s]")
            ax.set_ylabel("imaginary part [rad/s]")
            ax.set_title(label, loc="left")
        if open_loop is not None:
            ax_all.legend(loc="lower left")
        bar = fig.colorbar(sc, ax=ax_zoom)
        label = "|N|, transformer turns ratio [-]"
        if unstable_at is not None and math.isfinite(unstable_at):
            label += f"\n(unstable beyond N = {unstable_at:.4g})"
        bar.set_label(label)
        finish_figure(fig, title=title, caption=caption)
    return fig


def plot_mode_shapes(
    *,
    x: np.ndarray,
    shapes: np.ndarray,
    title: str,
    caption: str | None = None,
    patches: Sequence[tuple[float, float, str]] = (),
) -> Figure:
    """Cantilever mode shapes along the beam (Appendix B, Fig. B.1).

    Parameters
    ----------
    x : ndarray, shape (K,)
        Positions from the clamp [m].
    shapes : ndarray, shape (K, n_modes)
        Mode shapes [-].
    title, caption : str
        Figure title and small print.
    patches : sequence of (float, float, str)
        Piezo patches to shade: start [m], end [m], label.

    Returns
    -------
    matplotlib.figure.Figure
    """
    with style_context():
        fig = Figure(figsize=(10, 5.5), layout="constrained")
        ax = fig.subplots()
        for start, end, label in patches:
            ax.axvspan(start, end, color="#dddddd", alpha=0.6, lw=0)
            ax.text((start + end) / 2, 0.98, label, transform=ax.get_xaxis_transform(), ha="center", va="top",
                    fontsize=8.5, color="#555555")
        for k in range(shapes.shape[1]):
            ax.plot(x, shapes[:, k], lw=1.6, label=f"mode {k + 1}")
        ax.axhline(0.0, color="black", lw=0.8)
        ax.set_xlabel("position from the clamped end x [m]")
        ax.set_ylabel("mode shape \u03c8\u2099(x) [-]")
        ax.set_xlim(x[0], x[-1])
        ax.legend(loc="lower left")
        finish_figure(fig, title=title, caption=caption)
    return fig


def plot_turns_ratio_sweep(
    *,
    frame: pd.DataFrame,
    title: str,
    caption: str | None = None,
    stability_limits: tuple[float | None, float | None] = (None, None),
    power_rating: float | None = None,
    voltage_limit: float | None = None,
    horizon_s: float | None = None,
) -> Figure:
    """A BPE loop across the transformer turns ratio N: six panels over one symlog N axis.

    Parameters
    ----------
    frame : pandas.DataFrame
        One row per sweep point, sorted by ``n_ratio`` [-], with ``settling_5pct_s``,
        ``settling_1pct_s`` [s] (NaN: not settled within the horizon),
        ``slowest_damping`` [-] and ``slowest_decay_per_s`` [1/s] (the closed-loop pole
        nearest the imaginary axis), ``opamp_source_J``, ``opamp_J`` and optionally
        ``opamp_constant_source_J`` [J] (over the horizon), ``opamp_peak_power_W``,
        optionally ``opamp_cs_peak_power_W`` [W], ``actuator_peak_voltage_V`` [V] and
        ``stable`` (bool).
    title, caption : str
        Figure title and small print.
    stability_limits : (float or None, float or None)
        Turns ratios beyond which the loop is unstable, negative and positive side [-]:
        a vertical line in every panel, the unstable side shaded.
    power_rating : float, optional
        The op-amp's power rating [W], a horizontal line.
    voltage_limit : float, optional
        The actuator pair's voltage limit [V], a horizontal line.
    horizon_s : float, optional
        Simulated horizon [s]; points that did not settle are drawn at it (open triangles).

    Returns
    -------
    matplotlib.figure.Figure
        Every line has one point per sweep point; the lines at the stability limits have
        the gid ``stability_limit``, the rating and voltage limit lines ``rating`` and
        ``voltage_limit``.
    """
    with style_context():
        fig = Figure(figsize=(13, 10.5), layout="constrained")
        axes = fig.subplots(3, 2, sharex=True)
        (ax_set, ax_zeta), (ax_rate, ax_energy), (ax_power, ax_volt) = axes
        series = _series_drawer(frame)
        _settling_panel(ax_set, series=series, frame=frame, horizon_s=horizon_s)
        _damping_panels(ax_zeta, ax_rate, series=series)
        _opamp_energy_panel(ax_energy, series=series, frame=frame)
        _peak_panels(ax_power, ax_volt, series=series, frame=frame, power_rating=power_rating,
                     voltage_limit=voltage_limit)
        _turns_ratio_axis(axes, n=frame["n_ratio"].to_numpy(dtype=float), stability_limits=stability_limits,
                          legend_ax=ax_zeta)
        finish_figure(fig, title=title, caption=caption)
        thin_tick_labels(fig, axes[-1])
    return fig


def _series_drawer(frame: pd.DataFrame):
    """``series(ax, column, label, color, marker="o", ls="-")``: a column of the sweep
    against N, one marker per point, its unstable runs crossed."""
    n = frame["n_ratio"].to_numpy(dtype=float)
    stable = frame["stable"].to_numpy(dtype=bool) if "stable" in frame.columns else np.ones(n.size, bool)

    def series(ax, column, label, color, marker="o", ls="-"):
        values = frame[column].to_numpy(dtype=float)
        (line,) = ax.plot(n, values, color=color, marker=marker, ms=5, lw=1.4, ls=ls, label=label)
        if not stable.all():
            ax.plot(n[~stable], values[~stable], ls="none", marker="x", ms=9, mew=2, color="#d62728")
        return line

    return series


def _settling_panel(ax, *, series, frame: pd.DataFrame, horizon_s: float | None) -> None:
    """Both settling times; points that did not settle drawn at the horizon."""
    n = frame["n_ratio"].to_numpy(dtype=float)
    settling = (("settling_5pct_s", "5 % settling (first mode)", "#1f77b4", "o", "-"),
                ("settling_1pct_s", "1 % settling (stored energy)", "#ff7f0e", "s", "--"))
    for column, label, color, marker, ls in settling:
        series(ax, column, label, color, marker, ls)
        late = frame[column].isna().to_numpy()
        if horizon_s is not None and late.any():
            ax.plot(n[late], np.full(late.sum(), horizon_s), ls="none", marker="^", ms=8, mfc="none",
                    mec=color, mew=1.5, label=f"{label.split(' (')[0]}: not settled within {horizon_s:g} s")
    if horizon_s is not None:
        ax.axhline(horizon_s, color="#888888", ls=":", lw=1.0)
    ax.set_ylabel("settling time [s]")
    ax.set_title("settling time", loc="left")
    top = np.nanmax(frame[["settling_5pct_s", "settling_1pct_s"]].to_numpy(dtype=float), initial=0.0)
    ax.set_ylim(0.0, 1.45 * max(top, horizon_s or 0.0))
    ax.legend(loc="upper center", fontsize=8, ncols=2)


def _damping_panels(ax_zeta, ax_rate, *, series) -> None:
    """The slowest closed-loop pole's damping ratio and decay rate."""
    series(ax_zeta, "slowest_damping", "damping ratio of the slowest closed-loop pole", "#2ca02c")
    ax_zeta.set_yscale("log")
    ax_zeta.set_ylabel("damping ratio [-]")
    ax_zeta.set_title("damping: the slowest closed-loop pole's damping ratio", loc="left")
    series(ax_rate, "slowest_decay_per_s", "decay rate -Re(\u03bb) of the slowest pole", "#17becf")
    ax_rate.set_yscale("log")
    ax_rate.set_ylabel("decay rate [1/s]")
    ax_rate.set_title("damping: the slowest pole's decay rate -Re(\u03bb)", loc="left")


def _opamp_energy_panel(ax, *, series, frame: pd.DataFrame) -> None:
    """The op-amp's energies over the horizon (symlog)."""
    series(ax, "opamp_source_J", "op-amp internal source: net supplied", "#d62728")
    series(ax, "opamp_J", "op-amp (R_i + R_o - source): net absorbed", "#000000", "s", "--")
    if "opamp_constant_source_J" in frame.columns:
        series(ax, "opamp_constant_source_J", "constant-source model: supplied", "#8c564b", "D", ":")
    ax.set_yscale("symlog", linthresh=1e-3)
    ax.axhline(0.0, color="black", lw=0.8)
    ax.set_ylabel("energy over the horizon [J]\n(linear within \u00b11 mJ)")
    ax.set_title("op-amp energy", loc="left")
    ax.legend(loc="upper right", fontsize=8)


def _peak_panels(ax_power, ax_volt, *, series, frame: pd.DataFrame, power_rating: float | None,
                 voltage_limit: float | None) -> None:
    """The op-amp's peak power against its rating, the actuator's peak voltage against its limit."""
    series(ax_power, "opamp_peak_power_W", "variable-source model (the run's)", "#000000")
    if "opamp_cs_peak_power_W" in frame.columns:
        series(ax_power, "opamp_cs_peak_power_W", "constant-source model", "#8c564b", "D", ":")
    if power_rating is not None:
        ax_power.axhline(power_rating, color="#d62728", ls="--", lw=1.2, gid="rating",
                         label=f"op-amp rating {power_rating:g} W")
    ax_power.set_yscale("log")
    ax_power.set_ylabel("peak op-amp dissipation [W]")
    ax_power.set_title("op-amp peak power against its rating", loc="left")
    ax_power.legend(loc="upper right", fontsize=8)

    series(ax_volt, "actuator_peak_voltage_V", "actuator pair peak voltage", "#e377c2")
    if voltage_limit is not None:
        ax_volt.axhline(voltage_limit, color="#d62728", ls="--", lw=1.2, gid="voltage_limit",
                        label=f"piezo limit {voltage_limit:.3g} V")
    ax_volt.set_yscale("log")
    ax_volt.set_ylabel("peak voltage [V]")
    ax_volt.set_title("actuator voltage against the piezo limit", loc="left")
    ax_volt.legend(loc="upper right", fontsize=8)


def _turns_ratio_axis(axes, *, n: np.ndarray, stability_limits: tuple[float | None, float | None],
                      legend_ax) -> None:
    """The shared symlog N axis, the stability limits and their unstable sides in every
    panel, and their legend in ``legend_ax``."""
    from matplotlib.patches import Patch

    finite_limits = [v for v in stability_limits if v is not None and np.isfinite(v)]
    lo = min([n.min(), *finite_limits]) * 1.18 if n.min() < 0 else n.min() - 1
    hi = max([n.max(), *finite_limits]) * 1.18 if n.max() > 0 else n.max() + 1
    small = float(np.min(np.abs(n[n != 0]))) if np.any(n != 0) else 1.0
    for ax in axes.ravel():
        ax.set_xscale("symlog", linthresh=2.0 * small, linscale=0.8)
        ax.set_xlim(lo, hi)
        for limit in finite_limits:
            ax.axvline(limit, color="#d62728", lw=1.2, ls="-.", gid="stability_limit",
                       label=f"stability limit N = {limit:.4g}")
            if limit < 0:
                ax.axvspan(lo, limit, color="#d62728", alpha=0.08, lw=0)
            else:
                ax.axvspan(limit, hi, color="#d62728", alpha=0.08, lw=0)
        symlog_x_ticks(ax, n)
    if finite_limits:
        handles = [Line2D([], [], color="#d62728", lw=1.2, ls="-.",
                          label="stability limits: N = " + ", ".join(f"{v:.5g}" for v in finite_limits)),
                   Patch(color="#d62728", alpha=0.15, lw=0, label="unstable beyond them"),
                   Line2D([], [], ls="none", marker="x", ms=8, mew=2, color="#d62728", label="an unstable run")]
        # In the damping panel's empty lower half, off the curves and the caption.
        legend_ax.legend(handles=handles, loc="lower center", fontsize=8.5, framealpha=0.9)
    for ax in axes[-1]:
        ax.set_xlabel("transformer turns ratio N [-] (symlog axis)")


def plot_mean_power_spectrum(*, frame: pd.DataFrame, primitives: Sequence[str], modes_Hz: Sequence[float],
                             title: str, caption: str | None = None) -> Figure:
    """Mean power of chosen primitives against forcing frequency (log-log), with the
    disturbance's injected power and the structure's modes marked.

    Parameters
    ----------
    frame : pandas.DataFrame
        ``mean_power`` rows of one run: ``frequency_Hz``, ``primitive``,
        ``mean_power_W``, ``injected_power_W``.
    primitives : sequence of str
        Primitives to draw; a negative mean power (a source absorbing) is drawn dashed,
        at its magnitude.
    modes_Hz : sequence of float
        Natural frequencies to mark [Hz].
    """
    with style_context():
        fig = Figure(figsize=(11, 7.5), layout="constrained")
        top, bottom = fig.subplots(2, 1, sharex=True, height_ratios=(3, 2))
        injected = frame.drop_duplicates("frequency_Hz").sort_values("frequency_Hz")
        nu = injected["frequency_Hz"].to_numpy(float)
        top.loglog(nu, injected["injected_power_W"].to_numpy(float), color="#555555", lw=2.0, label="injected")
        for name in primitives:
            rows = frame[frame["primitive"] == name].sort_values("frequency_Hz")
            if rows.empty:
                continue
            f = rows["frequency_Hz"].to_numpy(float)
            p = rows["mean_power_W"].to_numpy(float)
            color = color_for(name)
            positive = np.where(p > 0, p, np.nan)
            negative = np.where(p < 0, -p, np.nan)
            label = label_for(name)
            top.loglog(f, positive, color=color, label=label)
            top.loglog(f, negative, color=color, ls="--",
                       label=f"{label} (absorbing: -P)" if np.isfinite(negative).any() else None)
            bottom.semilogx(f, 100 * p / rows["injected_power_W"].to_numpy(float), color=color, label=label)
        for mode, where in enumerate(modes_Hz, start=1):
            if nu.size and nu.min() <= where <= nu.max():
                for ax in (top, bottom):
                    ax.axvline(where, color="#bbbbbb", lw=0.9, ls=":")
                top.annotate(f"mode {mode}\n{where:.4g} Hz", (where, 1.0), xycoords=("data", "axes fraction"),
                             xytext=(3, -24), textcoords="offset points", fontsize=8, color="#666666")
        top.set_ylabel("mean power [W]")
        top.legend(loc="lower left", fontsize=8, ncol=2)
        bottom.axhline(0.0, color="#999999", lw=0.8)
        bottom.set_ylabel("share of injected [%]")
        bottom.set_xlabel("forcing frequency [Hz]")
        finish_figure(fig, title=title, caption=caption)
    return fig
