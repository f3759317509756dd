"""The run catalog, ``python -m pipeline.store`` (issue 29, item 4): comparisons and lists
in ``--where``, ``--columns``, the swept keys as columns under ``--sweep``, "N of M runs",
per-primitive totals in ``show`` and a sweep-wide ``diff``. One small store, written
in-process (three single SMD runs and a four-run zeta sweep, 51 samples each)."""

from __future__ import annotations

import json
import math
from datetime import datetime, timedelta, timezone

import pytest

from analysis.loaders import load_runs
from pipeline.cli.catalog import CatalogError, main, parse_where
from pipeline.io.store import Store
from pipeline.io.tables import result_tables
from pipeline.study.build import build_study
from pipeline.study.result import execute_study
from tests.conftest import smd_config

SWEEP = "sweep-20261225T000000-zeta"
ZETAS = (0.05, 0.15, 0.4, 0.8)
SINGLE_R = (0.1, 1.0, 10.0)


@pytest.fixture(scope="module")
def store(tmp_path_factory) -> Store:
    store = Store(tmp_path_factory.mktemp("catalog") / "store")
    start = datetime(2026, 12, 25, 6, 0, tzinfo=timezone.utc)
    configs = [({"controller__r": r}, None) for r in SINGLE_R] + [({"system__zeta": z}, SWEEP) for z in ZETAS]
    for i, (over, sweep) in enumerate(configs):
        cfg = smd_config(sim__samples=51, **over)
        result = execute_study(build_study(cfg))
        run_id = f"20261225T060000-{i:012d}"
        meta = {"schema_version": 2, "created_utc": start + timedelta(minutes=i), "sweep_id": sweep,
                "job_num": i - len(SINGLE_R) if sweep else None}
        store.write_run(run_id=run_id, tables=result_tables(result, run_id=run_id, meta=meta))
    return store


def _cli(store, capsys, *args) -> tuple[int, str, str]:
    code = main([*args, "--store", str(store.root)])
    out = capsys.readouterr()
    return code, out.out, out.err


def _listed(store, capsys, *args) -> list[dict]:
    code, out, err = _cli(store, capsys, "list", "--json", *args)
    assert code == 0, err
    return json.loads(out)


def _frame(store):
    return load_runs(store.root)


@pytest.mark.parametrize("op, keep", [(">", lambda v, x: v > x), ("<", lambda v, x: v < x),
                                      (">=", lambda v, x: v >= x), ("<=", lambda v, x: v <= x),
                                      ("!=", lambda v, x: v != x), ("=", lambda v, x: v == x)])
def test_where_compares_a_float_column_in_its_type(store, capsys, op, keep):
    frame = _frame(store)
    # A threshold that is one of the stored values, so > and >= (< and <=) differ.
    threshold = float(sorted(frame["settling_time_1pct_s"].dropna())[2])
    rows = _listed(store, capsys, "--where", f"settling_time_1pct_s{op}{threshold!r}")
    # A missing value (a run that does not settle) matches no comparison, != included.
    expected = {run_id for run_id, v in zip(frame["run_id"], frame["settling_time_1pct_s"])
                if math.isfinite(v) and keep(v, threshold)}
    assert {r["run_id"] for r in rows} == expected
    assert 0 < len(expected) < len(frame)


def test_where_compares_config_keys_and_lists_of_values(store, capsys):
    assert {r["system.zeta"] for r in _listed(store, capsys, "--where", "system.zeta>0.15")} == {0.4, 0.8}
    assert {r["system.zeta"] for r in _listed(store, capsys, "--where", "system.zeta>=0.15", "--sweep", SWEEP)} \
        == {0.15, 0.4, 0.8}
    # A list of values, two spellings; and its negation (missing values stay out, as with !=).
    assert {r["controller.r"] for r in _listed(store, capsys, "--where", "controller.r=0.1,10")} == {0.1, 10.0}
    assert {r["controller.r"] for r in _listed(store, capsys, "--where", "controller.r in (0.1, 10)")} \
        == {0.1, 10.0}
    assert {r["system.zeta"] for r in _listed(store, capsys, "--where", "system.zeta not in (0.05,0.15)",
                                              "--sweep", SWEEP)} == {0.4, 0.8}
    # Text columns compare as text; null is a missing value.
    assert len(_listed(store, capsys, "--where", "status=ok,warn,unstable,failed")) == len(_frame(store))
    assert len(_listed(store, capsys, "--where", "sweep_id=null")) == len(SINGLE_R)
    assert len(_listed(store, capsys, "--where", "sweep_id!=null")) == len(ZETAS)
    # Times: an ISO date or time.
    later = _listed(store, capsys, "--where", "created_utc>=2026-12-25T06:05")
    assert {r["run_id"] for r in later} == {"20261225T060000-000000000005", "20261225T060000-000000000006"}


@pytest.mark.parametrize("expr, words", [
    ("system.zetta>0.1", ["no column 'system.zetta'", "did you mean system.zeta"]),
    ("r<1", ["no column 'r'", "did you mean controller.r"]),
    ("settling<1", ["no column 'settling'", "settling_time_1pct_s"]),
    ("system.zeta>abc", ["system.zeta", "'abc' is not one"]),
    ("stable>true", ["only = and != compare"]),
    ("job_num<1.5", ["'1.5' is not one"]),
    ("created_utc<yesterday", ["not one", "ISO"]),
    ("system.zeta", ["expected KEY OP VALUE"]),
    ("system.zeta>", ["no value"]),
    ("system.zeta>null", ["null"]),
    ("overrides=a", ["lists"]),
])
def test_a_bad_where_is_one_line_and_exit_status_2(store, capsys, expr, words):
    code, out, err = _cli(store, capsys, "list", "--where", expr)
    assert code == 2 and out == ""
    assert len(err.strip().splitlines()) == 1 and err.startswith("error: --where")
    for word in words:
        assert word in err


def test_parse_where_reads_the_operators_longest_first():
    assert parse_where("a>=1").op == ">=" and parse_where("a<=1").op == "<="
    assert parse_where("a==1").op == "=" and parse_where("a != 1").values == ("1",)
    assert parse_where("a=1,2").op == "in" and parse_where("a!=1,2").op == "not in"
    assert parse_where("a NOT IN (x, 'y')").values == ("x", "y")
    with pytest.raises(CatalogError):
        parse_where("a in ()")


def test_columns_chooses_what_list_shows(store, capsys):
    code, out, _ = _cli(store, capsys, "list", "--columns", "run_id,system.zeta,status")
    assert code == 0
    header = out.splitlines()[0].split()
    assert header == ["run_id", "system.zeta", "status"]
    rows = _listed(store, capsys, "--columns", "run_id,controller.r")
    assert all(set(r) == {"run_id", "controller.r"} for r in rows)
    code, out, err = _cli(store, capsys, "list", "--columns", "run_id,stauts")
    assert code == 2 and out == "" and len(err.strip().splitlines()) == 1
    assert "'stauts'" in err and "did you mean status" in err


def test_list_under_sweep_shows_the_swept_keys_and_the_count_says_of_how_many(store, capsys):
    code, out, _ = _cli(store, capsys, "list", "--sweep", SWEEP)
    assert code == 0
    lines = out.splitlines()
    assert "system.zeta" in lines[0].split()
    # Only the key that varies: the others are the same in every run of the sweep.
    assert "controller.r" not in lines[0].split()
    assert lines[-1] == f"{len(ZETAS)} runs (swept: system.zeta)"
    code, out, _ = _cli(store, capsys, "list", "--sweep", SWEEP, "--limit", "2")
    assert out.splitlines()[-1] == f"2 of {len(ZETAS)} runs (swept: system.zeta)"
    assert len(out.splitlines()) == 1 + 2 + 1
    code, out, _ = _cli(store, capsys, "list", "--limit", "1")
    assert out.splitlines()[-1] == f"1 of {len(SINGLE_R) + len(ZETAS)} runs"
    # Outside a sweep no key is added: the default columns.
    code, out, _ = _cli(store, capsys, "list")
    assert "system.zeta" not in out.splitlines()[0]


def test_show_gives_each_primitives_totals_from_the_totals_table(store, capsys):
    import pyarrow.compute as pc

    run_id = "20261225T060000-000000000001"
    code, out, _ = _cli(store, capsys, "show", run_id, "--json")
    assert code == 0
    shown = json.loads(out)["totals"]
    stored = store.scan("totals", run_ids=[run_id], filter=pc.field("run_id").cast("string") == run_id).to_pylist()
    assert [t["primitive"] for t in shown] == [t["primitive"] for t in stored] and len(stored) >= 3
    for s, t in zip(stored, shown):
        for key in ("energy_total_J", "gross_supplied_J", "gross_absorbed_J", "peak_power_W",
                    "share_total_of_initial"):
            assert t[key] == s[key]
    code, out, _ = _cli(store, capsys, "show", run_id)
    text = out.split("totals per primitive", 1)[1].split("\nwhere", 1)[0]
    for s in stored:
        assert s["primitive"] in text
    assert "gross_supplied_J" in text and "peak_power_W" in text


def test_diff_of_a_sweep_names_the_swept_key_and_the_figures_that_change_most(store, capsys):
    code, out, _ = _cli(store, capsys, "diff", "--sweep", SWEEP, "--json")
    assert code == 0
    got = json.loads(out)
    assert got["runs"] == len(ZETAS)
    assert list(got["varying"]) == ["system.zeta"]
    assert got["varying"]["system.zeta"]["values"] == list(ZETAS)
    figures = got["figures"]
    spreads = [f["spread"] for f in figures]
    assert spreads == sorted(spreads, reverse=True)
    # Each spread is the figure's own (max - min) / max(|min|, |max|) over the sweep's runs.
    frame = _frame(store)
    sweep = frame[frame["sweep_id"] == SWEEP]
    for f in figures:
        values = sweep[f["figure"]].dropna().astype(float)
        assert f["min"] == values.min() and f["max"] == values.max()
        scale = max(abs(values.min()), abs(values.max()))
        assert f["spread"] == pytest.approx((values.max() - values.min()) / scale if scale else 0.0)
    # Damping changes the settling time; the initial energy (same initial state) does not.
    by_name = {f["figure"]: f for f in figures}
    assert by_name["settling_time_1pct_s"]["spread"] > 0
    assert by_name["initial_energy_J"]["spread"] == 0
    # Bookkeeping, config keys and the ledger's round-off residuals are not figures here.
    assert "job_num" not in by_name and not any("." in name or "residual" in name for name in by_name)
    code, out, _ = _cli(store, capsys, "diff", "--sweep", SWEEP, "--top", "3")
    assert "keys that vary" in out and "system.zeta" in out and "figures that change most" in out
    residual = max(sweep["residual_max_rel"].astype(float))
    assert out.splitlines()[-1] == f"ledger residual_max_rel at most {residual:.3g} over the sweep"
    table = out.split("figures that change most", 1)[1].splitlines()[2:5]
    assert [line.split()[0] for line in table] == [f["figure"] for f in figures[:3]]


@pytest.mark.parametrize("args, words", [
    (["diff", "--sweep", "nope"], ["no runs of sweep 'nope'"]),
    (["diff", "20261225T060000-000000000001"], ["two run ids"]),
    (["diff", "20261225T060000-000000000001", "--sweep", SWEEP], ["not both"]),
])
def test_a_bad_diff_is_one_line(store, capsys, args, words):
    code, out, err = _cli(store, capsys, *args)
    assert code == 2 and out == "" and len(err.strip().splitlines()) == 1
    for word in words:
        assert word in err


def test_diff_of_two_runs_still_compares_them_side_by_side(store, capsys):
    code, out, _ = _cli(store, capsys, "diff", "20261225T060000-000000000000", "20261225T060000-000000000002")
    assert code == 0 and "controller.r" in out.split("config keys that differ", 1)[1]


def test_a_reader_that_stops_early_gets_no_traceback(store, monkeypatch):
    """``python -m pipeline.store list | head -1``: the pipe closes under the print."""
    import os
    import sys

    read_end, write_end = os.pipe()
    os.close(read_end)

    class ClosedPipe:
        def write(self, text):
            raise BrokenPipeError(32, "Broken pipe")

        def flush(self):
            raise BrokenPipeError(32, "Broken pipe")

        def fileno(self):
            return write_end

    monkeypatch.setattr(sys, "stdout", ClosedPipe())
    try:
        assert main(["list", "--store", str(store.root)]) == 0
    finally:
        os.close(write_end)
