"""Exact mean power per primitive under a stationary random or harmonic disturbance.

A disturbance is a set of ``d`` external forces ``w(t)`` [N] that enter the plant
through an input matrix ``E`` (shape (n, d)): ``x' = A x + B u + E w``. Each force does
work at the velocity of its own point, ``v_w = C_w x`` (``C_w`` shape (d, n), [m/s]
per state unit), so the disturbance injects the power ``p_w = w^T C_w x`` [W]. The
system declares both (:class:`DisturbanceInputs`). Every primitive's power stays the
quadratic form ``s^T Q s`` of its signal vector; only storage elements see the force
directly (their power is d/dt of what they store, ``s' `` includes ``E w``), so their
power gains the cross term ``2 z^T A_s G w`` with ``A_s`` the stored-energy matrix over
the loop state.

Two kinds of disturbance, each treated exactly:

**White noise.** ``w`` is zero-mean Gaussian white noise with two-sided spectral
density matrix ``S0`` over angular frequency [N^2 s/rad] (``E[w(t) w(t')^T] =
2 pi S0 delta(t - t')``; a single force of density ``S0`` has the autocorrelation
``2 pi S0 delta(tau)``); its intensity is ``W = 2 pi S0`` [N^2 s]. White noise is the
limit of broadband physical noise, so products of ``w`` with the state are read as
Stratonovich (midpoint) integrals: ``E[z(t) w(t)^T] = 1/2 G W`` with ``G`` the
disturbance's input matrix over the loop state. That is the factor 1/2 of the injected
power, ``E[p_w] = 1/2 trace(C G W)``.

- Continuous loop (``z' = F z + G w``): the stationary covariance ``P`` solves
  ``F P + P F^T + G W G^T = 0``, and primitive ``i`` takes ``trace(Q_i P)`` [W] on
  average.
- Sampled loop (zero-order hold, ``z = [x; u]``): the noise acts throughout, the
  control input is held between samples and reset at each one (``z+ = J z-``). The
  covariance is periodic: ``P(t) = e^{Ft} P0 e^{F^T t} + int_0^t e^{Fs} V e^{F^T s} ds``
  (``V = G W G^T``) on each interval, with ``P0 = (J Phi) P0 (J Phi)^T + J Qc J^T`` at
  the sample instants (discrete Lyapunov equation, ``Qc`` the interval's noise
  covariance). The mean power is the exact time average over one period,
  ``(trace(Gram_i P0) + trace(Z_i V)) / T``, with the interval Gramian ``Gram_i =
  int_0^T e^{F^T s} Q_i e^{Fs} ds`` and ``Z_i = int_0^T (T - s) e^{F^T s} Q_i e^{Fs} ds``
  from one block exponential (Van Loan 1978, :func:`van_loan_integrals`).

**Harmonic.** ``w(t) = f cos(omega t)`` with ``f`` the forces' amplitudes [N].

- Continuous loop: the steady state is ``z(t) = Re(Z e^{j omega t})`` with
  ``Z = (j omega I - F)^-1 G f``; primitive ``i`` takes ``1/2 Re(Z^H Q_i Z)`` on
  average (storage: plus ``Re(Z)^T A_s G f``), and the disturbance injects
  ``1/2 f^T C Re(Z)``.
- Sampled loop: the response is not periodic in general (the forcing's period and the
  sample period are unrelated), but it is ``z(kT + tau) = Re(e^{j omega k T} y(tau))``
  with ``y`` the same on every interval; ``y`` and the forcing's phasor form a linear
  system ``w' = [[F, G f], [0, j omega]] w`` over one interval, whose start is fixed by
  the reset. Averaged over the intervals (the phase ``omega k T`` runs through the
  circle), every mean power is ``1/(2T) int_0^T w^H H w dtau``, one complex Van Loan
  Gramian. This needs ``2 omega T`` not to be a multiple of ``2 pi`` (a forcing at a
  multiple of the Nyquist frequency ``1/(2T)`` keeps its phase to the samples, and its
  mean power depends on that phase): such a frequency is refused.

Balance (docs/concepts.md "Conventions": power positive into storage and dissipators, positive
out of sources): in steady state every storage element's mean power is zero, so the
injected mean power equals the dissipated mean power minus the sources' mean supply.
:attr:`MeanPowers.residual_W` is ``injected - (dissipated - supplied)``; it tests the
covariance (or the complex amplitude) itself, not an identity of the model.

Everything here is pure: matrices in, arrays out.
"""

from __future__ import annotations

import enum
import math
from dataclasses import dataclass, field
from typing import Any, Optional

import numpy as np
import scipy.linalg

from pipeline.core.expm import expm_extended
from pipeline.core.lyapunov import solve_continuous_energy, solve_discrete_energy
from pipeline.core.primitives import Kind, ModelError, symmetrize
from pipeline.dynamics.loop import Loop


class DisturbanceKind(str, enum.Enum):
    """What drives the structure (the ``disturbance.kind`` option)."""

    NONE = "none"
    WHITE_NOISE = "white_noise"
    HARMONIC = "harmonic"


class FrequencySpacing(str, enum.Enum):
    """How a harmonic frequency grid is spaced (``disturbance.grid.spacing``)."""

    LOG = "log"
    LINEAR = "linear"


class DisturbanceError(ModelError):
    """A disturbance that cannot be applied to this loop (one line, names the setting)."""


#: ``2 omega T`` within this (relative, of ``2 pi``) of a multiple of ``2 pi`` is a
#: forcing locked to the samples (see the module docstring).
NYQUIST_LOCK_RTOL = 1e-9


# --------------------------------------------------------------------- configuration
@dataclass
class FrequencyGridConfig:
    """A harmonic disturbance's frequency grid: ``count`` frequencies from ``start_Hz`` to
    ``stop_Hz``, both included."""

    start_Hz: Optional[float] = None  # [Hz], > 0
    stop_Hz: Optional[float] = None  # [Hz], >= start_Hz
    count: Optional[int] = None  # [-], >= 2 for a range
    spacing: str = "log"  # log | linear (FrequencySpacing)


@dataclass
class DisturbanceConfig:
    """The ``disturbance`` config block (the schema the CLI registers): what drives the
    structure besides its initial condition (docs/studies.md "Disturbances: mean power"; checked
    by :func:`pipeline.study.disturbance.disturbance_spec`).

    ``kind``: ``none`` (the initial-condition study alone), ``white_noise`` or
    ``harmonic`` (:class:`DisturbanceKind`). ``inputs`` names
    the forces, as the system offers them: ``mass`` (SMD), ``mass_<i>`` (chain, 1-based),
    ``tip`` and ``point`` (BPE; ``point`` at ``position_m`` from the clamp).
    """

    kind: str = "none"  # none | white_noise | harmonic
    inputs: list[str] = field(default_factory=list)
    position_m: Optional[float] = None  # BPE ``point`` force: distance from the clamp [m]
    # white_noise: two-sided spectral density over angular frequency [N^2 s/rad] of each
    # input (independent inputs), autocorrelation 2 pi S0 delta(tau) ...
    s0_N2_s_per_rad: Optional[float] = None
    # ... or the whole density matrix, one row and column per input [N^2 s/rad]
    density_N2_s_per_rad: Optional[list[Any]] = None  # rows of numbers (checked by the study)
    amplitude_N: Optional[float] = None  # harmonic: every input's amplitude, in phase [N]
    frequency_Hz: Optional[float] = None  # harmonic: one frequency [Hz] ...
    grid: FrequencyGridConfig = field(default_factory=FrequencyGridConfig)  # ... or a grid


# --------------------------------------------------------------------- the forces
@dataclass(frozen=True)
class DisturbanceInputs:
    """The forces a system can be disturbed by (``System.disturbance_inputs``).

    Parameters
    ----------
    names : tuple of str, length d
        Input names (``mass``, ``mass_2``, ``tip``), as ``disturbance.inputs`` lists them.
    matrix : ndarray, shape (n, d)
        ``E`` with ``x' = A x + B u + E w``, ``w`` in [N].
    velocity : ndarray, shape (d, n)
        ``C_w``: the velocity of each force's point, ``v_w = C_w x`` [m/s]; the power
        the force injects is ``w_i v_w,i`` [W].
    """

    names: tuple[str, ...]
    matrix: np.ndarray
    velocity: np.ndarray

    def select(self, names: list[str] | tuple[str, ...]) -> "DisturbanceInputs":
        """The inputs called ``names``, in that order (KeyError names the unknown one)."""
        index = []
        for name in names:
            if name not in self.names:
                raise KeyError(name)
            index.append(self.names.index(name))
        return DisturbanceInputs(names=tuple(names), matrix=self.matrix[:, index],
                                 velocity=self.velocity[index, :])


@dataclass(frozen=True)
class MeanPowers:
    """Every primitive's mean power under one stationary disturbance (one frequency).

    Parameters
    ----------
    names : tuple of str, length P
        Primitive names (model order).
    kinds : tuple of Kind, length P
    power_W : ndarray, shape (P,)
        Mean power of each primitive [W] (sign convention of docs/concepts.md: positive into
        storage, dissipators, couplings; positive out of sources). Storage elements'
        are zero up to rounding in steady state.
    injected_W : float
        Mean power the disturbance injects [W].
    frequency_Hz : float
        The forcing frequency [Hz]; NaN for white noise.
    """

    names: tuple[str, ...]
    kinds: tuple[Kind, ...]
    power_W: np.ndarray
    injected_W: float
    frequency_Hz: float = math.nan

    def _kind_sum(self, kind: Kind) -> float:
        mask = np.array([k is kind for k in self.kinds], dtype=bool)
        return float(self.power_W[mask].sum()) if mask.any() else 0.0

    @property
    def dissipated_W(self) -> float:
        """Mean power into every dissipator [W]."""
        return self._kind_sum(Kind.DISSIPATOR)

    @property
    def supplied_W(self) -> float:
        """Mean power out of every source [W] (negative: the sources absorb)."""
        return self._kind_sum(Kind.SOURCE)

    @property
    def stored_W(self) -> float:
        """Mean power into storage [W] (zero in steady state, up to rounding)."""
        return self._kind_sum(Kind.STORAGE)

    @property
    def residual_W(self) -> float:
        """``injected - (dissipated - supplied)`` [W]: zero for an exact steady state."""
        return self.injected_W - (self.dissipated_W - self.supplied_W)

    @property
    def relative_residual(self) -> float:
        """``|residual| / |injected|`` [-] (``|residual|`` when nothing is injected)."""
        scale = abs(self.injected_W)
        return abs(self.residual_W) / scale if scale > 0 else abs(self.residual_W)

    @property
    def balance_scale_W(self) -> float:
        """The magnitude of the terms whose sum is the balance [W] (docs/concepts.md "Conventions",
        "Status"): ``|injected|`` plus every dissipator's and source's ``|mean power|``.
        A source can supply far more than is injected (the BPE op-amp feeds its output
        resistor); its rounding is relative to what it supplies."""
        mask = np.array([k in (Kind.DISSIPATOR, Kind.SOURCE) for k in self.kinds], dtype=bool)
        return abs(self.injected_W) + float(np.abs(self.power_W[mask]).sum())

    @property
    def residual_of_scale(self) -> float:
        """``|residual| / balance scale`` [-] (:attr:`balance_scale_W`): the figure the
        ``inexact`` status judges (0 when every term is zero)."""
        scale, residual = self.balance_scale_W, abs(self.residual_W)
        if scale > 0:
            return residual / scale
        return 0.0 if residual == 0 else math.inf

    @property
    def share_of_injected(self) -> np.ndarray:
        """Each primitive's mean power over the injected mean power [-], shape (P,)."""
        if self.injected_W == 0:
            return np.full(self.power_W.shape, math.nan)
        return self.power_W / self.injected_W


# --------------------------------------------------------------------- the loop's view
@dataclass(frozen=True)
class _LoopTerms:
    """A loop's matrices as the mean powers need them (all over the loop state ``z``)."""

    generator: np.ndarray  # F, (nz, nz)
    noise_input: np.ndarray  # G, (nz, d)
    velocity: np.ndarray  # C over z, (d, nz)
    powers: list[np.ndarray]  # L^T Q_i L, each (nz, nz)
    cross: list[np.ndarray | None]  # 2 A_s G for storage (nz, d), None otherwise
    names: tuple[str, ...]
    kinds: tuple[Kind, ...]


def _loop_terms(*, loop: Loop, inputs: DisturbanceInputs) -> _LoopTerms:
    model = loop.model
    n, m = model.n_states, model.n_inputs
    d = len(inputs.names)
    if inputs.matrix.shape != (n, d) or inputs.velocity.shape != (d, n):
        raise DisturbanceError(f"disturbance inputs of shape {inputs.matrix.shape} / {inputs.velocity.shape} "
                               f"do not fit a plant of {n} states")
    if loop.dynamics is not None:
        # z = [x; u; x_c] or [x; x_c]: the forces enter x only (a controller measures
        # the plant's state, not the forces).
        nz = loop.n_loop_states
        g, c = np.zeros((nz, d)), np.zeros((d, nz))
        g[:n], c[:, :n] = inputs.matrix, inputs.velocity
    elif loop.sampled:
        # z = [x; u]: the noise enters x only, the held input does not move.
        g = np.vstack([inputs.matrix, np.zeros((m, d))])
        c = np.hstack([inputs.velocity, np.zeros((d, m))])
    else:
        g, c = inputs.matrix, inputs.velocity
    lmap = loop.signal_map
    powers, cross = [], []
    for prim in model.primitives:
        powers.append(lmap.T @ prim.power @ lmap)
        if prim.kind is Kind.STORAGE and prim.storage is not None:
            # d/dt 1/2 z^T (L^T S L) z along z' = F z + G w: the w-term is z^T (L^T S L) G w.
            cross.append(symmetrize(lmap.T @ prim.storage @ lmap) @ g)
        else:
            cross.append(None)
    return _LoopTerms(generator=loop.generator, noise_input=g, velocity=c, powers=powers, cross=cross,
                      names=tuple(p.name for p in model.primitives),
                      kinds=tuple(p.kind for p in model.primitives))


# --------------------------------------------------------------------- Van Loan
def van_loan_integrals(*, a: np.ndarray, q: np.ndarray, t: float) -> tuple[np.ndarray, np.ndarray]:
    """``int_0^t e^{a s} q e^{a^T s} ds`` and ``int_0^t (t - s) e^{a s} q e^{a^T s} ds``.

    From one block exponential (Van Loan 1978, Theorem 1): with
    ``C = [[-a, I, 0], [0, -a, q], [0, 0, a^T]] t`` and ``exp(C) = [[F1, G1, H1],
    [0, F2, G2], [0, 0, F3]]``, the first integral is ``F3^T G2`` and the second
    (``int_0^t int_0^tau ... ds dtau``) ``F3^T H1``.

    Parameters
    ----------
    a : ndarray, shape (k, k)
        [1/s].
    q : ndarray, shape (k, k)
        Symmetric.
    t : float
        [s].

    Returns
    -------
    gram : ndarray, shape (k, k)
        [q units s].
    weighted : ndarray, shape (k, k)
        [q units s^2].
    """
    k = a.shape[0]
    block = np.zeros((3 * k, 3 * k))
    block[:k, :k] = -a
    block[:k, k:2 * k] = np.eye(k)
    block[k:2 * k, k:2 * k] = -a
    block[k:2 * k, 2 * k:] = q
    block[2 * k:, 2 * k:] = a.T
    big = expm_extended(block * t)
    f3 = big[2 * k:, 2 * k:]
    gram = f3.T @ big[k:2 * k, 2 * k:]
    weighted = f3.T @ big[:k, 2 * k:]
    return symmetrize(gram), symmetrize(weighted)


def _complex_gram(*, a: np.ndarray, q: np.ndarray, t: float) -> np.ndarray:
    """``int_0^t e^{a s} q e^{a^H s} ds`` (``q`` Hermitian), complex (Van Loan)."""
    k = a.shape[0]
    block = np.zeros((2 * k, 2 * k), dtype=complex)
    block[:k, :k] = -a
    block[:k, k:] = q
    block[k:, k:] = a.conj().T
    big = scipy.linalg.expm(block * t)
    gram = big[k:, k:].conj().T @ big[:k, k:]
    return 0.5 * (gram + gram.conj().T)


# --------------------------------------------------------------------- white noise
def _check_intensity(intensity: np.ndarray, d: int) -> np.ndarray:
    s0 = np.asarray(intensity, dtype=float)
    if s0.shape != (d, d):
        raise DisturbanceError(f"the spectral density matrix must be {d} x {d} (one row per input), "
                               f"got shape {s0.shape}")
    if not np.all(np.isfinite(s0)) or np.abs(s0 - s0.T).max() > 1e-12 * max(np.abs(s0).max(), 1e-300):
        raise DisturbanceError("the spectral density matrix must be finite and symmetric")
    if np.linalg.eigvalsh(symmetrize(s0)).min() < -1e-12 * max(np.abs(s0).max(), 1e-300):
        raise DisturbanceError("the spectral density matrix must be positive semi-definite "
                               "(a spectral density is never negative)")
    return symmetrize(s0)


def white_noise_mean_powers(*, loop: Loop, inputs: DisturbanceInputs, density: np.ndarray) -> MeanPowers:
    """Exact mean power of every primitive under stationary white-noise forces.

    Parameters
    ----------
    loop : Loop
        Asymptotically stable (continuous, or sampled with zero-order hold).
    inputs : DisturbanceInputs
        The ``d`` forces.
    density : ndarray, shape (d, d)
        Two-sided spectral density matrix ``S0`` over angular frequency [N^2 s/rad];
        ``E[w(t) w(t')^T] = 2 pi S0 delta(t - t')``.

    Returns
    -------
    MeanPowers
        ``frequency_Hz`` NaN.
    """
    return _white_noise(loop=loop, inputs=inputs, density=_check_intensity(density, len(inputs.names)))


def _white_noise(*, loop: Loop, inputs: DisturbanceInputs, density: np.ndarray) -> MeanPowers:
    """:func:`white_noise_mean_powers` of a density matrix taken as it is: every mean
    power is linear in it, so an indefinite one (a polarisation basis element) is used
    as well."""
    terms = _loop_terms(loop=loop, inputs=inputs)
    intensity = 2.0 * math.pi * np.asarray(density, dtype=float)
    g = terms.noise_input
    v = symmetrize(g @ intensity @ g.T)
    injected = 0.5 * float(np.trace(terms.velocity @ g @ intensity))
    if loop.sampled:
        power = _sampled_noise_powers(loop=loop, terms=terms, v=v)
    else:
        # F P + P F^T + V = 0 is the energy equation of F^T (pipeline.core.lyapunov).
        (cov,), _ = solve_continuous_energy(generator=terms.generator.T, powers=[v])
        power = np.array([float(np.sum(q * cov)) for q in terms.powers])
    for i, cross in enumerate(terms.cross):
        if cross is not None:
            # E[z^T (2 A_s G) w] = trace(2 A_s G E[w z^T]) = 1/2 trace(2 A_s G W G^T).
            power[i] += 0.5 * float(np.trace(cross @ intensity @ g.T))
    return MeanPowers(names=terms.names, kinds=terms.kinds, power_W=power, injected_W=injected)


def _sampled_noise_powers(*, loop: Loop, terms: _LoopTerms, v: np.ndarray) -> np.ndarray:
    """The period-averaged ``trace(Q_i P(t))`` of a sampled loop under white noise.

    Every primitive's average is ``trace(Q_i Y) / T`` with ``Y = int_0^T P(t) dt =
    int_0^T e^{Ft} P0 e^{F^T t} dt + int_0^T (T - s) e^{Fs} V e^{F^T s} ds`` (the same
    as ``trace(Gram_i P0) + trace(Z_i V)``, with two block exponentials for every
    primitive at once instead of one per primitive).
    """
    f, period = terms.generator, loop.period
    jmat, phi = loop.reset_matrix, loop.transition
    noise_cov, noise_weighted = van_loan_integrals(a=f, q=v, t=period)
    step = jmat @ phi
    (start,), _ = solve_discrete_energy(step=step.T, gramians=[symmetrize(jmat @ noise_cov @ jmat.T)])
    from_start, _ = van_loan_integrals(a=f, q=start, t=period)
    integral = from_start + noise_weighted
    return np.array([float(np.sum(q * integral)) for q in terms.powers]) / period


# --------------------------------------------------------------------- harmonic
def harmonic_mean_powers(*, loop: Loop, inputs: DisturbanceInputs, amplitude: np.ndarray,
                         frequencies_Hz: np.ndarray) -> list[MeanPowers]:
    """Exact mean power of every primitive under harmonic forces ``f cos(2 pi nu t)``.

    Parameters
    ----------
    loop : Loop
        Asymptotically stable.
    inputs : DisturbanceInputs
    amplitude : ndarray, shape (d,)
        ``f`` [N], the forces in phase.
    frequencies_Hz : ndarray, shape (K,)
        ``nu`` [Hz], each > 0.

    Returns
    -------
    list of MeanPowers
        One per frequency, in the given order.

    Raises
    ------
    DisturbanceError
        For a sampled loop forced at a multiple of its Nyquist frequency.
    """
    terms = _loop_terms(loop=loop, inputs=inputs)
    f = np.asarray(amplitude, dtype=float).ravel()
    force = terms.noise_input @ f
    out = []
    for nu in np.asarray(frequencies_Hz, dtype=float).ravel():
        omega = 2.0 * math.pi * nu
        if loop.sampled:
            power, injected = _sampled_harmonic(loop=loop, terms=terms, f=f, force=force, omega=omega)
        else:
            power, injected = _continuous_harmonic(terms=terms, f=f, force=force, omega=omega)
        out.append(MeanPowers(names=terms.names, kinds=terms.kinds, power_W=power, injected_W=injected,
                              frequency_Hz=float(nu)))
    return out


def _continuous_harmonic(*, terms: _LoopTerms, f: np.ndarray, force: np.ndarray,
                         omega: float) -> tuple[np.ndarray, float]:
    nz = terms.generator.shape[0]
    operator = 1j * omega * np.eye(nz) - terms.generator
    amp = scipy.linalg.solve(operator, force.astype(complex))
    # One refinement step with the residual in extended precision: the BPE loop's
    # generator spans 1 to 1.6e9 1/s, and the balance is checked to 1e-9.
    residual = (force.astype(np.clongdouble) - operator.astype(np.clongdouble) @ amp.astype(np.clongdouble))
    amp = amp + scipy.linalg.solve(operator, np.asarray(residual, dtype=complex))
    power = np.array([0.5 * float(np.real(amp.conj() @ q @ amp)) for q in terms.powers])
    for i, cross in enumerate(terms.cross):
        if cross is not None:
            # mean of Re(Z e^{j omega t})^T (2 A_s G) f cos(omega t).
            power[i] += 0.5 * float(np.real(amp) @ cross @ f)
    injected = 0.5 * float(f @ terms.velocity @ np.real(amp))
    return power, injected


def _sampled_harmonic(*, loop: Loop, terms: _LoopTerms, f: np.ndarray, force: np.ndarray,
                      omega: float) -> tuple[np.ndarray, float]:
    period = loop.period
    turns = omega * period / math.pi  # 2 omega T / 2 pi
    if abs(turns - round(turns)) <= NYQUIST_LOCK_RTOL * max(1.0, abs(turns)):
        raise DisturbanceError(
            f"harmonic frequency {omega / (2 * math.pi):g} Hz is a multiple of the sampled loop's Nyquist "
            f"frequency {1 / (2 * period):g} Hz: its mean power depends on its phase to the samples")
    nz = terms.generator.shape[0]
    aug = np.zeros((nz + 1, nz + 1), dtype=complex)
    aug[:nz, :nz] = terms.generator
    aug[:nz, nz] = force
    aug[nz, nz] = 1j * omega
    rot = np.exp(-1j * omega * period)
    jmat = loop.reset_matrix
    big = scipy.linalg.expm(aug * period)
    phi, drive = big[:nz, :nz], big[:nz, nz]
    # y(0) = e^{-j omega T} J (Phi y(0) + h): the reset at the end of the interval, in
    # the next interval's phase.
    y0 = np.linalg.solve(np.eye(nz) - rot * (jmat @ phi), rot * (jmat @ drive))
    w0 = np.concatenate([y0, [1.0]])
    # X = int_0^T w w^H dtau once; every mean power is Re trace(H X) / (2T).
    second = _complex_gram(a=aug, q=np.outer(w0, w0.conj()), t=period)

    def mean_of(h: np.ndarray) -> float:
        return float(np.real(np.sum(h * second.T))) / (2.0 * period)

    zero = np.zeros((nz + 1, nz + 1), dtype=complex)
    power = []
    for q, cross in zip(terms.powers, terms.cross):
        h = zero.copy()
        h[:nz, :nz] = q
        if cross is not None:
            # 1/2 Re(y^H (2 A_s G f) xi) is w^H herm(N) w with N[:nz, nz] = 2 A_s G f.
            h[:nz, nz] += 0.5 * (cross @ f)
            h[nz, :nz] += 0.5 * (cross @ f)
        power.append(mean_of(h))
    h = zero.copy()
    # Re(conj(xi) f^T C y) is w^H herm(N) w with N[nz, :nz] = f^T C.
    h[nz, :nz] += 0.5 * (f @ terms.velocity)
    h[:nz, nz] += 0.5 * (f @ terms.velocity)
    return np.array(power), mean_of(h)


# --------------------------------------------------------------------- grids
def frequency_grid(*, start_Hz: float, stop_Hz: float, count: int,
                   spacing: FrequencySpacing = FrequencySpacing.LOG) -> np.ndarray:
    """``count`` frequencies from ``start_Hz`` to ``stop_Hz``, both included [Hz].

    Raises
    ------
    DisturbanceError
        For a non-positive or unordered range or a count below 1.
    """
    if not (math.isfinite(start_Hz) and math.isfinite(stop_Hz) and 0 < start_Hz <= stop_Hz):
        raise DisturbanceError(f"disturbance.grid needs 0 < start_Hz <= stop_Hz, got {start_Hz} and {stop_Hz}")
    if count < 1 or (count == 1 and start_Hz != stop_Hz):
        raise DisturbanceError(f"disturbance.grid.count must be >= 2 for a range (1 for one frequency), got {count}")
    if FrequencySpacing(spacing) is FrequencySpacing.LOG:
        return np.geomspace(start_Hz, stop_Hz, count)
    return np.linspace(start_Hz, stop_Hz, count)


# --------------------------------------------------------------------- directions
@dataclass(frozen=True)
class ExtremeDirections:
    """The white-noise directions that make a primitive take the largest and smallest
    share of the injected mean power (:func:`extreme_disturbance_directions`).

    Parameters
    ----------
    primitive : str
    names : tuple of str, length d
        The disturbance inputs, the directions' component order.
    largest, smallest : ndarray, shape (d,)
        Unit directions ``w`` (intensity ``S0 = w w^T`` [N^2 s/rad]).
    largest_share, smallest_share : float
        The primitive's mean power over the injected mean power along each [-].
    power_matrix, injected_matrix : ndarray, shape (d, d)
        ``H`` and ``N`` with mean power ``trace(H S0)`` and injected power
        ``trace(N S0)`` [W per N^2 s/rad] for any density matrix ``S0``.
    """

    primitive: str
    names: tuple[str, ...]
    largest: np.ndarray
    smallest: np.ndarray
    largest_share: float
    smallest_share: float
    power_matrix: np.ndarray
    injected_matrix: np.ndarray


def extreme_disturbance_directions(*, loop: Loop, inputs: DisturbanceInputs,
                                   primitive: str | Kind) -> ExtremeDirections:
    """Which direction of white noise over several inputs sends the largest (and the
    smallest) share of its injected mean power into ``primitive``.

    The counterpart of the extreme initial conditions
    (:func:`pipeline.energy.allocation.extreme_initial_conditions`): every mean power is
    linear in the density matrix, ``trace(H S0)``, and so is the injected power,
    ``trace(N S0)``; over rank-one densities ``S0 = w w^T`` the share ``w^T H w /
    w^T N w`` is extreme at the generalized eigenvectors of ``H w = lambda N w``.

    Parameters
    ----------
    loop : Loop
        Asymptotically stable.
    inputs : DisturbanceInputs
        ``d`` forces whose injected-power matrix is positive definite (independent
        forces at distinct points).
    primitive : str or Kind
        A primitive's name, or a kind: the sum of that kind's primitives (``Kind.SOURCE``:
        every source's mean supply, the sign of docs/concepts.md).

    Returns
    -------
    ExtremeDirections
        Directions of unit length, sign fixed so that the largest component is positive.
    """
    d = len(inputs.names)
    prims = loop.model.primitives
    if isinstance(primitive, Kind):
        mask = np.array([p.kind is primitive for p in prims], dtype=float)
        label = primitive.value
    else:
        names = [p.name for p in prims]
        if primitive not in names:
            raise KeyError(primitive)
        mask = np.zeros(len(prims))
        mask[names.index(primitive)] = 1.0
        label = primitive
    h = np.zeros((d, d))
    n_mat = np.zeros((d, d))
    for i in range(d):
        for j in range(i, d):
            basis = np.zeros((d, d))
            basis[i, j] = basis[j, i] = 1.0 if i == j else 0.5
            # Polarisation: trace(H B) of the symmetric basis element gives H_ij.
            mean = _white_noise(loop=loop, inputs=inputs, density=basis)
            h[i, j] = h[j, i] = float(mask @ mean.power_W)
            n_mat[i, j] = n_mat[j, i] = mean.injected_W
    values, vectors = scipy.linalg.eigh(h, n_mat)

    def unit(vec: np.ndarray) -> np.ndarray:
        vec = vec / np.linalg.norm(vec)
        return vec if vec[np.argmax(np.abs(vec))] > 0 else -vec

    return ExtremeDirections(primitive=label, names=inputs.names, largest=unit(vectors[:, -1]),
                             smallest=unit(vectors[:, 0]), largest_share=float(values[-1]),
                             smallest_share=float(values[0]), power_matrix=h, injected_matrix=n_mat)

