"""The beam's options: a beam with no patches runs open loop with the bare-beam model
and is refused in one line closed loop (never replaced by the thesis' two patches); the
bending modulus is a choice (thesis, Euler-Bernoulli, plane strain)."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hydra import compose, initialize_config_dir

from pipeline.cli.app import CONF_DIR
from pipeline.config.schemas import register_configs
from pipeline.study.build import build_study
from pipeline.study.result import execute_study


def compose_cfg(*overrides: str):
    register_configs()
    with initialize_config_dir(config_dir=str(CONF_DIR), version_base="1.3"):
        return compose(config_name="config", overrides=list(overrides))


# --------------------------------------------------------------------- a beam without patches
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


# --------------------------------------------------------------------- the beam's bending modulus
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
