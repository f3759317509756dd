"""The documentation's gallery (docs/_ext/gallery.py) lists every figure ``make figures``
draws: each figure of the registry and each per-run kind, once, with the question it
answers and an experiment that exists. Nothing is drawn (``make docs`` draws them)."""

from __future__ import annotations

import importlib.util
import sys
from pathlib import Path

import pytest

from analysis.figures import FIGURES, RUN_FIGURES, SWEEP_FIGURES

ROOT = Path(__file__).resolve().parents[2]
DOCS = ROOT / "docs"


@pytest.fixture(scope="module")
def gallery():
    spec = importlib.util.spec_from_file_location("gallery", DOCS / "_ext" / "gallery.py")
    module = importlib.util.module_from_spec(spec)
    sys.modules.setdefault("gallery", module)
    spec.loader.exec_module(module)
    return module


def test_every_registered_figure_and_kind_is_in_the_gallery_once(gallery):
    names = [entry.name for entry in gallery.entries()]
    assert len(names) == len(set(names)), "a figure is listed twice"
    assert set(names) == set(FIGURES) | set(RUN_FIGURES)
    assert set(SWEEP_FIGURES) <= set(RUN_FIGURES), "a sweep kind the gallery does not show"
    for entry in gallery.entries():
        assert entry.question.strip(), entry.name
        if entry.experiment is not None:
            assert (ROOT / "conf" / "experiment" / f"{entry.experiment}.yaml").is_file(), entry


def test_the_store_runs_every_experiment_a_figure_names(gallery):
    runs = {experiment for experiment, _ in gallery.GALLERY_RUNS}
    for entry in gallery.entries():
        assert entry.experiment is None or entry.experiment in runs, entry.name
    for experiment in runs - {""}:  # "": the default study
        assert (ROOT / "conf" / "experiment" / f"{experiment}.yaml").is_file(), experiment


def test_the_store_holds_the_run_the_root_locus_figures_read(gallery):
    """Figs. 4.7 and 4.8 read a single default study with its root locus (off by default)."""
    from analysis.figures.bpe import MODEL_FIGURES_COMMAND

    wanted = MODEL_FIGURES_COMMAND.split()[3:]  # after "python -m pipeline"
    assert any(p[2] is None and not any(o.startswith("experiment=") for o in p[1])
               and all(w in p[1] for w in wanted) for p in gallery.run_points())


def test_a_sweep_is_run_over_every_point_it_declares(gallery):
    from pipeline.config.experiments import declared_sweep, sweep_size

    points = gallery.run_points()
    for experiment, _ in gallery.GALLERY_RUNS:
        params = declared_sweep(ROOT / "conf" / "experiment" / f"{experiment}.yaml") if experiment else {}
        mine = [p for p in points if p[0] == experiment]
        if params:
            assert len(mine) == sweep_size(params)
            assert len({p[2] for p in mine}) == 1 and mine[0][2] is not None
        else:
            assert all(p[2] is None for p in mine)


def test_the_page_shows_each_drawn_figure_with_its_question(gallery):
    stems = list(FIGURES) + [f"{kind}_{stem}" for stem in gallery.PER_RUN_STEMS for kind in RUN_FIGURES]
    text = gallery.page_markdown(stems)
    for entry in gallery.entries():
        assert f"(gallery-{entry.name})=" in text
        assert entry.question in text
    for stem in stems:
        assert f"_generated/{gallery.FIGURE_DIR}/{stem}.png" in text
    assert "{include} _generated/gallery.md" in (DOCS / "gallery.md").read_text()


def test_each_study_section_shows_its_figures(gallery, tmp_path):
    """The studies page's section of an experiment shows the figures drawn from its runs
    (those the gallery drew, found in its folder), with their questions."""
    spec = importlib.util.spec_from_file_location("confref", DOCS / "_ext" / "confref.py")
    confref = importlib.util.module_from_spec(spec)
    sys.modules.setdefault("confref", confref)
    spec.loader.exec_module(confref)
    drawn = tmp_path / gallery.FIGURE_DIR
    drawn.mkdir()
    (drawn / "fig4_3.png").write_bytes(b"png")
    figures = gallery.study_figures(tmp_path)
    assert list(figures) == ["zeta_sweep"]
    text = confref.experiments_sections_markdown(figures=figures)
    section = text[text.index("(study-zeta_sweep)="):]
    section = section[: section.index("(study-", 1)] if "(study-" in section[1:] else section
    question = next(e.question for e in gallery.entries() if e.name == "fig4_3")
    assert f"```{{figure}} _generated/{gallery.FIGURE_DIR}/fig4_3.png" in section and question in section
    assert text.count("{figure}") == 1
