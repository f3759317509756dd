"""Golden stores: studies run through the CLI, reduced to a small fingerprint.

A refactor must keep every number bit for bit. The fingerprint of a store holds, for
every numeric column of every table of every case, a SHA-256 digest of the whole
column's float64 (or int64) bytes and an evenly spaced sample of its values, so that a
test can say *which* column moved and by how much (``np.array_equal`` on the samples,
digest equality on the whole column) while the files in the repository stay small.

Regenerate (only when a change is *meant* to move numbers, or after a deliberate upgrade
of the pinned environment, and say so in the commit)::

    python -m tests.golden.cases tests/golden/fingerprint

The last bits depend on the numerical libraries (numpy, scipy and their OpenBLAS build
and kernel): the fingerprints are written with ``environment.json`` beside them, and
``make test`` installs the versions of ``.ci/constraints.txt``, the same ones.
"""

from __future__ import annotations

import hashlib
import json
import os
import subprocess
import sys
import tempfile
from pathlib import Path

import numpy as np
import pyarrow as pa

ROOT = Path(__file__).resolve().parents[2]

#: name -> CLI overrides. The 10-point batch writes ten runs of one sweep.
CASES: dict[str, list[str]] = {
    "bpe_default": [],
    # The default study with its root locus (Figs. 4.7/4.8), a stage off in other runs.
    "bpe_root_locus": ["system.stages.root_locus=true"],
    "fig4_1": ["+experiment=fig4_1"],
    "fig4_4": ["+experiment=fig4_4"],
    "fig4_5": ["+experiment=fig4_5"],
    "place_zeta05_fig4_4": ["system=smd", "controller=place", "system.zeta=0.5", "ic=smd_fig4_4"],
    "lqr_zeta07": ["system=smd", "controller=lqr", "system.zeta=0.7"],
    "energy_lqr_zeta0": ["system=smd", "controller=energy_lqr", "system.zeta=0.0"],
    "smd_batch10": ["system=smd", "batch.parameter=system.zeta", "batch.linspace=[0,1.5,10]"],
}

#: Runs-table columns that differ between two runs of the same study by design.
VOLATILE = {"run_id", "created_utc", "code_version", "package_versions_json", "recording_path",
            "file_id", "batch_id", "sweep_id", "config_json", "overrides"}

#: Values kept per column for a readable comparison (the digest covers the rest).
SAMPLES_PER_COLUMN = 64


def run_case(name: str, store_root: Path) -> None:
    """Run one case into ``store_root`` (a subprocess, as a user would)."""
    env = {**os.environ, "OMP_NUM_THREADS": "1", "RERUN": "off"}
    args = [sys.executable, "-m", "pipeline", *CASES[name], f"store.root={store_root}", "recording=off",
            f"hydra.run.dir={store_root.parent / 'hydra'}"]
    proc = subprocess.run(args, cwd=ROOT, env=env, capture_output=True, text=True, timeout=600)
    if proc.returncode != 0:
        raise RuntimeError(f"case {name} failed ({proc.returncode}): {proc.stderr.strip()[-2000:]}")


def read_table(root: Path, table: str) -> pa.Table | None:
    """A table's rows through its Delta log (each run's rows in the order they were
    written); None for a table with no rows."""
    from pipeline.io.store import Store

    data = Store(root).scan(table)
    return data if data.num_rows else None


def numeric_columns(table: pa.Table) -> dict[str, np.ndarray]:
    out = {}
    for name in table.column_names:
        col = table.column(name)
        typ = col.type
        if pa.types.is_list(typ) or pa.types.is_large_list(typ):
            flat = pa.compute.list_flatten(col)
            lengths = pa.compute.list_value_length(col).fill_null(-1)
            out[f"{name}[len]"] = lengths.to_numpy().astype(np.int64)
            typ, col = flat.type, flat
        if pa.types.is_floating(typ):
            # Null as NaN with a fixed bit pattern.
            out[name] = col.to_numpy(zero_copy_only=False).astype(np.float64) if col.null_count == 0 \
                else np.where(col.is_null().to_numpy(zero_copy_only=False), np.nan,
                              col.fill_null(0.0).to_numpy(zero_copy_only=False)).astype(np.float64)
        elif pa.types.is_integer(typ) or pa.types.is_boolean(typ):
            values = [(-(2**31) if v is None else int(v)) for v in col.to_pylist()]
            out[name] = np.array(values, dtype=np.int64)
        elif name in ("primitive", "kind", "domain", "channel", "status", "controller", "system"):
            # Labels: order and content matter to a reader; digest their text.
            out[name] = np.frombuffer("\x00".join(str(v) for v in col.to_pylist()).encode(), dtype=np.uint8)
    return out


def run_order(runs: pa.Table) -> list[str]:
    """The run ids of a runs table in creation order: by their job number in a batch
    (``job_num``), the only run otherwise."""
    order_key = runs.column("job_num").fill_null(0).to_pylist()
    return [rid for _, rid in sorted(zip(order_key, runs.column("run_id").to_pylist()))]


def fingerprint(root: Path) -> dict[str, dict[str, dict]]:
    """{table: {column: {"digest": hex, "n": rows, "sample": list}}} over a store's runs.

    Runs are ordered by their creation order in a batch (job_num) or their only row;
    each table's rows follow that run order, and the file's own row order within a run.
    """
    runs = read_table(root, "runs")
    if runs is None:
        raise RuntimeError(f"no runs under {root}")
    run_ids = run_order(runs)
    result: dict[str, dict[str, dict]] = {}
    for table in ("runs", "ledger", "totals", "states", "allocation", "root_locus", "frequency_response"):
        data = read_table(root, table)
        if data is None:
            continue
        ids = [str(v) for v in data.column("run_id").to_pylist()]
        rows = np.concatenate([np.flatnonzero(np.array(ids) == rid) for rid in run_ids]) if ids else []
        data = data.take(pa.array(rows, pa.int64()))
        cols = {}
        for name, values in numeric_columns(data).items():
            if name in VOLATILE:
                continue
            step = max(1, values.size // SAMPLES_PER_COLUMN)
            cols[name] = {
                "digest": hashlib.sha256(np.ascontiguousarray(values).tobytes()).hexdigest(),
                "n": int(values.size),
                "dtype": str(values.dtype),
                "sample": values[::step].tolist(),
            }
        result[table] = cols
    return result


#: The packages whose versions the last bits depend on.
NUMERIC_PACKAGES = ("numpy", "scipy", "control", "pyarrow", "pandas", "deltalake")


def environment() -> dict[str, str]:
    """What the numbers of this process depend on besides the code: the numerical
    packages' versions, each BLAS library's version and kernel, and the OpenBLAS
    settings of the environment."""
    import importlib.metadata

    import scipy.linalg  # noqa: F401  (loads scipy's own BLAS, so that it is listed)
    from threadpoolctl import threadpool_info

    env = {name: importlib.metadata.version(name) for name in NUMERIC_PACKAGES}
    for info in threadpool_info():
        if info.get("user_api") == "blas":
            env[f"blas:{Path(info['filepath']).parent.name}"] = f"{info.get('internal_api')} {info.get('version')} " \
                                                               f"{info.get('architecture')}"
    for key in ("OPENBLAS_CORETYPE", "OPENBLAS_L2_SIZE"):
        env[key] = os.environ.get(key, "")
    return env


def case_fingerprint(name: str) -> dict:
    with tempfile.TemporaryDirectory() as tmp:
        store = Path(tmp) / "store"
        run_case(name, store)
        return fingerprint(store)


def main(out_dir: str) -> None:
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    (out / "environment.json").write_text(json.dumps(environment(), indent=1, sort_keys=True) + "\n")
    for name in CASES:
        (out / f"{name}.json").write_text(json.dumps(case_fingerprint(name), indent=0, sort_keys=True))


if __name__ == "__main__":
    main(sys.argv[1])
