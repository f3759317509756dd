"""The BPE figures: thesis Figs. 4.5 to 4.15 and B.1 (the model figures read the stage
tables), the turns-ratio sweep, the harmonic tip force."""

from __future__ import annotations

import math
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np
import pandas as pd

from analysis import plots
from analysis.figures.choice import (describe_run, experiment_hint, find_sweep, format_x0, is_bpe_loop, opamp_model,
                                     pick_run, sweep_caption, with_note)
from analysis.figures.registry import MissingRunError, register_figure
from analysis.frames import pivot_ledger
from analysis.loaders import (load_ledger, load_mean_power, load_mode_shapes, load_open_loop_poles, load_root_locus,
                              load_runs, load_states, load_totals)
from analysis.selection import read_config_value, select_latest_run
from analysis.studies import (complex_poles, dense_zoom, locus_arrays, n_sweep_frame, settling_5pct,
                              stability_limits, study_key)

if TYPE_CHECKING:
    from matplotlib.figure import Figure


#: Experiments whose runs the BPE figures can be drawn from, in order of preference.
BPE_OPEN_LOOP_EXPERIMENTS = ("fig4_5", "fig4_6", "fig4_9")


BPE_CLOSED_LOOP_EXPERIMENTS = ("fig4_10", "fig4_11", "fig4_12", "fig4_13", "fig4_14")


BPE_CONSTANT_SOURCE_EXPERIMENTS = ("fig4_15",)


#: Primitive names that may carry the constant-source ("black box", Fig. 3.5) op-amp
#: power when a run evaluates both op-amp models; the first present is used.
CONSTANT_SOURCE_PRIMITIVES = ("opamp_constant_source", "opamp_black_box")


def _open_loop_run(root: Path, name: str) -> pd.Series:
    order = (name, *[e for e in BPE_OPEN_LOOP_EXPERIMENTS if e != name])
    return pick_run(root, experiments=order, predicate=lambda r: is_bpe_loop(r, loop="open"),
                    hint=experiment_hint(order) + " (an open-loop BPE run, system.loop=open)")


def _closed_loop_run(root: Path, name: str) -> pd.Series:
    order = (name, *[e for e in BPE_CLOSED_LOOP_EXPERIMENTS if e != name])
    return pick_run(
        root, experiments=order,
        predicate=lambda r: is_bpe_loop(r, loop="closed") and opamp_model(r) in (None, "variable_source"),
        hint=experiment_hint(order) + " (a closed-loop BPE run)",
    )


@register_figure("fig4_5", title="Open-loop BPE: energy dissipated by beam damping and stored energy")
def draw_fig4_5(*, root: Path) -> "Figure":
    """Thesis Fig. 4.5: energy transfer in the open-loop BPE system."""
    run = _open_loop_run(root, "fig4_5")
    ledger = load_ledger(root, run_ids=[run["run_id"]])
    return plots.plot_energy_balance(ledger=ledger, title="Thesis Fig. 4.5: energy transfer in the open-loop BPE system",
                                     caption=describe_run(run))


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


def _draw_modal(*, root: Path, run: pd.Series, title: str) -> "Figure":
    states = load_states(root, run_ids=[run["run_id"]])
    channels = [c for c in dict.fromkeys(states["channel"].astype(str)) if c.startswith("modal_displacement_")]
    if not channels:
        raise MissingRunError(f"run {run['run_id']} has no modal_displacement_* channels")
    labels = {c: f"mode {c.split('_')[2]}" for c in channels}
    return plots.plot_channels(states=states, channels=channels, title=title, caption=describe_run(run),
                               labels=labels, settling=settling_5pct(run, states, channels[0]))


@register_figure("fig4_9", title="Open-loop BPE: modal displacements")
def draw_fig4_9(*, root: Path) -> "Figure":
    """Thesis Fig. 4.9: open-loop modal displacement response."""
    run = _open_loop_run(root, "fig4_9")
    return _draw_modal(root=root, run=run, title="Thesis Fig. 4.9: open-loop modal displacements of the piezostructure")


#: Figs. 4.10, 4.12, 4.13 and 4.14 plot one study: their experiments compose the same
#: configuration (the closed loop at N = -5 from section 4.2's initial condition), each
#: figure a different primitive of it.
SECTION_4_2_EXPERIMENTS = ("fig4_10", "fig4_12", "fig4_13", "fig4_14")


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


@register_figure("fig4_10", title="Closed-loop BPE: stored energy and energy that left storage")
def draw_fig4_10(*, root: Path) -> "Figure":
    """Thesis Fig. 4.10: total energy transfer in the closed-loop BPE system."""
    run, note = _section_4_2_run(root, "fig4_10")
    ledger = load_ledger(root, run_ids=[run["run_id"]])
    return plots.plot_energy_balance(ledger=ledger,
                                     title="Thesis Fig. 4.10: total energy transfer in the closed-loop BPE system",
                                     caption=with_note(describe_run(run), note))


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
                                   caption=with_note(describe_run(run), note),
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
                            predicate=lambda r: is_bpe_loop(r, loop="closed") and opamp_model(r) == "constant_source")
    candidates = [] if run is None else [run]
    # A run evaluates both op-amp models when it carries the constant-source power as
    # a primitive of its own; the latest closed-loop run will do then.
    candidates += [runs.iloc[i] for i in range(len(runs) - 1, -1, -1) if is_bpe_loop(runs.iloc[i], loop="closed")]
    for row in candidates:
        names = set(load_totals(root, run_ids=[row["run_id"]], columns=["primitive"])["primitive"].astype(str))
        found = [p for p in CONSTANT_SOURCE_PRIMITIVES if p in names]
        if found:
            run, primitive = row, found[0]
            break
        if opamp_model(row) == "constant_source" and "opamp" in names:
            run, primitive = row, "opamp"
            break
    else:
        raise MissingRunError(experiment_hint(BPE_CONSTANT_SOURCE_EXPERIMENTS)
                              + " (a closed-loop BPE run with the constant-source op-amp power)")
    return _draw_bpe_primitive(root=root, name="fig4_15", primitive=primitive, time_limit=2.0, rating=True, run=run,
                               title="Thesis Fig. 4.15: total op-amp power, constant-source model (Fig. 3.5)")


#: The thesis' model of Figs. 4.7, 4.8 and B.1 as the runs table shows it (BEAM1.M's
#: stiffness, four modes, 1 % modal damping); a run's other parameters are the
#: defaults unless it overrides them (:func:`keeps_thesis_model`).
THESIS_MODEL = {"n_modes": 4, "stiffness_form": "thesis", "zeta": 0.01}


#: Overrides that leave the model of those figures alone: the turns ratio is the root
#: locus' own axis, and the op-amp model and the stage settings do not enter it.
MODEL_NEUTRAL_OVERRIDES = ("system.circuit.n_ratio", "system/opamp", "system.opamp.", "system.stages.")


#: The command whose run the model figures read: the default study (the thesis' loop) with
#: its root locus (off in other runs).
MODEL_FIGURES_COMMAND = "python -m pipeline system.stages.root_locus=true"


def keeps_thesis_model(run: pd.Series) -> bool:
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


def _model_run(root: Path, *, closed: bool, locus: bool = False) -> pd.Series:
    """The latest BPE run with the thesis' model (closed loop only, when ``closed``; with
    its root-locus stage on, when ``locus``)."""
    runs = load_runs(root, system="bpe")
    row = select_latest_run(
        runs, predicate=lambda r: keeps_thesis_model(r) and (not closed or is_bpe_loop(r, loop="closed"))
        and (not locus or r.get("system.stages.root_locus") is True))
    if row is None:
        loop = ("a closed-loop BPE run with its root locus" if locus else "a closed-loop BPE run") if closed \
            else "a BPE run"
        raise MissingRunError(f"run `{MODEL_FIGURES_COMMAND}` first ({loop} with the thesis' model: "
                              f"{', '.join(f'{k} = {v}' for k, v in THESIS_MODEL.items())}, not in a sweep)")
    return row


def _stage_table(frame: pd.DataFrame, *, run: pd.Series, table: str) -> pd.DataFrame:
    if frame.empty:
        raise MissingRunError(f"run {run['run_id']} has no {table} table (stored before runs wrote it, or "
                              f"with its stage turned off); run `{MODEL_FIGURES_COMMAND}` to make one")
    return frame


def _draw_root_locus(*, root: Path, sign: float, figure: str, thesis_range: str) -> "Figure":
    run = _model_run(root, closed=True, locus=True)
    run_id = run["run_id"]
    locus = _stage_table(load_root_locus(root, run_ids=[run_id]), run=run, table="root_locus")
    open_loop = _stage_table(load_open_loop_poles(root, run_ids=[run_id]), run=run, table="open_loop_poles")
    ratios, poles = locus_arrays(locus, sign=sign)
    limit = run.get("stability_limit_positive" if sign > 0 else "stability_limit_negative")
    limit = float(limit) if limit is not None and np.isfinite(limit) else None
    side = "positive" if sign > 0 else "negative"
    limit_text = f"unstable beyond N = {limit:.4g}" if limit is not None else "no stability limit stored"
    return plots.plot_root_locus(
        ratios=ratios, poles=poles, open_loop=complex_poles(open_loop.sort_values("pole")), unstable_at=limit,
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


@register_figure("n_sweep", title="BPE across the turns ratio N: settling, damping, op-amp energy and peaks, limits")
def draw_n_sweep(*, root: Path) -> "Figure":
    """The ``n_sweep`` study: every turns ratio of the newest BPE sweep over N."""
    members, sweep = find_sweep(root, experiment="n_sweep", system="bpe", parameter="n_ratio")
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
    caption = (f"{sweep_caption(sweep, members, ['system.circuit.n_ratio'])} \u00b7 {format_x0(first)} \u00b7 "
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
