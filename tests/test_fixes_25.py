"""Issue 25, item 10: the smaller fixes, each checked in-process.

a) every supply row with a peak power says when it occurs, and the power there is that peak;
b) the runs row's ``ic`` names what was used (an explicit ``ic.x0`` is not a chain mode);
c) with no controller the actuators' force sources are not listed;
d) a beam with no patches is refused in one line, never replaced by the thesis' two;
e) the beam's bending modulus is a choice (thesis, Euler-Bernoulli, plane strain);
f) recordings for object storage are staged in a private folder per process.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
import scipy.linalg
from hydra import compose, initialize_config_dir

from pipeline.cli.app import CONF_DIR
from pipeline.cli.config import register_configs
from pipeline.energy.signals import QuadraticSignal
from pipeline.energy.supply import supply_columns
from pipeline.study.build import build_study
from pipeline.study.result import execute_study
from tests.conftest import smd_config


def compose_cfg(*overrides: str):
    register_configs()
    with initialize_config_dir(config_dir=str(CONF_DIR), version_base="1.3"):
        return compose(config_name="config", overrides=list(overrides))


# --------------------------------------------------------------------- (a) supply peak times
def _power_at(result, *, primitive: str, time_s: float) -> list[float]:
    """A channel's power at ``time_s`` [W], recomputed from the loop state there
    (propagated exactly from the sample that starts the interval; at a sample instant
    of a loop with resets, the nearer of the value and the left limit)."""
    study, traj, led = result.study, result.trajectory, result.ledger
    c = led.index(primitive)
    powers = study.loop_energy.powers
    signal = QuadraticSignal(powers[c]) if c < len(powers) else led.primitives[c].peak_signal
    t = traj.time_s
    k = int(np.clip(np.searchsorted(t, time_s, side="right") - 1, 0, t.size - 2))
    z = scipy.linalg.expm(study.loop.generator * (time_s - t[k])) @ traj.z[k]
    values = [float(signal.values(z[None, :])[0])]
    if k > 0 and math.isclose(time_s, t[k], rel_tol=0.0, abs_tol=1e-12 * t[-1]):
        values.append(float(signal.values(traj.z_end[k - 1][None, :])[0]))
    return values


def _supply_runs():
    smd = smd_config(ic__x0=[-1.0, -0.5])
    smd["supply"] = {"enabled": True, "buffer": {"kind": "energy", "capacity_J": 2e-3}, "efficiency": 0.81,
                     "channels": None}
    yield "smd", smd
    for opamp in ("variable_source", "constant_source"):
        yield f"bpe_{opamp}", compose_cfg("experiment=supply_bpe", f"system/opamp={opamp}")


@pytest.mark.parametrize("name, cfg", list(_supply_runs()), ids=lambda v: v if isinstance(v, str) else "")
def test_every_supply_peak_has_its_time_and_the_power_there_is_the_peak(name, cfg):
    result = execute_study(build_study(cfg))
    assert result.supply, f"{name}: no supply rows"
    table = supply_columns(result.supply, run_id="r")
    for row, s in enumerate(result.supply):
        peak = s.peak_external_power_W
        if not peak > 0:  # the external supply never delivers: no time to give
            continue
        t = table["peak_external_time_s"].values[row]
        assert np.isfinite(t), f"{name}: {s.primitive} has a peak {peak} W but no time"
        assert result.trajectory.time_s[0] <= t <= result.trajectory.time_s[-1]
        at = _power_at(result, primitive=s.primitive, time_s=float(t))
        assert min(abs(v - peak) for v in at) <= 1e-9 * peak, (name, s.primitive, peak, at)
    if name.startswith("bpe"):
        assert {s.primitive for s in result.supply} >= {"opamp_rails"}


# --------------------------------------------------------------------- (b) the recorded ic
CHAIN_X0 = [0.1, 0.0, -0.05, 0.0, 0.0, 0.2]


@pytest.mark.parametrize("overrides, expected", [
    (["system=chain"], "chain_mode"),
    (["system=chain", "ic=chain_mass"], "chain_mass"),
    (["system=chain", "ic.mode=null", f"ic.x0={CHAIN_X0}"], "x0"),
    (["system=chain", "ic=chain_mass", "ic.mass=null", f"ic.x0={CHAIN_X0}"], "x0"),
    (["system=chain", "ic=chain_mass", "ic.mass=null", "ic.mode=2", "ic.amplitude=0.1"], "mode"),
    # A user's own name is theirs: kept whatever the choice.
    (["system=chain", "ic.name=my_state", "ic.mode=null", f"ic.x0={CHAIN_X0}"], "my_state"),
    (["system=bpe"], "bpe_section4_2"),
    (["system=bpe", "ic=bpe_beam2"], "bpe_beam2"),
    (["system=bpe", "ic.tip_displacement=null", "ic.modal_displacement=[0.0,0.001]"], "modal_displacement"),
    (["system=bpe", "ic=bpe_beam2", "ic.modal_displacement=[]", "ic.tip_displacement=0.01"], "tip_displacement"),
])
def test_the_recorded_ic_names_what_set_the_state(overrides, expected):
    study = build_study(compose_cfg(*overrides))
    assert study.ic_name == expected


def test_a_chain_run_given_x0_records_ic_x0_and_that_state():
    cfg = compose_cfg("system=chain", "ic.mode=null", f"ic.x0={CHAIN_X0}", "sim.samples=51", "sim.horizon=1.0")
    result = execute_study(build_study(cfg))
    row = result.runs_row(run_id="r", meta={})
    assert row["ic"] == "x0"
    assert row["x0"] == CHAIN_X0


def test_a_chain_given_x0_beside_its_mode_says_which_to_null():
    from pipeline.dynamics.simulate import SimulationError

    with pytest.raises(SimulationError) as err:
        build_study(compose_cfg("system=chain", f"ic.x0={CHAIN_X0}"))
    message = str(err.value)
    assert "\n" not in message and "ic.mode=null" in message


# --------------------------------------------------------------------- (c) no controller, no force source
@pytest.mark.parametrize("overrides", [
    ["system=chain", "controller=none"],
    ["system=chain", "controller=none", "system.masses=[1,2,1,3]", "system.stiffnesses=[1,1,2,1]",
     "system.actuators=[2,4]", "ic.mode=2"],
    ["system=smd", "controller=none"],
    ["system=smd", "controller=none", "system.zeta=0"],
])
def test_no_controller_lists_no_force_source(overrides):
    result = execute_study(build_study(compose_cfg(*overrides, "sim.samples=41", "sim.horizon=2.0")))
    names = result.ledger.names
    assert not any(name.startswith("force") for name in names), names
    assert not any(p.kind.value == "source" for p in result.ledger.primitives), names
    # The structure is all there (a damper of coefficient 0 included) and the balance holds.
    assert any(name.startswith("damper") for name in names)
    totals = result.totals_columns(run_id="r")
    assert len(totals["primitive"].codes) == len(names)
    assert result.ledger.max_relative_residual < 1e-9


def test_no_controller_refuses_a_supply_analysis_of_its_force_before_running():
    from pipeline.energy.supply import SupplyError

    with pytest.raises(SupplyError) as err:
        build_study(compose_cfg("system=smd", "controller=none", "supply.enabled=true", "supply.channels=[force]"))
    assert "\n" not in str(err.value) and "'force'" in str(err.value)
    study = build_study(compose_cfg("system=smd", "controller=none"))
    assert [p.name for p in study.parts.model.primitives] == [p.name for p in study.model.primitives]


@pytest.mark.parametrize("overrides", [["system=chain"], ["system=smd"]])
def test_with_a_controller_the_force_source_is_listed(overrides):
    result = execute_study(build_study(compose_cfg(*overrides, "sim.samples=41", "sim.horizon=2.0")))
    sources = [p.name for p in result.ledger.primitives if p.kind.value == "source"]
    assert sources and all(name.startswith("force") for name in sources)


def test_the_bpe_without_controller_keeps_its_circuit_source():
    """The BPE's source is the op-amp's (the circuit's feedback), not a controller's."""
    study = build_study(compose_cfg("system=bpe", "controller=none"))
    assert "opamp_source" in [p.name for p in study.model.primitives]


# --------------------------------------------------------------------- (d) a beam without patches
def test_a_bare_beam_runs_open_loop_with_the_bare_beam_model():
    from pipeline.systems.bpe import beam as bm

    cfg = compose_cfg("system/patches=none", "system.loop=open", "sim.samples=201", "sim.horizon=0.2")
    assert dict(cfg.system.patches) == {}
    result = execute_study(build_study(cfg))
    assert result.status == "ok", result.status_detail
    assert result.ledger.names == ("beam_kinetic", "beam_potential", "beam_damping")
    assert result.ledger.max_relative_residual < 1e-9
    row = result.runs_row(run_id="r", meta={})
    assert row["n_patches"] == 0 and row["patch_names"] == [] and row["patch_peak_voltages_V"] == []
    assert "frequency_response" not in result.stage_tables
    # The very structure of a beam assembled with no patches (no piezo mass or stiffness).
    from pipeline.systems.bpe.piezo import PiezoMaterial

    system = cfg.system
    material = {k: v for k, v in dict(system.material).items() if k != "voltage_limit_per_thickness"}
    bare = bm.assemble_piezostructure(beam=bm.BeamSpec(**dict(system.beam)), patches=(),
                                      material=PiezoMaterial(**material), n_modes=system.n_modes,
                                      stiffness_form=system.stiffness_form, zeta=system.zeta,
                                      quadrature_points=system.quadrature_points)
    structure = result.study.parts.context.structure
    np.testing.assert_array_equal(structure.stiffness, bare.stiffness)
    np.testing.assert_array_equal(structure.mass, bare.mass)
    # Lighter and softer than the beam with the thesis' patches: it differs.
    thesis = build_study(compose_cfg("system.loop=open")).parts.context.structure
    assert not np.allclose(thesis.natural_frequencies, structure.natural_frequencies)


def test_a_bare_beam_closed_loop_is_refused_in_one_line():
    from pipeline.core.primitives import ModelError

    with pytest.raises(ModelError) as err:
        build_study(compose_cfg("system/patches=none"))
    message = str(err.value)
    assert "\n" not in message and "system.patches" in message and "system.loop=open" in message


@pytest.mark.parametrize("override", ["system.patches={}", "system.patches={ }", "+system.patches={}"])
def test_an_empty_patches_dict_is_refused_not_silently_the_thesis_patches(override, tmp_path, capsys):
    from pipeline.cli.app import main
    from tests.conftest import snapshot

    root = tmp_path / "store"
    with pytest.raises(SystemExit) as exit_info:
        main([override, "system.loop=open", f"store.root={root}", "recording=off",
              f"hydra.run.dir={tmp_path / 'hydra'}"])
    assert exit_info.value.code == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and err.startswith("error: ") and "system/patches=none" in err, err
    assert snapshot(root) == {}


# --------------------------------------------------------------------- (e) the beam's bending modulus
def _cantilever_beta_l(n_modes: int) -> np.ndarray:
    """Roots ``beta_n L`` of the clamped-free frequency equation ``1 + cos(x) cosh(x) = 0``
    (1.8751, 4.6941, ...), found here on their own: ``cos(x) + 1/cosh(x)`` is monotone and
    changes sign once in (1, 2.5) and in ``(n - 1/2) pi +- 1`` for n >= 2."""
    from scipy.optimize import brentq

    f = lambda x: math.cos(x) + 1.0 / math.cosh(x)  # noqa: E731
    roots = [brentq(f, 1.0, 2.5, xtol=1e-15)]
    for n in range(2, n_modes + 1):
        centre = (n - 0.5) * math.pi
        roots.append(brentq(f, centre - 1.0, centre + 1.0, xtol=1e-15))
    return np.array(roots)


def _bare_beam(choice: str | None, *, n_modes: int = 8, stiffness_form: str = "thesis"):
    """The bare beam's structure as a run builds it (open loop, no patches)."""
    overrides = ["system/patches=none", "system.loop=open", f"system.n_modes={n_modes}",
                 f"system.stiffness_form={stiffness_form}"]
    if choice is not None:
        overrides.append(f"system.beam.bending_modulus={choice}")
    cfg = compose_cfg(*overrides)
    return cfg, build_study(cfg).parts.context.structure


#: The Ritz basis is the cantilever's own mode shapes, so the bare beam's frequencies are
#: exact but for the quadrature of the mass and curvature integrals (Gauss-Legendre,
#: < 1e-12 of each matrix) and the eigen-solution: 1e-9 relative is ample.
RTOL_MODES = 1e-9


@pytest.mark.parametrize("stiffness_form", ["thesis", "rayleigh_ritz"])
def test_euler_bernoulli_bare_beam_has_the_cantilever_closed_form_frequencies(stiffness_form):
    cfg, structure = _bare_beam("euler_bernoulli", stiffness_form=stiffness_form)
    b = cfg.system.beam
    second_moment = b.width * b.thickness**3 / 12.0
    beta_l = _cantilever_beta_l(structure.n_modes)
    expected = beta_l**2 / b.length**2 * math.sqrt(b.modulus * second_moment / (b.density * b.width * b.thickness))
    np.testing.assert_allclose(structure.natural_frequencies, expected, rtol=RTOL_MODES)


@pytest.mark.parametrize("choice, ratio_of_nu", [
    ("thesis", lambda nu: (1 - nu - nu**2 - nu**3) / ((1 + nu) * (1 - 2 * nu))),
    ("plane_strain", lambda nu: 1.0 / (1 - nu**2)),
])
def test_the_bending_modulus_scales_the_frequencies_by_the_root_of_its_ratio(choice, ratio_of_nu):
    cfg, euler = _bare_beam("euler_bernoulli")
    _, other = _bare_beam(choice)
    ratio = ratio_of_nu(cfg.system.beam.poisson)
    assert ratio > 1.0  # both stiffer than E alone at the aluminium's nu
    np.testing.assert_allclose(other.stiffness, ratio * euler.stiffness, rtol=1e-12, atol=0)
    np.testing.assert_allclose(other.natural_frequencies / euler.natural_frequencies, math.sqrt(ratio), rtol=1e-12)


def test_thesis_is_the_default_bit_for_bit():
    for loop in ("open", "closed"):
        default = build_study(compose_cfg(f"system.loop={loop}")).parts.context.structure
        explicit = build_study(compose_cfg(f"system.loop={loop}", "system.beam.bending_modulus=thesis")).parts.context.structure
        assert np.array_equal(default.stiffness, explicit.stiffness)
        assert np.array_equal(default.natural_frequencies, explicit.natural_frequencies)


def test_an_unknown_bending_modulus_is_refused_in_one_line():
    from pipeline.core.primitives import ModelError

    with pytest.raises(ModelError) as err:
        build_study(compose_cfg("system.beam.bending_modulus=timoshenko"))
    message = str(err.value)
    assert "\n" not in message and "bending_modulus" in message and "euler_bernoulli" in message


# --------------------------------------------------------------------- (f) private staging of recordings
STAGING_PROBE = """
import os, stat, sys
from pipeline.io.store import Store
path = Store("s3://bucket/prefix", storage_options={"AWS_REGION": "us-east-1"}).recording_path("r1")
folder = path.parent
print(folder, oct(stat.S_IMODE(folder.stat().st_mode)), os.getpid())
"""


def test_recordings_for_object_storage_are_staged_in_a_private_folder_per_process(tmp_path):
    import os
    import stat
    import subprocess
    import sys
    import tempfile
    from pathlib import Path

    from pipeline.io.store import Store

    store = Store("s3://bucket/prefix", storage_options={"AWS_REGION": "us-east-1"})
    path = store.recording_path("run-a")
    folder = path.parent
    assert path.name == "run-a.rrd"
    assert folder.is_dir() and folder.name != "energyflow-recordings"
    assert folder.parent == Path(tempfile.gettempdir())
    assert stat.S_IMODE(folder.stat().st_mode) == 0o700
    assert folder.stat().st_uid == os.getuid()
    # One folder for the process' runs; a local store keeps its recordings below its root.
    assert store.recording_path("run-b").parent == folder
    assert Store(tmp_path / "store").recording_path("run-a") == tmp_path / "store" / "recordings" / "run-a.rrd"
    # Another process has its own, and removes it when it exits.
    env = {**os.environ, "PYTHONPATH": str(Path(__file__).resolve().parents[1])}
    out = subprocess.run([sys.executable, "-c", STAGING_PROBE], env=env, capture_output=True, text=True,
                         timeout=60, check=True).stdout.split()
    other = Path(out[0])
    assert out[1] == "0o700" and int(out[2]) != os.getpid()
    assert other != folder and other.parent == folder.parent
    assert not other.exists()
