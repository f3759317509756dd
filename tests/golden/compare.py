"""The golden stores by tolerance: what performance work (issue 28) may move.

A refactor keeps every number bit for bit (``tests/integration/test_golden_stores.py``,
the default). Performance work may move the last bits, within the issue's tolerances:

- every **energy** (a column in joules, ``*_J``) within :data:`ENERGY_TOLERANCE` of the
  run's gross energy flow, its ``balance_scale_J`` (the magnitude of the terms whose sum
  is the balance: the stored energies plus every dissipator's and source's gross
  energy);
- every **peak, time and other scalar** of the runs table within
  :data:`RELATIVE_TOLERANCE` relative, value by value;
- every **series** of the other tables (powers, states, poles, magnitudes, the
  allocation's matrix entries, in joules per squared state unit) within
  :data:`RELATIVE_TOLERANCE` of the largest magnitude of that column in the run (a
  sample near a zero crossing has no relative precision of its own);
- the balance residuals relative to a scale (:data:`RESIDUAL_COLUMNS`: round-off
  figures) within :data:`ENERGY_TOLERANCE` absolute, as the energies they are
  fractions of;
- integers, lengths and labels exactly, and a null (NaN) where there was one.

Two ways to compare::

    python -m tests.golden.compare --tolerance            # every golden case, against the fingerprints
    python -m tests.golden.compare --tolerance fig4_1     # some of them
    python -m tests.golden.compare --large --against main # larger models, before/after, whole columns

The first runs the cases of :data:`tests.golden.cases.CASES` and compares them with the
fingerprints' sampled values (64 per column; a digest cannot be compared by
tolerance) and row counts. The second runs the studies of :data:`LARGE_CASES` (32- and
64-mode BPE runs, a 100-mode structure from a file) with the code of a git revision
(``git archive`` of it, in a temporary folder) and with this tree, and compares every
value of every column, run by run. ``--stores BEFORE AFTER`` compares two stores that
exist already. Each prints the worst figure of each kind and exits 1 if one is over.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import subprocess
import sys
import tempfile
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pyarrow as pa

from tests.golden.cases import CASES, ROOT, VOLATILE, fingerprint, numeric_columns, read_table, run_case, run_order

#: An energy's largest move, relative to its run's gross energy flow [-].
ENERGY_TOLERANCE = 1e-12

#: A peak's, time's or series' largest move, relative (see the module docstring) [-].
RELATIVE_TOLERANCE = 1e-10

GOLDEN = Path(__file__).resolve().parent / "fingerprint"

#: Larger studies than the golden cases, for before/after comparisons of performance work.
#: ``matrices_100`` reads a model file that :func:`write_large_model` writes.
LARGE_CASES: dict[str, list[str]] = {
    "bpe_32_modes": ["system.n_modes=32", "system.stages.root_locus=true"],
    "bpe_64_modes": ["system.n_modes=64", "system.stages.root_locus=true"],
    "matrices_100": ["system=matrices", "system.file={model}", "system.zeta=0.02", "controller=dlqr",
                     "ic=matrices", "ic.mode=1", "ic.amplitude=0.01", "sim.horizon=2", "sim.samples=2001"],
    # Its lowest 20 modes (42 states): small enough for the code before issue 28, whose
    # Van Loan block for the 100 modes' 300 primitives needed 28.5 GiB.
    "matrices_100_20_modes": ["system=matrices", "system.file={model}", "system.n_modes=20", "system.zeta=0.02",
                              "controller=dlqr", "ic=matrices", "ic.mode=1", "ic.amplitude=0.01", "sim.horizon=2",
                              "sim.samples=2001"],
}

#: What a column is compared as (see the module docstring).
EXACT, ENERGY, SCALAR, SERIES, RESIDUAL = "exact", "energy", "scalar", "series", "residual"

#: The runs table's dimensionless balance residuals (round-off, as fractions of the
#: initial energy, the balance's scale or the injected power).
RESIDUAL_COLUMNS = ("residual_max_rel", "residual_max_of_scale", "mean_power_residual_rel",
                    "mean_power_residual_of_scale")


def column_kind(table: str, name: str, values: np.ndarray) -> str:
    """How ``table.name`` is compared: one of EXACT, ENERGY, SCALAR, SERIES, RESIDUAL."""
    if values.dtype.kind != "f" or name.endswith("[len]"):
        return EXACT
    if name in RESIDUAL_COLUMNS:
        return RESIDUAL
    if name.endswith("_J"):
        return ENERGY
    return SCALAR if table == "runs" else SERIES


@dataclass(frozen=True)
class Deviation:
    """The worst move of one column: ``figure`` in the unit its tolerance is stated in
    (a fraction of the gross flow, or relative), ``limit`` that tolerance."""

    table: str
    column: str
    kind: str
    figure: float
    limit: float

    @property
    def ok(self) -> bool:
        return self.figure <= self.limit

    def __str__(self) -> str:
        return f"{self.table}.{self.column} ({self.kind}): {self.figure:.3g} (limit {self.limit:.0e})"


def deviation(table: str, name: str, want: np.ndarray, have: np.ndarray, *, scale_J: float) -> Deviation:
    """The worst move of one column from ``want`` to ``have`` (same length, or the
    figure is infinite); ``scale_J`` the run's gross energy flow [J]."""
    kind = column_kind(table, name, want)
    limit = 0.0 if kind == EXACT else ENERGY_TOLERANCE if kind in (ENERGY, RESIDUAL) else RELATIVE_TOLERANCE
    if want.shape != have.shape:
        return Deviation(table, name, kind, math.inf, limit)
    if kind == EXACT:
        same = np.array_equal(want, have, equal_nan=want.dtype.kind == "f")
        return Deviation(table, name, kind, 0.0 if same else math.inf, limit)
    if not np.array_equal(np.isnan(want), np.isnan(have)):
        return Deviation(table, name, kind, math.inf, limit)
    finite = np.isfinite(want) & np.isfinite(have)
    if not np.array_equal(want[~finite], have[~finite], equal_nan=True):
        return Deviation(table, name, kind, math.inf, limit)
    a, b = want[finite], have[finite]
    if a.size == 0:
        return Deviation(table, name, kind, 0.0, limit)
    moved = np.abs(a - b)
    if kind == ENERGY:
        figure = float(moved.max()) / scale_J if scale_J > 0 else (0.0 if moved.max() == 0 else math.inf)
    elif kind == RESIDUAL:
        figure = float(moved.max())
    elif kind == SCALAR:
        size = np.maximum(np.abs(a), np.abs(b))
        figure = float(np.max(np.where(moved == 0, 0.0, moved / np.where(size > 0, size, 1.0))))
    else:
        size = float(max(np.abs(a).max(), np.abs(b).max()))
        figure = float(moved.max()) / size if size > 0 else 0.0
    return Deviation(table, name, kind, figure, limit)


def compare_tables(want: dict[str, dict[str, np.ndarray]], have: dict[str, dict[str, np.ndarray]], *,
                   scale_J: float) -> list[Deviation]:
    """Every column of ``want`` against ``have`` ({table: {column: values}}); a table or
    column that vanished is an infinite deviation, one that was added is allowed."""
    out = []
    for table, columns in want.items():
        for name, values in columns.items():
            other = have.get(table, {}).get(name)
            if other is None:
                out.append(Deviation(table, name, "missing", math.inf, 0.0))
            else:
                out.append(deviation(table, name, values, other, scale_J=scale_J))
    return out


def compare_fingerprints(expected: dict, got: dict, *, scale_J: float) -> list[Deviation]:
    """Two fingerprints (:func:`tests.golden.cases.fingerprint`) by tolerance: each
    column's row count exactly, its sampled values by its kind. ``scale_J``: the
    smallest gross energy flow of the case's runs [J] (the samples do not say which run
    they belong to, so the strictest one holds)."""
    def samples(fp: dict) -> dict:
        return {table: {name: np.array(col["sample"], dtype=np.float64 if col["dtype"].startswith("float")
                                       else np.int64) for name, col in cols.items()}
                for table, cols in fp.items()}

    out = compare_tables(samples(expected), samples(got), scale_J=scale_J)
    for table, cols in expected.items():
        for name, col in cols.items():
            other = got.get(table, {}).get(name)
            if other is not None and other["n"] != col["n"]:
                out.append(Deviation(table, f"{name} (rows)", EXACT, math.inf, 0.0))
    return out


def gross_flows(root: Path) -> list[float]:
    """Each run's gross energy flow, ``balance_scale_J`` [J], in run order (NaN where a
    run has none)."""
    runs = read_table(root, "runs")
    order = run_order(runs)
    ids = runs.column("run_id").to_pylist()
    scale = runs.column("balance_scale_J").to_pylist() if "balance_scale_J" in runs.column_names \
        else [None] * len(ids)
    by_id = dict(zip(ids, scale))
    return [math.nan if by_id[rid] is None else float(by_id[rid]) for rid in order]


def run_columns(root: Path) -> list[dict[str, dict[str, np.ndarray]]]:
    """Every run's numeric columns, whole, in run order: [{table: {column: values}}]."""
    runs = read_table(root, "runs")
    order = run_order(runs)
    out: list[dict[str, dict[str, np.ndarray]]] = [{} for _ in order]
    for table in ("runs", "ledger", "totals", "states", "allocation", "root_locus", "frequency_response"):
        data = read_table(root, table)
        if data is None:
            continue
        ids = np.array([str(v) for v in data.column("run_id").to_pylist()])
        for k, rid in enumerate(order):
            rows = data.take(pa.array(np.flatnonzero(ids == rid), pa.int64()))
            # A volatile column's lengths (overrides[len]) are as volatile as its values.
            out[k][table] = {name: values for name, values in numeric_columns(rows).items()
                             if name.removesuffix("[len]") not in VOLATILE}
    return out


def compare_stores(before: Path, after: Path) -> list[Deviation]:
    """Two stores of the same studies, run by run, every value of every column."""
    want, have = run_columns(before), run_columns(after)
    if len(want) != len(have):
        return [Deviation("runs", "(runs)", EXACT, math.inf, 0.0)]
    out = []
    for w, h, scale in zip(want, have, gross_flows(after)):
        out.extend(compare_tables(w, h, scale_J=scale))
    return out


def worst_by_kind(deviations: list[Deviation]) -> dict[str, Deviation]:
    """The worst deviation of each kind (its figure against its own limit)."""
    worst: dict[str, Deviation] = {}
    for d in deviations:
        if d.kind not in worst or d.figure > worst[d.kind].figure:
            worst[d.kind] = d
    return worst


def report(title: str, deviations: list[Deviation]) -> bool:
    """Print the worst figure of each kind and every deviation over its limit; True if none is."""
    bad = [d for d in deviations if not d.ok]
    print(f"{title}: {'within tolerance' if not bad else f'{len(bad)} column(s) over'}")
    for kind, d in sorted(worst_by_kind(deviations).items()):
        print(f"  worst {kind:8s} {d}")
    for d in bad:
        print(f"  OVER  {d}")
    return not bad


def write_large_model(path: Path, *, n_dof: int = 100) -> Path:
    """The 100-DOF structure of the large comparison and benchmark: a fixed-free chain of
    unequal masses and springs (M, K from the element lists), two force inputs (at the
    middle and the free end), written as ``.npz``; damping comes from ``system.zeta``."""
    rng = np.random.default_rng(28)
    m = 1.0 + 0.5 * rng.random(n_dof)
    k = 100.0 * (1.0 + 0.5 * rng.random(n_dof))
    stiffness = np.diag(k + np.append(k[1:], 0.0)) - np.diag(k[1:], 1) - np.diag(k[1:], -1)
    b = np.zeros((n_dof, 2))
    b[n_dof // 2, 0] = 1.0
    b[-1, 1] = 1.0
    np.savez(path, M=np.diag(m), K=stiffness, B=b)
    return path


def run_large(code: Path, store: Path, *, name: str, model: Path) -> None:
    """Run one of :data:`LARGE_CASES` with the code under ``code`` into ``store``."""
    overrides = [o.format(model=model) for o in LARGE_CASES[name]]
    env = {**os.environ, "OMP_NUM_THREADS": "1", "RERUN": "off", "PYTHONPATH": str(code)}
    args = [sys.executable, "-m", "pipeline", *overrides, f"store.root={store}", "recording=off",
            f"hydra.run.dir={store.parent / 'hydra'}"]
    proc = subprocess.run(args, cwd=code, env=env, capture_output=True, text=True, timeout=3600)
    if proc.returncode != 0:
        raise RuntimeError(f"{name} with {code} failed ({proc.returncode}): {proc.stderr.strip()[-2000:]}")


def compare_large(revision: str, names: list[str]) -> bool:
    """The studies ``names`` of :data:`LARGE_CASES` with ``revision``'s code and with this
    tree's, compared value by value."""
    ok = True
    with tempfile.TemporaryDirectory() as tmp:
        tmp = Path(tmp)
        before_code = tmp / "before"
        before_code.mkdir()
        archive = subprocess.run(["git", "archive", revision], cwd=ROOT, capture_output=True, check=True).stdout
        subprocess.run(["tar", "-x", "-C", str(before_code)], input=archive, check=True)
        model = write_large_model(tmp / "structure_100.npz")
        for name in names:
            run_large(before_code, tmp / name / "before" / "store", name=name, model=model)
            run_large(ROOT, tmp / name / "after" / "store", name=name, model=model)
            ok &= report(f"{name} ({revision} -> this tree)",
                         compare_stores(tmp / name / "before" / "store", tmp / name / "after" / "store"))
    return ok


def compare_golden(names: list[str]) -> bool:
    """The golden cases ``names`` run again, against their fingerprints by tolerance."""
    ok = True
    for name in names:
        expected = json.loads((GOLDEN / f"{name}.json").read_text())
        with tempfile.TemporaryDirectory() as tmp:
            store = Path(tmp) / "store"
            run_case(name, store)
            got = fingerprint(store)
            scale = float(np.nanmin(gross_flows(store)))
        ok &= report(name, compare_fingerprints(expected, got, scale_J=scale))
    return ok


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m tests.golden.compare", description=__doc__.split("\n\n")[0])
    mode = parser.add_mutually_exclusive_group(required=True)
    mode.add_argument("--tolerance", nargs="*", metavar="CASE", help="golden cases against their fingerprints "
                                                                    "(all if none named)")
    mode.add_argument("--large", nargs="*", metavar="CASE", help=f"larger studies before/after ({', '.join(LARGE_CASES)}; "
                                                                 "all if none named)")
    mode.add_argument("--stores", nargs=2, metavar=("BEFORE", "AFTER"), type=Path, help="two existing stores")
    parser.add_argument("--against", default="HEAD", help="the revision --large runs as 'before' (default HEAD)")
    args = parser.parse_args(argv)
    if args.tolerance is not None:
        unknown = sorted(set(args.tolerance) - set(CASES))
        if unknown:
            parser.error(f"unknown golden case(s) {', '.join(unknown)}; known: {', '.join(CASES)}")
        ok = compare_golden(args.tolerance or list(CASES))
    elif args.large is not None:
        unknown = sorted(set(args.large) - set(LARGE_CASES))
        if unknown:
            parser.error(f"unknown large case(s) {', '.join(unknown)}; known: {', '.join(LARGE_CASES)}")
        ok = compare_large(args.against, args.large or list(LARGE_CASES))
    else:
        ok = report(f"{args.stores[0]} -> {args.stores[1]}", compare_stores(*args.stores))
    return 0 if ok else 1


if __name__ == "__main__":
    sys.exit(main())
