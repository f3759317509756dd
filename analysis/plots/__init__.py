"""Drawing functions: frames in, :class:`matplotlib.figure.Figure` out.

Every function builds a free-standing ``Figure`` (no pyplot, no global state, no
display; saving to PNG renders with Agg) from frames of :mod:`analysis.loaders` and
:mod:`analysis.frames`, and knows nothing about the store or the thesis' figure
numbers (that is :mod:`analysis.figures`). Values are plotted in SI units with a
decimal prefix chosen per axis (J, mJ, uJ, ...), and the unit is in every axis label.
Signs follow "Conventions" in docs/concepts.md (positive out of sources, into everything
else).

One module per family, one style for all:

- :mod:`analysis.plots.style`: matplotlib settings, colours, axis scales, the title and
  caption strip, tick and label helpers; a primitive's label and colour come from its
  system's plug-in (``display``, through :mod:`pipeline.io.display`), else its name and a
  colour made from it;
- :mod:`analysis.plots.run`: one run (power and energy, balance, zoom, shares, panels,
  channels);
- :mod:`analysis.plots.smd`, :mod:`analysis.plots.bpe`: the two systems' studies;
- :mod:`analysis.plots.sweeps`: whole sweeps;
- :mod:`analysis.plots.supply`, :mod:`analysis.plots.design`: supply buffers, design fronts.

Every public drawing function is also reachable here (``analysis.plots.plot_sweep``).
"""

from analysis.plots.bpe import plot_mean_power_spectrum, plot_mode_shapes, plot_root_locus, plot_turns_ratio_sweep
from analysis.plots.design import plot_front
from analysis.plots.run import (plot_channels, plot_energy_balance, plot_energy_shares, plot_power_energy,
                                plot_power_zoom, plot_primitive_panels)
from analysis.plots.smd import plot_design_sweep, plot_mean_power_sweep
from analysis.plots.style import (DESIGN_STYLES, FALLBACK_COLORS, KIND_COLORS, STORED_COLOR, STYLE, SYMLOG_SHARE_PCT,
                                  choose_scale, color_for, format_quantity, generated_color, label_for,
                                  primitive_display)
from analysis.plots.supply import plot_supply
from analysis.plots.sweeps import (LEGEND_POINTS, plot_initial_condition_shares, plot_sweep, plot_sweep_panels,
                                   plot_sweep_shares)
from analysis.signals import ENVELOPE_POINTS, dominant_frequency, envelope, sign_crossings

__all__ = [
    "FALLBACK_COLORS",
    "KIND_COLORS",
    "STORED_COLOR",
    "STYLE",
    "DESIGN_STYLES",
    "SYMLOG_SHARE_PCT",
    "LEGEND_POINTS",
    "ENVELOPE_POINTS",
    "color_for",
    "label_for",
    "primitive_display",
    "generated_color",
    "choose_scale",
    "format_quantity",
    "dominant_frequency",
    "envelope",
    "sign_crossings",
    "plot_power_energy",
    "plot_energy_balance",
    "plot_power_zoom",
    "plot_sweep",
    "plot_energy_shares",
    "plot_turns_ratio_sweep",
    "plot_design_sweep",
    "plot_initial_condition_shares",
    "plot_sweep_shares",
    "plot_sweep_panels",
    "plot_primitive_panels",
    "plot_channels",
    "plot_root_locus",
    "plot_mode_shapes",
    "plot_supply",
    "plot_front",
    "plot_mean_power_sweep",
    "plot_mean_power_spectrum",
]
