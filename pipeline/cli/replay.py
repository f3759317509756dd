"""Rerun a stored run from its record: ``python -m pipeline.rerun RUN_ID [--store ROOT]``.

A run's row in the ``runs`` table holds its resolved configuration (``config_json``), its
overrides, code version and package versions. This command rebuilds the study from
that configuration and runs exactly that study again into the same store: a new run
whose ``rerun_of`` names the old one, of no sweep (a rerun of a multirun job or of a
batch point does not join the original sweep; a batch point's configuration is the
point's own). With ``--check`` it compares the new ledger with the stored one value for
value, exiting 1 if they differ. It says when the code or package versions differ from
the recorded ones.
"""

from __future__ import annotations

import argparse
import json
import sys

from pipeline.io.schema import DEFAULT_STORE_ROOT



EXIT_DIFFERENT = 1


EXIT_BAD_INPUT = 2


def load_record(*, store, run_id: str) -> dict:
    """The runs row of ``run_id`` as a dict; raises KeyError if there is none.

    Parameters
    ----------
    store : pipeline.io.store.Store
    run_id : str
    """
    import pyarrow.dataset as ds

    table = store.scan("runs", filter=ds.field("run_id") == run_id)
    if table.num_rows == 0:
        raise KeyError(f"no run {run_id!r} in {store.root}")
    return table.slice(0, 1).to_pylist()[0]


def replay_config(record: dict, *, store_root: str) -> dict:
    """The configuration that runs the recorded study again: the recorded one, into
    ``store_root``, outside any sweep or batch (a batch point's configuration already
    holds the point's value)."""
    config = json.loads(record["config_json"])
    config["store"] = {**config.get("store", {}), "root": store_root}
    config["sweep_id"] = None
    if config.get("batch"):
        config["batch"] = {**config["batch"], "parameter": None, "values": None, "linspace": None}
    return config


def compare_ledgers(*, store, old: str, new: str) -> list[str]:
    """Columns whose values differ between two runs' ledgers (empty: identical)."""
    import pyarrow.dataset as ds

    def read(run_id: str):
        table = store.scan("ledger", run_ids=[run_id],
                           filter=ds.field("run_id").cast("string") == run_id).drop_columns(["run_id"])
        frame = table.to_pandas()
        return frame.sort_values(["primitive", "sample"], kind="stable").reset_index(drop=True)

    a, b = read(old), read(new)
    if a.shape != b.shape:
        return ["shape"]
    return [c for c in a.columns if not a[c].astype(object).equals(b[c].astype(object))]


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m pipeline.rerun", description=__doc__.splitlines()[0])
    parser.add_argument("run_id")
    parser.add_argument("--store", default=DEFAULT_STORE_ROOT, help=f"store root (default {DEFAULT_STORE_ROOT})")
    parser.add_argument("--check", action="store_true", help="compare the new ledger with the stored one")
    parser.add_argument("--storage-option", action="append", metavar="KEY=VALUE",
                        help="delta-rs storage option for object storage (repeatable)")
    args = parser.parse_args(argv)
    from pipeline.io.schema import StoreError
    from pipeline.io.store import Store

    options = dict(item.partition("=")[::2] for item in args.storage_option or [])
    store = Store(args.store, storage_options=options)
    try:
        store.check_version()
        record = load_record(store=store, run_id=args.run_id)
    except KeyError as exc:
        print(f"error: {exc.args[0]}", file=sys.stderr)
        return EXIT_BAD_INPUT
    except StoreError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return EXIT_BAD_INPUT

    from pipeline.cli.app import run
    from pipeline.io.provenance import code_version, package_versions

    config = replay_config(record, store_root=store.root)
    config["store"]["storage_options"] = store.storage_options
    recorded = json.loads(record.get("package_versions_json") or "{}")
    now = package_versions()
    changed = sorted(k for k in recorded if recorded.get(k) != now.get(k))
    if record.get("code_version") != code_version():
        print(f"note: recorded code version {record.get('code_version')}, running {code_version()}")
    if changed:
        print("note: package versions differ: " + ", ".join(f"{k} {recorded[k]} -> {now.get(k)}" for k in changed))
    out = run(config, extra_meta={"rerun_of": args.run_id})
    print(f"rerun of {args.run_id}: new run {out['run_id']} (status {out['status']})")
    if args.check:
        differing = compare_ledgers(store=store, old=args.run_id, new=out["run_id"])
        if differing:
            print(f"ledgers differ in: {', '.join(differing)}")
            return EXIT_DIFFERENT
        print("ledgers identical, value for value")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
