"""Figures from the store: every registered figure written as a real, non-blank PNG."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from analysis.figures import FIGURES, RUN_FIGURES, main, write_figures
from tests.test_analysis_support import analysis_store, smd_run  # noqa: F401  (fixture)

#: All drawable from the test store: SMD runs, a zeta sweep, the three BPE runs, and
#: the model figures.
EXPECTED = set(FIGURES)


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


def test_every_drawable_figure_is_written(drawn):
    report, out, _ = drawn
    assert not report.failed, report.failed
    assert EXPECTED <= set(report.written), report.skipped
    for name in EXPECTED:
        assert report.written[name] == out / f"{name}.png"
        assert_real_png(report.written[name])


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
