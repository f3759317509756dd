"""Reproducibility: the same configuration gives the same ledger, bit for bit, and a
stored run records everything needed to run it again.

- in-process: building and executing one configuration twice gives identical arrays;
- through the store: two CLI runs (and two in-process ``pipeline.app.run`` calls) of one
  configuration write identical ledger and totals tables (run ids and creation times
  aside);
- from the record: the runs row's ``config_json`` rebuilds the study, whose re-executed
  ledger equals the stored one bit for bit; its ``overrides`` recompose the same
  configuration; ``code_version`` and ``package_versions_json`` name the code and the
  environment;
- ``python -m pipeline.rerun RUN_ID --store ROOT --check`` reruns a stored run by id into
  the same store and confirms (or denies) that the ledger is the same.
"""

from __future__ import annotations

import copy
import importlib.metadata
import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from pipeline.io.schema import table_schema
from pipeline.io.tables import build_table
from pipeline.study.build import build_study
from pipeline.study.result import execute_study, recorded_config
from tests.conftest import run_cli, smd_config

#: Ledger table columns that must agree bit for bit between two runs of one config.
LEDGER_COLUMNS = ["sample", "time_s", "power_W", "energy_J", "energy_simpson_J", "stored_J"]
#: Totals table columns that must agree bit for bit.
TOTALS_COLUMNS = ["kind", "domain", "energy_end_J", "energy_total_J", "share_of_initial",
                  "energy_simpson_J", "gross_supplied_J", "gross_absorbed_J", "sign_changes", "peak_power_W"]

#: One SMD study through the CLI: a non-default design, damping and initial state.
SMD_ARGS = ["system=smd", "controller=place", "system.zeta=0.3", "ic=smd_fig4_4",
            "sim.samples=301", "recording=off"]


# --------------------------------------------------------------------------- helpers
def small_bpe_config(store_root: Path | None = None) -> dict:
    """The default closed BPE loop on a short grid, stage tables and recording off."""
    from hydra import compose, initialize_config_dir
    from omegaconf import OmegaConf

    from pipeline.cli.app import CONF_DIR
    from pipeline.config.schemas import register_configs

    register_configs()
    overrides = ["recording=off", "sim.samples=601", "sim.horizon=0.6", "system.n_modes=3",
                 "system.stages.root_locus=false", "system.stages.bode=false"]
    if store_root is not None:
        overrides.append(f"store.root={store_root}")
    with initialize_config_dir(config_dir=str(CONF_DIR), version_base="1.3"):
        return OmegaConf.to_container(compose(config_name="config", overrides=overrides), resolve=True)


def ledger_arrays(result) -> dict[str, np.ndarray]:
    led = result.ledger
    arrays = {
        "time_s": led.time_s, "power_W": led.power_W, "energy_J": led.energy_J,
        "energy_simpson_J": led.energy_simpson_J, "stored_J": led.stored_J,
        "residual_J": led.residual_J, "gross_supplied_J": led.gross_supplied_J,
        "gross_absorbed_J": led.gross_absorbed_J, "sign_changes": led.sign_changes,
        "z": result.trajectory.z, "z_end": result.trajectory.z_end,
    }
    if led.total_J is not None:
        arrays["total_J"] = led.total_J
    return arrays


def assert_identical_results(a, b) -> None:
    assert a.ledger.names == b.ledger.names
    arrays_a, arrays_b = ledger_arrays(a), ledger_arrays(b)
    assert arrays_a.keys() == arrays_b.keys()
    for key in arrays_a:
        assert arrays_a[key].shape == arrays_b[key].shape, key
        assert np.array_equal(arrays_a[key], arrays_b[key], equal_nan=True), key
    assert a.status == b.status and a.status_detail == b.status_detail


def read_run_table(root: Path, table: str, run_id: str) -> pd.DataFrame:
    """One run's rows of ``table`` through the loaders, in the order they were written."""
    from analysis import loaders

    frame = getattr(loaders, f"load_{table}")(root, run_ids=[run_id])
    assert set(frame["run_id"].astype(str)) <= {run_id}
    frame = frame.drop(columns=["run_id"])
    for col in frame.columns:
        if isinstance(frame[col].dtype, pd.CategoricalDtype):
            frame[col] = frame[col].astype(str)
    return frame


def sorted_ledger(frame: pd.DataFrame) -> pd.DataFrame:
    return frame.sort_values(["primitive", "sample"], kind="stable").reset_index(drop=True)


def assert_frames_bitwise_equal(a: pd.DataFrame, b: pd.DataFrame, columns: list[str]) -> None:
    assert len(a) == len(b) > 0
    for col in columns:
        va, vb = a[col].to_numpy(), b[col].to_numpy()
        if va.dtype.kind == "f" or vb.dtype.kind == "f":
            # stored_J is null for non-storage rows: compare the float bits with NaN = NaN.
            va, vb = va.astype(float), vb.astype(float)
            assert np.array_equal(va, vb, equal_nan=True), col
        else:
            assert np.array_equal(va, vb), col


def runs_table(root: Path) -> pd.DataFrame:
    from analysis import load_runs

    return load_runs(root).sort_values("created_utc").reset_index(drop=True)


def assert_run_reexecutes_bitwise(root: Path, run_id: str) -> None:
    """Rebuild the study from the runs row's config_json; its ledger must equal the store's."""
    row = runs_table(root).set_index("run_id").loc[run_id]
    result = execute_study(build_study(json.loads(row["config_json"])))
    fresh = build_table(result.ledger_columns(run_id=run_id), table_schema("ledger")).to_pandas().drop(columns=["run_id"])
    for col in fresh.columns:
        if isinstance(fresh[col].dtype, pd.CategoricalDtype):
            fresh[col] = fresh[col].astype(str)
    stored = read_run_table(root, "ledger", run_id)
    assert set(stored["primitive"]) == set(result.ledger.names)
    assert_frames_bitwise_equal(sorted_ledger(fresh), sorted_ledger(stored), ["primitive", *LEDGER_COLUMNS])
    assert result.status == row["status"]


# --------------------------------------------------------------------------- fixtures
@pytest.fixture(scope="module")
def cli_store(tmp_path_factory) -> tuple[Path, list[str]]:
    """One store holding two CLI runs of the same SMD configuration."""
    tmp = tmp_path_factory.mktemp("repro_cli")
    root = tmp / "store"
    for _ in range(2):
        proc = run_cli([*SMD_ARGS, f"store.root={root}"], cwd=tmp)
        assert proc.returncode == 0, proc.stderr
    runs = runs_table(root)
    return root, list(runs["run_id"])


@pytest.fixture(scope="module")
def bpe_store(tmp_path_factory) -> tuple[Path, list[str]]:
    """One store holding two in-process ``pipeline.app.run`` calls of one BPE config."""
    from pipeline.cli.app import run

    root = tmp_path_factory.mktemp("repro_bpe") / "store"
    cfg = small_bpe_config(root)
    ids = [run(copy.deepcopy(cfg))["run_id"] for _ in range(2)]
    return root, ids


# --------------------------------------------------------------------------- in-process
@pytest.mark.parametrize("system", ["smd_dlqr", "smd_lqr", "bpe"])
def test_same_config_twice_in_process_gives_identical_ledgers(system):
    """Building and executing one configuration twice (and executing one built study
    twice) gives every ledger and trajectory array bit for bit."""
    if system == "bpe":
        cfg = small_bpe_config()
    else:
        cfg = smd_config(controller__design=system.split("_")[1], system__zeta=0.15, ic__x0=[-1.0, -0.5])
    first = execute_study(build_study(copy.deepcopy(cfg)))
    second = execute_study(build_study(copy.deepcopy(cfg)))
    assert_identical_results(first, second)
    again = execute_study(first.study)
    assert_identical_results(first, again)
    assert first.ledger.max_relative_residual < 1e-9  # the compared runs are real ones


# --------------------------------------------------------------------------- through the store
def test_two_cli_runs_write_identical_ledgers(cli_store):
    """Two CLI runs of one configuration into one store: two distinct runs whose ledger
    and totals tables agree bit for bit."""
    root, ids = cli_store
    assert len(ids) == 2 and ids[0] != ids[1]
    a, b = (sorted_ledger(read_run_table(root, "ledger", i)) for i in ids)
    assert_frames_bitwise_equal(a, b, ["primitive", *LEDGER_COLUMNS])
    ta, tb = (read_run_table(root, "totals", i).sort_values("primitive").reset_index(drop=True) for i in ids)
    assert_frames_bitwise_equal(ta, tb, ["primitive", *TOTALS_COLUMNS])
    runs = runs_table(root)
    assert runs["config_json"].nunique() == 1
    assert runs["residual_max_rel"].iloc[0] == runs["residual_max_rel"].iloc[1]


def test_two_in_process_app_runs_write_identical_ledgers(bpe_store):
    """Two ``pipeline.app.run`` calls of one BPE configuration write identical ledger
    and totals tables (including the constant-source op-amp channels)."""
    root, ids = bpe_store
    assert ids[0] != ids[1]
    a, b = (sorted_ledger(read_run_table(root, "ledger", i)) for i in ids)
    assert {"opamp_rails", "opamp_constant_source", "transformer"} <= set(a["primitive"])
    assert_frames_bitwise_equal(a, b, ["primitive", *LEDGER_COLUMNS])
    ta, tb = (read_run_table(root, "totals", i).sort_values("primitive").reset_index(drop=True) for i in ids)
    assert_frames_bitwise_equal(ta, tb, ["primitive", *TOTALS_COLUMNS])


# --------------------------------------------------------------------------- from the record
def test_cli_run_record_holds_what_is_needed_to_rerun_it(cli_store):
    """The runs row of a CLI run: its overrides recompose its config_json exactly; its
    code and package versions are recorded and are this environment's; and the study
    rebuilt from config_json re-executes to the stored ledger bit for bit."""
    from hydra import compose, initialize_config_dir
    from omegaconf import OmegaConf

    from pipeline.cli.app import CONF_DIR
    from pipeline.config.schemas import register_configs
    from pipeline.io.provenance import package_versions

    root, ids = cli_store
    row = runs_table(root).set_index("run_id").loc[ids[0]]
    overrides = list(row["overrides"])
    assert overrides == [*SMD_ARGS, f"store.root={root}"]
    register_configs()
    with initialize_config_dir(config_dir=str(CONF_DIR), version_base="1.3"):
        recomposed = OmegaConf.to_container(compose(config_name="config", overrides=overrides), resolve=True)
    # As recorded: all of it but the store's storage options (they can be credentials).
    assert json.dumps(recorded_config(recomposed), sort_keys=True) == row["config_json"]
    assert "storage_options" in recomposed["store"] and "storage_options" not in json.loads(row["config_json"])["store"]

    assert isinstance(row["code_version"], str) and row["code_version"] not in ("", "unknown")
    versions = json.loads(row["package_versions_json"])
    assert versions == package_versions()
    for name in ("numpy", "scipy", "pyarrow", "hydra-core"):
        assert versions[name] == importlib.metadata.version(name)
    assert versions["python"] == sys.version.split()[0]

    assert_run_reexecutes_bitwise(root, ids[0])


def test_bpe_run_record_reexecutes_to_the_stored_ledger(bpe_store):
    """A BPE run written by ``pipeline.app.run``: the study rebuilt from its config_json
    re-executes to the stored ledger bit for bit."""
    root, ids = bpe_store
    row = runs_table(root).set_index("run_id").loc[ids[1]]
    assert json.loads(row["config_json"])["system"]["name"] == "bpe"
    assert json.loads(row["package_versions_json"])["numpy"] == importlib.metadata.version("numpy")
    assert_run_reexecutes_bitwise(root, ids[1])


# --------------------------------------------------------------------------- pipeline.rerun
def run_rerun(args: list[str], *, cwd: Path) -> subprocess.CompletedProcess:
    """``python -m pipeline.rerun ARGS`` in a subprocess (one BLAS thread, as run_cli)."""
    env = {**os.environ, "OMP_NUM_THREADS": "1"}
    return subprocess.run([sys.executable, "-m", "pipeline.rerun", *args], cwd=cwd, env=env,
                          capture_output=True, text=True, timeout=240)


@pytest.fixture
def one_run_store(tmp_path) -> tuple[Path, str]:
    root = tmp_path / "store"
    proc = run_cli([*SMD_ARGS, f"store.root={root}"], cwd=tmp_path)
    assert proc.returncode == 0, proc.stderr
    (run_id,) = runs_table(root)["run_id"]
    return root, run_id


def test_rerun_command_reproduces_a_stored_run(one_run_store, tmp_path):
    """``python -m pipeline.rerun RUN_ID --store ROOT --check`` reruns a stored run: it
    exits 0 and says the ledgers are identical, and the store gains a run that names
    the original (rerun_of), has the same configuration and the same ledger bit for bit."""
    root, original = one_run_store
    proc = run_rerun([original, "--store", str(root), "--check"], cwd=tmp_path)
    assert proc.returncode == 0, proc.stdout + proc.stderr
    assert original in proc.stdout
    assert "ledgers identical" in proc.stdout
    runs = runs_table(root)
    assert len(runs) == 2
    new = runs.loc[runs["run_id"] != original].iloc[0]
    old = runs.loc[runs["run_id"] == original].iloc[0]
    assert new["rerun_of"] == original and pd.isna(old["rerun_of"])
    assert new["run_id"] in proc.stdout
    assert json.loads(new["config_json"]) == json.loads(old["config_json"])
    a = sorted_ledger(read_run_table(root, "ledger", original))
    b = sorted_ledger(read_run_table(root, "ledger", new["run_id"]))
    assert_frames_bitwise_equal(a, b, ["primitive", *LEDGER_COLUMNS])


def test_rerun_check_notices_a_ledger_that_differs(one_run_store, tmp_path):
    """If the stored ledger is not what the code computes (one value changed by one ulp),
    ``--check`` exits 1 and names the differing column."""
    from pipeline.io.store import Store

    root, original = one_run_store
    stored = read_run_table(root, "ledger", original)
    last = stored.iloc[-1]
    changed = float(np.nextafter(last["energy_J"], np.inf))
    # An update through the table's log (a new version whose file holds the changed row).
    Store(root).delta_table("ledger").update(
        updates={"energy_J": repr(changed)},
        predicate=f"run_id = '{original}' AND primitive = '{last['primitive']}' AND sample = {int(last['sample'])}")
    now = read_run_table(root, "ledger", original)
    assert len(now) == len(stored)
    assert (now["energy_J"].to_numpy() != stored["energy_J"].to_numpy()).sum() == 1
    assert changed in set(now["energy_J"])
    proc = run_rerun([original, "--store", str(root), "--check"], cwd=tmp_path)
    assert proc.returncode == 1, proc.stdout + proc.stderr
    assert "energy_J" in proc.stdout


def test_rerun_command_refuses_an_unknown_run(one_run_store, tmp_path):
    """An id that is not in the store: a one-line error naming it, exit status 2, no
    traceback and nothing written."""
    from tests.conftest import snapshot

    root, _ = one_run_store
    before = snapshot(root)
    proc = run_rerun(["20000101T000000-000000000000", "--store", str(root)], cwd=tmp_path)
    assert proc.returncode == 2
    assert "Traceback" not in proc.stderr
    assert "20000101T000000-000000000000" in proc.stderr
    assert len(proc.stderr.strip().splitlines()) == 1
    assert snapshot(root) == before
