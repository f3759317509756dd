"""Bad input of issue 25, item 8 (the design block and the white-noise density): one line
naming what is wrong, exit status 2, nothing written. Through the command line's own
entry point, in-process (as tests/cli/test_bad_input.py does)."""

from __future__ import annotations

import pytest

from pipeline.cli.app import main
from pipeline.io.schema import runs_schema
from tests.conftest import snapshot


def _refused(args, *, tmp_path, capsys) -> str:
    """Run the CLI in-process on a fresh store: it must refuse with one line, exit 2 and
    write nothing. Returns the line."""
    root = tmp_path / "store"
    with pytest.raises(SystemExit) as exit_info:
        main([*args, f"store.root={root}", f"hydra.run.dir={tmp_path / 'hydra'}"])
    assert exit_info.value.code == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and err.startswith("error: "), err
    assert snapshot(root) == {}
    return err


def _non_numeric_runs_columns() -> list[str]:
    """One runs column of each non-numeric kind the schema holds (text, bool, list)."""
    import pyarrow as pa

    picks = {}
    for field in runs_schema():
        kind = ("text" if pa.types.is_string(field.type) else "bool" if pa.types.is_boolean(field.type)
                else "list" if pa.types.is_list(field.type) else None)
        if kind and kind not in picks and field.name not in ("run_id",):
            picks[kind] = field.name
    assert set(picks) == {"text", "bool", "list"}
    return sorted({"integrator", "status", *picks.values()})


@pytest.mark.parametrize("column", _non_numeric_runs_columns())
def test_a_non_numeric_constraint_column_is_refused(column, tmp_path, capsys):
    err = _refused(["+experiment=design_smd_lqr", f"+design.constraints.{column}=1.0"],
                   tmp_path=tmp_path, capsys=capsys)
    assert f"design.constraints.{column}" in err and "not numeric" in err, err


@pytest.mark.parametrize("objective", ["settling_time", "external_energy"])
def test_a_front_of_one_objective_twice_is_refused(objective, tmp_path, capsys):
    err = _refused(["+experiment=front_smd_lqr", f"design.objective={objective}",
                    f"design.second_objective={objective}", "design.grid_points=3"],
                   tmp_path=tmp_path, capsys=capsys)
    assert "design.second_objective" in err and objective in err and "two different objectives" in err, err


@pytest.mark.parametrize("value", ["nan", "inf", "-inf"])
@pytest.mark.parametrize("where", [(0, 1), (1, 1)])
def test_a_non_finite_density_entry_is_named(value, where, tmp_path, capsys):
    rows = [["1e-3", "0.0"], ["0.0", "1e-3"]]
    rows[where[0]][where[1]] = value
    if where[0] != where[1]:
        rows[where[1]][where[0]] = value  # keep it symmetric: only the value is wrong
    matrix = "[" + ",".join("[" + ",".join(r) + "]" for r in rows) + "]"
    err = _refused(["system=chain", "disturbance=white_noise", "disturbance.inputs=[mass_1,mass_2]",
                    "disturbance.s0_N2_s_per_rad=null", f"disturbance.density_N2_s_per_rad={matrix}"],
                   tmp_path=tmp_path, capsys=capsys)
    assert "disturbance.density_N2_s_per_rad" in err and "finite" in err and value.lstrip("-") in err, err
    assert "shape" not in err, err


@pytest.mark.parametrize("override", [
    "disturbance.s0_N2_s_per_rad=nan", "disturbance.s0_N2_s_per_rad=inf",
])
def test_a_non_finite_white_noise_density_is_named(override, tmp_path, capsys):
    err = _refused(["system=smd", "disturbance=white_noise", override], tmp_path=tmp_path, capsys=capsys)
    key = override.split("=")[0]
    assert key in err and "finite" in err, err


@pytest.mark.parametrize("override", [
    "disturbance.amplitude_N=nan", "disturbance.frequency_Hz=inf", "disturbance.frequency_Hz=nan",
])
def test_a_non_finite_harmonic_setting_is_named(override, tmp_path, capsys):
    err = _refused(["system=smd", "disturbance=harmonic", override], tmp_path=tmp_path, capsys=capsys)
    key = override.split("=")[0]
    assert key in err and ("finite" in err or "positive" in err), err


@pytest.mark.parametrize("override", ["disturbance.grid.start_Hz=nan", "disturbance.grid.stop_Hz=inf"])
def test_a_non_finite_frequency_grid_bound_is_named(override, tmp_path, capsys):
    err = _refused(["system=smd", "disturbance=harmonic", "disturbance.frequency_Hz=null", "disturbance.grid.start_Hz=0.1",
                    "disturbance.grid.stop_Hz=10", "disturbance.grid.count=5", override],
                   tmp_path=tmp_path, capsys=capsys)
    assert override.split("=")[0] in err and "finite" in err, err


def test_a_non_finite_point_force_position_is_named(tmp_path, capsys):
    err = _refused(["disturbance=white_noise", "disturbance.inputs=[point]", "disturbance.position_m=nan"],
                   tmp_path=tmp_path, capsys=capsys)
    assert "disturbance.position_m" in err and "nan" in err, err
