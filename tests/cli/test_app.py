"""The command-line app: configs, bad input, what a run writes."""

from __future__ import annotations

import functools
import json
import re
import shutil
from pathlib import Path

import pandas as pd
import pytest

from analysis.loaders import load_ledger, load_runs, load_states, load_totals
from pipeline.cli.app import CONF_DIR, BadInput, main, validate
from pipeline.io.schema import SCHEMA_VERSION
from pipeline.io.store import Store
from tests.conftest import run_cli, snapshot

GROUPS = ("system", "controller", "ic", "sim", "store", "recording")


def referenced_files(root: Path, table: str) -> set[str]:
    """The data files a table's transaction log holds now."""
    import pyarrow as pa

    return {a["path"] for a in pa.table(Store(root).delta_table(table).get_add_actions(flatten=True)).to_pylist()}


def group_options(group: str) -> list[str]:
    return sorted(p.stem for p in (CONF_DIR / group).glob("*.yaml"))


@functools.cache
def _matrices_file() -> str:
    """A small model file for ``system=matrices`` (which has no default file: conf/
    holds no binaries), written once per session."""
    import tempfile

    import numpy as np

    path = Path(tempfile.mkdtemp(prefix="energyflow-matrices-")) / "model.npz"
    np.savez(path, M=np.eye(2), K=np.array([[2.0, -1.0], [-1.0, 1.0]]), B=np.array([[1.0], [0.0]]))
    return str(path)


#: What a system needs beside its option to build (a file it cannot ship).
SYSTEM_NEEDS = {"matrices": lambda: [f"system.file={_matrices_file()}", "system.zeta=0.05"]}


#: What a controller needs beside its option to build (statespace: its matrices; the
#: SMD's default loop samples every 8 ms).
CONTROLLER_NEEDS = {"statespace": ["controller.d=[[-1.0,-1.0]]", "controller.dt=0.008"]}


def system_for(group: str, option: str) -> list[str]:
    """Options that only fit one system say so by their name (smd_*, bpe_*, chain_*)."""
    from pipeline.systems import registry

    if group == "controller" and option not in ("auto", "none"):
        return ["system=smd", *CONTROLLER_NEEDS.get(option, [])]
    if group in ("ic", "sim") and option in group_options("system"):
        # A system option's own ic and sim (ic: ${system}), e.g. a netlist's ic names its elements.
        return [f"system={option}", *SYSTEM_NEEDS.get(option, list)()]
    for system in registry():
        if option == system or option.startswith(f"{system}_"):
            needs = SYSTEM_NEEDS.get(system, list)()
            return [f"system={system}", *needs] if group != "system" else needs
    return []


@pytest.mark.parametrize("group", GROUPS)
def test_every_option_of_every_group_composes_and_builds(group):
    for option in group_options(group):
        validate([*system_for(group, option), f"{group}={option}"])


@pytest.mark.parametrize("group", ["beam", "patches", "material", "circuit", "opamp"])
def test_every_bpe_data_option_composes_and_builds(group):
    for option in sorted(p.stem for p in (CONF_DIR / "system" / group).glob("*.yaml")):
        # The bare beam (no patches) has no circuit: only its open loop builds.
        needs = ["system.loop=open"] if (group, option) == ("patches", "none") else []
        validate([f"system/{group}={option}", *needs])


@pytest.mark.parametrize("experiment", sorted(p.stem for p in (CONF_DIR / "experiment").glob("*.yaml")))
def test_every_experiment_composes_builds_and_is_documented(experiment):
    from pipeline.config.experiments import declared_sweep

    path = CONF_DIR / "experiment" / f"{experiment}.yaml"
    # A sweep experiment is a multirun (run alone it is refused: tests/cli/test_hydra_conventions.py).
    validate([f"+experiment={experiment}"], multirun=bool(declared_sweep(path)))
    text = path.read_text()
    assert text.startswith("# @package _global_")
    assert f"experiment: {experiment}" in text
    # Documented: the experiment's section of docs/studies.md is generated from the comment
    # its config opens with (docs/_ext/confref.py), so that comment says what it shows.
    lines = text.splitlines()[1:]
    opening = [line.lstrip("#").strip() for line in lines[:next((i for i, line in enumerate(lines)
                                                                  if not line.startswith("#")), len(lines))]]
    assert len(" ".join(opening)) > 40, f"conf/experiment/{experiment}.yaml opens with no comment for the docs"


BAD_INPUTS = [
    (["system=smd", "system.mass=-1"], "system.mass must be positive"),
    (["system=smd", "system.mass=0"], "system.mass must be positive"),
    (["system=smd", "system.zeta=-0.2"], "system.zeta must be a non-negative"),
    (["system=smd", "system.stiffness=-1"], "system.stiffness must be non-negative"),
    (["system=smd", "sim.samples=0"], "sim.samples must be an integer >= 2"),
    (["system=smd", "sim.samples=-5"], "sim.samples must be an integer >= 2"),
    (["system=smd", "sim.horizon=0"], "sim.horizon must be a positive"),
    (["system=smd", "sim.horizon=-4"], "sim.horizon must be a positive"),
    (["controller=foo"], "unknown option 'foo' for config group 'controller'"),
    (["system=smd", "ic.x0=[1,abc]"], "could not be converted to Float"),
    (["system=smd", "ic.x0=[1,2,3]"], "ic.x0 must hold 2 values"),
    (["system=smd", "ic.x0=[0.1]"], "ic.x0 must hold 2 values"),
    (["system=smd", "controller=place", "controller.poles=[-1,-1]"], "cannot be placed"),
    (["system=smd", "controller=place", "controller.poles=[-1]"], "controller.poles must hold 2 poles"),
    (["system=smd", "controller=place", "controller.poles=[0.5,-1]"], "left half-plane"),
    (["system=smd", "controller.r=-1"], "controller.r must be positive definite"),
    (["system=smd", "controller.r=0"], "controller.r must be positive definite"),
    (["system=smd", "controller=lqr", "controller.q=[1,-1]"], "controller.q must be positive semi-definite"),
    (["system=smd", "controller=lqr", "controller.force_limit=0.5"], "force_limit needs a sampled"),
    (["system=smd", "system.zetaa=1"], "unknown key system.zetaa (did you mean system.zeta? valid keys under system: "),
    (["system=smd", "system.mass=heavy"], "could not be converted to Float"),
    (["sim.samples=[1"], "malformed override"),
    (["system=smd", "system.zeta=0.1", "system.damping=0.3"], "exactly one of zeta"),
    (["system=smd", "system.zeta=0", "controller.q=[0,0]"], "no stabilising solution"),
    (["system=smd", "system.zeta=0", "controller=lqr", "controller.q=[0,0]"], "no stabilising solution"),
    # BPE: physically impossible or inconsistent data.
    (["system.patches.pair1.end=0.5"], "outside the beam"),
    (["system.patches.pair2.end=0.05"], "overlap"),
    (["system.patches.pair1.thickness=0"], "thickness must be positive"),
    (["system.patches.pair2.thickness=-1e-4"], "thickness must be positive"),
    (["system.circuit.n_ratio=0"], "n_ratio must be non-zero"),
    (["system.circuit.r_f=0"], "r_f"),
    (["system.circuit.r_o=-75"], "r_o"),
    (["system.circuit.c_f=0"], "c_f"),
    (["system.n_modes=0"], "n_modes must be at least 1"),
    (["system.beam.length=-0.3"], "length must be positive"),
    (["system.circuit.sensor=pair9"], "is not one of the patches"),
    (["system.stiffness_form=exact"], "stiffness_form must be one of"),
    (["system/opamp=ideal"], "unknown option 'ideal' for config group 'system/opamp'"),
    (["system.opamp.vcc=-15"], "vcc must be 'auto' or a positive voltage"),
    (["ic=smd_fig4_1"], "is not an initial condition of the bpe system"),
    (["system=smd", "ic=bpe_beam2"], "is not an initial condition of the smd system"),
    (["controller=dlqr"], "needs an input"),
    # Too large for the machine (the test's machine has 16 GiB available): refused by the
    # size guard, in one line instead of a traceback.
    (["system=smd", "sim.samples=10000000000"], "of memory (10000000000 samples x 4 ledger channels"),
    (["system=smd", "sim.samples=50000000"], "more than the 16 GiB available"),
    # The BPE system sizes its model from the configuration, before assembling it.
    (["system.n_modes=100000"], "bpe model of 200002 states"),
    # '+' adds no keys to a typed schema.
    (["system=smd", "+system.zetaa=1"], "unknown key system.zetaa (did you mean system.zeta? valid keys under "
                                        "system: name, mass, stiffness, zeta, damping): '+' adds no keys"),
    (["+system.patches.pair1.colour=red"],
     "unknown key system.patches.pair1.colour (valid keys under system.patches.pair1: start, "),
    (["system=smd", "+seed=3"], "unknown config group or key seed ("),
    # Extreme values (their numpy warnings are dropped: tests/cli/test_bad_input.py).
    (["system=smd", "system.mass=1e308"], "the energy terms of 'mass' overflow float64"),
    (["system=smd", "controller.q=[inf,1]"], "controller.q must hold finite numbers, got [inf, 1.0]"),
    (["system=smd", "sim.horizon=1e-300"], "no stabilising solution"),
    # Every batch point, with the swept key's own type.
    (["system=smd", "batch.parameter=system.zeta", "batch.values=[0.1,-1,0.2]"],
     "batch point 2 of 3 (system.zeta=-1.0): system.zeta must be a non-negative damping ratio"),
    (["system=smd", "batch.parameter=system.zeta", "batch.values=[0.1,nan,0.2]"],
     "batch point 2 of 3 (system.zeta=nan): batch points must be finite numbers"),
    (["system=smd", "batch.parameter=system.zeta", "batch.linspace=[0,1,nan]"],
     "batch.linspace count must be a whole number >= 1, got nan"),
    (["batch.parameter=system.circuit.n_ratio", "batch.linspace=[-5,5,3]"],
     "batch point 2 of 3 (system.circuit.n_ratio=0.0): system.circuit: transformer turns ratio n_ratio must be non-zero"),
    (["system=smd", "batch.parameter=sim.samples", "batch.values=[101,201.5]"], "sim.samples takes whole numbers"),
    (["system=smd", "batch.parameter=system.zeta", "batch.values=[0.1,abc]"], "batch.values point 2 of 2 is 'abc', not a number"),
]


@pytest.fixture(scope="module")
def store_with_a_run(tmp_path_factory) -> Path:
    """A store holding one SMD run, written once for the module."""
    from pipeline.cli.app import run
    from tests.conftest import smd_config

    store = tmp_path_factory.mktemp("existing") / "store"
    run(smd_config(store__root=str(store)))
    return store


@pytest.mark.parametrize(("args", "message"), BAD_INPUTS, ids=[" ".join(a) for a, _ in BAD_INPUTS])
def test_bad_input_one_line_nonzero_exit_nothing_written(args, message, store_with_a_run, tmp_path, monkeypatch,
                                                          capsys):
    from pipeline.study import build

    monkeypatch.chdir(tmp_path)
    monkeypatch.setattr(build, "available_memory_bytes", lambda: 16 * 2**30)
    store = tmp_path / "store"
    # A store that already holds a run must stay byte-for-byte as it was.
    shutil.copytree(store_with_a_run, store)
    before = snapshot(tmp_path)
    with pytest.raises(SystemExit) as exit_info:
        main([*args, f"store.root={store}"])
    assert exit_info.value.code == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1, err
    assert err.startswith("error: ") and message in err, err
    assert snapshot(tmp_path) == before


def test_bad_value_inside_a_sweep_is_refused_before_any_job(tmp_path, monkeypatch, capsys):
    monkeypatch.chdir(tmp_path)
    with pytest.raises(SystemExit):
        main(["-m", "system=smd", "system.zeta=0.1,0.5,-1", f"store.root={tmp_path / 'store'}"])
    err = capsys.readouterr().err
    assert "system.zeta must be a non-negative" in err and "system.zeta=-1" in err
    assert not (tmp_path / "store").exists() and not (tmp_path / "outputs").exists()


def test_validate_raises_badinput_for_library_use():
    with pytest.raises(BadInput, match="system.mass"):
        validate(["system=smd", "system.mass=-3"])


def test_a_run_writes_every_table_and_a_recording(tmp_path):
    store = tmp_path / "store"
    proc = run_cli([f"store.root={store}", "+experiment=fig4_1"], cwd=tmp_path)
    assert proc.returncode == 0, proc.stderr
    out = proc.stdout
    assert "status=ok" in out and "damper" in out and "force" in out
    assert "open it with: rerun " in out
    runs = load_runs(store)
    assert len(runs) == 1
    row = runs.iloc[0]
    run_id = row["run_id"]
    for table, load in (("ledger", load_ledger), ("totals", load_totals), ("states", load_states)):
        frame = load(store, run_ids=[run_id])
        assert len(frame) > 0 and set(frame["run_id"].astype(str)) == {run_id}
        # The run committed one data file per table, named by no run id.
        (name,) = referenced_files(store, table)
        assert re.fullmatch(r"part-[0-9a-f]{32}\.zstd\.parquet", name) and run_id not in name
    assert row["experiment"] == "fig4_1"
    assert "experiment=fig4_1" in list(row["overrides"])  # +experiment= is recorded in Hydra's form
    config = json.loads(row["config_json"])
    assert config["system"]["zeta"] == 0.15 and config["controller"]["design"] == "dlqr"
    # The resolved configuration is a column per key, too.
    assert row["system.zeta"] == 0.15 and row["controller.design"] == "dlqr"
    assert row["sim.samples"] == config["sim"]["samples"] and row["store.root"] == str(store)
    assert pd.isna(row["batch_id"]) and pd.isna(row["sweep_id"])
    assert row["code_version"] and json.loads(row["package_versions_json"])["rerun-sdk"]
    rrd = Path(row["recording_path"])
    assert rrd.is_file() and rrd.stat().st_size > 1000
    assert Store(store).schema_version() == row["schema_version"] == SCHEMA_VERSION
    assert not (store / "store.json").exists()
    # Nothing was left beside the committed files (no temporary or uncommitted file).
    for table in Store(store).existing_tables():
        assert {p.name for p in (store / table).iterdir() if p.is_file()} == referenced_files(store, table)
    assert not [p for p in store.rglob("*") if p.name.startswith(".") or p.name.endswith(".tmp")]


def test_recording_off_and_rerun_env_off(tmp_path):
    store = tmp_path / "store"
    proc = run_cli([f"store.root={store}", "system=smd", "recording=off"], cwd=tmp_path)
    assert proc.returncode == 0, proc.stderr
    proc = run_cli([f"store.root={store}", "system=smd"], cwd=tmp_path, env={"RERUN": "off"})
    assert proc.returncode == 0, proc.stderr
    assert not list((store / "recordings").glob("*.rrd"))
    runs = load_runs(store)
    assert len(runs) == 2 and runs["recording_path"].isna().all()


def test_multirun_jobs_share_one_sweep_id_and_swept_values_are_columns(tmp_path):
    store = tmp_path / "store"
    proc = run_cli(["-m", "system=smd", "system.zeta=0.0,0.5", f"store.root={store}", "recording=off"], cwd=tmp_path)
    assert proc.returncode == 0, proc.stderr
    runs = load_runs(store)
    assert len(runs) == 2
    assert runs["sweep_id"].nunique() == 1 and runs["sweep_id"].notna().all()
    assert runs["batch_id"].isna().all()
    assert sorted(runs["zeta"]) == [0.0, 0.5] and sorted(runs["system.zeta"]) == [0.0, 0.5]
    assert sorted(runs["job_num"]) == [0, 1]
    assert f"2 runs in {store}" in proc.stdout
    # The multirun compacted the store when it ended: one data file per table.
    for table in ("runs", "ledger", "totals", "states"):
        assert len(referenced_files(store, table)) == 1, table


def test_a_run_imports_only_what_it_uses(tmp_path):
    """Lazy imports: a recording-off SMD dlqr run loads neither the rerun SDK, nor
    python-control, nor scipy.signal (half a second of start-up)."""
    import subprocess
    import sys

    code = (
        "import sys\n"
        "from pipeline.cli.app import main\n"
        "try:\n"
        f"    main(['system=smd', 'recording=off', 'store.root={tmp_path / 's'}'])\n"
        "finally:\n"
        "    print('LOADED', sorted(m for m in ('rerun', 'control', 'scipy.signal') if m in sys.modules))\n"
    )
    proc = subprocess.run([sys.executable, "-c", code], cwd=tmp_path, capture_output=True, text=True, timeout=120)
    assert "LOADED []" in proc.stdout, proc.stdout + proc.stderr


def test_help_lists_the_projects_groups_and_experiments_not_internal_schemas(capsys):
    main(["--help"])
    text = capsys.readouterr().out
    from pipeline.control.designs import registry

    # Every system option, in order, whatever the wrapping of a long group line.
    flat = " ".join(text.split())
    assert f"system: {', '.join(group_options('system'))} " in flat
    # Every registered design (and auto, the system's choice), whoever added it.
    assert f"controller: {', '.join(sorted(['auto', *registry()]))}" in text
    assert "_schema" not in text
    for path in (CONF_DIR / "experiment").glob("*.yaml"):
        assert f"  {path.stem} " in text
    assert all(len(line) <= 120 for line in text.splitlines())


@pytest.mark.parametrize("args, group", [
    (["system=smd_schema"], "system"),
    (["system=smd", "controller=controller_schema"], "controller"),
    (["-m", "system=smd", "controller=dlqr,controller_schema"], "controller"),
])
def test_an_internal_schema_given_as_an_option_is_refused(args, group, tmp_path, capsys, monkeypatch):
    monkeypatch.chdir(tmp_path)
    with pytest.raises(SystemExit) as info:
        main([*args, f"store.root={tmp_path / 'store'}"])
    assert info.value.code == 2
    err = capsys.readouterr().err.strip()
    assert err.startswith("error: unknown option '") and f"for config group '{group}' (available: " in err
    assert "_schema" not in err.split("(available:")[1]
    assert not (tmp_path / "store").exists()
