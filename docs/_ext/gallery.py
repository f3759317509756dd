"""The gallery: every figure ``make figures`` draws, drawn at build time from a small store.

``docs/conf.py`` calls :func:`write_gallery` when the build starts (through
``gallery_sphinx``): it runs the named experiments the figures need into a temporary
store, in-process and as the command line would write them (each sweep's points share a
``sweep_id``, as a multirun's do), draws every registered figure and the per-run and
per-sweep kinds with ``analysis.figures`` (the code ``make figures`` runs), and writes
``docs/_generated/gallery.md`` and its PNGs for ``gallery.md`` to include. The figures
are those of fewer samples than the experiments' own (:data:`GALLERY_OVERRIDES`, said on
the page): the ledger is exact at any sample count, so the curves are the same, and the
build stays within a few minutes on two cores.

The figures are drawn again only when the code, ``conf/`` or this file changed (a
fingerprint of them is kept beside the PNGs). The functions are plain Python (no
Sphinx), so a test can check the page without drawing.
"""

from __future__ import annotations

import contextlib
import hashlib
import io
import itertools
import logging
import os
import shutil
import subprocess
import sys
import tempfile
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Sequence

ROOT = Path(__file__).resolve().parents[2]

log = logging.getLogger(__name__)


@dataclass(frozen=True)
class GalleryEntry:
    """One figure of the gallery: its registry name, the question it answers, and the
    experiment whose runs it draws (None for the per-run kinds, drawn for every experiment)."""

    name: str
    question: str
    experiment: str | None


#: Sections of the gallery, in order: (title, entries). Every figure of
#: ``analysis.figures.FIGURES`` is in exactly one, and so is every kind of
#: ``RUN_FIGURES`` (tests/integration/test_docs_gallery.py).
SECTIONS: tuple[tuple[str, tuple[GalleryEntry, ...]], ...] = (
    ("The spring-mass-damper (thesis section 4.1)", (
        GalleryEntry("fig4_1", "Under dlqr at zeta = 0.15, how much of the initial energy does the damper take, how "
                     "much the force source, and when does the source deliver power rather than absorb it?",
                     "fig4_1"),
        GalleryEntry("fig4_2", "Without damping, does the controller's source remove all of the initial energy?",
                     "fig4_2"),
        GalleryEntry("fig4_3", "At which damping ratio does the force source stop absorbing net energy and start "
                     "adding it (the thesis: about 0.7)?", "zeta_sweep"),
        GalleryEntry("fig4_4", "From ENERGY1A.M's state (-1 m, -0.5 m/s), in which direction does power first "
                     "flow through the source, and for how long?", "fig4_4"),
        GalleryEntry("place_vs_lqr", "How do dlqr, place, lqr and energy_lqr split the initial energy between "
                     "damper and source across damping ratios, and at what peak force and source power?",
                     "place_vs_lqr"),
        GalleryEntry("ic_sweep", "How does the source's share depend on the initial state, and how far can it go "
                     "(the allocation's extreme initial conditions)?", "ic_sweep"),
    )),
    ("The beam with piezoelectric pairs and an op-amp (thesis section 4.2)", (
        GalleryEntry("fig4_5", "With the electrodes shorted, how does the initial energy leave through modal "
                     "damping alone?", "fig4_5"),
        GalleryEntry("fig4_6", "How does the open loop's damping power oscillate, exactly, between the samples?",
                     "fig4_6"),
        GalleryEntry("fig4_9", "How long do the open loop's modal displacements take to settle to 5 %?", "fig4_9"),
        GalleryEntry("fig4_10", "With the charge-amplifier loop closed (N = -5), how does the stored energy "
                     "mirror the energy that has left?", "fig4_10"),
        GalleryEntry("fig4_11", "How much sooner do the closed loop's modal displacements settle?", "fig4_11"),
        GalleryEntry("fig4_12", "How much power flows into and out of the op-amp's internal source, and what "
                     "net energy does it supply?", "fig4_12"),
        GalleryEntry("fig4_13", "What does the op-amp's output resistor dissipate?", "fig4_13"),
        GalleryEntry("fig4_14", "Does the op-amp's total power (variable-source model) stay within the 741's "
                     "0.57 W rating?", "fig4_14"),
        GalleryEntry("fig4_15", "What does the constant-source op-amp model draw, against the variable-source "
                     "one?", "fig4_15"),
        GalleryEntry("fig4_7", "Where do the closed loop's poles go for positive turns ratios N, and where does "
                     "the loop go unstable?", None),
        GalleryEntry("fig4_8", "Where do the poles go for negative N, and where is the stability limit?", None),
        GalleryEntry("figB_1", "What do the cantilever's mode shapes look like, and where do the piezo pairs "
                     "sit on them?", None),
        GalleryEntry("n_sweep", "Across the stable range of N: how fast does the loop settle, what does the "
                     "op-amp spend, and where are its rating and the piezo voltage limit exceeded?", "n_sweep"),
        GalleryEntry("ic_sweep_bpe", "How does the path of the energy through the op-amp depend on the mode "
                     "that starts the motion?", "ic_sweep_bpe"),
    )),
    ("Disturbances: mean power", (
        GalleryEntry("zeta_sweep_noise", "Under a white-noise force, does the dlqr source absorb or supply on "
                     "average, and does that change with the damping ratio?", "zeta_sweep_noise"),
        GalleryEntry("bpe_tip_harmonic", "Under a harmonic tip force, where does the mean power go at each "
                     "frequency, and where does the op-amp source absorb?", "bpe_tip_harmonic"),
    )),
    ("Supply buffers and energy-aware design (thesis section 5.2)", (
        GalleryEntry("supply_fig4_1", "In the Fig. 4.1 case, how much external energy would a buffer beside "
                     "the force source save, and how large must it be?", "fig4_1"),
        GalleryEntry("supply_fig4_4", "The same question from Fig. 4.4's state, where the source absorbs first.",
                     "fig4_4"),
        GalleryEntry("supply_bpe_variable_source", "How much of the op-amp's external energy could a buffer at "
                     "its internal source save, and does it lower the peak power?", "supply_bpe"),
        GalleryEntry("supply_bpe_constant_source", "Can a buffer on the constant-source model's rails save "
                     "anything?", "supply_bpe"),
        GalleryEntry("front_smd_lqr", "Across dlqr's R, what settling time does each external energy buy, and "
                     "is the thesis' R = 1 on the Pareto front?", "front_smd_lqr"),
        GalleryEntry("front_bpe", "Across the turns ratio N, what settling time does each joule of op-amp "
                     "energy buy, and is the thesis' N = -5 on the front?", "front_bpe"),
    )),
    ("Every run and every sweep", (
        GalleryEntry("shares", "Where did this run's initial energy go: each primitive's share, and does the "
                     "balance close? (drawn as shares_<experiment> for every experiment in the store; for a "
                     "sweep, a heat map of every primitive's share over the points)", None),
        GalleryEntry("panels", "How did each primitive's power and energy evolve? (panels_<experiment>; for a "
                     "sweep, every point's panels)", None),
    )),
)


#: What the gallery's store holds: (experiment, overrides). Each sweep experiment is run
#: over every point of its ``hydra.sweeper.params`` (one ``sweep_id`` per experiment); the
#: experiment "" is the default study (no ``experiment=``).
GALLERY_RUNS: tuple[tuple[str, tuple[str, ...]], ...] = (
    # Figs. 4.7 and 4.8 read the default study's root locus, which only this setting writes.
    ("", ("system.stages.root_locus=true",)),
    ("fig4_1", ("supply.enabled=true", "supply.efficiency=0.81")),
    ("fig4_2", ()),
    ("fig4_4", ("supply.enabled=true", "supply.efficiency=0.81")),
    ("zeta_sweep", ()),
    ("place_vs_lqr", ()),
    ("ic_sweep", ()),
    ("zeta_sweep_noise", ()),
    ("fig4_5", ()),
    ("fig4_6", ()),
    ("fig4_9", ()),
    ("fig4_10", ()),
    ("fig4_11", ()),
    ("fig4_12", ()),
    ("fig4_13", ()),
    ("fig4_14", ()),
    ("fig4_15", ()),
    ("n_sweep", ()),
    ("ic_sweep_bpe", ()),
    ("bpe_tip_harmonic", ("disturbance.grid.count=200",)),
    ("supply_bpe", ("system/opamp=variable_source",)),
    ("supply_bpe", ("system/opamp=constant_source",)),
    ("front_smd_lqr", ("design.grid_points=21",)),
    ("front_bpe", ("design.grid_points=8",)),
)

#: Overrides every gallery run of a system takes, to keep the build short (said on the page).
GALLERY_OVERRIDES: dict[str, tuple[str, ...]] = {
    "bpe": ("sim.samples=1201",),
}

#: Per-run and per-sweep figures are drawn for these experiments only (``make figures``
#: draws them for every experiment in the store; one single run of each system and one
#: sweep show every kind).
PER_RUN_STEMS = ("fig4_1", "fig4_10", "zeta_sweep")

#: The figures' folder and the page, under ``docs/_generated``.
FIGURE_DIR = "gallery"
PAGE = "gallery.md"
FINGERPRINT = ".fingerprint"


def registered_names() -> tuple[list[str], list[str]]:
    """The figure registry's names and the per-run kinds (``analysis.figures``)."""
    from analysis.figures import FIGURES, RUN_FIGURES

    return list(FIGURES), list(RUN_FIGURES)


def entries() -> list[GalleryEntry]:
    """Every entry of :data:`SECTIONS`, in order."""
    return [entry for _, section in SECTIONS for entry in section]


def _system_of(experiment: str) -> str:
    import yaml

    if not experiment:
        return "bpe"  # the default study's system (conf/config.yaml)

    text = (ROOT / "conf" / "experiment" / f"{experiment}.yaml").read_text()
    for entry in (yaml.safe_load(text) or {}).get("defaults") or []:
        if isinstance(entry, dict) and "override /system" in entry:
            return str(entry["override /system"])
    return "bpe"


def run_points() -> list[tuple[str, list[str], str | None]]:
    """Every run of the gallery's store: (experiment, overrides, sweep id or None)."""
    from hydra.core.override_parser.overrides_parser import OverridesParser

    from pipeline.config.experiments import declared_sweep

    parser = OverridesParser.create()
    points: list[tuple[str, list[str], str | None]] = []
    for experiment, extra in GALLERY_RUNS:
        chosen = [f"experiment={experiment}"] if experiment else []
        base = [*chosen, *GALLERY_OVERRIDES.get(_system_of(experiment), ()), *extra]
        params = declared_sweep(ROOT / "conf" / "experiment" / f"{experiment}.yaml") if experiment else {}
        if not params:
            points.append((experiment, base, None))
            continue
        axes = []
        for key, value in params.items():
            override = parser.parse_override(f"{key}={value}")
            axes.append([f"{key}={v}" for v in override.sweep_string_iterator()])
        for combo in itertools.product(*axes):
            points.append((experiment, [*base, *combo], f"gallery-{experiment.replace('_', '-')}"))
    return points


def run_shard(root: Path, *, shard: int, shards: int) -> int:
    """Run every ``shards``-th point of :func:`run_points` from ``shard`` into ``root``
    (one worker's share), each composed as the command line composes it; the run count."""
    from pipeline.cli.app import run
    from pipeline.config.composition import compose_config

    points = run_points()[shard::shards]
    for _, overrides, sweep_id in points:
        ids = [f"sweep_id={sweep_id}"] if sweep_id else []
        cfg = compose_config([*overrides, *ids, f"store.root={root}", "recording=off"], job_name="docs_gallery")
        with contextlib.redirect_stdout(io.StringIO()):
            run(cfg)
    return len(points)


def _workers(args: list[str], *, workers: int, what: str) -> None:
    """This file run as a script ``workers`` times side by side, ``args + [shard, shards]``."""
    env = {**os.environ, "OMP_NUM_THREADS": "1", "RERUN": "off", "MPLBACKEND": "Agg",
           "PYTHONPATH": os.pathsep.join([str(ROOT), os.environ.get("PYTHONPATH", "")]).rstrip(os.pathsep)}
    procs = [subprocess.Popen([sys.executable, __file__, *args, str(shard), str(workers)], env=env,
                              stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
             for shard in range(workers)]
    outputs = [proc.communicate()[0] for proc in procs]
    failed = [out for proc, out in zip(procs, outputs) if proc.returncode]
    if failed:
        raise RuntimeError(f"the gallery's {what} failed:\n" + "\n".join(out[-3000:] for out in failed))


def build_store(root: Path, *, workers: int = 2) -> int:
    """Run :func:`run_points` into ``root``, side by side in ``workers`` processes (each
    its share; a store takes concurrent writers), then compact it as a multirun does at
    its end; the run count."""
    from pipeline.io.store import Store

    _workers(["runs", str(root)], workers=workers, what="runs")
    Store(root).compact()
    return len(run_points())


def figure_jobs(root: Path) -> list[tuple[str, str, str | None, str | None]]:
    """What :func:`draw` draws: (PNG stem, figure or kind, ``run`` or ``sweep`` or None,
    its id): every registered figure, and the per-run kinds for :data:`PER_RUN_STEMS`."""
    from analysis.figures import FIGURES, RUN_FIGURES, SWEEP_FIGURES, run_figure_targets

    jobs: list[tuple[str, str, str | None, str | None]] = [(name, name, None, None) for name in FIGURES]
    targets = run_figure_targets(root, None)
    for stem in PER_RUN_STEMS:
        target = targets[stem]
        for kind in (SWEEP_FIGURES if target.kind == "sweep" else RUN_FIGURES):
            jobs.append((f"{kind}_{stem}", kind, target.kind, target.id))
    return jobs


def draw_shard(root: Path, out: Path, *, shard: int, shards: int) -> list[str]:
    """Draw every ``shards``-th job of :func:`figure_jobs` from ``shard`` into ``out``
    with ``analysis.figures``'s own drawing and writing; the stems written."""
    import matplotlib.pyplot as plt

    from analysis.figures import FIGURES, RUN_FIGURES, SWEEP_FIGURES, save_figure

    written = []
    for stem, name, kind, ident in figure_jobs(root)[shard::shards]:
        if kind is None:
            figure = FIGURES[name].draw(root=root)
        elif kind == "sweep":
            figure = SWEEP_FIGURES[name](root=root, sweep_id=ident)
        else:
            figure = RUN_FIGURES[name](root=root, run_id=ident)
        save_figure(figure, out / f"{stem}.png")
        plt.close(figure)
        written.append(stem)
    return written


def draw(root: Path, out: Path, *, workers: int = 2) -> list[str]:
    """Every job of :func:`figure_jobs` drawn into ``out``, side by side in ``workers``
    processes; a figure that cannot be drawn fails the build (its message says why)."""
    _workers(["draw", str(root), str(out)], workers=workers, what="figures")
    stems = [job[0] for job in figure_jobs(root)]
    missing = [stem for stem in stems if not (out / f"{stem}.png").is_file()]
    if missing:
        raise RuntimeError(f"the gallery did not draw {missing}")
    return stems


def _experiment_link(experiment: str | None) -> str:
    from pipeline.config.experiments import declared_sweep

    if experiment is None:
        return ""
    sweep = "-m " if declared_sweep(ROOT / "conf" / "experiment" / f"{experiment}.yaml") else ""
    return f" Made by `python -m pipeline {sweep}experiment={experiment}` ({{ref}}`the study <study-{experiment}>`)."


def page_markdown(figures: Sequence[str]) -> str:
    """The gallery's text: a section per family, each figure with its question.

    ``figures`` are the PNG stems drawn (in ``_generated/gallery/``).
    """
    from analysis.figures import FIGURES

    drawn = set(figures)
    out: list[str] = []
    for title, section in SECTIONS:
        out += [f"## {title}", ""]
        for entry in section:
            stems = [entry.name] if entry.name in FIGURES else [f"{entry.name}_{s}" for s in PER_RUN_STEMS]
            title_text = FIGURES[entry.name].title if entry.name in FIGURES else "one run, or one sweep"
            out += [f"(gallery-{entry.name})=", f"### `{entry.name}`: {title_text}", ""]
            out += [f"**{entry.question}**{_experiment_link(entry.experiment)}", ""]
            for stem in stems:
                if stem in drawn:
                    out += [f"```{{figure}} _generated/{FIGURE_DIR}/{stem}.png", ":width: 100%", "",
                            f"`{stem}.png`", "```", ""]
    return "\n".join(out)


def study_figures(out_dir: Path) -> dict[str, list[tuple[str, str]]]:
    """Experiment -> its figures drawn in ``out_dir/gallery`` (image path relative to a
    page in ``docs/``, caption: the question and a link to the gallery's entry)."""
    figures: dict[str, list[tuple[str, str]]] = {}
    for entry in entries():
        if entry.experiment and (out_dir / FIGURE_DIR / f"{entry.name}.png").is_file():
            caption = f"`{entry.name}`: {entry.question} ({{ref}}`in the gallery <gallery-{entry.name}>`)"
            figures.setdefault(entry.experiment, []).append((f"_generated/{FIGURE_DIR}/{entry.name}.png", caption))
    return figures


def fingerprint() -> str:
    """A hash of what the figures depend on: the code, ``conf/`` and this file."""
    digest = hashlib.sha256()
    files = [*sorted((ROOT / "pipeline").rglob("*.py")), *sorted((ROOT / "analysis").rglob("*.py")),
             *sorted((ROOT / "conf").rglob("*.yaml")), Path(__file__)]
    for path in files:
        digest.update(str(path.relative_to(ROOT)).encode())
        digest.update(path.read_bytes())
    return digest.hexdigest()


def write_gallery(out_dir: Path, *, workers: int = 2) -> Path:
    """Build the store, draw the figures into ``out_dir/gallery`` and write
    ``out_dir/gallery.md``; nothing is redrawn when :func:`fingerprint` is unchanged."""
    figure_dir = out_dir / FIGURE_DIR
    page = out_dir / PAGE
    stamp = figure_dir / FINGERPRINT
    current = fingerprint()
    if page.is_file() and stamp.is_file() and stamp.read_text() == current:
        return page
    started = time.perf_counter()
    with tempfile.TemporaryDirectory(prefix="energyflow-gallery-") as tmp:
        root = Path(tmp) / "store"
        count = build_store(root, workers=workers)
        made = time.perf_counter()
        drawn_dir = Path(tmp) / FIGURE_DIR
        written = draw(root, drawn_dir, workers=workers)
        if figure_dir.exists():
            shutil.rmtree(figure_dir)
        shutil.copytree(drawn_dir, figure_dir)
    page.write_text(page_markdown(sorted(written)))
    stamp.write_text(current)
    log.debug("gallery: %d runs in %.0f s, %d figures in %.0f s", count, made - started, len(written),
              time.perf_counter() - made)
    return page


if __name__ == "__main__":  # one worker: runs STORE SHARD SHARDS, or draw STORE OUT SHARD SHARDS
    if sys.argv[1] == "runs":
        run_shard(Path(sys.argv[2]), shard=int(sys.argv[3]), shards=int(sys.argv[4]))
    else:
        draw_shard(Path(sys.argv[2]), Path(sys.argv[3]), shard=int(sys.argv[4]), shards=int(sys.argv[5]))
