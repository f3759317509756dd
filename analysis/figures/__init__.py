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
The package, one module per part:

- :mod:`analysis.figures.registry`: the registry (:data:`FIGURES`, :data:`RUN_FIGURES`,
  :data:`SWEEP_FIGURES`) and :func:`write_figures`;
- :mod:`analysis.figures.choice`: which run a figure reads, and how its caption names it;
- the figures by family: :mod:`~analysis.figures.smd`, :mod:`~analysis.figures.bpe`,
  :mod:`~analysis.figures.sweeps`, :mod:`~analysis.figures.run`,
  :mod:`~analysis.figures.supply`, :mod:`~analysis.figures.design`;
- :mod:`analysis.figures.cli`: the command (``__main__`` runs it).

To add a figure, decorate a function ``draw(*, root) -> Figure`` with
:func:`~analysis.figures.registry.register_figure` in the module of its family; raise
:class:`~analysis.figures.registry.MissingRunError` with a hint when its run is not in
the store. Its numbers come from :mod:`analysis.frames` and :mod:`analysis.studies`, its
drawing from :mod:`analysis.plots`.
"""

# The family modules register their figures when imported: all of them, here, in the
# order ``--list`` shows them.
from analysis.figures import smd, bpe, sweeps, run, supply, design  # noqa: F401, I001  (registers, in this order)
from analysis.figures.bpe import (BPE_CLOSED_LOOP_EXPERIMENTS, BPE_CONSTANT_SOURCE_EXPERIMENTS,
                                  BPE_OPEN_LOOP_EXPERIMENTS, CONSTANT_SOURCE_PRIMITIVES, MODEL_FIGURES_COMMAND,
                                  MODEL_NEUTRAL_OVERRIDES, SECTION_4_2_EXPERIMENTS, THESIS_MODEL, draw_bpe_tip_harmonic,
                                  draw_fig4_5, draw_fig4_6, draw_fig4_7, draw_fig4_8, draw_fig4_9, draw_fig4_10,
                                  draw_fig4_11, draw_fig4_12, draw_fig4_13, draw_fig4_14, draw_fig4_15, draw_figB_1,
                                  draw_n_sweep, keeps_thesis_model)
from analysis.figures.choice import (PARAMETER_SYMBOLS, describe_run, experiment_hint, format_w0, format_x0,
                                     pick_run, point_label, state_label)
from analysis.figures.cli import DEFAULT_OUT, DEFAULT_STORE, main
from analysis.figures.design import draw_front_bpe, draw_front_smd_lqr
from analysis.figures.registry import (DISTURBANCE_FIGURES, FIGURES, RUN_FIGURES, SUPPLY_AND_DESIGN_FIGURES,
                                       SWEEP_FIGURES, SWEEP_STUDY_FIGURES, FigureReport, FigureSpec, MissingRunError,
                                       Target, register_figure, register_run_figure, register_sweep_figure,
                                       run_figure_targets, save_figure, write_figures)
from analysis.figures.run import draw_run_panels, draw_run_shares
from analysis.figures.smd import (FIG4_3_COMMAND, draw_fig4_1, draw_fig4_2, draw_fig4_3, draw_fig4_4,
                                  draw_place_vs_lqr, draw_zeta_sweep_noise, place_vs_lqr_frame)
from analysis.figures.supply import (draw_supply_bpe_constant_source, draw_supply_bpe_variable_source,
                                     draw_supply_fig4_1, draw_supply_fig4_4)
from analysis.figures.sweeps import draw_ic_sweep, draw_ic_sweep_bpe, draw_sweep_panels, draw_sweep_shares
# Computations the figures use, importable from here as before the split.
from analysis.studies import (DENSE_FIT_RTOL, DENSE_POINTS_PER_PERIOD, dense_zoom, locus_arrays, n_sweep_frame,
                              stability_limits, study_key)

# The names the package had before it was split (notebooks and tests import them here).
__all__ = [
    "BPE_CLOSED_LOOP_EXPERIMENTS",
    "BPE_CONSTANT_SOURCE_EXPERIMENTS",
    "BPE_OPEN_LOOP_EXPERIMENTS",
    "CONSTANT_SOURCE_PRIMITIVES",
    "DEFAULT_OUT",
    "DEFAULT_STORE",
    "DENSE_FIT_RTOL",
    "DENSE_POINTS_PER_PERIOD",
    "DISTURBANCE_FIGURES",
    "FIG4_3_COMMAND",
    "FIGURES",
    "FigureReport",
    "FigureSpec",
    "MODEL_FIGURES_COMMAND",
    "MODEL_NEUTRAL_OVERRIDES",
    "MissingRunError",
    "PARAMETER_SYMBOLS",
    "RUN_FIGURES",
    "SECTION_4_2_EXPERIMENTS",
    "SUPPLY_AND_DESIGN_FIGURES",
    "SWEEP_FIGURES",
    "SWEEP_STUDY_FIGURES",
    "THESIS_MODEL",
    "Target",
    "dense_zoom",
    "describe_run",
    "draw_bpe_tip_harmonic",
    "draw_fig4_1",
    "draw_fig4_10",
    "draw_fig4_11",
    "draw_fig4_12",
    "draw_fig4_13",
    "draw_fig4_14",
    "draw_fig4_15",
    "draw_fig4_2",
    "draw_fig4_3",
    "draw_fig4_4",
    "draw_fig4_5",
    "draw_fig4_6",
    "draw_fig4_7",
    "draw_fig4_8",
    "draw_fig4_9",
    "draw_figB_1",
    "draw_front_bpe",
    "draw_front_smd_lqr",
    "draw_ic_sweep",
    "draw_ic_sweep_bpe",
    "draw_n_sweep",
    "draw_place_vs_lqr",
    "draw_run_panels",
    "draw_run_shares",
    "draw_supply_bpe_constant_source",
    "draw_supply_bpe_variable_source",
    "draw_supply_fig4_1",
    "draw_supply_fig4_4",
    "draw_sweep_panels",
    "draw_sweep_shares",
    "draw_zeta_sweep_noise",
    "experiment_hint",
    "format_w0",
    "format_x0",
    "keeps_thesis_model",
    "locus_arrays",
    "main",
    "n_sweep_frame",
    "pick_run",
    "place_vs_lqr_frame",
    "point_label",
    "register_figure",
    "register_run_figure",
    "register_sweep_figure",
    "run_figure_targets",
    "save_figure",
    "stability_limits",
    "state_label",
    "study_key",
    "write_figures",
]
