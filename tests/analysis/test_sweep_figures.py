"""The figures of the sweep studies, drawn from a small real store.

The store (one module fixture, made in-process like the multiruns would make it: each
sweep's runs share a ``sweep_id`` and name their experiment):

- ``n_sweep``: four turns ratios of the BPE closed loop (801 samples each);
- ``place_vs_lqr``: dlqr and place, zeta = 0.15 and 0.7, both thesis initial conditions;
- ``ic_sweep``: the SMD under dlqr from three initial states;
- ``ic_sweep_bpe``: the BPE closed loop from two modal initial states.

Each test asserts something the figure could get wrong: one marker per sweep point, the
stability limits where the store puts them, bounds equal to the pipeline's own,
rounding drawn as 0, labels that do not overlap, bounded axes.
"""

from __future__ import annotations

import itertools
from pathlib import Path

import numpy as np
import pytest
from matplotlib.text import Text

from analysis.figures import (SWEEP_FIGURES, SWEEP_STUDY_FIGURES, Target, draw_ic_sweep, draw_ic_sweep_bpe,
                              draw_n_sweep, draw_place_vs_lqr, draw_run_panels, draw_run_shares, draw_sweep_panels,
                              draw_sweep_shares, run_figure_targets, write_figures)
from analysis.frames import ROUNDING_RTOL
from analysis.loaders import load_energy_allocation, load_root_locus, load_runs, load_totals
from analysis.plots.style import renderer
from tests.analysis.test_analysis_figures import assert_real_png
from tests.analysis.test_analysis_support import run_quietly, smd_run

#: Turns ratios of the small N sweep: both sides of N = 0, one far from it.
N_RATIOS = (-100.0, -5.0, 5.0, 20.0)
#: Initial states of the small SMD ic sweep [m, m/s].
IC_X0S = ([0.1, 0.0], [0.0, 1.0], [-1.0, 1.0])
#: Modal displacements of the small BPE ic sweep [m].
BPE_MODAL = ([0.0125], [0.0, 0.001])
DESIGNS = ("dlqr", "place")
ZETAS = (0.15, 0.7)
BPE_SAMPLES = 801
SMD_SAMPLES = 201

SWEEP_IDS = {"n_sweep": "test-n-sweep", "place_vs_lqr": "test-place-vs-lqr", "ic_sweep": "test-ic-sweep",
             "ic_sweep_bpe": "test-ic-sweep-bpe"}


def composed_run(root: Path, overrides: list[str]) -> str:
    """One run composed by Hydra from ``conf/`` with the command line's overrides."""
    from hydra import compose, initialize_config_dir

    from pipeline.cli.app import CONF_DIR, CONFIG_NAME
    from pipeline.config.schemas import register_configs

    register_configs()
    with initialize_config_dir(config_dir=str(CONF_DIR), version_base="1.3", job_name="sweep_figure_tests"):
        cfg = compose(config_name=CONFIG_NAME,
                      overrides=[*overrides, f"store.root={root}", "recording=off"])
    return run_quietly(cfg)


def build_sweep_store(root: Path) -> dict[str, list[str]]:
    """The four small sweeps of this module's docstring; run ids by experiment."""
    ids: dict[str, list[str]] = {name: [] for name in SWEEP_IDS}
    for ratio in N_RATIOS:
        ids["n_sweep"].append(composed_run(root, ["experiment=n_sweep", f"system.circuit.n_ratio={ratio}",
                                                  f"sim.samples={BPE_SAMPLES}", f"sweep_id={SWEEP_IDS['n_sweep']}"]))
    for design, zeta, (ic, x0) in itertools.product(DESIGNS, ZETAS, (("smd_fig4_1", [0.1, 0.0]),
                                                                     ("smd_fig4_4", [-1.0, -0.5]))):
        ids["place_vs_lqr"].append(smd_run(root, experiment="place_vs_lqr", sweep_id=SWEEP_IDS["place_vs_lqr"],
                                           controller__design=design, system__zeta=zeta, ic__name=ic, ic__x0=x0,
                                           sim__samples=SMD_SAMPLES))
    for x0 in IC_X0S:
        ids["ic_sweep"].append(smd_run(root, experiment="ic_sweep", sweep_id=SWEEP_IDS["ic_sweep"], ic__x0=x0,
                                       sim__samples=SMD_SAMPLES))
    for modal in BPE_MODAL:
        text = "[" + ",".join(f"{v:g}" for v in modal) + "]"
        ids["ic_sweep_bpe"].append(composed_run(root, ["experiment=ic_sweep_bpe", f"ic.modal_displacement={text}",
                                                       f"sim.samples={BPE_SAMPLES}",
                                                       f"sweep_id={SWEEP_IDS['ic_sweep_bpe']}"]))
    return ids


@pytest.fixture(scope="module")
def sweep_store(tmp_path_factory) -> tuple[Path, dict[str, list[str]]]:
    root = tmp_path_factory.mktemp("sweep_figures") / "store"
    return root, build_sweep_store(root)


# --------------------------------------------------------------------- helpers
def caption(fig) -> str:
    """The figure's small print, unwrapped."""
    return " ".join(" ".join(t.get_text() for t in fig.texts).split())


def overlapping_texts(fig, axes) -> list[tuple[str, str]]:
    """Pairs of visible, non-empty texts of ``axes`` (tick labels included) whose boxes overlap."""
    drawn = renderer(fig)
    texts = []
    for ax in axes:
        for text in ax.findobj(Text):
            if text.get_visible() and text.get_text().strip() and text.axes is ax:
                texts.append(text)
    boxes = [(t.get_text(), Text.get_window_extent(t, drawn)) for t in texts]
    return [(a, b) for (a, box_a), (b, box_b) in itertools.combinations(boxes, 2)
            if box_a.overlaps(box_b) and box_a.width > 0 and box_b.width > 0]


# --------------------------------------------------------------------- n_sweep
def test_n_sweep_draws_every_ratio_and_the_stored_stability_limits(sweep_store):
    root, ids = sweep_store
    fig = draw_n_sweep(root=root)
    runs = load_runs(root, run_ids=ids["n_sweep"])
    negative = float(runs["stability_limit_negative"].iloc[0])
    positive = float(runs["stability_limit_positive"].iloc[0])
    # The limits are those of the root locus the runs stored: stable inside, unstable beyond.
    locus = load_root_locus(root, run_ids=[ids["n_sweep"][0]])
    growth = locus.groupby("n_ratio")["real_per_s"].max()
    inside = growth[(growth.index > negative) & (growth.index < positive)]
    beyond = growth[(growth.index < negative - 1) | (growth.index > positive + 0.5)]
    assert (inside < 0).all() and len(beyond) and (beyond > 0).all()

    axes = fig.axes[:6]
    for ax in axes:
        limits = sorted(line.get_xdata()[0] for line in ax.get_lines() if line.get_gid() == "stability_limit")
        assert limits == pytest.approx([negative, positive], rel=1e-12)
        # Bounded: the sweep and both limits, not much more.
        lo, hi = ax.get_xlim()
        assert 1.0 * negative > lo > 1.5 * negative and 1.0 * positive < hi < 1.5 * positive
        for line in ax.get_lines():
            if line.get_gid() is None and line.get_label() and not line.get_label().startswith("_") \
                    and "not settled" not in line.get_label():
                assert sorted(line.get_xdata()) == sorted(N_RATIOS), line.get_label()
    # One point per ratio, at the runs' values.
    ax_power = axes[4]
    (vs,) = [line for line in ax_power.get_lines() if line.get_label().startswith("variable-source")]
    by_ratio = runs.set_index("n_ratio")["opamp_peak_power_W"]
    assert np.allclose(vs.get_ydata(), by_ratio.loc[list(vs.get_xdata())].to_numpy(), rtol=1e-12)
    (rating,) = [line for line in ax_power.get_lines() if line.get_gid() == "rating"]
    assert rating.get_ydata()[0] == pytest.approx(0.57)
    (limit,) = [line for line in axes[5].get_lines() if line.get_gid() == "voltage_limit"]
    assert limit.get_ydata()[0] == pytest.approx(float(runs["patch_voltage_limits_V"].iloc[0][0]))
    # The damping panel: the slowest pole's damping ratio, positive for a stable loop.
    (zeta,) = [line for line in axes[1].get_lines() if line.get_gid() is None and line.get_label()[0] != "_"]
    assert np.all(np.asarray(zeta.get_ydata()) > 0)
    assert not overlapping_texts(fig, axes[4:]), "tick labels of the N axis overlap"
    assert "x0: q1 = 12.5 mm" in caption(fig)


# --------------------------------------------------------------------- place_vs_lqr
def test_place_vs_lqr_shows_designs_by_zeta_for_both_initial_conditions(sweep_store):
    root, ids = sweep_store
    fig = draw_place_vs_lqr(root=root)
    axes = np.array(fig.axes[:8]).reshape(4, 2)
    titles = [ax.get_title(loc="left") for ax in axes[0]]
    assert titles[0].startswith("x0 = (0.1 m, 0 m/s)") and titles[1].startswith("x0 = (-1 m, -0.5 m/s)")
    runs = load_runs(root, run_ids=ids["place_vs_lqr"])
    totals = load_totals(root, run_ids=ids["place_vs_lqr"], primitives=["force"]).set_index("run_id")
    for column, x0 in enumerate(([0.1, 0.0], [-1.0, -0.5])):
        for design in DESIGNS:
            (line,) = [ln for ln in axes[1, column].get_lines() if ln.get_label() == design]
            assert list(line.get_xdata()) == list(ZETAS)
            mine = runs[(runs["controller"] == design) & runs["x0"].map(lambda v, x0=x0: list(v) == x0)]
            expected = [100 * totals.loc[r, "share_total_of_initial"] for r in mine.sort_values("zeta")["run_id"]]
            assert np.allclose(line.get_ydata(), expected, rtol=1e-12)
            (force,) = [ln for ln in axes[2, column].get_lines() if ln.get_label() == design]
            assert np.allclose(force.get_ydata(), mine.sort_values("zeta")["peak_input"].to_numpy(), rtol=1e-12)
    # One unit per row across both columns, no offset or multiplier on an axis.
    for row in axes:
        assert len({ax.get_ylabel() for ax in row}) == 1
    renderer(fig)
    assert all(not ax.yaxis.get_offset_text().get_text() for ax in axes.ravel())
    # Whole-transient split: the damper takes W(0) plus what the source supplied.
    for column in range(2):
        for design in DESIGNS:
            damper = [ln for ln in axes[0, column].get_lines() if ln.get_label() == design][0].get_ydata()
            source = [ln for ln in axes[1, column].get_lines() if ln.get_label() == design][0].get_ydata()
            assert np.allclose(np.asarray(damper), 100 + np.asarray(source), atol=1e-6)


def test_design_sweep_writes_each_row_in_one_unit_without_a_multiplier():
    """Peak powers of milliwatts in one column and watts in the other: one prefix for
    the row, tick labels in it (no "+1e-3" offset beside them)."""
    import pandas as pd

    from analysis.plots import plot_design_sweep

    rows = []
    for label, power in (("small", 1.0e-3), ("large", 0.8)):
        for design in ("dlqr", "place"):
            for zeta in (0.1, 0.5):
                rows.append({"design": design, "zeta": zeta, "ic_label": label, "damper_share": 0.5,
                             "source_share": -0.5, "peak_force_N": 1.0 + zeta / 100,
                             "peak_source_power_W": power * (1 + zeta / 1000 + (design == "place") / 1000)})
    fig = plot_design_sweep(frame=pd.DataFrame(rows), title="t")
    axes = np.array(fig.axes[:8]).reshape(4, 2)
    renderer(fig)
    assert [ax.get_ylabel() for ax in axes[3]] == ["peak source power [mW]"] * 2
    assert all(not ax.yaxis.get_offset_text().get_text() for ax in axes.ravel())
    small = [ln for ln in axes[3, 0].get_lines() if ln.get_label() == "dlqr"][0]
    assert np.allclose(small.get_ydata(), [1.0001, 1.0005])


# --------------------------------------------------------------------- ic sweeps
@pytest.mark.parametrize("experiment, draw, source", [("ic_sweep", draw_ic_sweep, "force"),
                                                      ("ic_sweep_bpe", draw_ic_sweep_bpe, "opamp_source")])
def test_ic_sweep_marks_each_run_inside_the_pipelines_bounds(sweep_store, experiment, draw, source):
    from pipeline.energy.allocation import extreme_initial_conditions

    root, ids = sweep_store
    fig = draw(root=root)
    ax_points = fig.axes[1]  # right of the plane or the extreme states (a colour bar comes after)
    (points,) = [line for line in ax_points.get_lines() if line.get_gid() == "point"]
    totals = load_totals(root, run_ids=ids[experiment], primitives=[source]).set_index("run_id")
    runs = load_runs(root, run_ids=ids[experiment])
    assert len(points.get_xdata()) == len(ids[experiment])
    expected = [100 * totals.loc[r, "share_total_of_initial"] for r in runs.sort_values("created_utc")["run_id"]]
    assert np.allclose(sorted(points.get_ydata()), sorted(expected), rtol=1e-12)
    extremes = extreme_initial_conditions(allocation=load_energy_allocation(root, run_id=ids[experiment][-1]),
                                          primitive=source)
    bounds = sorted(line.get_ydata()[0] for line in ax_points.get_lines() if line.get_gid() == "bound")
    assert bounds == pytest.approx([100 * extremes.min_share, 100 * extremes.max_share], rel=1e-9)
    assert all(bounds[0] - 1e-9 <= y <= bounds[1] + 1e-9 for y in points.get_ydata())
    # The x0 each run started from, not the ic option's name (a sweep over ic.x0 keeps it).
    # Each tick: the x0, then its run's share (off the bound lines, where a label beside
    # the marker sat).
    ticks = [t.get_text().split("\n") for t in ax_points.get_xticklabels()]
    assert [share for _, share in ticks] == [f"{v:.3g} %" for v in points.get_ydata()]
    labels = [label for label, _ in ticks]
    if experiment == "ic_sweep":
        assert labels == ["(0.1 m, 0 m/s)", "(0 m, 1 m/s)", "(-1 m, 1 m/s)"]
        assert "smd_fig4_1" not in caption(fig)
    else:
        assert labels == ["q1 = 12.5 mm", "q2 = 1 mm"]
        # The op-amp source's largest share dwarfs the runs': a log scale beyond 100 %.
        assert ax_points.get_yscale() == "symlog"
    lo, hi = ax_points.get_ylim()
    assert lo < bounds[0] and hi > bounds[1] and hi - lo < 10 * (abs(bounds[0]) + abs(bounds[1]) + 100)
    assert not overlapping_texts(fig, [ax_points])
    # No text inside the panel (a value, the legend) lies across a bound line.
    drawn = renderer(fig)
    frame = ax_points.get_window_extent(drawn)
    lines_px = [ax_points.transData.transform((0.0, y))[1] for y in bounds]
    inside = [t for t in ax_points.findobj(Text) if t.get_visible() and t.get_text().strip()
              and frame.contains(*t.get_window_extent(drawn).get_points().mean(axis=0))]
    for text in inside:
        box = text.get_window_extent(drawn)
        assert not any(box.y0 <= y <= box.y1 for y in lines_px), text.get_text()


@pytest.mark.parametrize("experiment, draw, source", [("ic_sweep", draw_ic_sweep, "force"),
                                                      ("ic_sweep_bpe", draw_ic_sweep_bpe, "opamp_source")])
def test_ic_sweep_answers_when_power_flows_into_or_out_of_the_source(sweep_store, experiment, draw, source):
    """The study's question (conf/experiment/ic_sweep.yaml): when power first flows into
    or out of the source, from each x0."""
    from matplotlib.collections import PolyCollection

    from analysis.loaders import load_ledger

    root, ids = sweep_store
    fig = draw(root=root)
    (ax_flow,) = [ax for ax in fig.axes if ax.get_title(loc="left").startswith("when power flows")]
    runs = load_runs(root, run_ids=ids[experiment]).sort_values("created_utc")
    totals = load_totals(root, run_ids=ids[experiment], primitives=[source]).set_index("run_id")
    rows = [t.get_text() for t in ax_flow.get_yticklabels()]
    assert len(rows) == len(runs)
    notes = sorted((t for t in ax_flow.texts if "sign changes" in t.get_text()), key=lambda t: t.get_position()[1])
    bands = [c for c in ax_flow.collections if isinstance(c, PolyCollection) and c.get_gid() == "flow"]
    for row, run_id in enumerate(runs["run_id"]):
        ledger = load_ledger(root, run_ids=[run_id], primitives=[source]).sort_values("sample")
        p = ledger["power_W"].to_numpy()
        first = p[np.abs(p) > 1e-12 * np.abs(p).max()][0]
        note = notes[row].get_text()
        assert note.startswith(f"first {'out of it' if first > 0 else 'into it'}; "
                               f"{int(totals.loc[run_id, 'sign_changes'])} sign changes")
        # The bands of this row cover the run's horizon (but where the power is 0, as at
        # a start from rest), red (supplied) where p > 0.
        spans = [(path.vertices[:, 0].min(), path.vertices[:, 0].max(), tuple(np.round(c.get_facecolor()[0][:3], 3)))
                 for c in bands for path in c.get_paths()
                 if abs(path.vertices[:, 1].mean() - row) < 0.4]
        covered = sum(b - a for a, b, _ in spans)
        t = ledger["time_s"].to_numpy()
        zero = np.abs(p) <= 1e-12 * np.abs(p).max()
        assert t[-1] - t[0] - covered <= np.count_nonzero(zero) * np.max(np.diff(t)) + 1e-12
        red = [(a, b) for a, b, color in spans if color[0] > 0.5]
        assert all(np.all(p[(t > a) & (t < b)] >= 0) for a, b in red)
    assert not overlapping_texts(fig, [ax_flow])


# --------------------------------------------------------------------- per-experiment sweep figures
def test_sweep_shares_show_every_point_with_rounding_as_zero(sweep_store):
    root, ids = sweep_store
    fig = draw_sweep_shares(root=root, sweep_id=SWEEP_IDS["n_sweep"])
    ax = fig.axes[0]
    image = ax.get_images()[0].get_array()
    assert image.shape[1] == len(N_RATIOS)
    assert [t.get_text() for t in ax.get_xticklabels()] == [f"N = {n:g}" for n in N_RATIOS]
    rows = [t.get_text().split(" (")[0] for t in ax.get_yticklabels()]
    totals = load_totals(root, run_ids=ids["n_sweep"], primitives=["transformer"])
    w0 = load_runs(root, run_ids=ids["n_sweep"])["initial_energy_J"].to_numpy()
    # The ideal transformer's energy is rounding: not exactly 0 in the store, 0 in the figure.
    assert (totals["energy_end_J"].abs() > 0).any()
    assert (totals["energy_end_J"].abs() < ROUNDING_RTOL * w0.max()).all()
    assert np.all(image[rows.index("transformer")] == 0)
    cells = [t.get_text() for t in ax.texts]
    assert cells[rows.index("transformer") * len(N_RATIOS):][:len(N_RATIOS)] == ["0"] * len(N_RATIOS)
    # The colour scale spans the data (the output resistor's thousands of per cent).
    norm = ax.get_images()[0].norm
    assert norm.vmax == pytest.approx(np.nanmax(np.abs(image)))


def test_sweep_panels_draw_one_line_per_point(sweep_store):
    root, ids = sweep_store
    fig = draw_sweep_panels(root=root, sweep_id=SWEEP_IDS["ic_sweep"])
    for ax in fig.axes:
        traces = [line for line in ax.get_lines() if not line.get_label().startswith("_")]
        assert len(traces) == len(IC_X0S), ax.get_title(loc="left")
    assert [t.get_text() for t in fig.legends[0].get_texts()] == ["x0 = (0.1 m, 0 m/s)", "x0 = (0 m, 1 m/s)",
                                                                  "x0 = (-1 m, 1 m/s)"]


@pytest.mark.slow
def test_every_experiment_that_is_a_sweep_gets_its_sweep_figures(sweep_store, tmp_path):
    root, _ = sweep_store
    targets = run_figure_targets(root, None)
    assert {name: targets[name] for name in SWEEP_IDS} == {name: Target("sweep", sweep_id)
                                                           for name, sweep_id in SWEEP_IDS.items()}
    report = write_figures(root=root, out=tmp_path, names=SWEEP_STUDY_FIGURES)
    assert not report.failed, report.failed
    for name in [*SWEEP_STUDY_FIGURES, *(f"{kind}_{e}" for kind in SWEEP_FIGURES for e in SWEEP_IDS)]:
        assert_real_png(tmp_path / f"{name}.png")


# --------------------------------------------------------------------- one point of a sweep
def test_shares_of_a_high_gain_point_stay_readable(sweep_store):
    root, ids = sweep_store
    run_id = ids["n_sweep"][0]  # N = -100: the source supplies thousands of per cent of W(0)
    fig = draw_run_shares(root=root, run_id=run_id)
    ax_bar, ax_balance = fig.axes[0], fig.axes[1]
    totals = load_totals(root, run_ids=[run_id]).set_index("primitive")
    assert totals.loc["opamp_source", "share_of_initial"] > 10  # more than 1000 %
    assert ax_bar.get_xscale() == "symlog"
    lo, hi = ax_bar.get_xlim()
    biggest = 100 * totals.loc[totals["kind"] != "aggregate", "share_of_initial"].abs().max()
    assert hi == -lo and biggest < hi <= 2 * biggest
    assert not overlapping_texts(fig, [ax_balance]), "labels of the balance overlap"
    assert not overlapping_texts(fig, [ax_bar]), "labels of the shares overlap"
    # Rounding drawn as 0: the transformer's bar and its figures.
    order = [t.get_text().split("\n")[0] for t in ax_bar.get_yticklabels()]
    bar = ax_bar.patches[order.index("transformer")]
    assert bar.get_width() == 0
    assert "0 J (rounding)" in [t.get_text().split("\n")[-1] for t in ax_bar.texts]


def test_panels_symlog_axes_keep_clear_ticks_and_hide_the_rounding_step():
    """A sweep whose peaks span twelve decades (one point near the rounding threshold):
    the symlog panel opens at most four decades below its peak, so that neither the
    decades' tick labels pile up at zero nor a trace set to 0 below 1e-12 W(0) drops
    visibly, and no two tick labels overlap."""
    import pandas as pd

    from analysis.plots import plot_sweep_panels
    from analysis.plots.sweeps import SYMLOG_LINEAR_FRACTION

    t = np.linspace(0.0, 1.0, 201)
    rows = []
    scales = {"a": 1.0, "b": 1e-3, "c": 1e-7, "d": 3e-11}
    for run, scale in scales.items():
        energy = scale * (1 - np.exp(-5 * t)) * np.where(t < 0.5, 1.0, -1.0)
        power = np.gradient(energy, t)
        for name, kind, e, p in (("src", "source", energy, power), ("damper", "dissipator", np.abs(energy), power)):
            rows.append(pd.DataFrame({"run_id": run, "primitive": name, "kind": kind, "sample": np.arange(t.size),
                                      "time_s": t, "power_W": p, "energy_J": e}))
    ledger = pd.concat(rows, ignore_index=True)
    fig = plot_sweep_panels(ledger=ledger, labels={r: f"point {r}" for r in scales}, initial_energy=dict.fromkeys(
        scales, 1.0), title="t")
    symlog = [ax for ax in fig.axes if ax.get_yscale() == "symlog"]
    assert symlog
    for ax in symlog:
        peak = max(float(np.max(np.abs(line.get_ydata()))) for line in ax.get_lines() if line.get_label() in
                   {f"point {r}" for r in scales})
        linthresh = ax.yaxis.get_transform().linthresh
        assert linthresh >= SYMLOG_LINEAR_FRACTION * peak * (1 - 1e-9)
        labels = [t for t in ax.get_yticklabels() if t.get_text()]
        assert "0" in [t.get_text() for t in labels] and len(labels) >= 2
        lo, hi = ax.get_ylim()
        assert all(lo <= t.get_position()[1] <= hi for t in labels)
    assert not overlapping_texts(fig, symlog)


def test_panels_draw_rounding_as_zero(sweep_store):
    root, ids = sweep_store
    fig = draw_run_panels(root=root, run_id=ids["n_sweep"][1])
    titled = {ax.get_title(loc="left"): ax for ax in fig.axes}
    (power_title,) = [t for t in titled if t.startswith("transformer (coupling): power")]
    assert "rounding" in power_title
    assert np.all(titled[power_title].get_lines()[0].get_ydata() == 0)
    (beam,) = [t for t in titled if t.startswith("beam_damping (dissipator): power")]
    assert "rounding" not in beam and np.any(titled[beam].get_lines()[0].get_ydata() != 0)
