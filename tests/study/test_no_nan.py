"""No NaN or infinity in any table, whatever the run's trouble (issue 13, part 2).

A value with no meaning (an overflowed response, the whole-transient total of an
unstable loop) is stored as null, and the run's status and status_detail say why. Every
column of every table a troubled run wrote is read back with pyarrow and scanned, list
columns included.
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pyarrow as pa
import pyarrow.compute as pc
import pytest
from hydra import compose, initialize_config_dir

from analysis.loaders import load_runs
from pipeline.cli.app import CONF_DIR, run
from pipeline.config.schemas import register_configs
from pipeline.control.base import FeedbackLaw
from pipeline.dynamics.loop import build_loop
from pipeline.energy.loop_energy import LoopEnergy
from pipeline.io.store import Store
from pipeline.io.tables import finite_or_null
from pipeline.io.writer import write_result
from pipeline.study import result as result_module
from pipeline.study.build import build_study
from pipeline.study.result import execute_study


def compose_cfg(*overrides: str):
    register_configs()
    with initialize_config_dir(config_dir=str(CONF_DIR), version_base="1.3"):
        return compose(config_name="config", overrides=list(overrides))


def non_finite_columns(root) -> list[str]:
    """``table.column`` of every float (or list-of-float) column of every table of the
    store at ``root`` (read through its log) holding a NaN or an infinity; also fails
    when a run's core table is empty."""
    store = Store(root)
    tables = store.existing_tables()
    assert {"runs", "ledger", "totals", "states"} <= set(tables), f"no tables under {root}"
    bad = []
    for folder in tables:
        table = store.scan(folder)
        assert table.num_rows > 0 or folder not in ("runs", "ledger", "totals", "states"), folder
        for name in table.column_names:
            column = table[name]
            kind = column.type
            while pa.types.is_list(kind) or pa.types.is_large_list(kind) or pa.types.is_fixed_size_list(kind):
                column, kind = pc.list_flatten(column), kind.value_type
            if pa.types.is_floating(kind):
                values = column.to_numpy(zero_copy_only=False)  # nulls become NaN here
                if not np.all(np.isfinite(values[np.asarray(column.is_valid())])):
                    bad.append(f"{folder}.{name}")
    return bad


def runs_row(root) -> dict:
    """The store's only runs row, read through the log with pyarrow (null stays None)."""
    (row,) = Store(root).scan("runs").to_pylist()
    assert list(load_runs(root)["run_id"]) == [row["run_id"]]
    return row


def _cli_run(root, *overrides: str) -> dict:
    run(compose_cfg(*overrides, f"store.root={root}", "recording=off"))
    return runs_row(root)


def _stored(root, result) -> dict:
    write_result(result, store=Store.for_writing(str(root)), overrides=[])
    return runs_row(root)


# A response of 1e200 m overflows in the quadratic forms by design (that is the case
# under test); the warnings are the arithmetic's, the run itself must say "overflow".
@pytest.mark.filterwarnings("ignore:overflow encountered:RuntimeWarning")
@pytest.mark.filterwarnings("ignore:invalid value encountered:RuntimeWarning")
def test_overflow_run_writes_null_not_nan(tmp_path):
    """x0 = 1e200 m: the initial energy is already beyond float64 (status overflow)."""
    root = tmp_path / "store"
    row = _cli_run(root, "system=smd", "ic.x0=[1e200,0]")
    assert row["status"] == "overflow"
    assert "overflowed at t = " in row["status_detail"] and "null" in row["status_detail"]
    assert non_finite_columns(root) == []
    # The meaningless headline figures are null (not NaN, not a misleading 0).
    assert row["initial_energy_J"] is None and row["residual_max_J"] is None
    assert row["residual_max_rel"] is None


def test_bpe_overflow_writes_null_not_nan(tmp_path):
    """N = -300 over 60 s leaves float64's range mid-run: the ledger is cut there."""
    root = tmp_path / "store"
    row = _cli_run(root, "system.circuit.n_ratio=-300", "sim.horizon=60", "sim.samples=3001")
    assert row["status"] == "overflow", row["status_detail"]
    assert non_finite_columns(root) == []


def test_unstable_bpe_writes_null_totals(tmp_path):
    root = tmp_path / "store"
    row = _cli_run(root, "system.circuit.n_ratio=-300", "sim.samples=401", "sim.horizon=1.0")
    assert row["status"] == "unstable" and not row["stable"]
    assert "energy grows without bound" in row["status_detail"]
    assert non_finite_columns(root) == []
    totals = Store(root).scan("totals")
    assert totals.num_rows > 0 and totals["energy_total_J"].null_count == totals.num_rows
    assert row["source_energy_total_J"] is None


def test_unstable_smd_law_writes_null_totals(tmp_path):
    """A law that pushes (negative gains): validation refuses such designs, so the loop is
    built here and the run written as the command line writes it."""
    study = build_study(compose_cfg("system=smd"))
    pushing = FeedbackLaw(design="dlqr", gain=np.array([[-3.0, -1.0]]), sampled=True)
    loop = build_loop(model=study.model, law=pushing, period=study.loop.period)
    study = dataclasses.replace(study, law=pushing, loop=loop, loop_energy=LoopEnergy(loop))
    root = tmp_path / "store"
    row = _stored(root, execute_study(study))
    assert row["status"] in ("unstable", "overflow") and not row["stable"]
    assert "energy grows without bound" in row["status_detail"] or "overflowed" in row["status_detail"]
    assert non_finite_columns(root) == []


def test_marginal_smd_writes_null_totals(tmp_path):
    root = tmp_path / "store"
    row = _cli_run(root, "system=smd", "system.zeta=0", "controller=none")
    assert row["status"] == "unstable" and "marginal" in row["status_detail"]
    assert non_finite_columns(root) == []


def test_rating_exceeded_default_bpe_is_finite(tmp_path):
    root = tmp_path / "store"
    row = _cli_run(root)
    assert row["status"] == "rating_exceeded" and "rating" in row["status_detail"]
    assert non_finite_columns(root) == []


def test_saturating_force_limit_is_finite(tmp_path):
    root = tmp_path / "store"
    row = _cli_run(root, "system=smd", "controller.force_limit=0.01")
    assert row["saturated_samples"] > 0 and "force limit active" in row["status_detail"]
    assert non_finite_columns(root) == []
    totals = Store(root).scan("totals")
    assert totals.num_rows == 4 and totals["energy_total_J"].null_count == totals.num_rows  # not quadratic


def test_inexact_run_is_finite(tmp_path, monkeypatch):
    """No model here has a ledger above the 1e-9 tolerance; a zero tolerance makes an
    ordinary run's rounding-level residual count as inexact, through the same paths."""
    monkeypatch.setattr(result_module, "RESIDUAL_TOLERANCE", 0.0)
    study = build_study(compose_cfg("system=smd", "controller=none"))
    root = tmp_path / "store"
    row = _stored(root, execute_study(study))
    assert row["status"] == "inexact" and "balance residual" in row["status_detail"]
    assert non_finite_columns(root) == []


def test_finite_or_null_keeps_finite_values_bit_for_bit():
    values = np.array([1.0, -0.0, 5e-324, np.nan, np.inf, -np.inf, 1.7976931348623157e308])
    out = finite_or_null(pa.array(values))
    assert out.null_count == 3
    kept = out.to_numpy(zero_copy_only=False)[[0, 1, 2, 6]]
    assert kept.tobytes() == values[[0, 1, 2, 6]].tobytes()  # -0.0 and the subnormal included
    lists = finite_or_null(pa.array([[1.0, math.nan], None, [math.inf, 2.0]], pa.list_(pa.float64())))
    assert lists.to_pylist() == [[1.0, None], None, [None, 2.0]]
    clean = pa.array([1.0, 2.0])
    assert finite_or_null(clean) is clean
