"""Bad input, all of it, before any work (issue 13, part 5): the size guard, every batch
point, the store's root and version, unknown keys added with '+', numpy's warnings, and a
write that fails."""

from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
import textwrap
from pathlib import Path

import pandas as pd
import pytest

from analysis.loaders import load_ledger, load_runs
from pipeline.cli.app import BadInput, main, run, validate
from pipeline.io.schema import SCHEMA_VERSION, StoreError
from pipeline.io.store import Store, check_root
from pipeline.study import build
from tests.conftest import ROOT, run_cli, smd_config, snapshot


def _refused(args, *, capsys) -> str:
    """Run the CLI in-process; it must refuse with one line and exit 2. Returns the line."""
    with pytest.raises(SystemExit) as exit_info:
        main(args)
    assert exit_info.value.code == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and err.startswith("error: "), err
    return err


# --------------------------------------------------------------------- size guard
def test_estimate_follows_the_documented_rule():
    one = build.estimate_run_bytes(samples=1_000_000, stride=1, channels=4, signals=3, loop_states=3)
    # 7 channels and signals x 10 float64 per sample, plus 24 loop-sized matrices.
    assert one == 8 * (7 * 10 * 1_000_000 + 24 * 9)
    strided = build.estimate_run_bytes(samples=1_000_000, stride=10, channels=4, signals=3, loop_states=3)
    assert strided == 8 * (7 * (4 * 1_000_000 + 6 * 100_000) + 24 * 9)
    recorded = build.estimate_run_bytes(samples=1_000_000, stride=1, channels=4, signals=3, loop_states=3,
                                        recording=True)
    assert recorded - one == 8 * 7 * 4 * 1_000_000
    batch = build.estimate_run_bytes(samples=1_000_000, stride=1, channels=4, signals=3, loop_states=3,
                                     tables_held=100)
    assert batch - one == 8 * 7 * 6 * 1_000_000 * 99


def test_available_memory_is_read_from_the_machine():
    available = build.available_memory_bytes()
    assert available is None or available > 2**20
    if Path("/proc/meminfo").is_file():
        kb = next(int(line.split()[1]) for line in Path("/proc/meminfo").read_text().splitlines()
                  if line.startswith("MemAvailable:"))
        assert abs(available - kb * 1024) < 2**30  # the same figure, read moments apart


@pytest.mark.parametrize("samples", [10_000_000_000, 50_000_000])
def test_too_many_samples_are_refused_naming_the_estimate_and_the_memory(samples, monkeypatch):
    monkeypatch.setattr(build, "available_memory_bytes", lambda: 16 * 2**30)
    with pytest.raises(BadInput) as info:
        validate(["system=smd", f"sim.samples={samples}"])
    need = build.estimate_run_bytes(samples=samples, stride=1, channels=4, signals=3, loop_states=3,
                                    recording=True)  # conf/recording/default.yaml
    text = str(info.value)
    assert text.startswith(f"the run would need about {build._size_text(need)} of memory")
    assert "more than the 16 GiB available" in text and f"{samples} samples" in text


def test_the_guard_accepts_what_fits(monkeypatch):
    # 2 10^6 samples of the SMD without a recording: 1.04 GiB by the rule.
    monkeypatch.setattr(build, "available_memory_bytes", lambda: int(1.1 * 2**30))
    validate(["system=smd", "sim.samples=2000000", "recording=off"])
    monkeypatch.setattr(build, "available_memory_bytes", lambda: int(1.0 * 2**30))
    with pytest.raises(BadInput, match="more than the 1 GiB available"):
        validate(["system=smd", "sim.samples=2000000", "recording=off"])


def test_a_system_size_hint_is_checked_before_its_model_is_built(monkeypatch):
    from pipeline.systems import get_system

    smd = get_system("smd")

    def never(*, system, ic):
        raise AssertionError("the model was built before the size guard")

    monkeypatch.setattr(smd, "size_hint", lambda *, system: {"states": 2, "inputs": 1, "channels": 4,
                                                             "model_bytes": 2**50}, raising=False)
    monkeypatch.setattr(smd, "build", never)
    with pytest.raises(BadInput, match=r"the run would need about 1 PiB of memory \(501 samples, smd model of 2 states"):
        validate(["system=smd"])


def test_a_batch_counts_the_points_whose_tables_it_holds(monkeypatch):
    # One point of 2 10^5 samples fits in 1 GiB; a batch holds 100 points' tables.
    monkeypatch.setattr(build, "available_memory_bytes", lambda: 2**30)
    validate(["system=smd", "sim.samples=200000"])
    with pytest.raises(BadInput, match=r"batch point 1 of 150 .*the tables of 100 points at once"):
        validate(["system=smd", "sim.samples=200000", "batch.parameter=system.zeta",
                  "batch.linspace=[0.1,1,150]"])


# --------------------------------------------------------------------- batches
def test_every_batch_point_is_checked_with_one_compose_and_two_full_builds(monkeypatch):
    from hydra._internal.config_loader_impl import ConfigLoaderImpl

    from pipeline.cli import batch as batch_module

    calls = {"compose": 0, "build": 0, "check": 0}
    real_compose, real_build, real_check = (ConfigLoaderImpl.load_configuration, build.build_study,
                                            build.check_study)

    def counting(name, real):
        def wrapper(*args, **kwargs):
            calls[name] += 1
            return real(*args, **kwargs)
        return wrapper

    # Hydra's compositions, whoever asks for them (pipeline.cli.compose keeps them).
    monkeypatch.setattr(ConfigLoaderImpl, "load_configuration", counting("compose", real_compose))
    monkeypatch.setattr(build, "build_study", counting("build", real_build))
    monkeypatch.setattr(build, "check_study", counting("check", real_check))
    with pytest.raises(BadInput, match=r"batch point 37 of 40 \(system.zeta=-0.2\)"):
        validate(["system=smd", "batch.parameter=system.zeta",
                  f"batch.values=[{','.join(['0.3'] * 36 + ['-0.2', '0.1', '0.2', '0.4'])}]"])
    assert calls == {"compose": 1, "build": 1, "check": 37}
    assert batch_module.batch_points({"batch": {"parameter": "sim.samples", "values": [101, 201.0],
                                                "linspace": None}, "sim": {"samples": 501}}) == [101, 201]


@pytest.mark.parametrize(("values", "message"), [
    ({"values": [101, 201], "linspace": None}, None),
    ({"values": [101, 201.5], "linspace": None}, "batch point 2 of 2 (sim.samples=201.5): sim.samples takes whole numbers"),
    ({"values": [101, True], "linspace": None}, "batch.values point 2 of 2 is True, not a number"),
    ({"values": None, "linspace": [101, 301, 3]}, None),
    ({"values": None, "linspace": [101, 300, 3]}, "batch point 2 of 3 (sim.samples=200.5): sim.samples takes whole numbers"),
    ({"values": None, "linspace": [0, 1, 2.5]}, "batch.linspace count must be a whole number >= 1, got 2.5"),
    ({"values": None, "linspace": [0, float("inf"), 2]}, "batch.linspace start and stop must be finite numbers, got [0, inf, 2]"),
    ({"values": [101, float("nan")], "linspace": None},
     "batch point 2 of 2 (sim.samples=nan): batch points must be finite numbers"),
])
def test_batch_points_take_the_swept_key_type(values, message):
    from pipeline.cli.batch import batch_points
    from pipeline.dynamics.simulate import SimulationError

    plain = {"batch": {"parameter": "sim.samples", **values}, "sim": {"samples": 501}}
    if message is None:
        points = batch_points(plain)
        assert all(type(p) is int for p in points) and points[0] == 101
    else:
        with pytest.raises(SimulationError) as info:
            batch_points(plain)
        assert str(info.value) == message


def test_integer_batches_are_accepted_and_run(tmp_path, monkeypatch, capsys):
    monkeypatch.chdir(tmp_path)
    store = tmp_path / "store"
    main(["system=smd", "batch.parameter=sim.samples", "batch.values=[101,201]", "batch.progress=false",
          f"store.root={store}"])
    main(["batch.parameter=system.n_modes", "batch.values=[2,3]", "batch.progress=false", f"store.root={store}"])
    out = capsys.readouterr().out
    assert "2 points of sim.samples" in out and "2 points of system.n_modes" in out
    runs = load_runs(store)
    configs = [json.loads(c) for c in runs["config_json"]]
    assert sorted(c["sim"]["samples"] for c in configs if c["system"]["name"] == "smd") == [101, 201]
    smd = runs.loc[runs["system"] == "smd"]
    # The swept key's column keeps its integer type.
    assert sorted(smd["sim.samples"]) == [101, 201] and pd.api.types.is_integer_dtype(runs["sim.samples"])
    assert sorted(runs.loc[runs["system"] == "bpe", "n_modes"]) == [2, 3]
    assert sorted(runs.loc[runs["system"] == "bpe", "system.n_modes"]) == [2, 3]
    ledger = load_ledger(store, run_ids=list(smd["run_id"]))
    assert len(ledger) == (101 + 201) * 4


# --------------------------------------------------------------------- the store
@pytest.mark.parametrize("case", ["empty", "file", "below_file"])
def test_a_store_root_that_cannot_be_a_store_is_refused(case, tmp_path, monkeypatch, capsys):
    monkeypatch.chdir(tmp_path)
    (tmp_path / "a_file").write_text("not a store")
    root = {"empty": "", "file": str(tmp_path / "a_file"), "below_file": str(tmp_path / "a_file" / "store")}[case]
    expected = {
        "empty": "error: store.root is empty; give the store's folder (the default is outputs/store)",
        "file": f"error: store.root {root} is a file, not a directory",
        "below_file": f"error: store.root {root} is below {tmp_path / 'a_file'}, which is a file, not a directory",
    }[case]
    before = snapshot(tmp_path)
    assert _refused(["system=smd", "recording=off", f"store.root={root}"], capsys=capsys) == expected
    assert snapshot(tmp_path) == before  # an empty root used to write a store into the working directory


@pytest.mark.skipif(os.geteuid() == 0, reason="root writes into a chmod 555 directory; "
                                              "test_a_store_root_nobody_may_write_is_refused covers root")
def test_a_store_root_in_a_read_only_directory_is_refused(tmp_path, monkeypatch, capsys):
    monkeypatch.chdir(tmp_path)
    locked = tmp_path / "locked"
    locked.mkdir()
    locked.chmod(0o555)
    try:
        err = _refused(["system=smd", f"store.root={locked / 'store'}"], capsys=capsys)
    finally:
        locked.chmod(0o755)
    assert err == f"error: store.root {locked / 'store'} cannot be written: {locked} is read-only"
    assert not any(locked.iterdir())


@pytest.mark.skipif(not Path("/proc/sys").is_dir() or os.access("/proc/sys", os.W_OK),
                    reason="needs Linux's /proc/sys, a directory in which nobody, root included, creates files")
def test_a_store_root_nobody_may_write_is_refused(tmp_path, monkeypatch, capsys):
    monkeypatch.chdir(tmp_path)
    err = _refused(["system=smd", "store.root=/proc/sys/energyflow_store"], capsys=capsys)
    assert err == "error: store.root /proc/sys/energyflow_store cannot be written: /proc/sys is read-only"
    with pytest.raises(OSError):  # what the check foresaw
        Path("/proc/sys/energyflow_store").mkdir()


def test_check_root_accepts_a_new_folder_below_a_writable_one(tmp_path):
    assert check_root(tmp_path / "a" / "b") == str(tmp_path / "a" / "b")
    (tmp_path / "store").mkdir()
    (tmp_path / "store" / "runs").write_text("")
    with pytest.raises(StoreError, match="runs is not a writable directory"):
        check_root(tmp_path / "store")


@pytest.mark.parametrize("version", [1.9, "1", True, None, 2])
def test_a_version_1_store_is_refused_whatever_its_store_json_says(version, tmp_path, monkeypatch, capsys):
    """A store.json marks a version-1 store (a folder of parquet files), whatever version
    it names: refused before any work, naming the command that migrates it."""
    monkeypatch.chdir(tmp_path)
    store = tmp_path / "store"
    store.mkdir()
    (store / "store.json").write_text(json.dumps({"schema_version": version}))
    with pytest.raises(StoreError, match=f"migrate it with: python -m pipeline.store migrate {store}"):
        Store(store).check_version()
    before = snapshot(tmp_path)
    err = _refused(["system=smd", f"store.root={store}"], capsys=capsys)
    assert f"python -m pipeline.store migrate {store}" in err
    assert snapshot(tmp_path) == before


@pytest.fixture(scope="module")
def a_v2_store(tmp_path_factory) -> Path:
    """A store holding one SMD run (copied by the tests that alter it)."""
    store = tmp_path_factory.mktemp("v2") / "store"
    run(smd_config(store__root=str(store)))
    return store


@pytest.mark.parametrize(("description", "expected"), [
    (f"energyflow results store: table runs, schema version {SCHEMA_VERSION + 1}",
     f"has schema version {SCHEMA_VERSION + 1}"),
    # 2.5, 2x and "two" are not version 2 (a prefix read as an integer would take them for it).
    ("energyflow results store: table runs, schema version two", "names schema version 'two', which is not a version"),
    (f"energyflow results store: table runs, schema version {SCHEMA_VERSION}.5",
     f"names schema version '{SCHEMA_VERSION}.5', which is not a version"),
    (f"energyflow results store: table runs, schema version {SCHEMA_VERSION}x",
     f"names schema version '{SCHEMA_VERSION}x', which is not a version"),
    ("energyflow results store: table runs", "is a Delta table, but not a results store's runs table"),
    ("", "is a Delta table, but not a results store's runs table"),
])
def test_a_runs_table_of_no_readable_integer_version_is_refused(description, expected, a_v2_store, tmp_path,
                                                                 monkeypatch, capsys):
    monkeypatch.chdir(tmp_path)
    store = tmp_path / "store"
    shutil.copytree(a_v2_store, store)
    Store(store).delta_table("runs").alter.set_table_description(description)
    with pytest.raises(StoreError, match=expected):
        Store(store).check_version()
    before = snapshot(tmp_path)
    err = _refused(["system=smd", f"store.root={store}"], capsys=capsys)
    assert expected in err
    assert snapshot(tmp_path) == before


# --------------------------------------------------------------------- keys added with '+'
def test_unknown_keys_are_refused_but_dict_entries_are_not():
    from hydra import compose, initialize_config_dir
    from omegaconf import OmegaConf

    from pipeline.cli.app import CONF_DIR
    from pipeline.config.schemas import register_configs, unknown_keys

    register_configs()
    with initialize_config_dir(config_dir=str(CONF_DIR), version_base="1.3"):
        cfg = compose(config_name="config", overrides=["+system.patches.pair1.colour=red", "+foo=1"])
        plain = compose(config_name="config")
    assert unknown_keys(cfg) == ["Key 'colour' not in 'PatchConfig' (key system.patches.pair1.colour)",
                                 "Key 'foo' not in 'Config' (key foo)"]
    # A third patch, as the patches dict takes any name: typed as a patch, nothing unknown.
    pair3 = {"start": 0.25, "end": 0.3, "thickness": 2.54e-4, "width": 0.0254}
    OmegaConf.set_struct(plain, False)  # what composing with the new patch gives
    more = OmegaConf.merge(plain, {"system": {"patches": {"pair3": pair3}}})
    assert OmegaConf.get_type(more.system.patches.pair3).__name__ == "PatchConfig"
    assert list(more.system.patches) == ["pair1", "pair2", "pair3"] and unknown_keys(more) == []


# --------------------------------------------------------------------- numpy's warnings
@pytest.mark.parametrize(("args", "message"), [
    (["system.mass=1e308"], "error: system: the energy terms of 'mass' overflow float64"),
    (["controller.q=[inf,1]"], "error: controller.q must hold finite numbers, got [inf, 1.0]"),
    (["sim.horizon=1e-300"], "error: the Riccati equation has no stabilising solution"),
])
def test_refused_extreme_values_print_one_line_and_no_warning(args, message, tmp_path):
    # A subprocess: pytest would catch the warnings an in-process run emits.
    proc = run_cli(["system=smd", *args, f"store.root={tmp_path / 'store'}"], cwd=tmp_path)
    assert proc.returncode == 2
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith(message), proc.stderr
    assert not (tmp_path / "store").exists() and not (tmp_path / "outputs").exists()


def test_warnings_of_an_accepted_study_are_still_shown():
    import warnings

    from pipeline.study.build import _warnings_held

    with warnings.catch_warnings(record=True) as seen:
        warnings.simplefilter("always")
        with _warnings_held():
            warnings.warn("kept for a study that is built", RuntimeWarning)
        with pytest.raises(ValueError):
            with _warnings_held():
                warnings.warn("dropped for a study that is refused", RuntimeWarning)
                raise ValueError("refused")
    assert [str(w.message) for w in seen] == ["kept for a study that is built"]


# --------------------------------------------------------------------- a write that fails
_LIMITED = textwrap.dedent("""
    import resource, signal, sys
    # The write then fails with EFBIG instead of the process being killed by SIGXFSZ.
    signal.signal(signal.SIGXFSZ, signal.SIG_IGN)
    limit = int(sys.argv[1])
    resource.setrlimit(resource.RLIMIT_FSIZE, (limit, limit))
    from pipeline.cli.app import main
    main(sys.argv[2:])
""")


def _run_limited(*, limit: int, args: list[str], cwd: Path) -> subprocess.CompletedProcess:
    env = {**os.environ, "OMP_NUM_THREADS": "1", "HYDRA_FULL_ERROR": "0", "PYTHONPATH": str(ROOT)}
    return subprocess.run([sys.executable, "-c", _LIMITED, str(limit), *args, f"hydra.run.dir={cwd / 'hydra'}"],
                          cwd=cwd, env=env, capture_output=True, text=True, timeout=240)


def reader_view(root: Path) -> dict[str, str]:
    """What the analysis loaders read from the store, as text."""
    from analysis import loaders

    return {name: getattr(loaders, name)(root).to_csv() for name in (
        "load_runs", "load_ledger", "load_totals", "load_states", "load_allocation")}


def log_view(root: Path) -> dict[str, str]:
    """Every table's rows through its log (rows of no run included), as text."""
    store = Store(root)
    return {table: store.scan(table).to_pandas().to_csv() for table in store.existing_tables()}


def referenced_files(store: Store, table: str) -> set[str]:
    """The data files a table's log holds now."""
    import pyarrow as pa

    return {a["path"] for a in pa.table(store.delta_table(table).get_add_actions(flatten=True)).to_pylist()}


def data_files_on_disk(root: Path) -> dict[str, bytes]:
    """Every file under the store but the tables' transaction logs, with its bytes."""
    return {name: data for name, data in snapshot(root).items() if "_delta_log" not in Path(name).parts}


@pytest.fixture
def store_with_a_run(tmp_path) -> Path:
    store = tmp_path / "store"
    run(smd_config(store__root=str(store)))
    return store


@pytest.mark.parametrize("args", [
    ["system=smd"],  # the recording fails first, then the ledger
    # A thinned ledger: every table is written but the runs row (28 kB), so the tables
    # already in place must go again.
    ["system=smd", "recording=off", "sim.ledger_stride=50"],
    ["system=smd", "batch.parameter=system.zeta", "batch.linspace=[0,1,60]", "batch.progress=false"],
    ["system=smd", "batch.parameter=system.zeta", "batch.linspace=[0,1,60]", "batch.progress=false",
     "sim.ledger_stride=500"],
], ids=["run", "run_tables_then_runs", "batch", "batch_tables_then_runs"])
def test_a_write_that_fails_is_one_line_exit_1_and_the_store_as_it_was(args, store_with_a_run, tmp_path):
    before_view = reader_view(store_with_a_run)
    before_log_view = log_view(store_with_a_run)
    before_files = data_files_on_disk(store_with_a_run)
    proc = _run_limited(limit=20_000, args=[*args, f"store.root={store_with_a_run}"], cwd=tmp_path)
    assert proc.returncode == 1, proc.stderr
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1, proc.stderr
    what = "batch" if any(a.startswith("batch.parameter=") for a in args) else "run"
    assert lines[0].startswith(f"error: the {what} could not be written to "
                               f"{store_with_a_run}: ") and "File too large" in lines[0], lines[0]
    # Every reader sees the store as it was: the failed run's runs row was never
    # committed, and the rows it had committed to other tables were withdrawn.
    assert reader_view(store_with_a_run) == before_view
    assert log_view(store_with_a_run) == before_log_view
    # No partial file is left: what the log does not hold on disk is only whole files
    # the withdrawal removed from the log (a vacuum deletes them).
    store = Store(store_with_a_run)
    assert not [p for p in store_with_a_run.rglob("*") if p.name.startswith(".") or p.name.endswith(".tmp")]
    stray = {f"{table}/{p.name}" for table in store.existing_tables() for p in (store_with_a_run / table).iterdir()
             if p.is_file() and p.name not in referenced_files(store, table)}
    listed = store.vacuum(retention_hours=0, dry_run=True)
    assert stray <= {f"{table}/{name}" for table in store.existing_tables() for name in listed[table]}
    store.vacuum(retention_hours=0)
    assert data_files_on_disk(store_with_a_run) == before_files
    assert reader_view(store_with_a_run) == before_view


def test_a_recording_that_fails_leaves_no_temporary_file_and_the_run_is_kept(store_with_a_run, tmp_path):
    # 150 kB: every table of a 501-sample SMD run fits, its recording (about 250 kB) does not.
    proc = _run_limited(limit=150_000, args=["system=smd", f"store.root={store_with_a_run}"], cwd=tmp_path)
    assert proc.returncode == 0, proc.stderr
    # One line of the job's log (Hydra logs to stdout), nothing of rerun's own logger.
    assert proc.stderr == ""
    assert [ln for ln in proc.stdout.splitlines() if "ERROR" in ln or "WARN" in ln] == [
        next(ln for ln in proc.stdout.splitlines() if "recording failed, the run's tables are written" in ln)]
    runs = load_runs(store_with_a_run)
    assert len(runs) == 2 and runs["status_detail"].str.contains("recording failed").sum() == 1
    failed = runs.loc[runs["status_detail"].str.contains("recording failed"), "run_id"].iloc[0]
    assert len(load_ledger(store_with_a_run, run_ids=[failed])) == 501 * 4
    assert not list(store_with_a_run.glob("recordings/*"))
    assert not [p for p in store_with_a_run.rglob("*") if p.name.startswith(".") or p.name.endswith(".tmp")]
