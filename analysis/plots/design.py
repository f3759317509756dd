"""Figure of a design study: a trade-off front of two objectives."""

from __future__ import annotations

import numpy as np
import pandas as pd
from matplotlib.figure import Figure

from analysis.plots.style import choose_scale, finish_figure, style_context


def plot_front(*, front: pd.DataFrame, title: str, x_label: str, y_label: str, parameter_label: str,
               caption: str | None = None, x_unit: str = "s", y_unit: str = "J") -> Figure:
    """A trade-off front of two objectives (both minimised) over a controller family.

    Parameters
    ----------
    front : pandas.DataFrame
        ``front`` rows of one front: ``x_value``, ``y_value``, ``pareto``, ``reference``,
        ``feasible``, ``values`` (the parameters' values; the first colours the points).
    title, x_label, y_label, parameter_label : str
        Axis labels without units (units are added).
    caption : str
    x_unit, y_unit : str

    Returns
    -------
    matplotlib.figure.Figure
        Every candidate coloured by its parameter (on a logarithmic colour scale when
        its values are positive and span a decade or more, as a log-spaced grid of
        weights does), the Pareto front joined, the reference design marked.
    """
    from matplotlib.colors import LogNorm

    data = front[np.isfinite(front["x_value"].astype(float)) & np.isfinite(front["y_value"].astype(float))]
    x = data["x_value"].to_numpy(dtype=float)
    y = data["y_value"].to_numpy(dtype=float)
    param = np.array([v[0] for v in data["values"]], dtype=float)
    fx, ux = choose_scale(x, unit=x_unit)
    fy, uy = choose_scale(y, unit=y_unit)
    with style_context():
        fig = Figure(figsize=(8.0, 6.0), layout="constrained")
        ax = fig.subplots()
        cand = ~data["reference"].to_numpy(dtype=bool)
        shown = param[cand & np.isfinite(param)]
        norm = None
        if shown.size and shown.min() > 0 and shown.max() >= 10 * shown.min():
            norm = LogNorm(vmin=float(shown.min()), vmax=float(shown.max()))
        scatter = ax.scatter(x[cand] * fx, y[cand] * fy, c=param[cand], cmap="viridis", norm=norm, s=28, zorder=2,
                             label="candidates")
        fig.colorbar(scatter, ax=ax, label=parameter_label)
        pareto = data["pareto"].to_numpy(dtype=bool)
        order = np.argsort(x[pareto])
        ax.plot(x[pareto][order] * fx, y[pareto][order] * fy, color="black", lw=1.2, zorder=1,
                label="Pareto front")
        ref = data["reference"].to_numpy(dtype=bool)
        if ref.any():
            on = "on the front" if bool(pareto[ref][0]) else "off the front"
            ax.scatter(x[ref] * fx, y[ref] * fy, marker="*", s=260, color="#d62728", edgecolor="black",
                       zorder=3, label=f"thesis design ({on})")
        ax.set_xlabel(f"{x_label} [{ux}]")
        ax.set_ylabel(f"{y_label} [{uy}]")
        ax.set_yscale("log")
        ax.legend(loc="best", fontsize=9)
        finish_figure(fig, title=title, caption=caption)
    return fig
