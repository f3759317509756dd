"""Stores for the analysis tests, made in-process by :func:`pipeline.cli.app.run`.

SMD runs take the plain-dict configuration of ``tests/conftest.py``; BPE runs are the
named experiments composed by Hydra from ``conf/`` (their configuration has many
groups), at fewer samples.
"""

from __future__ import annotations

import contextlib
import io
from pathlib import Path

import pytest

from tests.conftest import smd_config

#: Damping ratios of the thesis' Fig. 4.3 sweep: 31 points over 0 .. 1.5 (step 0.05).
ZETAS = tuple(round(0.05 * i, 10) for i in range(31))
SWEEP_ID = "test-zeta-sweep"


def run_quietly(cfg: dict) -> str:
    """``pipeline.app.run`` without its printed summary; returns the run id."""
    from pipeline.cli.app import run

    with contextlib.redirect_stdout(io.StringIO()):
        return run(cfg)["run_id"]


def smd_run(root: Path, *, experiment: str | None = None, sweep_id: str | None = None, **over) -> str:
    """One SMD run (thesis settings unless overridden, e.g. ``system__zeta=0.5``)."""
    cfg = smd_config(store__root=str(root), **over)
    cfg["experiment"] = experiment
    cfg["sweep_id"] = sweep_id
    return run_quietly(cfg)


def bpe_run(root: Path, *, experiment: str, samples: int = 2001, extra: tuple[str, ...] = ()) -> str:
    """One BPE run of a named experiment (``conf/experiment/<name>.yaml``), composed by Hydra.

    ``samples`` thins BEAM2.M's 6001-sample grid to keep the tests fast; the ledger
    is exact at any sample count.
    """
    from hydra import compose, initialize_config_dir

    from pipeline.cli.app import CONF_DIR, CONFIG_NAME
    from pipeline.config.schemas import register_configs

    register_configs()
    overrides = [f"experiment={experiment}", f"sim.samples={samples}", f"store.root={root}", "recording=off", *extra]
    with initialize_config_dir(config_dir=str(CONF_DIR), version_base="1.3", job_name="analysis_tests"):
        cfg = compose(config_name=CONFIG_NAME, overrides=overrides)
    return run_quietly(cfg)


def build_analysis_store(root: Path, *, bpe: bool) -> dict:
    """The thesis' SMD runs, a Fig. 4.3 zeta sweep, and optionally three BPE runs.

    The BPE runs: open loop (``fig4_5``), closed loop with the variable-source op-amp
    (``fig4_10``, with its root locus) and with the constant-source one (``fig4_15``).
    """
    ids = {
        "fig4_1": smd_run(root, experiment="fig4_1"),
        "fig4_2": smd_run(root, experiment="fig4_2", system__zeta=0.0),
        "fig4_4": smd_run(root, experiment="fig4_4", ic__name="smd_fig4_4", ic__x0=[-1.0, -0.5]),
    }
    ids["sweep"] = [smd_run(root, sweep_id=SWEEP_ID, system__zeta=z) for z in ZETAS]
    if bpe:
        for name in ("fig4_5", "fig4_10", "fig4_15"):
            # fig4_10 with its root locus (system.stages.root_locus=true), the newer fig4_15 without.
            locus = ("system.stages.root_locus=true",) if name == "fig4_10" else ()
            ids[name] = bpe_run(root, experiment=name, extra=locus)
    return ids


#: The shared store, built once per session: each test module that imports the
#: fixture gets its own fixture definition, and these share this one store.
_SHARED: dict[str, tuple[Path, dict]] = {}


@pytest.fixture(scope="session")
def analysis_store(tmp_path_factory) -> tuple[Path, dict]:
    """A store shared by the analysis tests (read only): (root, run ids by role)."""
    if "store" not in _SHARED:
        root = tmp_path_factory.mktemp("analysis") / "store"
        _SHARED["store"] = (root, build_analysis_store(root, bpe=True))
    return _SHARED["store"]


def test_support_store_has_every_run(analysis_store):
    from analysis.loaders import load_runs

    root, ids = analysis_store
    runs = load_runs(root, columns=["run_id", "status"])
    assert len(runs) == 3 + len(ZETAS) + 3
    # The BPE loop exceeds the 741's power rating (thesis: 0.83 W against 0.57 W).
    assert set(runs["status"]) <= {"ok", "rating_exceeded"}
