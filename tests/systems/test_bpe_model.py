"""Tests of the beam-piezoelectrics-electronics model against the thesis (section 4.2).

Every figure is computed from the model and compared with the number the thesis
prints; nothing here is a typed-in result. ``printed`` tolerances are half a unit in
the last printed digit. The thesis' data (beam, patches, material, circuit, initial
conditions) come from ``conf/`` through :mod:`tests.thesis_data`, as a run takes them.
"""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
import scipy.integrate
import scipy.linalg
from hypothesis import given, settings
from hypothesis import strategies as st

from pipeline.systems.bpe import beam as bm
from pipeline.systems.bpe import circuit as cc
from pipeline.systems.bpe import piezo as pz
from pipeline.core.primitives import Kind, ModelError, check_conservation
from tests import thesis_data

# ---------------------------------------------------------------------------- helpers


def printed_tolerance(text: str) -> float:
    """Half a unit in the last digit of a number as printed (``"93.45"`` -> 0.005)."""
    mantissa, _, exponent = text.lower().partition("e")
    decimals = len(mantissa.partition(".")[2])
    return 0.5 * 10.0 ** (-decimals) * 10.0 ** (int(exponent) if exponent else 0)


def assert_printed(value: float, text: str) -> None:
    assert abs(value - float(text)) <= printed_tolerance(text), f"{value!r} does not print as {text}"


def nearest(poles: np.ndarray, target: complex) -> complex:
    return complex(poles[np.argmin(np.abs(poles - target))])


def entrywise_balance_error(model) -> float:
    """Largest |sum of signed Q| relative to the sum of |Q| at the same entry."""
    total = sum(p.kind.balance_sign * p.power for p in model.primitives)
    size = sum(abs(p.kind.balance_sign) * np.abs(p.power) for p in model.primitives)
    mask = size > 0
    return float((np.abs(total)[mask] / size[mask]).max())


TIME_S = np.linspace(0.0, 4.0, 6001)  # BEAM2.M: 0 to 4 s, 6000 steps


def structure_kwargs(**over) -> dict:
    """Keywords of :func:`bm.assemble_piezostructure` for the configured (thesis) beam,
    patches, material, modes, stiffness form and damping, with ``over`` replacing some."""
    kwargs = dict(
        beam=thesis_data.beam(),
        patches=thesis_data.patches(),
        material=thesis_data.material(),
        **thesis_data.structure_settings(),
    )
    kwargs.update(over)
    return kwargs


@pytest.fixture(scope="module")
def structure() -> bm.Piezostructure:
    return bm.assemble_piezostructure(**structure_kwargs())


@pytest.fixture(scope="module")
def circuit() -> cc.CircuitSpec:
    return thesis_data.circuit()


@pytest.fixture(scope="module")
def loop(structure, circuit):
    return cc.build_loop_model(structure=structure, circuit=circuit)


def test_configured_specs_assemble_the_runs_structure(structure):
    """The specs taken from conf/ build, bit for bit, the matrices a run builds."""
    run = thesis_data.structure()
    for name in ("mass", "stiffness", "damping", "coupling", "capacitance", "natural_frequencies"):
        np.testing.assert_array_equal(getattr(structure, name), getattr(run, name), err_msg=name)


def test_specs_hold_no_thesis_defaults():
    """The thesis' numbers live in conf/ only: every physical field must be given."""
    # Choices of model, not data: a pair's faces, the shorted patches, the beam's modulus form.
    structural = {"faces", "open_patches", "bending_modulus"}
    for spec in (bm.BeamSpec, pz.PatchSpec, pz.PiezoMaterial, cc.CircuitSpec):
        defaulted = {
            f.name for f in dataclasses.fields(spec)
            if f.default is not dataclasses.MISSING or f.default_factory is not dataclasses.MISSING
        }
        assert defaulted <= structural, (spec.__name__, defaulted - structural)
        with pytest.raises(TypeError):
            spec()


# ------------------------------------------------------------------ wavenumbers, shapes


def test_wavenumbers_solve_the_frequency_equation_and_match_appendix_b():
    beta = bm.cantilever_wavenumbers(n_modes=30)
    # the bounded form of 1 + cos cosh = 0
    # to rounding: an absolute root error of a few eps * beta
    assert np.all(np.abs(np.cos(beta) + 1.0 / np.cosh(beta)) < 8 * np.finfo(float).eps * beta)
    for value, text in zip(beta, ["1.8751041", "4.6940911", "7.8547574", "10.995541", "14.137168"]):
        assert_printed(value, text)
    n = np.arange(1, 31)
    assert np.all(np.abs(beta - (2 * n - 1) * np.pi / 2)[5:] < 1e-5)


def test_stable_mode_shapes_tip_boundary_and_orthogonality():
    length = 0.3
    beta = bm.cantilever_wavenumbers(n_modes=12)
    psi, psi_dd = bm.mode_shapes(x=np.array([0.0, length]), wavenumbers=beta, length=length)
    signs = (-1.0) ** np.arange(12)
    np.testing.assert_allclose(psi[1], 2.0 * signs, rtol=0, atol=1e-10)  # "2 at the tip"
    assert abs(psi[1, 9]) == pytest.approx(2.0, abs=1e-10)
    assert abs(psi[1, 11]) == pytest.approx(2.0, abs=1e-10)
    np.testing.assert_allclose(psi[0], 0.0, atol=1e-14)  # clamped at x = 0
    np.testing.assert_allclose(psi_dd[1] / (beta / length) ** 2, 0.0, atol=1e-10)  # no tip moment
    x, w = bm.gauss_legendre_nodes(start=0.0, end=length, points=200)
    psi, _ = bm.mode_shapes(x=x, wavenumbers=beta, length=length)
    np.testing.assert_allclose((psi.T * w) @ psi / length, np.eye(12), rtol=0, atol=1e-10)


def test_stable_form_equals_textbook_form_for_low_modes():
    length = 0.3
    beta = bm.cantilever_wavenumbers(n_modes=4)
    x = np.linspace(0.0, length, 41)
    psi, psi_dd = bm.mode_shapes(x=x, wavenumbers=beta, length=length)
    b = np.outer(x, beta / length)
    sigma = (np.cosh(beta) + np.cos(beta)) / (np.sinh(beta) + np.sin(beta))
    textbook = np.cosh(b) - np.cos(b) - sigma * (np.sinh(b) - np.sin(b))
    textbook_dd = (beta / length) ** 2 * (np.cosh(b) + np.cos(b) - sigma * (np.sinh(b) + np.sin(b)))
    np.testing.assert_allclose(psi, textbook, atol=1e-11)
    np.testing.assert_allclose(psi_dd, textbook_dd, rtol=1e-9, atol=1e-9 * np.abs(textbook_dd).max())


# ---------------------------------------------------------------------- piezo constants


def test_effective_constants_follow_the_material_matrices():
    material = thesis_data.material()
    constants = pz.compute_effective_constants(material=material)
    vp, ex, ey = material.poisson, material.modulus_x, material.modulus_y
    # by hand from BEAM1.M's matrices: the rotations pick the x and poling-axis terms
    assert constants.bending_modulus == pytest.approx(ex / (1 - vp**2) + vp**2 * ey, rel=1e-12)
    stress = -(ex * material.d31 + vp * ex * material.d32) / (1 - vp**2) + vp * ey * material.d33
    assert constants.stress_constant == pytest.approx(stress, rel=1e-12)
    assert 0 < constants.permittivity < material.relative_permittivity * pz.VACUUM_PERMITTIVITY
    stronger = pz.compute_effective_constants(material=dataclasses.replace(material, d31=1.2 * material.d31))
    assert stronger.stress_constant < constants.stress_constant < 0
    assert stronger.permittivity < constants.permittivity
    # a coupling larger than the dielectric constant allows is refused
    with pytest.raises(ModelError) as err:
        pz.compute_effective_constants(material=dataclasses.replace(material, d31=2 * material.d31))
    _one_line(err, "permittivity")


# ------------------------------------------------------------------- Rayleigh-Ritz matrices


def test_matrices_are_converged_in_the_quadrature(structure):
    for n_modes in (4, 10):
        kwargs = structure_kwargs(n_modes=n_modes)
        base = bm.assemble_piezostructure(**kwargs)
        fine = bm.assemble_piezostructure(**kwargs, quadrature_points=2 * base.quadrature_points)
        for name in ("mass", "stiffness", "coupling", "capacitance"):
            a, b = getattr(base, name), getattr(fine, name)
            assert np.abs(a - b).max() / np.abs(b).max() < 1e-12, name
        assert abs(base.natural_frequencies[0] / fine.natural_frequencies[0] - 1) < 1e-9


def test_natural_frequencies_match_section_4_2(structure):
    f = cc.natural_frequencies_hz(structure=structure)
    for value, text in zip(f, ["14.67", "113.9", "317.5", "612.7"]):
        assert_printed(value, text)
        assert value == pytest.approx(float(text), rel=5e-4)
    np.testing.assert_allclose(structure.natural_frequencies / (2 * np.pi), f, rtol=1e-5)


def test_open_loop_poles_match_section_4_2(structure):
    poles = cc.open_loop_poles(structure=structure)
    for re_text, im_text in [("-0.7368", "92.19"), ("-7.110", "715.6"), ("-20.00", "1995"), ("-38.68", "3850")]:
        pole = nearest(poles, complex(float(re_text), float(im_text)))
        assert_printed(pole.real, re_text)
        assert_printed(pole.imag, im_text)


def test_rayleigh_ritz_stiffness_is_stiffer_in_the_fundamental(structure):
    rr = bm.assemble_piezostructure(**structure_kwargs(stiffness_form="rayleigh_ritz"))
    ratio = rr.natural_frequencies / structure.natural_frequencies
    # measured: 19.44 / 14.67 Hz, 121.5 / 113.9, 323.6 / 317.5, and 605.6 / 612.7
    assert ratio[0] > 1.3
    assert np.all(ratio[:3] > 1.0)
    assert ratio[3] < 1.0


def test_stiffness_forms_agree_on_a_bare_beam():
    thesis = bm.assemble_piezostructure(**structure_kwargs(patches=(), n_modes=6, stiffness_form="thesis"))
    rr = bm.assemble_piezostructure(**structure_kwargs(patches=(), n_modes=6, stiffness_form="rayleigh_ritz"))
    np.testing.assert_allclose(rr.stiffness, thesis.stiffness, atol=1e-10 * np.abs(thesis.stiffness).max())


#: Issue 13's narrow pairs: 0.6 in (actuator, pair1) and 0.5 in (sensor, pair2) on the 1 in beam [m].
NARROW_WIDTHS = (0.6 * pz.INCH, 0.5 * pz.INCH)


def narrow_patches() -> tuple[pz.PatchSpec, ...]:
    return tuple(dataclasses.replace(p, width=w) for p, w in zip(thesis_data.patches(), NARROW_WIDTHS))


def textbook_shape(x: float, beta: float, length: float) -> tuple[float, float, float]:
    """``psi``, ``psi'`` [1/m] and ``psi''`` [1/m^2] of one cantilever mode, textbook form."""
    b = beta / length
    sigma = (np.cosh(beta) + np.cos(beta)) / (np.sinh(beta) + np.sin(beta))
    u = b * x
    psi = np.cosh(u) - np.cos(u) - sigma * (np.sinh(u) - np.sin(u))
    slope = b * (np.sinh(u) + np.sin(u) - sigma * (np.cosh(u) - np.cos(u)))
    curvature = b**2 * (np.cosh(u) + np.cos(u) - sigma * (np.sinh(u) + np.sin(u)))
    return psi, slope, curvature


def hand_patch_matrices(*, patches, widths, n_modes: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The patches' share of ``K`` and ``M`` and their ``Theta``, derived by hand.

    Per pair, with ``h`` the width the section is formed with:
    ``Ip = (faces/3) h ((ts/2 + tp)^3 - (ts/2)^3)``, ``Sp = (faces/2) h ((ts/2 + tp)^2 -
    (ts/2)^2)``, ``K += Ip Cphat int_p psi_i'' psi_j''`` and ``M += wp faces tp hp
    int_p psi_i psi_j`` (adaptive quadrature, ``scipy.integrate.quad``, on the textbook
    shapes), ``Theta[:, p] = Sp ehat (psi'(a2) - psi'(a1)) / tp`` (the curvature's
    integral in closed form). ``Cphat = Epx / (1 - vp^2) + vp^2 Epy`` and ``ehat`` are
    the hand forms of ``test_effective_constants_follow_the_material_matrices``.
    """
    beam, material = thesis_data.beam(), thesis_data.material()
    vp, ex, ey = material.poisson, material.modulus_x, material.modulus_y
    cphat = ex / (1 - vp**2) + vp**2 * ey
    ehat = -(ex * material.d31 + vp * ex * material.d32) / (1 - vp**2) + vp * ey * material.d33
    beta = bm.cantilever_wavenumbers(n_modes=n_modes)
    length, half = beam.length, beam.thickness / 2
    stiffness, mass = np.zeros((n_modes, n_modes)), np.zeros((n_modes, n_modes))
    coupling = np.zeros((n_modes, len(patches)))
    for p, (patch, h) in enumerate(zip(patches, widths)):
        faces, tp = patch.face_count, patch.thickness
        ip = faces / 3 * h * ((half + tp) ** 3 - half**3)
        sp = faces / 2 * h * ((half + tp) ** 2 - half**2)
        for i in range(n_modes):
            for j in range(i, n_modes):
                def curv(x):
                    return textbook_shape(x, beta[i], length)[2] * textbook_shape(x, beta[j], length)[2]

                def gram(x):
                    return textbook_shape(x, beta[i], length)[0] * textbook_shape(x, beta[j], length)[0]

                # absolute tolerances on the integrands' scale: off-diagonal entries can be near 0
                scale = patch.length * (beta[i] * beta[j] / length**2) ** 2
                k_ij = scipy.integrate.quad(curv, patch.start, patch.end, epsabs=1e-13 * scale, epsrel=1e-12)[0]
                m_ij = scipy.integrate.quad(gram, patch.start, patch.end, epsabs=1e-13 * patch.length, epsrel=1e-12)[0]
                stiffness[i, j] += ip * cphat * k_ij
                mass[i, j] += material.density * faces * tp * patch.width * m_ij
            ends = [textbook_shape(x, beta[i], length)[1] for x in (patch.start, patch.end)]
            coupling[i, p] = sp * ehat * (ends[1] - ends[0]) / tp
    upper = np.triu_indices(n_modes, 1)
    stiffness.T[upper], mass.T[upper] = stiffness[upper], mass[upper]
    return stiffness, mass, coupling


def test_rayleigh_ritz_forms_each_section_with_its_own_width():
    """Narrow pairs (0.6 in, 0.5 in on the 1 in beam) under ``rayleigh_ritz`` (reading note 10).

    Check: the assembled ``K``, ``M`` and ``Theta`` equal the bare beam's matrices plus a
    hand-derived patch share (:func:`hand_patch_matrices`, with the *patch* width in
    ``Ip`` and ``Sp``) to 1e-9 of each matrix's largest entry, and the natural
    frequencies are those of the hand matrices to 1e-9. The same hand model with the
    beam width in ``Ip``, ``Sp`` (the listing's reading carried into ``rayleigh_ritz``,
    as the code did before issue 13) is stiffer than the full-width pairs; the
    physical one lies between the bare beam and the full-width pairs in every mode:
    narrower pairs add less stiffness and less mass.
    """
    n_modes = 4
    patches = narrow_patches()
    narrow = bm.assemble_piezostructure(**structure_kwargs(patches=patches, n_modes=n_modes,
                                                           stiffness_form="rayleigh_ritz"))
    bare = bm.assemble_piezostructure(**structure_kwargs(patches=(), n_modes=n_modes, stiffness_form="rayleigh_ritz"))
    full = bm.assemble_piezostructure(**structure_kwargs(n_modes=n_modes, stiffness_form="rayleigh_ritz"))
    k_p, m_p, theta = hand_patch_matrices(patches=patches, widths=NARROW_WIDTHS, n_modes=n_modes)
    for name, got, expected in (("stiffness", narrow.stiffness, bare.stiffness + k_p),
                                ("mass", narrow.mass, bare.mass + m_p), ("coupling", narrow.coupling, theta)):
        np.testing.assert_allclose(got, expected, rtol=0, atol=1e-9 * np.abs(expected).max(), err_msg=name)
    hand_wn = np.sqrt(scipy.linalg.eigh(bare.stiffness + k_p, bare.mass + m_p, eigvals_only=True))
    np.testing.assert_allclose(narrow.natural_frequencies, hand_wn, rtol=1e-9)
    assert narrow.notes == ()
    # measured: 15.11 Hz bare, 18.24 Hz narrow, 19.44 Hz full width; 21.27 Hz with the beam width
    assert np.all(bare.natural_frequencies < narrow.natural_frequencies)
    assert np.all(narrow.natural_frequencies < full.natural_frequencies)
    beam_width = (thesis_data.beam().width,) * 2
    k_listing, _, _ = hand_patch_matrices(patches=patches, widths=beam_width, n_modes=n_modes)
    listing_wn = np.sqrt(scipy.linalg.eigh(bare.stiffness + k_listing, bare.mass + m_p, eigvals_only=True))
    assert listing_wn[0] > full.natural_frequencies[0]


def test_thesis_form_keeps_the_listings_width_and_says_so():
    """``thesis`` forms Ip, Sp with the beam width (BEAM1.M): narrow pairs change only the
    mass and capacitance, exactly in the width ratio, and each narrow pair gets a note;
    on the thesis' data (both widths 1 in) the two forms share their section."""
    patches = narrow_patches()
    narrow = bm.assemble_piezostructure(**structure_kwargs(patches=patches, stiffness_form="thesis"))
    full = bm.assemble_piezostructure(**structure_kwargs(stiffness_form="thesis"))
    np.testing.assert_array_equal(narrow.stiffness, full.stiffness)
    np.testing.assert_array_equal(narrow.coupling, full.coupling)
    ratios = np.array(NARROW_WIDTHS) / thesis_data.beam().width
    np.testing.assert_allclose(np.diag(narrow.capacitance), ratios * np.diag(full.capacitance), rtol=1e-14)
    assert len(narrow.notes) == 2
    for index, (note, width) in enumerate(zip(narrow.notes, NARROW_WIDTHS), start=1):
        assert "\n" not in note and f"patch {index} is {width:g} m wide" in note and "beam width" in note
    assert full.notes == ()
    # through the run's own configuration path, one narrow pair: one note
    run = thesis_data.structure(f"system.patches.pair2.width={NARROW_WIDTHS[1]}")
    assert len(run.notes) == 1 and run.notes[0].startswith("patch 2 ")
    for width, beam_width in ((0.01, 0.0254), (0.0254, 0.0254)):
        patch = dataclasses.replace(thesis_data.patches()[0], width=width)
        beam = dataclasses.replace(thesis_data.beam(), width=beam_width)
        assert bm.section_width(beam=beam, patch=patch, stiffness_form="thesis") == beam_width
        assert bm.section_width(beam=beam, patch=patch, stiffness_form="rayleigh_ritz") == width


def test_bare_beam_has_the_euler_bernoulli_frequencies():
    beam = thesis_data.beam()
    bare = bm.assemble_piezostructure(**structure_kwargs(beam=beam, patches=(), n_modes=8))
    rigidity = beam.second_moment * bm.compute_beam_bending_modulus(beam=beam)
    expected = bare.wavenumbers**2 / beam.length**2 * np.sqrt(rigidity / (beam.density * beam.width * beam.thickness))
    np.testing.assert_allclose(bare.natural_frequencies, expected, rtol=1e-12)
    np.testing.assert_allclose(bare.mass, beam.density * beam.width * beam.thickness * beam.length * np.eye(8), atol=1e-15)


def test_more_modes_build_and_move_the_fundamental_little(structure):
    f1 = structure.natural_frequencies[0]
    changes = {}
    for n_modes in (6, 10):
        more = bm.assemble_piezostructure(**structure_kwargs(n_modes=n_modes))
        assert more.mass.shape == (n_modes, n_modes) and more.coupling.shape == (n_modes, 2)
        changes[n_modes] = abs(more.natural_frequencies[0] / f1 - 1)
    # measured: 0.42 % with 6 modes, 1.83 % with 10 (the "thesis" form is no upper bound)
    assert changes[6] < 0.006
    assert changes[10] < 0.025


def test_damping_matrix_is_modal_and_only_its_symmetric_part_dissipates(structure):
    m, d = structure.mass, structure.damping
    np.testing.assert_allclose(np.linalg.solve(m, d), np.diag(2 * 0.01 * structure.natural_frequencies), atol=1e-12)
    assert np.abs(d - d.T).max() > 1e-6 * np.abs(d).max()


# --------------------------------------------------------------------------- closed loop


def test_descriptor_solution_matches_beam2_closed_form(structure, circuit):
    """BEAM2.M's hand-solved rows (Ar1, Av11, ...) agree with the solved descriptor."""
    c = circuit
    a = cc.closed_loop_matrix(structure=structure, circuit=c)
    n, t1, t2 = 4, structure.coupling[:, 0], structure.coupling[:, 1]
    cp1, cp2 = structure.capacitance[0, 0], structure.capacitance[1, 1]
    N, cf, rf, ri, ro, k = c.n_ratio, c.c_f, c.r_f, c.r_i, c.r_o, c.k
    d1 = N * cp1 + cf / N - cf**2 / (cf + cp2) / N
    d2 = cf + cp2 - cf**2 / (cf + N**2 * cp1)
    ar1 = (-N * t1 - cf * t2 / (cf + cp2)) / d1
    ar2 = (-t2 - cf * N * t1 / (cf + N**2 * cp1)) / d2
    av22 = -(1 / ri + 1 / rf + (cf * k / ro - cf / rf) / (cf + N**2 * cp1)) / d2
    av21 = -(k / ro - 1 / rf + (cf / ri + cf / rf) / (cf + cp2)) / d1
    av12 = (1 / N / rf - (cf / N / rf + cf / N / ro) / (cf + N**2 * cp1)) / d2
    av11 = (-1 / N / rf - 1 / N / ro + cf / (cf + cp2) / N / rf) / d1
    np.testing.assert_allclose(a[2 * n, n : 2 * n], ar1, rtol=1e-10)
    np.testing.assert_allclose(a[2 * n + 1, n : 2 * n], ar2, rtol=1e-10)
    np.testing.assert_allclose(a[2 * n, 2 * n :], [av11, av21], rtol=1e-10)
    np.testing.assert_allclose(a[2 * n + 1, 2 * n :], [av12, av22], rtol=1e-10)
    desc = cc.assemble_loop_descriptor(structure=structure, circuit=c)
    assert np.abs(desc.e @ a - desc.f).max() < 1e-12 * np.abs(desc.f).max()


def test_closed_loop_poles_at_n_minus_5(structure, circuit):
    poles = cc.closed_loop_poles(structure=structure, circuit=circuit)
    assert poles.shape == (10,)
    assert_printed(poles[np.argmin(poles.real)].real, "-1.642e9")
    assert_printed(nearest(poles, -9.83).real, "-9.830")
    for re_text, im_text in [("-38.67", "3847"), ("-20.01", "1995"), ("-7.050", "711.9")]:
        pole = nearest(poles, complex(float(re_text), float(im_text)))
        assert_printed(pole.real, re_text)
        assert_printed(pole.imag, im_text)
    first = nearest(poles, complex(-1.0, 93.45))
    # printed -8.808 +- 93.45i; the model gives -0.8808 +- 93.48i (reading note 3)
    assert first.real == pytest.approx(-0.88, rel=0.10)
    assert first.imag == pytest.approx(93.45, rel=5e-4)


def test_stability_limits_near_25_and_minus_249(structure, circuit):
    limits = cc.stability_limits(structure=structure, circuit=circuit)
    assert limits.positive == pytest.approx(25.0, rel=0.02)
    assert limits.negative == pytest.approx(-249.0, rel=0.02)
    for ratio in (limits.positive, limits.negative):
        poles = cc.closed_loop_poles(structure=structure, circuit=dataclasses.replace(circuit, n_ratio=ratio))
        assert abs(poles.real.max()) < 1e-6


def test_root_locus_rows_are_closed_loop_poles(structure, circuit):
    ratios = [1.0, -1.0, -5.0, -100.0]
    locus = cc.root_locus(structure=structure, circuit=circuit, n_ratios=ratios)
    assert locus.shape == (4, 10)
    np.testing.assert_allclose(locus[2], cc.closed_loop_poles(structure=structure, circuit=circuit))
    first = [nearest(row, complex(-1, 93)).real for row in locus[1:]]
    assert first[0] > first[1] > first[2]  # negative gain moves the first mode left


def test_settling_times_open_and_closed_loop(structure, loop):
    open_loop = thesis_data.parts("system.loop=open").model
    x0 = thesis_data.initial_state("system.loop=open", "ic=bpe_beam2")
    assert open_loop.n_states == 8 and x0[0] == 0.025  # BEAM2.M's r1
    step = TIME_S[1]
    x = cc.simulate_free_response(a=open_loop.a, x0=x0, time_s=TIME_S)
    opened = cc.settling_time_5pct(time_s=TIME_S, r1=x[:, 0])
    assert opened.settled and abs(opened.time_s - 3.958) <= step
    x0 = thesis_data.initial_state("ic=bpe_beam2")
    assert x0.shape == (loop.n_states,)
    x = cc.simulate_free_response(a=loop.a, x0=x0, time_s=TIME_S)
    closed = cc.settling_time_5pct(time_s=TIME_S, r1=x[:, 0])
    assert closed.settled and abs(closed.time_s - 3.363) <= step
    # the propagator agrees with the (LAPACK-balanced) modal solution at the end
    poles, vectors = np.linalg.eig(loop.a)
    modal = (vectors @ (np.exp(poles * 4.0) * np.linalg.solve(vectors, x0))).real
    assert np.abs(x[-1] - modal).max() < 1e-7 * np.abs(modal).max()


def test_settling_time_reports_an_unsettled_signal():
    t = np.linspace(0, 1, 11)
    result = cc.settling_time_5pct(time_s=t, r1=np.ones(11))
    assert result.time_s == 1.0 and not result.settled
    result = cc.settling_time_5pct(time_s=t, r1=np.r_[1.0, 0.5, -0.9, np.zeros(8)])
    assert result.time_s == pytest.approx(0.1) and result.settled  # signed comparison


def test_initial_energy_of_section_4_2(structure, loop):
    def stored(x0):
        return sum(0.5 * x0 @ p.storage @ x0 for p in loop.primitives if p.kind is Kind.STORAGE)

    half = thesis_data.initial_state()  # ic=bpe: section 4.2's 2.5 cm tip
    full = thesis_data.initial_state("ic=bpe_beam2")
    # the thesis' 0.04942 J belongs to r1 = 0.0125 m (tip 2.5 cm), not the 5 cm it states
    assert f"{stored(half):.4g}" == "0.04942"
    assert stored(full) == pytest.approx(4 * stored(half), rel=1e-12)
    assert cc.tip_to_modal_displacement(tip_displacement=0.05, structure=structure) == pytest.approx(0.025, rel=1e-12)
    assert 2 * half[0] == full[0] == 0.025


# ------------------------------------------------------------------- primitives, balance


EXPECTED_NAMES = [
    "beam_kinetic",
    "beam_potential",
    "beam_damping",
    "piezo1_capacitance",
    "piezo2_capacitance",
    "piezo1_port",
    "piezo2_port",
    "feedback_capacitor",
    "feedback_resistor",
    "input_resistor",
    "output_resistor",
    "opamp_source",
    "transformer",
    "opamp",
    "opamp_output",
]


def test_loop_model_shape_and_names(loop):
    assert [p.name for p in loop.primitives] == EXPECTED_NAMES
    assert loop.b.shape == (10, 0) and loop.input_names == ()
    assert loop.state_names[-2:] == ("actuator_voltage_v1_V", "sensor_voltage_v2_V")
    assert all(isinstance(v, (int, float, str)) for v in loop.parameters.values())
    full = thesis_data.parts().model
    assert full.parameters["n_ratio"] == -5.0 and full.parameters["stiffness_form"] == "thesis"
    np.testing.assert_allclose(full.a, loop.a)


@pytest.mark.parametrize("ratio", [-5.0, 1.0, 20.0, -100.0, -300.0])
def test_closed_loop_conserves_energy(structure, circuit, ratio):
    model = cc.build_loop_model(structure=structure, circuit=dataclasses.replace(circuit, n_ratio=ratio))
    report = check_conservation(model)
    assert report.ok and report.balance_error < 1e-12
    assert entrywise_balance_error(model) < 1e-9
    transformer = np.abs(model.primitive("transformer").power).max()
    assert transformer < 1e-13 * np.abs(model.primitive("opamp_output").power).max()


def test_six_modes_and_open_loop_conserve_energy():
    six = thesis_data.parts("system.n_modes=6").model
    assert six.n_states == 14 and check_conservation(six).ok
    assert entrywise_balance_error(six) < 1e-9
    open_loop = thesis_data.parts("system.loop=open").model
    assert [p.name for p in open_loop.primitives] == ["beam_kinetic", "beam_potential", "beam_damping"]
    assert open_loop.b.shape == (8, 0)
    report = check_conservation(open_loop)
    assert report.ok and report.balance_error < 1e-12


def test_port_signs_split_the_balance_into_its_two_domains(loop):
    q = {p.name: p.power for p in loop.primitives}
    scale = max(np.abs(v).max() for v in q.values())
    ports = q["piezo1_port"] + q["piezo2_port"]
    # the beam loses to the ports exactly what it does not store or dissipate
    mechanical = q["beam_kinetic"] + q["beam_potential"] + q["beam_damping"] + ports
    assert np.abs(mechanical).max() < 1e-12 * scale
    electrical = (
        q["piezo1_capacitance"]
        + q["piezo2_capacitance"]
        + q["feedback_capacitor"]
        + q["feedback_resistor"]
        + q["input_resistor"]
        + q["output_resistor"]
        - q["opamp_source"]
    )
    assert np.abs(electrical - ports).max() < 1e-12 * scale
    np.testing.assert_allclose(
        q["opamp"], q["output_resistor"] + q["input_resistor"] - q["opamp_source"], atol=1e-12 * scale
    )


def test_opamp_output_rows_are_the_terminal_voltage_and_current(structure, circuit, loop):
    """v = v1/N and i (out of the op-amp) from KCL at node B, by finite differences."""
    c = circuit
    x0 = thesis_data.initial_state()
    t, h = 0.0123, 1e-6
    x_minus, x_mid, x_plus = (scipy.linalg.expm(loop.a * s) @ x0 for s in (t - h, t, t + h))
    dx = (x_plus - x_minus) / (2 * h)
    port = loop.primitive("opamp_output")
    v, v2 = x_mid[8] / c.n_ratio, x_mid[9]
    assert port.effort @ x_mid == pytest.approx(v, rel=1e-12)
    actuator_current = structure.coupling[:, 0] @ x_mid[4:8] + structure.capacitance[0, 0] * dx[8]
    into_node_b = c.n_ratio * actuator_current
    through_feedback = (v2 - v) / c.r_f + c.c_f * (dx[9] - dx[8] / c.n_ratio)
    i = into_node_b - through_feedback
    assert port.flow @ x_mid == pytest.approx(i, rel=1e-5)
    assert port.flow @ x_mid == pytest.approx((-c.k * v2 - v) / c.r_o, rel=1e-9)
    # source: effort -k v2, flow the same current, positive out of the source
    source = loop.primitive("opamp_source")
    assert source.effort @ x_mid == pytest.approx(-c.k * v2, rel=1e-12)
    np.testing.assert_allclose(source.flow, port.flow)


def test_other_patches_open_or_shorted_conserve_energy(circuit):
    third = pz.PatchSpec(start=10 * pz.INCH, end=11.5 * pz.INCH, thickness=0.01 * pz.INCH, width=pz.INCH)
    three = bm.assemble_piezostructure(**structure_kwargs(patches=thesis_data.patches() + (third,)))
    shorted = cc.build_loop_model(structure=three, circuit=circuit)
    opened = cc.build_loop_model(structure=three, circuit=dataclasses.replace(circuit, open_patches=(2,)))
    assert shorted.n_states == 10 and opened.n_states == 11
    assert opened.state_names[-1] == "piezo3_voltage_V"
    for model in (shorted, opened):
        assert check_conservation(model).ok and entrywise_balance_error(model) < 1e-9
    assert np.abs(shorted.primitive("piezo3_capacitance").power).max() == 0.0
    assert np.abs(opened.primitive("piezo3_port").power).max() > 0.0


@settings(max_examples=20, deadline=None)
@given(
    ratio=st.floats(min_value=0.05, max_value=500.0) | st.floats(min_value=-500.0, max_value=-0.05),
    r_f=st.floats(min_value=1e3, max_value=1e7),
    c_f=st.floats(min_value=1e-9, max_value=1e-5),
    r_o=st.floats(min_value=1.0, max_value=1e3),
)
def test_conservation_holds_over_circuit_values(structure, circuit, ratio, r_f, c_f, r_o):
    varied = dataclasses.replace(circuit, n_ratio=ratio, r_f=r_f, c_f=c_f, r_o=r_o)
    model = cc.build_loop_model(structure=structure, circuit=varied)
    assert check_conservation(model).ok
    assert entrywise_balance_error(model) < 1e-9


# ---------------------------------------------------------------------------- open loop


def test_bode_magnitude_peaks_at_the_natural_frequencies(structure, circuit):
    stages = thesis_data.config()["system"]["stages"]
    grid = np.linspace(*stages["bode_hz"], stages["bode_points"])
    f, mag = cc.sensor_bode_magnitude(
        structure=structure, sensor=circuit.sensor, actuator=circuit.actuator, frequency_hz=grid
    )
    # the run's grid is BEAM2O.M's
    assert f.shape == mag.shape == (700,) and f[0] == 10.0 and f[-1] == 1000.0
    peaks = f[1:-1][(mag[1:-1] > mag[:-2]) & (mag[1:-1] > mag[2:])]
    for natural in cc.natural_frequencies_hz(structure=structure)[1:]:
        assert np.min(np.abs(peaks - natural)) < 1.5  # grid spacing 1.42 Hz
    control = pytest.importorskip("control")
    sys = cc.open_loop_state_space(structure=structure, sensor=circuit.sensor)
    drive = slice(circuit.actuator, circuit.actuator + 1)
    reference = control.ss(sys.a, sys.b[:, drive], sys.c, sys.d[:, drive])
    np.testing.assert_allclose(mag, np.abs(reference(2j * np.pi * f)).ravel(), rtol=1e-9)


@pytest.mark.parametrize("n_modes, points", [(24, 150), (7, 1)])
def test_bode_magnitude_is_the_state_space_response(circuit, n_modes, points):
    """The second-order solve (K - w^2 M + j w D) r = Theta_a, in batches, is the
    first-order open loop's C (j w I - A)^-1 B_a, on a grid through several batches and
    across the modes (up to 2.6 kHz at 24 modes)."""
    structure = bm.assemble_piezostructure(**structure_kwargs(n_modes=n_modes))
    grid = np.linspace(5.0, 2600.0, points)
    _, mag = cc.sensor_bode_magnitude(structure=structure, sensor=circuit.sensor, actuator=circuit.actuator,
                                      frequency_hz=grid)
    sys = cc.open_loop_state_space(structure=structure, sensor=circuit.sensor)
    pencils = 2j * np.pi * grid[:, None, None] * np.eye(sys.a.shape[0]) - sys.a
    reference = np.abs(np.linalg.solve(pencils, sys.b[:, circuit.actuator, None])[..., 0] @ sys.c[0])
    np.testing.assert_allclose(mag, reference, rtol=1e-9)


# ------------------------------------------------------------------------- bad input


def _one_line(excinfo, word: str) -> None:
    message = str(excinfo.value)
    assert "\n" not in message and word in message


def test_bad_geometry_is_refused():
    beam = thesis_data.beam()
    outside = (pz.PatchSpec(start=0.2, end=0.4, thickness=1e-4, width=0.02),)
    with pytest.raises(ModelError) as err:
        bm.assemble_piezostructure(**structure_kwargs(patches=outside))
    _one_line(err, "outside the beam")
    wide = (pz.PatchSpec(start=0.1, end=0.2, thickness=1e-4, width=1.01 * beam.width),)
    for form in bm.STIFFNESS_FORMS:
        with pytest.raises(ModelError) as err:
            bm.assemble_piezostructure(**structure_kwargs(patches=wide, stiffness_form=form))
        _one_line(err, "wider than the beam")
    with pytest.raises(ModelError) as err:
        thesis_data.parts("system.patches.pair1.width=0.1")
    _one_line(err, "patch 1 is 0.1 m wide, wider than the beam (0.0254 m)")
    overlapping = thesis_data.patches() + (pz.PatchSpec(start=0.2, end=0.25, thickness=1e-4, width=0.02),)
    with pytest.raises(ModelError) as err:
        bm.assemble_piezostructure(**structure_kwargs(patches=overlapping))
    _one_line(err, "overlap")
    faces = (
        pz.PatchSpec(start=0.1, end=0.2, thickness=1e-4, width=0.02, faces="top"),
        pz.PatchSpec(start=0.1, end=0.2, thickness=1e-4, width=0.02, faces="bottom"),
    )
    assert bm.assemble_piezostructure(**structure_kwargs(patches=faces)).n_patches == 2
    with pytest.raises(ModelError) as err:
        pz.PatchSpec(start=0.1, end=0.2, thickness=0.0, width=0.02)
    _one_line(err, "thickness")
    with pytest.raises(ModelError) as err:
        pz.PatchSpec(start=0.2, end=0.1, thickness=1e-4, width=0.02)
    _one_line(err, "start")
    with pytest.raises(ModelError) as err:
        dataclasses.replace(beam, thickness=-1e-3)
    _one_line(err, "thickness")
    for name in ("length", "width", "density", "modulus"):
        with pytest.raises(ModelError) as err:
            dataclasses.replace(beam, **{name: 0.0})
        _one_line(err, name)


def test_bad_modes_and_quadrature_are_refused():
    with pytest.raises(ModelError) as err:
        bm.assemble_piezostructure(**structure_kwargs(n_modes=0))
    _one_line(err, "n_modes")
    with pytest.raises(ModelError) as err:
        bm.assemble_piezostructure(**structure_kwargs(quadrature_points=1))
    _one_line(err, "quadrature_points")
    with pytest.raises(ModelError) as err:
        bm.assemble_piezostructure(**structure_kwargs(stiffness_form="fem"))
    _one_line(err, "stiffness_form")


@pytest.mark.parametrize(
    "field, value",
    [("n_ratio", 0.0), ("r_i", 0.0), ("r_o", -75.0), ("r_f", 0.0), ("c_f", 0.0), ("c_f", -1e-6), ("k", 0.0)],
)
def test_bad_circuit_is_refused(circuit, field, value):
    with pytest.raises(ModelError) as err:
        dataclasses.replace(circuit, **{field: value})
    _one_line(err, field)


def test_circuit_indices_are_checked(structure, circuit):
    with pytest.raises(ModelError) as err:
        cc.build_loop_model(structure=structure, circuit=dataclasses.replace(circuit, sensor=5))
    _one_line(err, "sensor")
