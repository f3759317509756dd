"""Run a study from Python, for notebooks and scripts: no command line, no Hydra job.

>>> from pipeline.api import run_study
>>> out = run_study(["system=smd", "controller=place", "system.zeta=0.5"])
>>> out.status, out.totals[["primitive", "energy_end_J"]]

The overrides are the command line's (``python -m pipeline`` takes the same ones), so a
notebook and a sweep describe a study in one language. With ``store=`` the run is also
written to a store, exactly as the command line writes it (:mod:`pipeline.io.writer`);
without, nothing is written. Frames follow the store's schema (docs/concepts.md "Conventions").
The configuration is composed as the command line composes it
(:mod:`pipeline.config.composition`); nothing here imports the command line.
"""

from __future__ import annotations

import functools
from datetime import datetime, timezone
from pathlib import Path
from typing import Sequence

from pipeline.study.result import StudyResult


class StudyOutput:
    """A study's result and its frames (pandas), as the store would hold them.

    Attributes
    ----------
    result : StudyResult
        The simulated study and its exact ledger (arrays; see :mod:`pipeline.study.result`).
    run_id : str
        The run's id (also when it was not stored).
    store_root : Path or None
        The store it was written to, None when not stored.
    recording : Path or None
        Its rerun recording, when one was written.
    """

    def __init__(self, *, result: StudyResult, run_id: str, store_root: Path | None,
                 recording: Path | None, meta: dict):
        self.result = result
        self.run_id = run_id
        self.store_root = store_root
        self.recording = recording
        self._meta = meta

    @property
    def status(self) -> str:
        """The most severe condition the run met: ``overflow``, ``unstable``,
        ``rating_exceeded``, ``inexact`` (in that order), or ``ok`` (docs/concepts.md "Conventions",
        "Status"); :attr:`status_detail` lists every one."""
        return self.result.status

    @property
    def status_detail(self) -> str:
        """Every condition the run met, most severe first, each ``<status>: <why>``, then
        its notes (``note: ...``), joined by ``"; "``."""
        return self.result.status_detail

    @functools.cached_property
    def runs(self):
        """The run's row of the runs table, shape (1, columns)."""
        from pipeline.io.tables import runs_table

        return runs_table([self.result.runs_row(run_id=self.run_id, meta=self._meta)],
                          configs=[self.result.study.config]).to_pandas()

    @functools.cached_property
    def ledger(self):
        """The ledger table: one row per kept sample and primitive (``power_W``,
        ``energy_J``, ``energy_simpson_J``, ``stored_J``)."""
        from pipeline.io.schema import table_schema
        from pipeline.io.tables import build_table

        return build_table(self.result.ledger_columns(run_id=self.run_id), table_schema("ledger")).to_pandas()

    @functools.cached_property
    def totals(self):
        """The totals table: one row per primitive (energy at the end, whole-transient
        total, shares, gross supplied and absorbed, peak power)."""
        from pipeline.io.schema import table_schema
        from pipeline.io.tables import build_table

        return build_table(self.result.totals_columns(run_id=self.run_id), table_schema("totals")).to_pandas()

    @functools.cached_property
    def allocation(self):
        """The allocation table (whole-transient energy matrices), None for a loop
        without one (unstable, saturating, overflowed)."""
        if self.result.allocation is None:
            return None
        from pipeline.io.tables import allocation_table

        return allocation_table(self.result.allocation, run_id=self.run_id).to_pandas()


def compose_config(overrides: Sequence[str] = ()):
    """The resolved configuration the command line would run for ``overrides``
    (:func:`pipeline.config.composition.compose_config`).

    Raises
    ------
    ValueError
        One line naming what is wrong (an unknown option, a misspelt key, a bad value).
    """
    from pipeline.config.composition import compose_config as compose

    return compose(overrides, job_name="notebook")


def run_study(overrides: Sequence[str] = (), *, store: str | Path | None = None,
              recording: bool = False) -> StudyOutput:
    """Build, simulate and account one study; optionally write it to a store.

    Parameters
    ----------
    overrides : sequence of str
        Command-line overrides (``["system=smd", "system.zeta=0.5"]``); empty for the
        default study. A ``batch.*`` sweep is the command line's (``python -m pipeline``).
    store : str or Path, optional
        Store root to write the run to (as ``python -m pipeline store.root=...``); None
        writes nothing.
    recording : bool
        Also write the rerun recording (only with ``store``).

    Returns
    -------
    StudyOutput
        ``.result`` (arrays), ``.ledger``, ``.totals``, ``.runs``, ``.allocation`` (frames).

    Raises
    ------
    ValueError
        Bad input, with one line naming what is wrong; nothing is written.
    """
    from pipeline.config.schemas import unknown_keys
    from pipeline.io.schema import StoreError
    from pipeline.io.store import check_store_id, new_run_id, store_for_writing
    from pipeline.io.writer import run_metadata, write_result
    from pipeline.study.build import InputError, build_study
    from pipeline.study.result import execute_study, recorded_overrides
    from pipeline.study.spec import spec_from_config

    overrides = list(overrides)
    if store is not None:
        overrides.append(f"store.root={store}")
    overrides.append(f"recording.enabled={'true' if recording and store is not None else 'false'}")
    cfg = compose_config(overrides)
    if cfg.batch.parameter:
        raise ValueError("run_study runs one study; run a batch with python -m pipeline batch.parameter=...")
    unknown = unknown_keys(cfg)
    if unknown:
        raise ValueError(unknown[0])
    try:
        study = build_study(spec_from_config(cfg))
        target = store_for_writing(study.config["store"]) if store is not None else None
        if study.config.get("sweep_id") is not None:
            check_store_id(str(study.config["sweep_id"]), what="sweep_id")
    except (*InputError, StoreError) as exc:
        raise ValueError(str(exc)) from None
    result = execute_study(study)
    if target is not None:
        written = write_result(result, store=target, overrides=recorded_overrides(overrides))
        run_id, rec, meta, root = written.run_id, written.recording, written.meta, target.root
    else:
        # Not stored: the runs row the store would hold, under an id of the same form.
        created = datetime.now(timezone.utc)
        run_id, rec, root = new_run_id(now=created), None, None
        meta = run_metadata(result, created_utc=created, overrides=recorded_overrides(overrides))
    return StudyOutput(result=result, run_id=run_id, store_root=root, recording=rec, meta=meta)
