"""Run a study from Python, for notebooks and scripts: no command line, no Hydra job.

>>> from pipeline.api import run_study
>>> out = run_study(["system=smd", "controller=place", "system.zeta=0.5"])
>>> out.status, out.totals[["primitive", "energy_end_J"]]

The overrides are the command line's (``python -m pipeline`` takes the same ones), so a
notebook and a sweep describe a study in one language. With ``store=`` the run is also
written to a store, exactly as the command line writes it; without, nothing is written.
Frames follow the store's schema (README, "Conventions").
"""

from __future__ import annotations

import functools
from datetime import datetime, timezone
from pathlib import Path
from typing import Sequence

from pipeline.cli.app import CONF_DIR, CONFIG_NAME, code_version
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
        ``rating_exceeded``, ``inexact`` (in that order), or ``ok`` (README "Conventions",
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
    """The resolved configuration the command line would run for ``overrides``.

    Raises
    ------
    ValueError
        One line naming what is wrong (an unknown option, a misspelt key, a bad value).
    """
    from hydra import compose, initialize_config_dir
    from hydra.core.global_hydra import GlobalHydra
    from hydra.errors import HydraException
    from omegaconf.errors import OmegaConfBaseException

    from pipeline.cli.app import _describe_hydra_error
    from pipeline.cli.config import register_configs
    from pipeline.cli.experiments import normalise_overrides

    register_configs()
    # A notebook may call this many times, or after another Hydra user.
    GlobalHydra.instance().clear()
    with initialize_config_dir(config_dir=str(CONF_DIR), version_base="1.3", job_name="notebook"):
        try:
            return compose(config_name=CONFIG_NAME, overrides=normalise_overrides(overrides))
        except (HydraException, OmegaConfBaseException) as exc:
            raise ValueError(_describe_hydra_error(exc)) from None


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
    from pipeline.io.schema import SCHEMA_VERSION
    from pipeline.io.store import check_store_id, new_run_id, store_for_writing
    from pipeline.study.build import InputError, build_study
    from pipeline.study.result import execute_study, recorded_overrides

    overrides = list(overrides)
    if store is not None:
        overrides.append(f"store.root={store}")
    overrides.append(f"recording.enabled={'true' if recording and store is not None else 'false'}")
    from pipeline.cli.config import unknown_keys
    from pipeline.io.schema import StoreError

    cfg = compose_config(overrides)
    if cfg.batch.parameter:
        raise ValueError("run_study runs one study; run a batch with python -m pipeline batch.parameter=...")
    unknown = unknown_keys(cfg)
    if unknown:
        raise ValueError(unknown[0])
    try:
        study = build_study(cfg)
        target = store_for_writing(study.config["store"]) if store is not None else None
        if study.config.get("sweep_id") is not None:
            check_store_id(str(study.config["sweep_id"]), what="sweep_id")
    except (*InputError, StoreError) as exc:
        raise ValueError(str(exc)) from None
    result = execute_study(study)
    if target is not None:
        from pipeline.cli.app import store_result

        run_id, rec, meta = store_result(result, store=target, overrides=recorded_overrides(overrides), job_num=None)
        root = target.root
    else:
        created = datetime.now(timezone.utc)
        run_id, rec, root = new_run_id(now=created), None, None
        meta = {"created_utc": created, "schema_version": SCHEMA_VERSION,
                "experiment": study.config.get("experiment"), "overrides": recorded_overrides(overrides),
                "code_version": code_version(), "status_detail": result.status_detail}
    return StudyOutput(result=result, run_id=run_id, store_root=root, recording=rec, meta=meta)
