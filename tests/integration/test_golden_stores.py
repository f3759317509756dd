"""Refactors keep numbers bit for bit: every golden case, run through the CLI, against
the fingerprint written before the change (``tests/golden``).

Every numeric column of every table must match: its sampled values with
``np.array_equal`` (NaN where the store holds null) and the SHA-256 digest of the whole
column. Columns added since the fingerprint was written are allowed; a column that
vanished or moved is not.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from tests.golden.cases import CASES, environment, fingerprint, run_case

GOLDEN = Path(__file__).resolve().parents[1] / "golden" / "fingerprint"


@pytest.mark.parametrize("case", sorted(CASES))
def test_golden_store_is_reproduced_bit_for_bit(case, tmp_path):
    expected = json.loads((GOLDEN / f"{case}.json").read_text())
    run_case(case, tmp_path / "store")
    got = fingerprint(tmp_path / "store")
    assert set(expected) <= set(got), f"tables missing: {set(expected) - set(got)}"
    moved = []
    for table, columns in expected.items():
        for name, want in columns.items():
            have = got[table].get(name)
            assert have is not None, f"{case}: column {table}.{name} is gone"
            same = (have["n"] == want["n"]
                    and np.array_equal(np.array(have["sample"], dtype=float),
                                       np.array(want["sample"], dtype=float), equal_nan=True)
                    and have["digest"] == want["digest"])
            if not same:
                moved.append(f"{table}.{name}")
    if moved:
        made_with = json.loads((GOLDEN / "environment.json").read_text())
        here = environment()
        differ = [f"{k} {made_with.get(k)!r} -> {here.get(k)!r}" for k in sorted(set(made_with) | set(here))
                  if made_with.get(k) != here.get(k)]
        hint = ("; the fingerprints were made in another environment (" + ", ".join(differ)
                + "): install .ci/constraints.txt (make test does)") if differ else ""
        pytest.fail(f"{case}: columns changed: {', '.join(moved)}{hint}")
