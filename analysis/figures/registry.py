"""The figure registry and the writer: which figures exist, and drawing them into files.

A figure is a function ``draw(*, root) -> Figure`` decorated with :func:`register_figure`
(in the family modules beside this one: ``smd``, ``bpe``, ``sweeps``, ``run``, ``supply``,
``design``); the per-run and per-sweep figures are decorated with
:func:`register_run_figure` and :func:`register_sweep_figure`. :func:`write_figures` draws
them from the store, skipping a figure whose run is missing (:class:`MissingRunError`).
"""

from __future__ import annotations

import logging
import os
import uuid
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Callable, Sequence

import pandas as pd

from analysis.loaders import load_runs
from analysis.selection import latest_experiment_sweep, select_latest_run
from pipeline.io.schema import StoreError

if TYPE_CHECKING:
    from matplotlib.figure import Figure


log = logging.getLogger(__name__)


class MissingRunError(LookupError):
    """The store has no run a figure needs; the message says how to make one."""


@dataclass(frozen=True)
class FigureSpec:
    """One entry of the figure registry.

    Parameters
    ----------
    name : str
        File stem, e.g. ``fig4_1``.
    title : str
        What the figure shows (for ``--list``).
    draw : callable
        ``draw(*, root: Path) -> matplotlib.figure.Figure``; raises
        :class:`MissingRunError` when its run is not in the store.
    """

    name: str
    title: str
    draw: Callable[..., "Figure"]


#: name -> figure; filled by :func:`register_figure`.
FIGURES: dict[str, FigureSpec] = {}


def register_figure(name: str, *, title: str) -> Callable:
    """Decorator adding ``draw(*, root) -> Figure`` to :data:`FIGURES` as ``name``."""

    def wrap(func: Callable) -> Callable:
        FIGURES[name] = FigureSpec(name=name, title=title, draw=func)
        return func

    return wrap


#: kind -> ``draw(*, root, run_id) -> Figure``, drawn as ``<kind>_<experiment or run id>.png``;
#: filled by :func:`register_run_figure`.
RUN_FIGURES: dict[str, Callable[..., "Figure"]] = {}

#: kind -> ``draw(*, root, sweep_id) -> Figure``: the same kinds for an experiment that
#: is a sweep, over all of its points (``<kind>_<experiment>.png``); filled by
#: :func:`register_sweep_figure`.
SWEEP_FIGURES: dict[str, Callable[..., "Figure"]] = {}


def register_run_figure(kind: str) -> Callable:
    """Decorator adding ``draw(*, root, run_id) -> Figure`` to :data:`RUN_FIGURES` as ``kind``."""

    def wrap(func: Callable) -> Callable:
        RUN_FIGURES[kind] = func
        return func

    return wrap


def register_sweep_figure(kind: str) -> Callable:
    """Decorator adding ``draw(*, root, sweep_id) -> Figure`` to :data:`SWEEP_FIGURES` as ``kind``."""

    def wrap(func: Callable) -> Callable:
        SWEEP_FIGURES[kind] = func
        return func

    return wrap


#: The registered figures that each show one sweep study (drawn from its multirun).
SWEEP_STUDY_FIGURES = ("n_sweep", "place_vs_lqr", "ic_sweep", "ic_sweep_bpe")


#: The disturbance studies' figures (issue 16): mean powers, read from the runs table
#: and the mean_power table of their experiments' runs.
DISTURBANCE_FIGURES = ("zeta_sweep_noise", "bpe_tip_harmonic")


#: Figures of runs made with ``supply.enabled`` and of design fronts: a default store
#: has none, so they are skipped with the command that makes their runs
#: (tests/energy/test_supply.py and tests/study/test_design.py draw them).
SUPPLY_AND_DESIGN_FIGURES = ("supply_fig4_1", "supply_fig4_4", "supply_bpe_variable_source",
                             "supply_bpe_constant_source", "front_smd_lqr", "front_bpe")


@dataclass
class FigureReport:
    """What :func:`write_figures` did: files written and figures skipped (with why)."""

    written: dict[str, Path] = field(default_factory=dict)
    skipped: dict[str, str] = field(default_factory=dict)
    failed: dict[str, str] = field(default_factory=dict)

    def _draw(self, key: str, draw: Callable[[], "Figure"], path: Path) -> None:
        try:
            figure = draw()
        except (MissingRunError, StoreError) as exc:
            self.skipped[key] = str(exc)
            log.info("skipped %s: %s", key, exc)
            return
        except Exception as exc:  # one broken figure must not cost the others
            log.exception("figure %s failed", key)
            self.failed[key] = f"{type(exc).__name__}: {exc}"
            return
        self.written[key] = save_figure(figure, path)


def save_figure(figure: "Figure", path: Path) -> Path:
    """Write a figure as PNG atomically (a hidden temporary name, then rename)."""
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(f".{path.name}.{uuid.uuid4().hex[:8]}.tmp")
    try:
        figure.savefig(tmp, format="png")
        os.replace(tmp, path)
    finally:
        if tmp.exists():
            tmp.unlink()
    return path


@dataclass(frozen=True)
class Target:
    """What a per-run figure shows: one run (``kind = "run"``) or a whole sweep (``"sweep"``)."""

    kind: str
    id: str


def run_figure_targets(root: Path, run_ids: Sequence[str] | None) -> dict[str, Target]:
    """Stem -> the run or sweep of the per-run figures to draw.

    An experiment with single runs gets its latest single run; one that only has sweep
    runs (a multirun such as ``n_sweep``) gets its latest sweep, all of its points.
    """
    if run_ids:
        return {run_id: Target("run", run_id) for run_id in run_ids}
    runs = load_runs(root, columns=["run_id", "created_utc", "experiment", "sweep_id"])
    targets: dict[str, Target] = {}
    for name in dict.fromkeys(runs["experiment"].dropna()):
        row = select_latest_run(runs, experiments=(name,))
        if row is None:
            continue
        if isinstance(row["sweep_id"], str):
            targets[str(name)] = Target("sweep", str(latest_experiment_sweep(runs, str(name))))
        else:
            targets[str(name)] = Target("run", str(row["run_id"]))
    if not runs.empty:
        newest = runs.iloc[-1]
        shown = {t.id for t in targets.values()}
        if isinstance(newest["sweep_id"], str) and newest["sweep_id"] not in shown and pd.isna(newest["experiment"]):
            # The newest sweep, when no experiment names it (e.g. `python -m pipeline -m system.zeta=...`).
            targets["latest"] = Target("sweep", str(newest["sweep_id"]))
        elif not isinstance(newest["sweep_id"], str) and str(newest["run_id"]) not in shown:
            # The newest run, when no experiment names it (e.g. a plain `python -m pipeline`).
            targets["latest"] = Target("run", str(newest["run_id"]))
    return targets


def write_figures(
    *,
    root: Path,
    out: Path,
    names: Sequence[str] | None = None,
    run_ids: Sequence[str] | None = None,
    per_run: bool = True,
) -> FigureReport:
    """Draw figures from the store and write them as ``<out>/<name>.png``.

    Parameters
    ----------
    root : Path
        Store root.
    out : Path
        Folder for the PNG files (created if missing).
    names : sequence of str, optional
        Registry entries to draw (default: all of :data:`FIGURES`).
    run_ids : sequence of str, optional
        Runs to draw per-run figures for (default: the latest run of each experiment).
    per_run : bool
        Draw the per-run figures (:data:`RUN_FIGURES`) at all.

    Returns
    -------
    FigureReport
    """
    report = FigureReport()
    wanted = list(FIGURES) if names is None else list(names)
    for name in wanted:
        if name not in FIGURES:
            raise KeyError(f"unknown figure {name!r}; known: {', '.join(FIGURES)}")
        spec = FIGURES[name]
        report._draw(name, lambda spec=spec: spec.draw(root=root), out / f"{name}.png")
    if per_run:
        try:
            targets = run_figure_targets(root, run_ids)
        except StoreError as exc:
            targets = {}
            report.skipped["per-run figures"] = str(exc)
        for stem, target in targets.items():
            if target.kind == "sweep":
                for kind, draw in SWEEP_FIGURES.items():
                    key = f"{kind}_{stem}"
                    report._draw(key, lambda draw=draw, sweep_id=target.id: draw(root=root, sweep_id=sweep_id),
                                 out / f"{key}.png")
                continue
            for kind, draw in RUN_FIGURES.items():
                key = f"{kind}_{stem}"
                report._draw(key, lambda draw=draw, run_id=target.id: draw(root=root, run_id=run_id),
                             out / f"{key}.png")
    return report
