"""The Python entry point for notebooks: pipeline.api.run_study."""

from __future__ import annotations

import numpy as np
import pytest

from pipeline.api import run_study
from tests.conftest import snapshot


def test_run_study_returns_frames_and_writes_nothing_by_default(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)  # the default store would be ./outputs/store
    out = run_study(["system=smd", "controller=place", "system.zeta=0.5"])
    assert out.status == "ok" and out.store_root is None and out.recording is None
    assert not (tmp_path / "outputs").exists()
    totals = out.totals.set_index("primitive")
    assert list(totals.index) == ["mass", "spring", "damper", "force"]
    # The frames are the arrays of the result, as the store would hold them.
    led = out.result.ledger
    assert np.array_equal(totals["energy_end_J"].to_numpy(), led.energy_J[-1])
    damper = out.ledger[out.ledger.primitive == "damper"]
    assert np.array_equal(damper["energy_J"].to_numpy(), led.energy_J[:, led.index("damper")])
    assert out.runs.shape[0] == 1 and out.runs.at[0, "controller"] == "place"
    assert out.runs.at[0, "zeta"] == 0.5 and out.runs.at[0, "run_id"] == out.run_id
    assert out.allocation is not None and set(out.allocation.primitive) >= {"damper", "force"}
    # Its runs row's metadata is the store's (pipeline.io.writer.run_metadata), unstored too.
    from pipeline.io.provenance import code_version

    assert out.runs.at[0, "code_version"] == code_version() and out.runs.at[0, "package_versions_json"]


def test_run_study_with_a_store_writes_what_the_cli_writes(tmp_path):
    from analysis import load_runs, load_totals

    root = tmp_path / "store"
    out = run_study(["system=smd"], store=root)
    runs = load_runs(root)
    assert list(runs.run_id) == [out.run_id]
    stored = load_totals(root, run_ids=[out.run_id]).set_index("primitive")["energy_end_J"]
    assert np.array_equal(stored.loc[list(out.totals.primitive)].to_numpy(), out.totals["energy_end_J"].to_numpy())


@pytest.mark.parametrize("overrides, message", [
    (["system=smd", "system.mass=0"], "system.mass must be positive"),
    (["controller=foo"], "unknown option 'foo' for config group 'controller'"),
    (["system=smd", "system.zetaa=1"], "zetaa"),
])
def test_bad_input_is_one_line_and_writes_nothing(tmp_path, overrides, message):
    root = tmp_path / "store"
    with pytest.raises(ValueError, match=message) as info:
        run_study(overrides, store=root)
    assert "\n" not in str(info.value)
    assert snapshot(root) == {}
