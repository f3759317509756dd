"""The one style of every figure: matplotlib settings, the primitives' labels and colours
(declared by each system's plug-in, read through :mod:`pipeline.io.display`), the colours
of kinds and of the SMD designs, axis scales with a decimal prefix, the title and caption
strip, tick and label helpers. Importing it changes nothing globally (figures are drawn
inside :func:`style_context`)."""

from __future__ import annotations

import colorsys
import math
import zlib
from typing import Iterable

import numpy as np
from matplotlib.figure import Figure

from pipeline.io.display import PrimitiveDisplay, display_table


#: Colours of series that are no primitive (channels, designs without a style of their own),
#: in the order they are drawn.
FALLBACK_COLORS = ("#393b79", "#637939", "#8c6d31", "#843c39", "#7b4173", "#3182bd", "#e6550d")

#: Colours of the primitives' kinds (the shares' bars).
KIND_COLORS = {
    "storage": "#2ca02c",
    "dissipator": "#1f77b4",
    "source": "#d62728",
    "coupling": "#7f7f7f",
    "aggregate": "#9467bd",
}

#: The total stored energy W(t).
STORED_COLOR = "#222222"


#: Matplotlib settings for every figure (drawn inside ``rc_context``, so importing
#: this module changes nothing globally).
STYLE = {
    "font.size": 10,
    "axes.titlesize": 11,
    "axes.labelsize": 10,
    "legend.fontsize": 9,
    "axes.grid": True,
    "grid.alpha": 0.3,
    "axes.spines.top": False,
    "axes.spines.right": False,
    "figure.dpi": 110,
    "savefig.dpi": 110,
}


_PREFIXES = ((1.0, ""), (1e-3, "m"), (1e-6, "\u00b5"), (1e-9, "n"), (1e-12, "p"), (1e-15, "f"), (1e-18, "a"))


def primitive_display(name: str) -> PrimitiveDisplay:
    """How a primitive is drawn: the label and colour its system's plug-in declares
    (:func:`pipeline.io.display.display_table`), else its name and a colour made from it.

    Parameters
    ----------
    name : str
        Primitive name as the store has it, e.g. ``damper``.

    Returns
    -------
    PrimitiveDisplay
        The same for a name in every figure, also for a primitive no system declares
        (a new system's figures are readable without editing :mod:`analysis`).
    """
    declared = display_table().get(name)
    return declared if declared is not None else PrimitiveDisplay(label=name, color=generated_color(name))


def generated_color(name: str) -> str:
    """A colour made from a name: the same name gets the same colour in every figure and
    run, different names hues about 0.62 turns apart per step of their hash."""
    hue = (zlib.crc32(name.encode()) * 0.6180339887) % 1.0
    red, green, blue = colorsys.hls_to_rgb(hue, 0.42, 0.62)
    return "#{:02x}{:02x}{:02x}".format(*(round(255 * c) for c in (red, green, blue)))


def color_for(name: str) -> str:
    """Colour of a primitive (:func:`primitive_display`)."""
    return primitive_display(name).color


def label_for(name: str) -> str:
    """Legend label of a primitive (:func:`primitive_display`)."""
    return primitive_display(name).label


def choose_scale(values: Iterable[float] | np.ndarray, *, unit: str) -> tuple[float, str]:
    """Decimal prefix for plotting values of one axis.

    Parameters
    ----------
    values : array_like
        The values that will share the axis [unit].
    unit : str
        SI unit, e.g. ``J`` or ``W``.

    Returns
    -------
    factor : float
        Multiply the values by this before plotting.
    label : str
        The prefixed unit, e.g. ``mJ``.
    """
    arr = np.asarray(list(values) if not isinstance(values, np.ndarray) else values, dtype=float)
    finite = np.abs(arr[np.isfinite(arr)])
    peak = float(finite.max()) if finite.size else 0.0
    if peak == 0.0 or peak >= 1.0:
        return 1.0, unit
    for scale, prefix in _PREFIXES:
        if peak >= scale:
            return 1.0 / scale, prefix + unit
    # Below atto-units the values are rounding noise; leave them unscaled.
    return 1.0, unit


def format_quantity(value: float, *, unit: str, digits: int = 3) -> str:
    """``0.0015186 J`` -> ``1.52 mJ`` (for legends and annotations)."""
    if value is None or not math.isfinite(value):
        return "n/a"
    if value == 0.0:
        return f"0 {unit}"
    factor, label = choose_scale(np.array([value]), unit=unit)
    return f"{value * factor:.{digits}g} {label}"


def style_context():
    import matplotlib

    return matplotlib.rc_context(STYLE)


def finish_figure(fig: Figure, *, title: str, caption: str | None) -> None:
    """Title on top, caption (wrapped) in a strip kept free at the bottom."""
    import textwrap

    fig.suptitle(title, fontsize=13)
    width_in, height_in = fig.get_size_inches()
    bottom = 0.0
    if caption:
        # About 15 characters of 8-point text per inch of figure width.
        lines = textwrap.wrap(caption, width=max(40, int(15 * width_in)), break_on_hyphens=False)
        fig.text(0.008, 0.006, "\n".join(lines), ha="left", va="bottom", fontsize=8, color="#444444")
        bottom = (len(lines) * 10.5 + 6.0) / (72.0 * height_in)
    fig.get_layout_engine().set(rect=(0.0, bottom, 1.0, 1.0 - bottom))


def renderer(fig: Figure):
    """The Agg renderer of a laid-out figure (the layout engine has run)."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg

    if not isinstance(fig.canvas, FigureCanvasAgg):
        FigureCanvasAgg(fig)
    fig.canvas.draw()
    return fig.canvas.get_renderer()


#: Above this share of W(0) [%] the per-primitive axis of :func:`plot_energy_shares`
#: turns logarithmic beyond +-100 % (symlog).
SYMLOG_SHARE_PCT = 300.0


def percent_formatter():
    from matplotlib.ticker import FuncFormatter

    return FuncFormatter(lambda v, _: f"{v:,.0f}".replace(",", "\u2009"))


#: Colours and markers of the SMD designs, kept across the sweep figures.
DESIGN_STYLES = {
    "dlqr": {"color": "#1f77b4", "marker": "o", "ms": 9, "mfc": "none", "mew": 1.6, "lw": 2.6},
    "place": {"color": "#ff7f0e", "marker": "s", "ms": 5, "lw": 1.4},
    "lqr": {"color": "#2ca02c", "marker": "^", "ms": 5, "lw": 1.2},
    "energy_lqr": {"color": "#9467bd", "marker": "D", "ms": 5, "lw": 1.4},
}


def symlog_x_ticks(ax, values: np.ndarray) -> None:
    """Candidate ticks for a symlog axis: 0 and 1-2-5 steps within the range, none in
    the linear part closer to 0 than the smallest swept value (thinned to labels that
    do not overlap by :func:`thin_tick_labels` once the figure is laid out)."""
    lo, hi = ax.get_xlim()
    steps = [m * 10**e for e in range(0, 6) for m in (1, 2, 5)]
    ticks = sorted({0.0, *[v for v in steps if v <= hi], *[-v for v in steps if -v >= lo]})
    small = float(np.min(np.abs(values[values != 0]))) if np.any(values != 0) else 1.0
    ticks = [v for v in ticks if v == 0 or abs(v) >= small]
    ax.set_xticks(ticks, [f"{v:g}" for v in ticks])


def align_zeros(ax, twin) -> None:
    """Set the y limits of ``ax`` and its twin so that their zeros are level.

    Each axis keeps its own range of data; the one whose zero sits lower in its frame
    sets where both zeros go, and the other gains room below (or above) its zero.
    """
    def zero_fraction(lo: float, hi: float) -> float:
        return min(max(-lo / (hi - lo), 0.0), 1.0) if hi > lo else 0.5

    limits = [a.get_ylim() for a in (ax, twin)]
    # Every range is widened to hold 0 first (a twin of energies that are all positive).
    limits = [(min(lo, 0.0), max(hi, 0.0)) for lo, hi in limits]
    f = max(zero_fraction(lo, hi) for lo, hi in limits)
    for a, (lo, hi) in zip((ax, twin), limits):
        if hi <= lo:
            continue
        if f >= 1.0:
            a.set_ylim(lo, 0.0)
        elif hi > 0:
            a.set_ylim(-f / (1.0 - f) * hi, hi)
        else:
            a.set_ylim(lo, -lo * (1.0 - f) / f if f > 0 else hi)


def thin_tick_labels(fig: Figure, axes: Iterable, *, pad_px: float = 12.0, formatter=None, axis: str = "x") -> None:
    """Drop ticks whose labels would overlap a kept neighbour.

    Ticks are kept in this order while they overlap no kept label: 0, the decades
    (largest ``|value|`` first), then the crowded 2s and 5s.

    Parameters
    ----------
    fig : Figure
        Laid out here (:func:`renderer`).
    axes : iterable of Axes
    pad_px : float
        Least gap between two labels [pixels].
    formatter : callable, optional
        ``formatter(value, pos) -> str`` for the kept labels (default ``%g``).
    axis : {"x", "y"}
        Which axis' ticks.
    """
    drawn = renderer(fig)
    index = 0 if axis == "x" else 1
    for ax in axes:
        labels = [t for t in (ax.get_xticklabels() if axis == "x" else ax.get_yticklabels()) if t.get_text()]
        if not labels:
            continue
        lo_hi = ax.get_xlim() if axis == "x" else ax.get_ylim()
        lo, hi = min(lo_hi), max(lo_hi)
        # On y, only the labels inside the axis are drawn (matplotlib hides the others).
        boxes = {float(t.get_position()[index]): t.get_window_extent(drawn) for t in labels
                 if axis == "x" or lo <= float(t.get_position()[index]) <= hi}
        texts = {float(t.get_position()[index]): t.get_text() for t in labels}

        def rank(v: float) -> tuple:
            mantissa = abs(v) / 10 ** math.floor(math.log10(abs(v))) if v else 1.0
            return (v != 0, round(mantissa) != 1, -abs(v))

        def apart(a, b) -> bool:
            if axis == "x":
                return a.x1 + pad_px < b.x0 or b.x1 + pad_px < a.x0
            return a.y1 + pad_px < b.y0 or b.y1 + pad_px < a.y0

        kept: list[float] = []
        for value in sorted(boxes, key=rank):
            if all(apart(boxes[value], boxes[k]) for k in kept):
                kept.append(value)
        kept.sort()
        names = [formatter(v, None) if formatter else (texts[v] if axis == "y" else f"{v:g}") for v in kept]
        if axis == "x":
            ax.set_xticks(kept, names)
        else:
            ax.set_yticks(kept, names)
