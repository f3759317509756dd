"""Figures from the store: every registered figure written as a real, non-blank PNG."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from analysis.figures import (DISTURBANCE_FIGURES, FIGURES, RUN_FIGURES, SUPPLY_AND_DESIGN_FIGURES, SWEEP_STUDY_FIGURES,
                              draw_fig4_6, draw_fig4_10, draw_fig4_12, draw_fig4_13, draw_fig4_14, main, write_figures)
from tests.analysis.test_analysis_support import analysis_store, bpe_run, smd_run  # noqa: F401  (fixture)

#: All drawable from the test store: SMD runs, a zeta sweep, the three BPE runs, and
#: the model figures. The sweep studies' figures need their multiruns
#: (tests/analysis/test_sweep_figures.py makes them), the disturbance studies' and the supply and
#: design figures their own runs (tests/energy/test_disturbance.py, test_supply.py, test_design.py).
EXPECTED = set(FIGURES) - set(SWEEP_STUDY_FIGURES) - set(DISTURBANCE_FIGURES) - set(SUPPLY_AND_DESIGN_FIGURES)


def assert_real_png(path: Path) -> None:
    """A PNG of a drawn figure: several KB, readable, not one flat colour."""
    import matplotlib.image

    assert path.is_file(), path
    assert path.stat().st_size > 20_000, f"{path} is only {path.stat().st_size} bytes"
    pixels = matplotlib.image.imread(path)
    assert pixels.ndim == 3 and min(pixels.shape[:2]) >= 400
    assert float(pixels[..., :3].std()) > 0.02, f"{path} is (nearly) blank"


@pytest.fixture(scope="module")
def drawn(analysis_store, tmp_path_factory):  # noqa: F811
    root, ids = analysis_store
    out = tmp_path_factory.mktemp("figures")
    report = write_figures(root=root, out=out, run_ids=[ids["fig4_1"], ids["fig4_10"]])
    return report, out, ids


@pytest.mark.slow
def test_every_drawable_figure_is_written(drawn):
    report, out, _ = drawn
    assert not report.failed, report.failed
    assert EXPECTED <= set(report.written), report.skipped
    for name in EXPECTED:
        assert report.written[name] == out / f"{name}.png"
        assert_real_png(report.written[name])


@pytest.mark.slow
def test_sweep_study_figures_name_their_multirun(drawn):
    report, _, _ = drawn
    for name in SWEEP_STUDY_FIGURES:
        assert f"python -m pipeline -m +experiment={name}" in report.skipped[name]
    assert "python -m pipeline -m +experiment=zeta_sweep_noise" in report.skipped["zeta_sweep_noise"]
    assert "python -m pipeline +experiment=bpe_tip_harmonic" in report.skipped["bpe_tip_harmonic"]


def _caption(fig) -> str:
    return " ".join(" ".join(t.get_text() for t in fig.texts).split())


def test_fig4_6_zoom_is_the_exact_power_between_samples(analysis_store):
    """The store's open-loop run has 2001 samples (Nyquist 250 Hz, below modes 2 to 4):
    the zoom's dense line must be the power a simulation on that dense grid gives."""
    from pipeline.api import run_study

    root, ids = analysis_store
    fig = draw_fig4_6(root=root)
    ax_zoom = fig.axes[1]
    dense, samples = ax_zoom.get_lines()[:2]
    times, drawn = np.asarray(dense.get_xdata()), np.asarray(dense.get_ydata())
    assert "[mW]" in ax_zoom.get_ylabel()
    assert times.size > 5 * len(samples.get_xdata())
    out = run_study(["+experiment=fig4_5", f"sim.horizon={times[-1]:.17g}", f"sim.samples={times.size}"])
    ledger = out.ledger[out.ledger["primitive"].astype(str) == "beam_damping"].sort_values("time_s")
    assert np.allclose(ledger["time_s"].to_numpy(), times, rtol=0, atol=1e-12)
    exact = 1e3 * ledger["power_W"].to_numpy()
    assert np.max(np.abs(drawn - exact)) < 1e-8 * np.max(np.abs(exact))
    # The samples alone miss the peaks between them.
    assert np.max(samples.get_ydata()) < 0.95 * np.max(exact)
    assert "exact power at" in _caption(fig) and "Nyquist" in _caption(fig)


def test_fig4_7_zooms_on_each_moving_branch_so_that_it_is_seen(analysis_store):
    """Over BEAM2.M's axes the branches over N > 0 move a few pixels, under the open-loop
    marks: each zoom panel fits one branch, which then spans most of it."""
    from analysis.figures import draw_fig4_7
    from analysis.loaders import load_root_locus
    from analysis.plots.bpe import locus_branches
    from analysis.plots.style import renderer
    from analysis.studies import locus_arrays

    root, ids = analysis_store
    fig = draw_fig4_7(root=root)
    zooms = [ax for ax in fig.axes if ax.get_gid() == "locus_zoom"]
    assert 1 <= len(zooms) <= 4
    drawn = renderer(fig)
    for ax in zooms:
        (branch,) = [c for c in ax.collections if c.get_gid() == "branch"]
        points = branch.get_offsets()
        frame = ax.get_window_extent(drawn)
        pixels = ax.transData.transform(points)
        width, height = np.ptp(pixels[:, 0]), np.ptp(pixels[:, 1])
        # The branch fills most of its panel along its longer direction, and is far
        # longer than the open-loop marker (7 points) that hid it.
        assert max(width / frame.width, height / frame.height) > 0.6
        assert max(width, height) > 10 * 7 * fig.dpi / 72
        assert frame.contains(*pixels.min(axis=0)) and frame.contains(*pixels.max(axis=0))
    # The panels draw the stored locus itself (read as now, branch by branch).
    run_ids = [r for r in ids.values() if r]
    locus = load_root_locus(root)
    locus = locus[locus["run_id"].astype(str).isin(run_ids)]
    for run_id, rows in locus.groupby(locus["run_id"].astype(str)):
        ratios, poles = locus_arrays(rows, sign=1.0)
        paths = locus_branches(poles)
        drawn_paths = [c.get_offsets() for ax in zooms for c in ax.collections if c.get_gid() == "branch"]
        if all(any(np.allclose(d, np.column_stack([paths[:, j].real, paths[:, j].imag])) for j in
                   range(paths.shape[1])) for d in drawn_paths):
            break
    else:
        raise AssertionError("a zoom panel draws no branch of the stored locus")


def test_locus_branches_follow_each_pole():
    from analysis.plots.bpe import locus_branches

    gains = np.linspace(0.0, 1.0, 11)
    a = -1.0 + 1j * (10 + gains)
    b = -3.0 - 2.0 * gains
    shuffled = np.where((np.arange(11) % 2 == 0)[:, None], np.column_stack([a, b]), np.column_stack([b, a]))
    branches = locus_branches(shuffled)
    assert np.allclose(branches[:, 0], a) and np.allclose(branches[:, 1], b)


def test_figs_4_10_to_4_14_read_one_run_of_their_one_study(tmp_path):
    root = tmp_path / "store"
    fig4_10 = bpe_run(root, experiment="fig4_10", samples=401)
    fig4_14 = bpe_run(root, experiment="fig4_14", samples=401)
    # The same experiment at another sample count is another study: it keeps its own run.
    fig4_13 = bpe_run(root, experiment="fig4_13", samples=301)
    for draw in (draw_fig4_10, draw_fig4_12, draw_fig4_14):
        text = _caption(draw(root=root))
        assert f"run {fig4_14}" in text and fig4_10 not in text
        assert "all four read this run" in text
    text = _caption(draw_fig4_13(root=root))
    assert f"run {fig4_13}" in text and "all four read this run" not in text


@pytest.mark.slow
def test_per_run_figures_for_named_runs(drawn):
    report, out, ids = drawn
    for run_id in (ids["fig4_1"], ids["fig4_10"]):
        for kind in RUN_FIGURES:
            assert_real_png(out / f"{kind}_{run_id}.png")


def test_cli_names_what_to_run_and_fails_when_nothing_drawn(tmp_path, capsys):
    root = tmp_path / "store"
    smd_run(root, experiment="fig4_1")
    out = tmp_path / "figures"
    assert main(["--store", str(root), "--out", str(out), "--only", "fig4_3", "fig4_4", "--no-run-figures"]) == 1
    text = capsys.readouterr()
    assert "python -m pipeline -m +experiment=zeta_sweep" in text.out
    assert "+experiment=fig4_4" in text.out
    assert "nothing could be drawn" in text.err
    assert not out.exists() or not list(out.glob("*.png"))

    assert main(["--store", str(root), "--out", str(out), "--only", "fig4_1"]) == 0
    printed = capsys.readouterr().out
    assert f"wrote   {out / 'fig4_1.png'}" in printed
    assert_real_png(out / "fig4_1.png")
    # Default per-run figures: the latest run of each experiment (here fig4_1).
    assert_real_png(out / "shares_fig4_1.png")
    assert_real_png(out / "panels_fig4_1.png")


def test_unknown_figure_name_is_an_error(tmp_path, capsys):
    assert main(["--store", str(tmp_path), "--out", str(tmp_path), "--only", "fig9_9"]) == 2
    assert "unknown figure" in capsys.readouterr().err


def test_listing_needs_no_store(capsys):
    assert main(["--list"]) == 0
    listed = capsys.readouterr().out
    assert all(name in listed for name in FIGURES)
    assert np.all([len(line) < 200 for line in listed.splitlines()])
