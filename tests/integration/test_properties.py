"""Property-based tests of the exact ledger over random plants, controllers and initial states.

For random SMD plants under every controller design, and random closed BPE loops, each
run must

- close its energy balance (docs/concepts.md "Conventions") to 1e-9 of the initial energy;
- book a storage primitive's energy as its stored-energy change, W(t) - W(0);
- give dissipators non-negative power and non-decreasing energy, and storage
  non-negative stored energy;
- agree with an independent fine quadrature of the *same* loop: the power of every
  primitive is evaluated on Gauss-Legendre nodes inside every sample interval, at states
  ``z(t_k + tau) = expm(F tau) z_k`` propagated from the simulated samples ``z_k`` with
  the loop's own generator ``F`` (so a sampled loop's held force is the one the ledger
  saw), and summed;
- (stable loops) have whole-transient totals in which all stored energy leaves and the
  balance closes;
- (BPE) have a transformer that conserves power at every sample.

The examples are derandomised and no example database is used, so every run of the
suite checks the same cases. Bugs these properties found, since fixed, are kept as
regression tests at the end, each a minimal reproduction.
"""

from __future__ import annotations

import copy
import functools
import math

import numpy as np
import pytest
import scipy.linalg
from hypothesis import HealthCheck, assume, event, given, settings
from hypothesis import strategies as st

from pipeline.core.primitives import Kind
from pipeline.study.build import build_study
from pipeline.study.result import execute_study
from tests.conftest import smd_config

#: Deterministic, database-free hypothesis settings shared by every property here.
PROPERTY_SETTINGS = dict(
    deadline=None,
    derandomize=True,
    database=None,
    suppress_health_check=[HealthCheck.too_slow, HealthCheck.filter_too_much],
)

#: Largest accepted balance residual, relative to the initial energy (docs/concepts.md).
BALANCE_TOLERANCE = 1e-9
#: BPE loops near their stability limit pass 1e4-1e5 times the initial energy through
#: the op-amp source; rounding then scales with that circulation, so the BPE balance is
#: checked against 1e-9 W0 + CIRCULATION_ROUNDING * (gross source energy). For the
#: thesis-like loops the second term is negligible. (The strict 1e-9 W0 bound is
#: checked at N = -240 by test_bpe_balance_closes_near_the_stability_limit.)
CIRCULATION_ROUNDING = 1e-11
#: Rounding allowed on monotonicity / sign checks, relative to the energy scale.
ROUNDING = 1e-12
#: Largest accepted |ledger - fine quadrature| of a primitive's energy at the horizon,
#: relative to (initial energy + integral of |power| of that primitive). SMD: observed
#: <= 4e-14. BPE: observed up to ~1e-7 on the stiffest loops (|N| <= 2, an electrical
#: pole near -1e10 1/s against structural modes of ~1e2 1/s; the Lyapunov solve's
#: conditioning), ~1e-11 for |N| >= 20.
SMD_QUADRATURE_TOLERANCE = 1e-10
BPE_QUADRATURE_TOLERANCE = 1e-6
#: Sampled SMD loops are drawn only where the plant decays by at most e^-5 per period
#: (max |Re eig(A)| T <= 5). Longer periods, where the ledger's Van Loan integrator
#: once lost accuracy or refused the loop, are the regression tests at the end.
STIFF_SAMPLED_LIMIT = 5.0

GAUSS_NODES, GAUSS_WEIGHTS = np.polynomial.legendre.leggauss(10)
finite = dict(allow_nan=False, allow_infinity=False)


# --------------------------------------------------------------------------- helpers
def _balanced_expms(generator: np.ndarray, taus: np.ndarray) -> np.ndarray:
    """``expm(F tau)`` for every ``tau``, shape (J, nz, nz), through diagonal balancing."""
    balanced, (scale, _) = scipy.linalg.matrix_balance(generator, permute=False, separate=True)
    out = np.empty((taus.size, *generator.shape))
    for j, tau in enumerate(taus):
        out[j] = scipy.linalg.expm(balanced * tau) * scale[:, None] / scale[None, :]
    return out


def _gauss_nodes(breaks: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Gauss-Legendre nodes and weights on every sub-interval ``[breaks[i], breaks[i+1]]``."""
    a, b = breaks[:-1, None], breaks[1:, None]
    nodes = a + (b - a) * (GAUSS_NODES[None, :] + 1.0) / 2.0
    weights = (b - a) / 2.0 * GAUSS_WEIGHTS[None, :]
    return nodes.ravel(), weights.ravel()


def fine_quadrature(loop, trajectory, channels) -> tuple[np.ndarray, np.ndarray]:
    """Energy over the simulated horizon of each channel, by fine quadrature.

    Parameters
    ----------
    loop : pipeline.simulate.Loop
    trajectory : pipeline.simulate.Trajectory
    channels : callable
        ``zs (K, nz) -> powers (K, C)`` [W].

    Returns
    -------
    energy, gross : ndarray, shape (C,)
        The integral of each channel's power, and of its absolute value [J].

    Every sample interval is cut into sub-intervals of at most 0.5 rad of the fastest
    mode that survives an interval (and at least 4), each with 10 Gauss-Legendre nodes.
    Modes that decay by more than e^-50 within one interval can only be excited at
    t = 0 (the loop is continuous, or its sampled generator is the open-loop plant), so
    the first interval also gets geometric break points down to 1e-12 of the period.
    """
    period = loop.period
    eig = np.linalg.eigvals(loop.generator)
    alive = np.abs(eig.real) * period < 50.0
    rate = float(np.max(np.abs(eig[alive]), initial=0.0))
    n_sub = max(4, math.ceil(rate * period / 0.5))
    uniform = np.linspace(0.0, period, n_sub + 1)
    first = np.unique(np.concatenate([uniform, period * np.geomspace(1e-12, 1.0, 60), [0.0]]))
    z = trajectory.z[:-1]
    energy = gross = 0.0
    for breaks, zs in ((first, z[:1]), (uniform, z[1:])):
        if zs.shape[0] == 0:
            continue
        taus, weights = _gauss_nodes(breaks)
        props = _balanced_expms(loop.generator, taus)
        states = np.einsum("jab,kb->kja", props, zs).reshape(-1, zs.shape[1])
        power = channels(states).reshape(zs.shape[0], taus.size, -1)
        energy = energy + np.einsum("kjc,j->c", power, weights)
        gross = gross + np.einsum("kjc,j->c", np.abs(power), weights)
    return energy, gross


def quadratic_channels(loop):
    """Powers of the model's quadratic-form primitives in loop coordinates."""
    lmap = loop.signal_map
    qs = np.stack([lmap.T @ p.power @ lmap for p in loop.model.primitives])

    def channels(zs: np.ndarray) -> np.ndarray:
        return np.einsum("ka,pab,kb->kp", zs, qs, zs)

    return channels


def source_circulation(ledger) -> float:
    """Gross energy through the sources (supplied plus absorbed) [J]."""
    return float(sum(ledger.gross_supplied_J[i] + ledger.gross_absorbed_J[i]
                     for i, p in enumerate(ledger.primitives) if p.kind is Kind.SOURCE))


def assert_balance_closes(ledger, *, circulation_rounding: float = 0.0) -> None:
    w0 = ledger.initial_energy_J
    assert w0 > 0
    bound = BALANCE_TOLERANCE * w0 + circulation_rounding * source_circulation(ledger)
    worst = float(np.max(np.abs(ledger.residual_J)))
    assert worst <= bound, (worst / w0, source_circulation(ledger) / w0)


def assert_storage_energy_is_stored_change(ledger) -> None:
    """A storage primitive's energy_J is W(t) - W(0) (docs/concepts.md "Conventions")."""
    w0 = ledger.initial_energy_J
    storage = [i for i, p in enumerate(ledger.primitives) if p.kind is Kind.STORAGE]
    assert len(storage) == len(ledger.storage_names) == ledger.stored_J.shape[1]
    change = ledger.stored_J - ledger.stored_J[0]
    err = float(np.max(np.abs(ledger.energy_J[:, storage] - change)))
    assert err <= BALANCE_TOLERANCE * w0, err / w0


def assert_signs_and_monotonicity(ledger) -> None:
    """Dissipators: power >= 0, energy starts at 0 and never decreases; storage: W >= 0."""
    w0 = ledger.initial_energy_J
    tol = ROUNDING * max(w0, float(np.max(ledger.stored_J.sum(axis=1))))
    power_tol = ROUNDING * float(np.max(np.abs(ledger.power_W)))
    n_dissipators = 0
    for i, prim in enumerate(ledger.primitives):
        if prim.kind is Kind.DISSIPATOR:
            n_dissipators += 1
            assert np.min(ledger.power_W[:, i]) >= -power_tol, (prim.name, np.min(ledger.power_W[:, i]))
            assert ledger.energy_J[0, i] == 0.0
            steps = np.diff(ledger.energy_J[:, i])
            assert np.min(steps, initial=0.0) >= -tol, (prim.name, np.min(steps))
    assert n_dissipators > 0
    assert np.min(ledger.stored_J) >= -tol, np.min(ledger.stored_J)


def assert_totals_balance(ledger, *, circulation_rounding: float = 0.0) -> None:
    """Whole-transient totals of a stable loop: all stored energy leaves (the storage
    totals sum to -W0), the totals balance, and no dissipator total is negative."""
    assert ledger.total_J is not None
    w0 = ledger.initial_energy_J
    bound = BALANCE_TOLERANCE * w0 + circulation_rounding * source_circulation(ledger)
    kinds = [p.kind for p in ledger.primitives]
    total = ledger.total_J
    stored = sum(t for t, k in zip(total, kinds) if k is Kind.STORAGE)
    balance = sum(k.balance_sign * t for t, k in zip(total, kinds) if k.balance_sign)
    assert abs(stored + w0) <= bound, (stored, w0)
    assert abs(balance) <= bound, (balance, w0)
    for t, k, name in zip(total, kinds, ledger.names):
        if k is Kind.DISSIPATOR:
            assert t >= -ROUNDING * w0, name


#: Gross energies against the fine quadrature of |p|: its Gauss-Legendre nodes converge
#: slowly across |p|'s kinks (one per sign change), which limits that reference to about
#: 1.4e-5 of W0 + gross on the coarsest grids drawn (seen; there the exact split agrees
#: with the general quadratic route to 3e-11 and with 1600-fold dense sampling to 3e-8).
#: This catches a lost lobe or a sign error, not rounding; tests/core/test_ledger_kernels.py
#: holds the precise comparisons.
GROSS_QUADRATURE_TOLERANCE = 1e-4


def assert_matches_quadrature(result, *, tolerance: float) -> None:
    """Each quadratic primitive's exact energy at the horizon equals the fine quadrature;
    its gross energies are non-negative, differ by its net energy, and (for the channels
    whose sign is split) sum to the fine quadrature of |p|."""
    study, led = result.study, result.ledger
    prims = study.model.primitives
    energy, gross = fine_quadrature(study.loop, result.trajectory, quadratic_channels(study.loop))
    w0 = led.initial_energy_J
    for i, prim in enumerate(prims):
        assert led.names[i] == prim.name
        exact = led.energy_J[-1, i]
        scale = w0 + gross[i]
        assert abs(exact - energy[i]) <= tolerance * scale, (
            prim.name, exact, energy[i], abs(exact - energy[i]) / scale)
        supplied, absorbed = led.gross_supplied_J[i], led.gross_absorbed_J[i]
        assert supplied >= 0 and absorbed >= 0, prim.name
        assert abs((supplied - absorbed) - exact) <= ROUNDING * scale, prim.name
        if prim.kind in (Kind.SOURCE, Kind.COUPLING, Kind.AGGREGATE):
            err = abs((supplied + absorbed) - gross[i])
            assert err <= max(tolerance, GROSS_QUADRATURE_TOLERANCE) * scale, (prim.name, err / scale)


# --------------------------------------------------------------------------- SMD
def plant_decay_per_period(cfg) -> float:
    """``max |Re eig(A)| * T`` of the SMD plant of ``cfg`` (no controller)."""
    m, k, zeta = (cfg["system"][key] for key in ("mass", "stiffness", "zeta"))
    c = 2.0 * zeta * math.sqrt(k / m) * m
    a = np.array([[0.0, 1.0], [-k / m, -c / m]])
    period = cfg["sim"]["horizon"] / (cfg["sim"]["samples"] - 1)
    return float(np.max(np.abs(np.linalg.eigvals(a).real))) * period


@st.composite
def smd_cases(draw):
    design = draw(st.sampled_from(["dlqr", "place", "lqr", "energy_lqr", "none"]))
    over = {
        "system__mass": draw(st.floats(0.1, 10.0, **finite)),
        "system__stiffness": draw(st.floats(0.1, 10.0, **finite)),
        "system__zeta": draw(st.floats(0.0, 2.0, **finite)),
        "controller__design": design,
        "controller__r": draw(st.floats(0.1, 10.0, **finite)),
        "sim__samples": draw(st.integers(2, 800)),
        "sim__horizon": draw(st.floats(0.5, 10.0, **finite)),
    }
    if design == "place":
        p1 = draw(st.floats(-5.0, -0.2, **finite))
        p2 = draw(st.floats(-5.0, -0.2, **finite))
        assume(abs(p1 - p2) > 0.1)
        over["controller__poles"] = [p1, p2]
    if design == "energy_lqr":
        over["controller__discrete"] = draw(st.booleans())
    x0 = [draw(st.floats(-2.0, 2.0, **finite)), draw(st.floats(-2.0, 2.0, **finite))]
    assume(math.hypot(*x0) > 1e-3)
    over["ic__x0"] = x0
    cfg = smd_config(**over)
    sampled = design in ("dlqr", "place") or (design == "energy_lqr" and over["controller__discrete"])
    assume(not sampled or plant_decay_per_period(cfg) <= STIFF_SAMPLED_LIMIT)
    return cfg


@pytest.mark.slow
@settings(max_examples=250, **PROPERTY_SETTINGS)
@given(cfg=smd_cases())
def test_smd_ledger_properties(cfg):
    """SMD, any plant/design/grid: the balance closes, storage energy is the stored
    change, signs and monotonicity hold, every primitive's exact energy equals a fine
    quadrature of the same loop, and a stable loop's whole-transient totals balance."""
    design, zeta = cfg["controller"]["design"], cfg["system"]["zeta"]
    event(f"design={design}")
    result = execute_study(build_study(cfg))
    led = result.ledger
    # Every design stabilises; the open loop is stable for zeta > 0, though a decay rate
    # below rounding (zeta ~ 1e-17 and less) may count as marginal.
    assert result.stable or (design == "none" and zeta < 1e-12)
    assert not result.trajectory.overflowed
    assert led.time_s.size == cfg["sim"]["samples"]
    assert led.time_s[-1] == pytest.approx(cfg["sim"]["horizon"], rel=1e-12)
    assert_balance_closes(led)
    assert_storage_energy_is_stored_change(led)
    assert_signs_and_monotonicity(led)
    assert_matches_quadrature(result, tolerance=SMD_QUADRATURE_TOLERANCE)
    # An open loop with 0 < zeta < 1e-12 decays on a time scale the Lyapunov solve cannot
    # resolve: it is marginal, with no whole-transient totals
    # (test_totals_of_a_barely_damped_open_loop_balance).
    if result.stable and not (design == "none" and zeta < 1e-12):
        assert_totals_balance(led)


# --------------------------------------------------------------------------- BPE
@functools.lru_cache(maxsize=1)
def _bpe_base() -> dict:
    """The default BPE configuration as a plain dict (composed once), stage tables off."""
    from hydra import compose, initialize_config_dir
    from omegaconf import OmegaConf

    from pipeline.cli.app import CONF_DIR
    from pipeline.config.schemas import register_configs

    register_configs()
    with initialize_config_dir(config_dir=str(CONF_DIR), version_base="1.3"):
        cfg = compose(config_name="config", overrides=["recording=off"])
    plain = OmegaConf.to_container(cfg, resolve=True)
    plain["system"]["stages"]["root_locus"] = False
    plain["system"]["stages"]["bode"] = False
    return plain


def bpe_config(*, n_ratio=-5.0, zeta=0.01, n_modes=4, r=(0.0125,), rdot=(), samples=401, horizon=0.4):
    cfg = copy.deepcopy(_bpe_base())
    cfg["system"]["circuit"]["n_ratio"] = float(n_ratio)
    cfg["system"]["zeta"] = float(zeta)
    cfg["system"]["n_modes"] = int(n_modes)
    cfg["ic"].update(name="modal", tip_displacement=None, modal_displacement=list(r), modal_velocity=list(rdot))
    cfg["sim"].update(samples=int(samples), horizon=float(horizon))
    return cfg


@st.composite
def bpe_cases(draw):
    r = [draw(st.floats(-0.02, 0.02, **finite)) for _ in range(2)]
    rdot = [draw(st.floats(-1.0, 1.0, **finite)) for _ in range(2)]
    assume(max(map(abs, r)) > 1e-4 or max(map(abs, rdot)) > 1e-2)
    return bpe_config(
        n_ratio=draw(st.one_of(st.floats(-200.0, -0.5, **finite), st.floats(0.5, 20.0, **finite))),
        zeta=draw(st.floats(0.001, 0.05, **finite)),
        n_modes=draw(st.sampled_from([2, 3, 4])),
        r=r, rdot=rdot,
        samples=draw(st.integers(200, 600)),
        horizon=draw(st.floats(0.2, 1.0, **finite)),
    )


def _ledger_is_finite(led) -> bool:
    arrays = [led.power_W, led.energy_J, led.energy_simpson_J, led.stored_J, led.residual_J,
              led.gross_supplied_J, led.gross_absorbed_J]
    return all(np.all(np.isfinite(a)) for a in arrays)


def assert_transformer_conserves_power(led) -> None:
    """The ideal transformer's power (in minus out) is zero at every sample."""
    transformer = led.power_W[:, led.index("transformer")]
    source = led.power_W[:, led.index("opamp_source")]
    assert np.max(np.abs(source)) > 0
    assert np.max(np.abs(transformer)) <= 1e-9 * np.max(np.abs(source))


@pytest.mark.slow
@settings(max_examples=50, **PROPERTY_SETTINGS)
@given(cfg=bpe_cases())
def test_bpe_ledger_properties(cfg):
    """Closed BPE loop, any N, damping, mode count and modal start: the balance closes,
    storage energy is the stored change, the transformer conserves power, signs and
    monotonicity hold, every primitive's exact energy equals a fine quadrature of the
    same loop, and the whole-transient totals balance. (Unstable loops, if drawn,
    must complete, say so and stay finite.)"""
    result = execute_study(build_study(cfg))
    led = result.ledger
    assert _ledger_is_finite(led)
    event("stable" if result.stable else "unstable")
    if not result.stable:
        assert result.status in ("unstable", "overflow"), result.status
        assert led.total_J is None
        return
    assert result.status in ("ok", "rating_exceeded"), (result.status, result.status_detail)
    assert_balance_closes(led, circulation_rounding=CIRCULATION_ROUNDING)
    assert_storage_energy_is_stored_change(led)
    assert_transformer_conserves_power(led)
    assert_signs_and_monotonicity(led)
    assert_matches_quadrature(result, tolerance=BPE_QUADRATURE_TOLERANCE)
    assert_totals_balance(led, circulation_rounding=CIRCULATION_ROUNDING)


@pytest.mark.parametrize("n_ratio", [30.0, -320.0])
def test_bpe_unstable_loop_completes_and_says_so(n_ratio):
    """Beyond the stability limits (about +25 and -249) the run completes with status
    unstable (or overflow), no whole-transient totals, and a finite ledger whose balance
    still closes relative to the largest stored energy reached."""
    result = execute_study(build_study(bpe_config(n_ratio=n_ratio, samples=801, horizon=2.0)))
    led = result.ledger
    assert not result.stable
    assert result.status in ("unstable", "overflow")
    assert "unstable" in result.status_detail or "overflow" in result.status_detail
    assert led.total_J is None
    assert _ledger_is_finite(led)
    peak = float(np.max(led.stored_J.sum(axis=1)))
    assert peak > led.initial_energy_J  # energy grows: the instability is visible
    assert np.max(np.abs(led.residual_J)) <= 1e-9 * peak + CIRCULATION_ROUNDING * source_circulation(led)
    assert_transformer_conserves_power(led)


def test_bpe_constant_source_channels_match_quadrature():
    """The constant-source op-amp model's |i| channels (not quadratic forms) agree with a
    fine quadrature of 2 Vcc Iq + Vcc |i| and 2 Vcc Iq + Vcc |i| - v i on the same loop."""
    cfg = copy.deepcopy(_bpe_base())
    cfg["sim"].update(samples=401, horizon=0.4)
    result = execute_study(build_study(cfg))
    study, led = result.study, result.ledger
    out = study.model.primitive("opamp_output")
    vcc, iq = result.run_fields["vcc_V"], result.run_fields["iq_A"]

    def channels(zs):
        s = zs @ study.loop.signal_map.T
        v, i = s @ out.effort, s @ out.flow
        rails = 2 * vcc * iq + vcc * np.abs(i)
        return np.column_stack([rails, rails - v * i])

    energy, _ = fine_quadrature(study.loop, result.trajectory, channels)
    for c, name in enumerate(["opamp_rails", "opamp_constant_source"]):
        exact = led.energy_J[-1, led.index(name)]
        # |i| has kinks where the current changes sign: Gauss-Legendre converges slowly there.
        assert exact == pytest.approx(energy[c], rel=1e-6), name


# ------------------------------------------------------- regression tests (bugs found above)
def test_sampled_loop_with_long_period_is_exact():
    """m = 1, k = 1, zeta = 2, dlqr, one 4 s sample period (plant pole -3.73 1/s)."""
    cfg = smd_config(system__zeta=2.0, ic__x0=[0.0, 1.0], sim__horizon=4.0, sim__samples=2)
    result = execute_study(build_study(cfg))
    assert_balance_closes(result.ledger)
    assert_storage_energy_is_stored_change(result.ledger)


def test_sampled_loop_with_very_long_period_runs():
    """m = 0.1, k = 10, zeta = 2 (plant pole -37.3 1/s), dlqr, one 6 s period."""
    cfg = smd_config(system__mass=0.1, system__stiffness=10.0, system__zeta=2.0,
                     ic__x0=[0.0, 1.0], sim__horizon=6.0, sim__samples=2)
    result = execute_study(build_study(cfg))
    assert result.ledger.max_relative_residual < BALANCE_TOLERANCE


def test_dlqr_design_reports_finite_poles_for_a_decayed_plant():
    """m = 1, k = 10, zeta = 2, dlqr, one 10 s period: the design must not warn."""
    import warnings

    from pipeline.control.designs import design_controller
    from pipeline.systems.smd import build_smd

    with warnings.catch_warnings():
        warnings.simplefilter("error", RuntimeWarning)
        law = design_controller(design="dlqr", model=build_smd(mass=1.0, stiffness=10.0, zeta=2.0), period=10.0)
    import json

    # Valid JSON (no NaN or infinity); a z-pole at 0 has no s-plane image: null.
    json.dumps(law.info, allow_nan=False)
    assert all(v is None or np.isfinite(v) for v in law.info["closed_loop_poles_real_per_s"])


@pytest.mark.filterwarnings("ignore:Input .a. has an eigenvalue pair:RuntimeWarning")
def test_totals_of_a_barely_damped_open_loop_balance():
    """m = 1, k = 2, zeta = 1e-30, open loop, x0 = (0, 1): a mode that decays over 1e30
    of its periods is marginal, not stable; it gets no whole-transient totals (rather than
    totals from a numerically singular Lyapunov solve), and the run says so."""
    cfg = smd_config(system__stiffness=2.0, system__zeta=1e-30, controller__design="none",
                     ic__x0=[0.0, 1.0], sim__horizon=1.0, sim__samples=2)
    result = execute_study(build_study(cfg))
    assert not result.stable and result.status == "unstable"
    assert result.ledger.total_J is None and result.allocation is None
    assert_balance_closes(result.ledger)


def test_bpe_balance_closes_near_the_stability_limit():
    """The default BPE study with N = -240, 6001 samples over 4 s: the balance must close
    to 1e-9 of the initial energy. (The op-amp source circulates ~1e5 W0 there; the
    interval Gramians X - Phi^T X Phi lost 2.2e-7 W0 to cancellation, so the ledger now
    takes the modal Gramians whenever they satisfy the conservation identity better.)"""
    cfg = copy.deepcopy(_bpe_base())  # thesis amplitude (2.5 cm tip), 6001 samples, 4 s
    cfg["system"]["circuit"]["n_ratio"] = -240.0
    assert (cfg["sim"]["horizon"], cfg["sim"]["samples"]) == (4.0, 6001)
    result = execute_study(build_study(cfg))
    assert result.stable
    assert_balance_closes(result.ledger)
