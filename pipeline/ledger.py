"""The exact energy ledger: power and energy of every primitive from quadratic forms.

Every port power is ``P = s^T Q s`` and the loop is linear between samples
(:mod:`pipeline.simulate`), so in loop coordinates ``P = z^T Q_z z`` with
``Q_z = L^T Q L``. The energy through a port over one sample interval that starts at
``z_k`` is exactly

    E_k = z_k^T G z_k,   G = integral_0^T exp(F^T t) Q_z exp(F t) dt,

computed once per primitive, either from the Lyapunov equation ``F^T X + X F = -Q_z``
(``G = X - Phi^T X Phi``; used whenever the Sylvester operator is well conditioned,
which includes stiff loops) or, where that is singular (held inputs, undamped modes),
from Van Loan's block exponential of ``[[-F^T, Q_z], [0, F]]``. No quadrature is
involved, so the balance closes to rounding at any sample count. The thesis' Simpson's
rule is evaluated beside it for comparison.

Gross energies (supplied and absorbed separately) are split where the power changes
sign: for a port, where its effort or its flow does (:func:`find_crossings`,
:func:`split_factored`); for any other quadratic channel, on the power itself
(:func:`gross_energies`). The README's "How the ledger is exact" says why each is exact
and where a fixed sub-step can still miss a pair of crossings.
"""

from __future__ import annotations

import dataclasses
import functools
import logging
import math
from dataclasses import dataclass
from typing import Callable, NamedTuple

import numpy as np
import scipy.integrate
import scipy.linalg
import scipy.optimize

from pipeline.primitives import Kind, Primitive
from pipeline.simulate import Loop, Trajectory, balance_generator, expm_extended

log = logging.getLogger(__name__)


# --------------------------------------------------------------------------- kernels
class IntegratorError(ValueError):
    """No exact interval integrator exists for a loop at the requested sample period."""


def _lyapunov_separation(eigenvalues: np.ndarray) -> float:
    """``min |l_i + l_j|`` relative to the spectrum's size: 0 for a singular operator."""
    sums = eigenvalues[:, None] + eigenvalues[None, :]
    size = max(1.0, float(np.max(np.abs(eigenvalues))))
    return float(np.min(np.abs(sums))) / size


@dataclass(frozen=True)
class IntervalIntegrator:
    """Exact integrals of quadratic forms of ``z(t) = exp(F t) z0`` over ``[0, t]``.

    Built once per loop; :meth:`gramian` gives ``G(t)`` for any power matrix.

    Parameters
    ----------
    generator : ndarray, shape (nz, nz)
    period : float
        Default interval length [s].
    """

    generator: np.ndarray
    period: float
    scale: np.ndarray
    balanced: np.ndarray
    method: str
    modal: "_Modal | None" = None

    @classmethod
    def for_loop(cls, *, generator: np.ndarray, period: float,
                 balancing: tuple[np.ndarray, np.ndarray] | None = None) -> "IntervalIntegrator":
        """The integrator of ``z' = F z`` at the sample ``period`` [s]; ``balancing``:
        :func:`pipeline.simulate.balance_generator` of ``F``, when already at hand."""
        scale, balanced = balance_generator(generator) if balancing is None else balancing
        modal = _Modal.of(balanced)
        eig = modal.lam if modal is not None else np.linalg.eigvals(balanced)
        separation = _lyapunov_separation(eig)
        # Van Loan's block exponential holds exp(+|Re l| T) beside exp(-|Re l| T): its
        # rounding grows like exp(2 |Re l| T) eps, so it is used only up to |Re l| T = 5
        # (about 2e-12 relative).
        van_loan_safe = float(np.max(np.abs(eig.real), initial=0.0)) * period <= 5.0
        if separation > 1e-7:
            method = "lyapunov"
        elif van_loan_safe:
            method = "van_loan"
        elif separation > 1e-12:
            # Stiff with a small but regular separation (the BPE loop: poles near -1 and
            # -1.6e9): the balanced, refined Lyapunov route is the accurate one.
            method = "lyapunov"
        elif modal is not None:
            # Singular Lyapunov operator (a held input) and too long a period for Van
            # Loan: the eigendecomposition integrates each pair of modes in closed form.
            method = "modal"
        else:
            raise IntegratorError(
                f"no exact integrator for this loop at a sample period of {period:g} s: its "
                "generator is defective with a singular Lyapunov operator and decays too fast "
                "within one period for Van Loan's method; use more samples (a shorter period)"
            )
        return cls(generator=generator, period=period, scale=scale, balanced=balanced, method=method,
                   modal=modal)

    def lyapunov_solution(self, power: np.ndarray) -> np.ndarray:
        """``X`` with ``F^T X + X F = -Q`` (only for the ``lyapunov`` method; read-only)."""
        return self._lyapunov_solutions([power])[0]

    def _lyapunov_solutions(self, powers: list[np.ndarray]) -> list[np.ndarray]:
        # Balanced, then refined with an extended-precision residual
        # (pipeline.allocation, memoised there): a stiff loop's plain float64 solution
        # costs the ledger two to three digits. Kept here too, read-only: a run asks for
        # the same solutions three times (Gramians, totals, cut integrals).
        from pipeline.allocation import solve_continuous_energy

        cache = self.__dict__.setdefault("_solutions", {})
        keys = [q.tobytes() for q in powers]
        missing = [q for q, key in zip(powers, keys) if key not in cache]
        if missing:
            for key, x in zip([q.tobytes() for q in missing],
                              solve_continuous_energy(generator=self.generator, powers=missing,
                                                      balancing=(self.scale, self.balanced))[0]):
                x.setflags(write=False)
                cache[key] = x
        return [cache[key] for key in keys]

    def gramians(self, powers: list[np.ndarray], *, t: float | None = None) -> list[np.ndarray]:
        """``G(t) = int_0^t exp(F^T s) Q exp(F s) ds`` for each power matrix, shape (nz, nz).

        Those of a whole sample period are kept: the ledger and the allocation both need
        them.
        """
        if t is None:
            cache = self.__dict__.setdefault("_period_gramians", {})
            missing = [p for p in powers if p.tobytes() not in cache]
            if missing:
                for p, g in zip(missing, self._gramians(missing, t=self.period)):
                    cache[p.tobytes()] = g
            return [cache[p.tobytes()] for p in powers]
        return self._gramians(powers, t=t)

    def _gramians(self, powers: list[np.ndarray], *, t: float) -> list[np.ndarray]:
        # The same matrix the run was propagated with (the interval energies telescope
        # along that recursion).
        if not powers:
            return []
        phib = self.transition_at(t) * self.scale[None, :] / self.scale[:, None]
        outer = self.scale[:, None] * self.scale[None, :]
        if self.method == "lyapunov":
            xb = np.array(self._lyapunov_solutions(powers)) * outer
            gb = xb - phib.T @ xb @ phib
        elif self.method == "modal":
            gb = np.stack([self._modal_gramian(power * outer, t) for power in powers])
        else:
            gb = np.stack(self._van_loan_blocks(powers, t=t))
        gb = 0.5 * (gb + gb.transpose(0, 2, 1)) / outer
        return list(gb)

    def _van_loan_blocks(self, powers: list[np.ndarray], *, t: float) -> list[np.ndarray]:
        """Balanced Gramians by Van Loan's method, every power matrix in one exponential.

        ``exp([[-F^T, Q_1 .. Q_P], [0, I (x) F]] t)`` holds ``int exp(-F^T (t - s)) Q_p
        exp(F s) ds`` in its first block row (the lower part is block diagonal, so the
        columns do not mix); times ``exp(F t)^T`` that is each Gramian. float64
        suffices: a Gramian's rounding does not compound over the run the way the
        transition matrix's does.
        """
        nz, n_p = self.generator.shape[0], len(powers)
        outer = self.scale[:, None] * self.scale[None, :]
        block = np.zeros((nz * (n_p + 1), nz * (n_p + 1)))
        block[:nz, :nz] = -self.balanced.T
        for p, power in enumerate(powers):
            lo = nz * (p + 1)
            block[:nz, lo:lo + nz] = power * outer
            block[lo:lo + nz, lo:lo + nz] = self.balanced
        exp = scipy.linalg.expm(block * t)
        return [exp[nz * (p + 1):nz * (p + 2), nz * (p + 1):nz * (p + 2)].T @ exp[:nz, nz * (p + 1):nz * (p + 2)]
                for p in range(n_p)]

    def _modal_gramian(self, qb: np.ndarray, t: float) -> np.ndarray:
        # G = V^-T [ (V^T Q V)_ij phi1(l_i + l_j, t) ] V^-1, real for real Q.
        m = self.modal
        core = (m.vec.T @ qb @ m.vec) * m.phi1(m.lam[:, None] + m.lam[None, :], t)
        return np.real(m.inv.T @ core @ m.inv)

    def modal_gramians(self, powers: list[np.ndarray], *, t: float | None = None) -> list[np.ndarray]:
        """The Gramians of :meth:`gramians` from the eigendecomposition (needs ``modal``)."""
        t = self.period if t is None else t
        m = self.modal
        outer = self.scale[:, None] * self.scale[None, :]
        # Every primitive at once: G = V^-T [ (V^T Q V)_ij phi1(l_i + l_j, t) ] V^-1.
        core = (m.vec.T @ (np.stack(powers) * outer) @ m.vec) * m.phi1(m.lam[:, None] + m.lam[None, :], t)
        gb = np.real(m.inv.T @ core @ m.inv)
        gb = 0.5 * (gb + gb.transpose(0, 2, 1)) / outer
        return list(gb)

    @functools.cached_property
    def half_modes(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """``(modes, weight, to_modes)``: :attr:`_Modal.real_half` (each conjugate pair
        once) and the map from loop states to those modes' coordinates,
        ``w = z @ to_modes``, shape (nz, M) (needs ``modal``)."""
        modes, weight = self.modal.real_half
        return modes, weight, (self.modal.inv[modes] / self.scale[None, :]).T

    def transition_at(self, t: float) -> np.ndarray:
        """``exp(F t)`` in extended precision (:func:`pipeline.simulate.expm_extended`),
        shape (nz, nz); kept per ``t``."""
        cache = self.__dict__.setdefault("_transitions", {})
        if t not in cache:
            cache[t] = expm_extended(self.balanced * t) * self.scale[:, None] / self.scale[None, :]
        return cache[t]

    def seed_transition(self, *, t: float, transition: np.ndarray) -> None:
        """Give :meth:`transition_at` a matrix already computed the same way (a loop's
        ``Phi``), so it is neither recomputed nor different by a rounding."""
        self.__dict__.setdefault("_transitions", {})[t] = transition

    def state_at(self, z0: np.ndarray, t: float) -> np.ndarray:
        """``exp(F t) z0`` (float64: root-finding evaluates it many times, and its
        rounding does not compound the way the run's transition matrix's does)."""
        zb = scipy.linalg.expm(self.balanced * t) @ (z0 / self.scale)
        return zb * self.scale

    def integral_map(self, *, t: float | None = None) -> np.ndarray:
        """``Psi(t) = int_0^t exp(F s) ds``, shape (nz, nz): ``int z dt = Psi z0``."""
        if t is None:
            cache = self.__dict__
            if "_period_integral_map" not in cache:
                cache["_period_integral_map"] = self.integral_map(t=self.period)
            return cache["_period_integral_map"]
        if self.modal is not None:
            # V diag(phi1(lam, t)) V^-1: exact to the eigenvectors' conditioning, and no
            # exponential of a doubled block.
            m = self.modal
            psib = np.real((m.vec * m.phi1(m.lam, t)[None, :]) @ m.inv)
        else:
            nz = self.generator.shape[0]
            block = np.zeros((2 * nz, 2 * nz))
            block[:nz, :nz] = self.balanced
            block[:nz, nz:] = np.eye(nz)
            psib = scipy.linalg.expm(block * t)[:nz, nz:]
        return psib * self.scale[:, None] / self.scale[None, :]


@dataclass(frozen=True)
class _Modal:
    """Eigendecomposition ``Fb = V diag(lam) V^-1`` of the balanced generator.

    With it, a channel at any time inside an interval, and its integral from the
    interval's start, cost O(n) (linear) or O(n^2) (quadratic) per state, vectorised
    over many states: root-finding at thousands of sign changes needs no matrix
    exponential per evaluation. Only used when ``V`` is well conditioned (not for
    defective or nearly defective generators, such as a critically damped mode).
    """

    lam: np.ndarray
    vec: np.ndarray
    inv: np.ndarray

    @classmethod
    def of(cls, balanced: np.ndarray) -> "_Modal | None":
        lam, vec = np.linalg.eig(balanced)
        if not np.all(np.isfinite(vec)):
            return None
        try:
            inv = np.linalg.inv(vec)
        except np.linalg.LinAlgError:
            return None
        # The 1-norm condition number (an SVD would cost more than the rest of a small
        # loop's set-up).
        if np.abs(vec).sum(axis=0).max() * np.abs(inv).sum(axis=0).max() > 1e6:
            return None
        return cls(lam=lam, vec=vec, inv=inv)

    def coordinates(self, zb: np.ndarray) -> np.ndarray:
        """Modal coordinates ``w = V^-1 zb`` of balanced states, shape (..., n)."""
        return zb @ self.inv.T

    @functools.cached_property
    def real_half(self) -> tuple[np.ndarray, np.ndarray]:
        """``(modes, weight)`` with ``Re(sum_i c_i) = Re(sum_modes weight c_i)`` for any
        real signal ``c_i`` of the modes: each complex-conjugate pair once (weight 2),
        real modes with weight 1; every mode, weight 1, when the spectrum is not made
        of exact conjugate pairs."""
        upper, lower = self.lam.imag > 0, self.lam.imag < 0
        paired = np.array_equal(np.sort_complex(self.lam[upper]), np.sort_complex(np.conj(self.lam[lower])))
        if not paired:
            return np.arange(self.lam.size), np.ones(self.lam.size)
        modes = np.flatnonzero(~lower)
        return modes, np.where(upper[modes], 2.0, 1.0)

    @staticmethod
    def phi1(mu: np.ndarray, t: np.ndarray) -> np.ndarray:
        """``(exp(mu t) - 1) / mu``, continuous at ``mu = 0`` (where it is ``t``)."""
        mt = mu * t
        small = np.abs(mt) < 1e-8
        safe = np.where(small, 1.0, mu)
        return np.where(small, t * (1 + mt / 2), np.expm1(mt) / safe)


def quadratic_form(zs: np.ndarray, matrix: np.ndarray) -> np.ndarray:
    """``z^T M z`` for every state in ``zs`` (shape (..., n)), through one matrix product."""
    flat = np.ascontiguousarray(zs).reshape(-1, zs.shape[-1])
    return np.einsum("ij,ij->i", flat @ matrix, flat).reshape(zs.shape[:-1])


@functools.lru_cache(maxsize=64)
def _pair_indices(n: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """``(i, j, weight)`` over ``i <= j``: the off-diagonal pairs count twice."""
    rows_i, rows_j = np.triu_indices(n)
    weights = np.where(rows_i == rows_j, 1.0, 2.0)
    for a in (rows_i, rows_j, weights):
        a.setflags(write=False)
    return rows_i, rows_j, weights


def pair_coefficients(matrices: np.ndarray) -> np.ndarray:
    """Coefficients of ``z_i z_j`` (i <= j) in ``z^T M_p z``: shape (P, n(n+1)/2), for
    :func:`quadratic_forms` (a caller that evaluates the same matrices often keeps them)."""
    rows_i, rows_j, weights = _pair_indices(matrices.shape[-1])
    return np.ascontiguousarray(matrices[:, rows_i, rows_j] * weights[None, :])


def quadratic_forms(zs: np.ndarray, matrices: np.ndarray | None = None, *,
                    coefficients: np.ndarray | None = None) -> np.ndarray:
    """``z_k^T M_p z_k`` for states (K, n) and symmetric matrices (P, n, n): shape (K, P).

    Through the products ``z_i z_j`` (i <= j) once per state, then one (P, n(n+1)/2) x
    (n(n+1)/2, K) product for every matrix at once: half the multiplications of
    ``z^T (M z)`` and a single BLAS call, in row chunks so the intermediate stays small
    for long runs. The result is column-major (each matrix's values contiguous, the
    layout of the ledger's per-channel columns); ``coefficients`` from
    :func:`pair_coefficients` may stand in for ``matrices``.
    """
    k, n = zs.shape
    flat = pair_coefficients(matrices) if coefficients is None else coefficients
    p = flat.shape[0]
    out = np.empty((p, k))
    if p == 0 or k == 0:
        return out.T
    rows_i = _pair_indices(n)[0]
    # About 4 MiB of pair products per chunk: few enough calls for a 6000-sample run to
    # be one chunk, and bounded for long runs.
    chunk = max(1, 2**19 // rows_i.size)
    pairs = np.empty((rows_i.size, min(chunk, k)))
    for lo in range(0, k, chunk):
        hi = min(lo + chunk, k)
        # State-major rows make each product z_i * z_{i..n} one contiguous operation.
        part = np.ascontiguousarray(zs[lo:hi].T)
        col = 0
        for i in range(n):
            np.multiply(part[i], part[i:], out=pairs[col:col + n - i, : hi - lo])
            col += n - i
        np.matmul(flat, pairs[:, : hi - lo], out=out[:, lo:hi])
    return out.T


def _bisect(f: Callable[[np.ndarray], np.ndarray], lo: np.ndarray, hi: np.ndarray, *, rtol: float = 1e-14) -> np.ndarray:
    """Roots of ``f`` in many brackets ``[lo, hi]`` (``f(lo) f(hi) < 0``) at once.

    The Illinois variant of regula falsi: superlinear for the smooth channels here
    (about ten evaluations instead of bisection's 47), and it never leaves its bracket.
    """
    f_lo, f_hi = f(lo), f(hi)
    width = hi - lo
    side = np.zeros(lo.shape, dtype=np.int8)
    x = 0.5 * (lo + hi)
    for _ in range(100):
        denom = f_hi - f_lo
        x = np.where(denom != 0, hi - f_hi * (hi - lo) / np.where(denom != 0, denom, 1.0), 0.5 * (lo + hi))
        x = np.clip(x, lo, hi)
        f_x = f(x)
        left = np.sign(f_x) == np.sign(f_lo)
        # Move the bracket end on the root's side; halve the stale end's value when the
        # same end is kept twice (Illinois), which restores superlinear convergence.
        lo = np.where(left, x, lo)
        f_lo = np.where(left, f_x, np.where(side == -1, 0.5 * f_lo, f_lo))
        hi = np.where(left, hi, x)
        f_hi = np.where(left, np.where(side == 1, 0.5 * f_hi, f_hi), f_x)
        side = np.where(left, 1, -1).astype(np.int8)
        if np.all((hi - lo <= rtol * width) | (f_x == 0)):
            break
    return x


def simpson_cumulative(power: np.ndarray, period: float) -> np.ndarray:
    """Cumulative Simpson's 1/3 rule of sampled power, as the thesis' ``integral.m``.

    Parameters
    ----------
    power : ndarray, shape (N, ...)
        Power at equally spaced samples [W].
    period : float
        Sample spacing [s].

    Returns
    -------
    ndarray, shape (N, ...)
        Energy from ``t = 0`` [J]. At even sample indices (0, 2, 4, ...) it is the
        composite Simpson rule; at odd indices, the rule of
        :func:`scipy.integrate.cumulative_simpson` (each interval from the parabola
        through it and a neighbour; the thesis' script leaves those points unusable,
        "ignore every other point"). The same arithmetic as scipy's, along axis 0 and
        without its copies.
    """
    n = power.shape[0]
    if n < 3:
        return scipy.integrate.cumulative_trapezoid(power, dx=period, axis=0, initial=0.0)
    d = period / 3
    pieces = np.empty((n,) + power.shape[1:])
    pieces[0] = 0.0
    # Interval [x_i, x_i+1] for even i from the parabola through x_i..x_i+2, for odd i
    # from the one through x_i-1..x_i+1; the last interval always from the latter.
    # Scaling by 5/4 is 5 then /4 to the bit (powers of two commute with rounding), so
    # each piece is scipy's d * ((5 f1 / 4 + 2 f2) - f3 / 4), computed in place.
    f1, f2, f3 = power[0:-2:2], power[1:-1:2], power[2::2]
    for out, near, far in ((pieces[1:-1:2], f1, f3), (pieces[2::2], f3, f1)):
        np.multiply(near, 1.25, out=out)
        out += 2.0 * f2
        out -= 0.25 * far
        out *= d
    if n % 2 == 0:
        pieces[-1] = d * (5 * power[-1] / 4 + 2 * power[-2] - power[-3] / 4)
    np.cumsum(pieces, axis=0, out=pieces)
    return pieces


# --------------------------------------------------------------------------- results
@dataclass(frozen=True)
class ChannelInfo:
    """Label of a ledger channel that is not a quadratic-form primitive.

    Same ``name``/``kind``/``domain`` attributes as :class:`~pipeline.primitives.Primitive`
    (the ledger only needs those), for channels such as the constant-source op-amp
    model whose power has a ``|i|`` term.
    """

    name: str
    kind: Kind
    domain: str
    description: str = ""


@dataclass(frozen=True)
class Ledger:
    """Per-primitive power and energy of one run at every sample.

    Parameters
    ----------
    time_s : ndarray, shape (N,)
    primitives : tuple of Primitive
    power_W : ndarray, shape (N, P)
        Power of each primitive at each sample (sign convention of the README) [W].
    energy_J : ndarray, shape (N, P)
        Exact energy into each primitive (out of each source) since ``t = 0`` [J].
    stored_J : ndarray, shape (N, S)
        Stored energy of each storage primitive [J], in the order of
        :attr:`storage_names`.
    residual_J : ndarray, shape (N,)
        ``(W(t) - W(0)) + E_dissipated - E_supplied``: zero for an exact ledger [J].
    total_J : ndarray or None, shape (P,)
        Exact energy over the whole transient (``t -> infinity``) for a stable linear
        loop, else None [J].
    gross_supplied_J, gross_absorbed_J : ndarray, shape (P,)
        For sources and couplings: energy integrated over the times the power is
        positive, and minus that over the times it is negative (both >= 0) [J]; NaN-free
        zeros for the other kinds.
    sign_changes : ndarray of int, shape (P,)
        Number of sign changes of the power found (sources and couplings).
    integrator : str
        ``lyapunov``, ``van_loan`` or ``modal``.
    crossings : SignalCrossings or None
        Where the port signals change sign (kept for other channels of the same run,
        such as the constant-source op-amp model's ``|i|``; not stored).
    """

    time_s: np.ndarray
    primitives: tuple[Primitive, ...]
    power_W: np.ndarray
    energy_J: np.ndarray
    stored_J: np.ndarray
    residual_J: np.ndarray
    total_J: np.ndarray | None
    gross_supplied_J: np.ndarray
    gross_absorbed_J: np.ndarray
    sign_changes: np.ndarray
    integrator: str
    crossings: "SignalCrossings | None" = dataclasses.field(default=None, repr=False, compare=False)

    @functools.cached_property
    def energy_simpson_J(self) -> np.ndarray:
        """Energy of each channel by the thesis' Simpson's rule on the sampled power,
        shape (N, P) [J]: the comparison figure, computed when first asked for (the
        exact ledger does not need it)."""
        period = float(self.time_s[1] - self.time_s[0]) if self.time_s.size > 1 else 0.0
        return simpson_cumulative(self.power_W, period)

    @property
    def names(self) -> tuple[str, ...]:
        return tuple(p.name for p in self.primitives)

    @property
    def storage_names(self) -> tuple[str, ...]:
        return tuple(p.name for p in self.primitives if p.kind is Kind.STORAGE)

    @property
    def initial_energy_J(self) -> float:
        return float(self.stored_J[0].sum())

    @property
    def max_relative_residual(self) -> float:
        """``max |residual| / initial energy`` over the run [-]."""
        w0 = self.initial_energy_J
        return float(np.max(np.abs(self.residual_J)) / w0) if w0 > 0 else 0.0

    def index(self, name: str) -> int:
        return self.names.index(name)

    def append_channels(
        self,
        *,
        infos: list[ChannelInfo],
        power_W: np.ndarray,
        energy_J: np.ndarray,
        gross_supplied_J: np.ndarray,
        gross_absorbed_J: np.ndarray,
        sign_changes: np.ndarray,
    ) -> "Ledger":
        """A ledger with extra channels (shape (N, C) arrays) that are not in the balance.

        The channels must not be storage, dissipator or source kinds: the residual is
        the balance of the quadratic-form primitives and stays as it is. Their
        whole-transient total is unknown (NaN in memory, null in the store).
        """
        if any(info.kind.balance_sign for info in infos):
            raise ValueError("appended channels must be couplings or aggregates")
        total = None
        if self.total_J is not None:
            total = np.concatenate([self.total_J, np.full(len(infos), np.nan)])
        return dataclasses.replace(
            self,
            primitives=(*self.primitives, *infos),
            # Column-major like the ledger's own arrays (one contiguous block per channel).
            power_W=np.concatenate([self.power_W.T, np.asarray(power_W).T]).T,
            energy_J=np.concatenate([self.energy_J.T, np.asarray(energy_J).T]).T,
            total_J=total,
            gross_supplied_J=np.concatenate([self.gross_supplied_J, gross_supplied_J]),
            gross_absorbed_J=np.concatenate([self.gross_absorbed_J, gross_absorbed_J]),
            sign_changes=np.concatenate([self.sign_changes, sign_changes]),
        )


def energy_settling_time(*, stored_J: np.ndarray, period: float, fraction: float = 0.01) -> float | None:
    """Energy settling time as ENERGY1A.M defines it.

    ENERGY1A.M keeps ``h``, the (1-based) index of the last sample whose stored energy
    is still at least ``fraction`` of the initial energy, and reports ``T * h``: the
    time of the first sample after it.

    Parameters
    ----------
    stored_J : ndarray, shape (N,)
        Total stored energy at each sample [J].
    period : float
        Sample period [s].
    fraction : float
        Threshold as a fraction of the initial energy (0.01: the 1 % settling time).

    Returns
    -------
    float or None
        Settling time [s]; None when the energy has not settled within the horizon.
    """
    above = np.nonzero(stored_J >= fraction * stored_J[0])[0]
    last = int(above[-1]) if above.size else 0
    if last >= stored_J.size - 1:
        return None
    return period * (last + 1)


def _subdivisions(integrator: IntervalIntegrator, *, points_per_period: int) -> int:
    """Sub-steps per interval so that the fastest oscillation that survives an interval
    is sampled ``points_per_period`` times per period: a channel can then change sign
    twice inside one sample interval and still be seen."""
    eig = integrator.modal.lam if integrator.modal is not None else np.linalg.eigvals(integrator.balanced)
    alive = np.abs(eig.real) * integrator.period < 50.0
    omega = float(np.max(np.abs(eig.imag[alive]), initial=0.0))
    return max(1, int(np.ceil(points_per_period * omega * integrator.period / (2 * np.pi))))


class SubGrid:
    """States at the sub-steps of every sample interval, in chunks of intervals.

    Shared by all the channels of one run whose sign changes are searched. A run's grid
    is kept in memory when small (the usual case) and recomputed chunk by chunk for long
    runs, so memory stays bounded.
    """

    #: Intervals per chunk, and the largest grid [bytes] kept between channels.
    CHUNK = 50_000
    KEEP_BYTES = 64 * 2**20

    def __init__(self, *, integrator: IntervalIntegrator, trajectory: Trajectory, points_per_period: int = 16):
        self.m = _subdivisions(integrator, points_per_period=points_per_period)
        self.h = integrator.period / self.m
        # float64: the sub-steps only bracket crossings (the exact end state is put back).
        self._step = scipy.linalg.expm(integrator.balanced * self.h) * integrator.scale[:, None] / integrator.scale[None, :]
        self._z, self._z_end = trajectory.z[:-1], trajectory.z_end[:-1]
        size = self._z.shape[0] * (self.m + 1) * self._z.shape[1] * 8
        self._kept: list | None = [] if size <= self.KEEP_BYTES else None

    def _build(self, lo: int, hi: int) -> np.ndarray:
        # Sub-step-major while stepping (each product on a contiguous block), then
        # interval-major for the consumers.
        sub = np.empty((self.m + 1, hi - lo, self._z.shape[1]))
        sub[0] = self._z[lo:hi]
        for j in range(self.m):
            np.matmul(sub[j], self._step.T, out=sub[j + 1])
        sub[self.m] = self._z_end[lo:hi]  # the exact end state (avoids drift of the sub-steps)
        return np.ascontiguousarray(sub.transpose(1, 0, 2))

    def chunks(self):
        """Yield ``(lo, hi, states)``; states shape (hi - lo, m + 1, nz)."""
        if self._kept:
            yield from self._kept
            return
        n_int = self._z.shape[0]
        for lo in range(0, n_int, self.CHUNK):
            hi = min(lo + self.CHUNK, n_int)
            item = (lo, hi, self._build(lo, hi))
            if self._kept is not None:
                self._kept.append(item)
            yield item


def split_by_sign(
    *,
    integrator: IntervalIntegrator,
    trajectory: Trajectory,
    value: Callable[[np.ndarray], np.ndarray],
    integral: Callable[[np.ndarray, float], np.ndarray],
    points_per_period: int,
    modal_value: Callable[[np.ndarray, np.ndarray], np.ndarray] | None = None,
    modal_integral: Callable[[np.ndarray, np.ndarray], np.ndarray] | None = None,
    grid: "SubGrid | None" = None,
) -> tuple[np.ndarray, np.ndarray, int]:
    """Integrate a channel's positive and negative parts exactly, interval by interval.

    Each sample interval is cut into sub-steps fine enough for its fastest surviving
    oscillation (:func:`_subdivisions`); in a sub-step whose end values differ in sign
    the crossing is found by root-finding on the exact channel ``value(exp(F t) z)`` and
    the sub-step's exact integral is split there.

    Parameters
    ----------
    integrator : IntervalIntegrator
    trajectory : Trajectory
    value : callable
        ``value(zs)``: the channel at states ``zs`` (shape (..., nz)) -> shape (...).
    integral : callable
        ``integral(zs, t)``: the channel's exact integral over ``[0, t]`` from each state.
    points_per_period : int
        Sub-steps per period of the fastest oscillation (linear channels need fewer than
        quadratic ones, whose frequencies double).
    modal_value, modal_integral : callable, optional
        Vectorised ``(zs, t) -> channel at time t`` and ``-> integral over [0, t]`` for
        states ``zs`` (shape (K, nz)) and times ``t`` (shape (K,)), from the generator's
        eigendecomposition; when given, every crossing is located at once.
    grid : SubGrid, optional
        Sub-step states shared by every channel of a run (built here when not given).

    Returns
    -------
    positive, negative : ndarray, shape (N - 1,)
        Integral of the channel where it is positive, and of minus it where negative
        (both >= 0), per interval.
    sign_changes : int
        Sign changes found inside intervals and at sample instants (a held input can
        flip a channel's sign there).
    """
    grid = grid if grid is not None else SubGrid(integrator=integrator, trajectory=trajectory,
                                                points_per_period=points_per_period)
    m, h = grid.m, grid.h
    z, z_end = trajectory.z[:-1], trajectory.z_end[:-1]
    n_int = z.shape[0]
    positive = np.zeros(n_int)
    negative = np.zeros(n_int)
    changes = 0
    scale = max(float(np.max(np.abs(value(trajectory.z)), initial=0.0)), 1e-300)
    tiny = 1e-13 * scale

    def signs(v: np.ndarray) -> np.ndarray:
        return np.where(np.abs(v) <= tiny, 0.0, np.sign(v))

    for lo, hi, sub in grid.chunks():
        vals = signs(value(sub))
        pieces = integral(sub[:, :m], h)
        ks, js = np.nonzero(vals[:, :-1] * vals[:, 1:] < 0)
        split_first = np.zeros_like(pieces)
        if ks.size and modal_value is not None:
            starts = sub[ks, js]
            t_star = _bisect(lambda t: modal_value(starts, t), np.zeros(ks.size), np.full(ks.size, h))
            split_first[ks, js] = modal_integral(starts, t_star)
        else:
            for k, j in zip(ks, js):
                zk = sub[k, j]
                t_star = scipy.optimize.brentq(lambda t, zk=zk: float(value(integrator.state_at(zk, t))),
                                               0.0, h, xtol=1e-14 * h)
                split_first[k, j] = float(integral(zk[None, :], t_star)[0])
        crossed = np.zeros(pieces.shape, dtype=bool)
        crossed[ks, js] = True
        second = pieces - split_first
        pos = np.where(~crossed, np.clip(pieces, 0, None), np.clip(split_first, 0, None) + np.clip(second, 0, None))
        neg = np.where(~crossed, np.clip(-pieces, 0, None), np.clip(-split_first, 0, None) + np.clip(-second, 0, None))
        positive[lo:hi] = pos.sum(axis=1)
        negative[lo:hi] = neg.sum(axis=1)
        changes += int(ks.size)
    start = signs(value(z))
    end = signs(value(z_end))
    changes += int(np.count_nonzero(end[:-1] * start[1:] < 0))
    return positive, negative, changes


def _cut_segments(key: np.ndarray, at: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Pieces of cut intervals: for cuts sorted by ``key`` (one key per channel and
    interval) and then by time, ``at`` the integral from the interval's start to each
    cut, returns each piece up to a cut (``at`` minus the previous cut's in the same
    interval) and a mask of each interval's last cut (its tail runs to the interval's
    end)."""
    new_key = key[1:] != key[:-1]
    first = np.concatenate(([True], new_key))
    last = np.concatenate((new_key, [True]))
    return at - np.where(first, 0.0, np.concatenate(([0.0], at[:-1]))), last


def _order_by_key_then_time(key: np.ndarray, t: np.ndarray) -> np.ndarray:
    """``np.lexsort((t, key))`` for keys that are mostly distinct (one per channel and
    interval; the cuts of a run): a stable sort on the integer keys, then the few runs
    of equal keys by time. numpy's stable sort of a thousand unordered times costs
    about thirty times the integer sort of nearly sorted keys."""
    order = np.argsort(key, kind="stable")
    sorted_key = key[order]
    tied = np.flatnonzero(sorted_key[1:] == sorted_key[:-1])
    if tied.size:
        members = np.zeros(order.size, dtype=bool)
        members[tied] = members[tied + 1] = True
        at = np.flatnonzero(members)  # whole runs of equal keys, in key order
        sub = order[at]
        order[at] = sub[np.lexsort((t[sub], key[sub]))]
    return order


def integrate_abs_linear(
    *, integrator: IntervalIntegrator, row: np.ndarray, trajectory: Trajectory, grid: SubGrid | None = None,
    resets: bool = True, crossings: "SignalCrossings | None" = None,
) -> tuple[np.ndarray, int]:
    """Exact ``int_0^t |c^T z| dt`` at every sample (see :func:`split_factored`).

    Parameters
    ----------
    integrator : IntervalIntegrator
    row : ndarray, shape (nz,)
        ``c`` (for example an op-amp output current row [A per state unit]).
    trajectory : Trajectory
    grid : SubGrid, optional
        Sub-step states, for a loop without a usable eigendecomposition.
    resets : bool
        The state jumps at sample instants (see :func:`split_factored`).
    crossings : SignalCrossings, optional
        The run's crossings (:attr:`Ledger.crossings`): reused when ``c`` is among them.

    Returns
    -------
    cumulative : ndarray, shape (N,)
        ``int_0^{t_k} |c^T z| dt`` [signal unit x s].
    sign_changes : int
    """
    per_interval = trajectory.z[:-1] @ (row @ integrator.integral_map())
    modal = integrator.modal
    if modal is not None:
        modes, weight, to_modes = integrator.half_modes  # each conjugate pair once (the signal is real)
        cv = ((row * integrator.scale) @ modal.vec)[modes] * weight  # c^T in modal coordinates

        def integral_from_start(zk, t):
            return np.real((modal.phi1(modal.lam[None, modes], t[:, None]) * (zk @ to_modes)) @ cv)

        def integral_at(_channel, root, zk, t):
            return integral_from_start(zk, t)[root]

        signal = None if crossings is None or resets else crossings.index_of(row)
        if signal is not None:
            # The run's crossings of this signal, in time order (find_crossings keeps
            # each signal's in order): cut each crossed interval at its roots directly.
            pick = np.flatnonzero(crossings.signal == signal)
            k = crossings.interval[pick]
            at = integral_from_start(trajectory.z[k], crossings.offset_s[pick])
            pieces, last = _cut_segments(k, at)
            absolute = np.abs(per_interval)
            k_last = k[last]
            absolute[k_last] = (np.bincount(k, weights=np.abs(pieces), minlength=per_interval.size)[k_last]
                                + np.abs(per_interval[k_last] - at[last]))
            cumulative = np.zeros(per_interval.size + 1)
            np.cumsum(absolute, out=cumulative[1:])
            return cumulative, int(k.size)
        pos, neg, changes, _ = split_factored(integrator=integrator, trajectory=trajectory,
                                              factors=[row[None, :]], integral_at=integral_at,
                                              interval=per_interval[:, None], resets=resets, crossings=crossings)
        pos, neg, changes = pos[:, 0], neg[:, 0], int(changes[0])
    else:
        cache: dict[float, np.ndarray] = {}

        def integral(zs: np.ndarray, t: float) -> np.ndarray:
            if t not in cache:
                cache[t] = row @ integrator.integral_map(t=t)
            return zs @ cache[t]

        pos, neg, changes = split_by_sign(integrator=integrator, trajectory=trajectory,
                                          value=lambda zs: zs @ row, integral=integral, points_per_period=16,
                                          grid=grid)
    cumulative = np.zeros(pos.size + 1)
    np.cumsum(pos + neg, out=cumulative[1:])
    return cumulative, changes


def _gramian_balance_error(*, loop: Loop, channels: np.ndarray, gramians) -> tuple[float, float]:
    """``max |sum(sign G_p, non-storage) + (Phi^T S Phi - S) / 2|``: zero for exact
    interval Gramians (what leaves through dissipators and sources over an interval is
    what the storage loses) [J per squared state unit], and the size of the terms
    (``max |S|`` and every ``max |G_p|``) it is rounding against. ``gramians``: those of
    the primitives ``channels`` (every non-storage one among them)."""
    lmap, phi = loop.signal_map, loop.transition
    prims = loop.model.primitives
    signs = np.array([0.0 if prims[i].kind is Kind.STORAGE else prims[i].kind.balance_sign for i in channels])
    stacked = np.array(gramians)
    total = (signs @ stacked.reshape(signs.size, -1)).reshape(stacked.shape[1:])
    storage = lmap.T @ sum((p.storage for p in prims if p.kind is Kind.STORAGE), np.zeros((lmap.shape[0],) * 2)) @ lmap
    total += 0.5 * (phi.T @ storage @ phi - storage)
    return float(np.abs(total).max()), max(float(np.abs(storage).max()), float(np.abs(stacked).max()))


#: A Gramian balance error below this many ulps of its terms is rounding: the second
#: route to the interval Gramians is then not tried.
GRAMIAN_ROUNDING_ULPS = 64


def gross_energies(
    *, integrator: IntervalIntegrator, powers: list[np.ndarray], trajectory: Trajectory, grid: SubGrid
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Gross supplied and absorbed energy of several quadratic channels in one pass.

    The method of :func:`split_by_sign` (sub-steps, exact sub-step integrals, each
    crossing located on the exact channel and the sub-step split there), with every
    channel evaluated by one matrix product over the shared sub-step grid and every
    crossing of every channel located at once.

    Returns
    -------
    positive, negative : ndarray, shape (P,)
        [J], both >= 0.
    sign_changes : ndarray of int, shape (P,)
    """
    n_ch = len(powers)
    qstack = np.stack(powers)
    gh = np.stack(integrator.gramians(powers, t=grid.h))
    positive, negative = np.zeros(n_ch), np.zeros(n_ch)
    changes = np.zeros(n_ch, dtype=int)
    values_all = quadratic_forms(trajectory.z, qstack)
    tiny = 1e-13 * np.maximum(np.max(np.abs(values_all), axis=0), 1e-300)
    modal = integrator.modal
    if modal is not None:
        qb = qstack * integrator.scale[None, :, None] * integrator.scale[None, None, :]
        qm = np.einsum("ia,pij,jb->pab", modal.vec, qb, modal.vec)
        mu = modal.lam[:, None] + modal.lam[None, :]

    def signs(v: np.ndarray) -> np.ndarray:
        return np.where(np.abs(v) <= tiny, 0.0, np.sign(v))

    for lo, hi, sub in grid.chunks():
        k_int, m1, nz = sub.shape
        flat = sub.reshape(-1, nz)
        vals = signs(quadratic_forms(flat, qstack).reshape(k_int, m1, n_ch))
        pieces = quadratic_forms(sub[:, :-1].reshape(-1, nz), gh).reshape(k_int, m1 - 1, n_ch)
        ks, js, ps = np.nonzero(vals[:, :-1] * vals[:, 1:] < 0)
        first = np.zeros_like(pieces)
        if ks.size:
            starts = sub[ks, js]
            if modal is not None:
                w = modal.coordinates(starts / integrator.scale)
                qsel = qm[ps]

                def value_at(t):
                    y = np.exp(np.outer(t, modal.lam)) * w
                    return np.real(np.einsum("ki,kij,kj->k", y, qsel, y))

                t_star = _bisect(value_at, np.zeros(ks.size), np.full(ks.size, grid.h))
                weights = modal.phi1(mu[None, :, :], t_star[:, None, None])
                first[ks, js, ps] = np.real(np.einsum("ki,kij,kj->k", w, qsel * weights, w))
            else:
                for c, (zk, p) in enumerate(zip(starts, ps)):
                    t_star = scipy.optimize.brentq(
                        lambda t, zk=zk, p=p: float(quadratic_form(integrator.state_at(zk, t), powers[p])),
                        0.0, grid.h, xtol=1e-14 * grid.h)
                    (g_first,) = integrator.gramians([powers[p]], t=t_star)
                    first[ks[c], js[c], p] = float(zk @ g_first @ zk)
        crossed = np.zeros(pieces.shape, dtype=bool)
        crossed[ks, js, ps] = True
        second = pieces - first
        pos = np.where(~crossed, np.clip(pieces, 0, None), np.clip(first, 0, None) + np.clip(second, 0, None))
        neg = np.where(~crossed, np.clip(-pieces, 0, None), np.clip(-first, 0, None) + np.clip(-second, 0, None))
        positive += pos.sum(axis=(0, 1))
        negative += neg.sum(axis=(0, 1))
        changes += np.bincount(ps, minlength=n_ch)
    start = signs(values_all[:-1])
    end = signs(quadratic_forms(trajectory.z_end[:-1], qstack))
    changes += np.count_nonzero(end[:-1] * start[1:] < 0, axis=0)
    return positive, negative, changes


# ------------------------------------------------------------- sign splits by factors
def sign_factors(power: np.ndarray, *, rtol: float = 1e-12) -> tuple[int, np.ndarray | None]:
    """How the sign of ``z^T Q z`` is decided, from the eigenvalues of ``Q``.

    A port's power matrix ``sym(e f^T)`` has one positive and one negative eigenvalue,
    and then ``z^T Q z = (g^T z)(h^T z)`` with ``g, h = sqrt(s+) u+ +- sqrt(-s-) u-``:
    the power changes sign exactly where one of two *linear* signals does, which is
    cheaper to locate (a linear form per evaluation, not a quadratic one) and needs
    half the sub-steps (the signals oscillate at the modes' frequencies, not twice them).

    Parameters
    ----------
    power : ndarray, shape (nz, nz)
        Symmetric ``Q``.
    rtol : float
        Eigenvalues below ``rtol`` times the largest are rounding.

    Returns
    -------
    sign : int
        ``+1`` or ``-1`` for a semidefinite ``Q`` (the power never changes sign), ``0``
        for the product form, ``2`` for anything else (more than two signed terms).
    rows : ndarray or None, shape (2, nz)
        ``[g; h]`` for the product form.
    """
    values, vectors = np.linalg.eigh(power)
    big = float(np.max(np.abs(values), initial=0.0))
    keep = np.abs(values) > rtol * big
    n_pos = int(np.count_nonzero(keep & (values > 0)))
    n_neg = int(np.count_nonzero(keep & (values < 0)))
    if n_neg == 0:
        return 1, None
    if n_pos == 0:
        return -1, None
    if n_pos == 1 and n_neg == 1:
        a = np.sqrt(values[-1]) * vectors[:, -1]
        b = np.sqrt(-values[0]) * vectors[:, 0]
        return 0, np.stack([a + b, a - b])
    return 2, None


def _phi_matrix(mu: np.ndarray, small: np.ndarray, t: np.ndarray, growth: np.ndarray) -> np.ndarray:
    """``(exp(mu_ij t) - 1) / mu_ij`` for many ``t`` (shape (R,)), shape (R, n, n).

    ``growth`` is ``exp(lam t)`` (R, n), so ``exp(mu_ij t) = growth_i growth_j`` costs a
    product instead of an exponential. That difference loses about ``eps / |mu|`` of
    absolute accuracy, at most ``100 eps T`` outside ``small`` (``|mu| T < 1e-2``);
    there a Taylor series in ``x = mu t`` (``|x| < 1e-2``, seven terms) is exact to
    rounding.
    """
    out = growth[:, :, None] * growth[:, None, :] - 1.0
    out /= np.where(small, 1.0, mu)[None]
    if np.any(small):
        ii, jj = np.nonzero(small)
        x = mu[ii, jj][None, :] * t[:, None]
        series = np.ones_like(x)
        for k in range(8, 1, -1):
            series = 1.0 + series * x / k
        out[:, ii, jj] = t[:, None] * series
    return out


@dataclass(frozen=True, eq=False)
class SignalCrossings:
    """Where linear signals ``row @ z(t)`` of one run change sign inside its intervals.

    Parameters
    ----------
    rows : ndarray, shape (F, nz)
        The signals, each scaled to a largest entry of 1 (distinct up to scale).
    interval : ndarray of int, shape (R,)
        Index ``k`` of the interval of each crossing.
    offset_s : ndarray, shape (R,)
        Time of each crossing after the interval's start [s].
    signal : ndarray of int, shape (R,)
        Row of each crossing.
    tiny : ndarray, shape (F,)
        Each signal's rounding level (values below it have no sign).
    """

    rows: np.ndarray
    interval: np.ndarray
    offset_s: np.ndarray
    signal: np.ndarray
    tiny: np.ndarray

    def index_of(self, row: np.ndarray) -> int | None:
        """Index of the signal parallel to ``row``, or None."""
        found = self.indices_of(np.atleast_2d(row))[0]
        return None if found < 0 else int(found)

    def indices_of(self, rows: np.ndarray) -> np.ndarray:
        """:meth:`index_of` for each row of ``rows`` (shape (R, nz)); -1 for none."""
        units = _unit_directions(rows)
        same = np.abs(units[:, None, :] - self.rows[None, :, :]).max(axis=2) <= DIRECTION_RTOL
        return np.where(same.any(axis=1), np.argmax(same, axis=1), -1)


#: Rows that agree to this (relative, after scaling to a largest entry of 1) are one signal.
DIRECTION_RTOL = 1e-12


#: Sub-steps per period of the fastest oscillation when bracketing crossings
#: (:func:`find_crossings`).
CROSSING_POINTS_PER_PERIOD = 16


class _CrossingSetup(NamedTuple):
    """What :func:`find_crossings` needs of a set of signals on a loop."""

    rows: np.ndarray  # the distinct signal rows, shape (F, nz)
    which: np.ndarray  # which distinct row each given row is
    m: int  # sub-steps per interval
    h: float  # sub-step length [s]
    sub_rows: np.ndarray  # rows @ Phi_h^j for j = 0..m, shape (nz, (m + 1) F)
    sub_rows_open: np.ndarray  # the same without j = m, shape (nz, m F)
    lam: np.ndarray  # the kept modes' eigenvalues
    amp: np.ndarray  # the signals' amplitudes on them, shape (F, kept)
    inv_kept: np.ndarray  # their rows of V^-1
    derivatives: np.ndarray  # powers 0..2 of lam, shape (kept, 3)


def _crossing_setup(*, integrator: IntervalIntegrator, rows: np.ndarray, points_per_period: int) -> _CrossingSetup:
    """:class:`_CrossingSetup` of a set of signals on a loop, kept on the integrator."""
    cache = integrator.__dict__.setdefault("_crossing_setup", {})
    key = (rows.tobytes(), rows.shape, points_per_period)
    if key in cache:
        return cache[key]
    modal = integrator.modal
    rows, which = _distinct_directions(rows)
    m = _subdivisions(integrator, points_per_period=points_per_period)
    h = integrator.period / m
    # rows @ Phi_h^j for j = 0..m: every sub-step value of every signal is one product.
    # From the eigendecomposition (float64 is plenty: these only bracket).
    stepb = np.real((modal.vec * np.exp(modal.lam * h)[None, :]) @ modal.inv)
    step = integrator.transition_at(h) if m == 1 else stepb * integrator.scale[:, None] / integrator.scale[None, :]
    stacked = [rows]
    for _ in range(m):
        stacked.append(stacked[-1] @ step)
    sub_rows = np.ascontiguousarray(np.concatenate(stacked, axis=0).T)  # (nz, (m + 1) F)
    # Without resets an interval ends where the next begins: its last sub-step value is
    # the next sample's first, so j = 0..m-1 suffice (and the brackets run on unbroken).
    sub_rows_open = np.ascontiguousarray(sub_rows[:, :m * rows.shape[0]])
    # Modal amplitudes of each signal: row @ z(t) = Re(sum_i amp_i w_i exp(lam_i t)).
    # Modes that die within a small fraction of a sub-step (the BPE's -1.6e9 1/s pole)
    # are left out: at a continuous loop's sample instants they hold only rounding, and
    # their derivative would throw the iteration off. Of a complex-conjugate pair one
    # mode is kept, twice (the signal is real).
    modes, weight = modal.real_half
    alive = modal.lam[modes].real * h > -50.0
    kept, weight = modes[alive], weight[alive]
    lam = modal.lam[kept]
    amp = ((rows * integrator.scale[None, :]) @ modal.vec)[:, kept] * weight
    # The signal and its first two derivatives in one product: sum_i e_i lam_i^d.
    derivatives = np.stack([np.ones_like(lam), lam, lam * lam], axis=1)
    cache[key] = _CrossingSetup(rows=rows, which=which, m=m, h=h, sub_rows=sub_rows, sub_rows_open=sub_rows_open,
                                lam=lam, amp=amp, inv_kept=np.ascontiguousarray(modal.inv[kept]),
                                derivatives=derivatives)
    return cache[key]


def find_crossings(
    *, integrator: IntervalIntegrator, trajectory: Trajectory, rows: np.ndarray,
    points_per_period: int = CROSSING_POINTS_PER_PERIOD, resets: bool = True,
) -> SignalCrossings:
    """Every sign change of the linear signals ``rows @ z(t)`` inside the run's intervals.

    Each interval is cut into sub-steps fine enough for its fastest surviving oscillation
    (:func:`_subdivisions`); the signals' values there (one matrix product for all:
    ``row @ Phi_h^j`` is formed once) bracket every crossing, and each is located by
    safeguarded Halley iteration on the exact signal ``row @ exp(F t) z_k`` (modal
    coordinates; needs the integrator's eigendecomposition).

    Parameters
    ----------
    integrator : IntervalIntegrator
    trajectory : Trajectory
    rows : ndarray, shape (F, nz)
        Signal rows (parallel rows are merged).
    points_per_period : int
        Sub-steps per period of the fastest oscillation. 16, twice what the Nyquist
        rate asks of a linear signal: at 8, two modes on a coarse grid (5 ms samples)
        hid pairs of crossings a sub-step apart (``tests/test_ledger_kernels.py``).
    resets : bool
        Whether the state jumps at sample instants (a held input). Without, each
        interval's end value is taken from the next sample.

    Returns
    -------
    SignalCrossings
    """
    z = trajectory.z
    n_int = z.shape[0] - 1
    setup = _crossing_setup(integrator=integrator, rows=rows, points_per_period=points_per_period)
    rows, m, h, lam, amp, inv_kept, derivatives = (setup.rows, setup.m, setup.h, setup.lam, setup.amp,
                                                   setup.inv_kept, setup.derivatives)
    n_f = rows.shape[0]
    # Rounding level of each signal: 1e-13 of a bound on its largest value (the states'
    # 2-norms over the run bound their largest entries, and cost one pass).
    tiny = 1e-13 * np.maximum(np.abs(rows) @ np.sqrt(np.einsum("ij,ij->j", z, z)), 1e-300)

    found_k, found_t, found_f = [np.zeros(0, dtype=int)], [np.zeros(0)], [np.zeros(0, dtype=int)]
    rows_per_chunk = max(1, 2**21 // ((m + 1) * n_f))
    for lo in range(0, n_int, rows_per_chunk):
        hi = min(lo + rows_per_chunk, n_int)
        if resets:
            vals = (z[lo:hi] @ setup.sub_rows).reshape(hi - lo, m + 1, n_f)
            # Sign bits first (cheap), then drop brackets with an end at rounding level.
            negative_bit = np.signbit(vals)
            flips = negative_bit[:, :-1] ^ negative_bit[:, 1:]
            ks, js, fs = np.unravel_index(np.flatnonzero(flips), flips.shape)
            v0, v1 = vals[ks, js, fs], vals[ks, js + 1, fs]
        else:
            # Sub-step values in time order, one row per sub-step (the next chunk's first
            # sample closes this one's last interval).
            vals = (z[lo:hi + 1] @ setup.sub_rows_open).reshape(-1, n_f)[: (hi - lo) * m + 1]
            negative_bit = np.signbit(vals)
            at, fs = np.divmod(np.flatnonzero(negative_bit[:-1] ^ negative_bit[1:]), n_f)
            v0, v1 = vals[at, fs], vals[at + 1, fs]
            ks, js = np.divmod(at, m)
        keep = (np.abs(v0) > tiny[fs]) & (np.abs(v1) > tiny[fs])
        ks, js, fs, v0, v1 = ks[keep], js[keep], fs[keep], v0[keep], v1[keep]
        if not ks.size:
            continue
        a, b = js * h, (js + 1) * h
        coef = amp[fs] * ((z[lo + ks] / integrator.scale) @ inv_kept.T)
        # Start from the chord between the bracket's grid values.
        t = a + h * v0 / (v0 - v1)
        f_a = np.sign(v0)
        with np.errstate(divide="ignore", invalid="ignore"):
            for _ in range(60):
                f, df, ddf = np.real((np.exp(t[:, None] * lam[None, :]) * coef) @ derivatives).T
                same = np.sign(f) == f_a
                a = np.where(same, t, a)
                b = np.where(same, b, t)
                # Halley's step (cubic convergence: two or three iterates from the chord);
                # a zero denominator gives an infinite or undefined step, which is not
                # inside the bracket, so that iterate bisects instead.
                step_t = 2 * f * df / (2 * df * df - f * ddf)
                t_new = t - step_t
                inside = (t_new >= a) & (t_new <= b)
                t = np.where(inside, t_new, 0.5 * (a + b))
                # A cut misplaced by d misassigns about |p'| d^2 of energy, so 1e-9 of a
                # sub-step is far below rounding. Halley's error after a step of size s
                # is of order (omega s)^2 s, with omega h < 1 on this grid: a step below
                # 1e-5 h leaves far less than 1e-9 h (on the BPE run, the next steps are
                # all below 3e-14 h), so the iterate it produced is accepted without
                # another evaluation.
                if np.all((inside & (np.abs(step_t) <= 1e-5 * h)) | (b - a <= 1e-9 * h)):
                    break
        found_k.append(lo + ks)
        found_t.append(t)
        found_f.append(fs)
    return SignalCrossings(rows=rows, interval=np.concatenate(found_k), offset_s=np.concatenate(found_t),
                           signal=np.concatenate(found_f), tiny=tiny)


def split_factored(
    *,
    integrator: IntervalIntegrator,
    trajectory: Trajectory,
    factors: list[np.ndarray],
    integral_at: Callable[[np.ndarray, np.ndarray, np.ndarray, np.ndarray], np.ndarray],
    interval: np.ndarray,
    resets: bool = True,
    crossings: SignalCrossings | None = None,
    totals: bool = False,
) -> tuple[np.ndarray, np.ndarray, np.ndarray, SignalCrossings]:
    """Positive and negative parts of channels whose sign is a product of linear signals.

    Channel ``c`` changes sign exactly where one of its factor rows ``factors[c]``
    (shape (r, nz), r = 1 or 2) does (:func:`find_crossings`); each crossed interval's
    exact integral is cut there. An interval with no crossing is all-positive or
    all-negative: its exact interval integral needs nothing more.

    Parameters
    ----------
    integrator : IntervalIntegrator
        Needs its modal decomposition.
    trajectory : Trajectory
    factors : list of ndarray, each shape (r, nz)
    integral_at : callable
        ``integral_at(channel, root, zk, t)``: for each cut (``channel`` and ``root``,
        shape (R,)), the channel's exact integral over ``[0, t[root]]`` from the
        interval start ``zk[root]``; ``zk`` (shape (U, nz)) and ``t`` (shape (U,)) are
        per distinct root. The cuts come sorted by channel.
    interval : ndarray, shape (N - 1, C)
        Each channel's exact integral over each interval.
    resets : bool
        The loop's state jumps at sample instants (a held input is recomputed), so a
        channel can also change sign there.
    crossings : SignalCrossings, optional
        Crossings already found on this run; used when they cover every factor.
    totals : bool
        Return the sums over the run (shape (C,)) instead of per interval.

    Returns
    -------
    positive, negative : ndarray, shape (N - 1, C), or (C,) with ``totals``
        Per interval, the integral where the channel is positive and minus it where
        negative (both >= 0).
    sign_changes : ndarray of int, shape (C,)
    crossings : SignalCrossings
        Those used (for reuse by other channels of the run).
    """
    every_row = np.concatenate(factors, axis=0)
    every_owner = np.concatenate([np.full(f.shape[0], c) for c, f in enumerate(factors)])
    # Channels share signals (one current is the flow of several ports): each distinct
    # signal's crossings are found once and handed to every channel that has it.
    which = None if crossings is None else crossings.indices_of(every_row)
    if which is None or np.any(which < 0):
        crossings = find_crossings(integrator=integrator, trajectory=trajectory, rows=every_row, resets=resets)
        # Its signals are every_row's distinct directions, in the set-up's order.
        which = _crossing_setup(integrator=integrator, rows=every_row, points_per_period=CROSSING_POINTS_PER_PERIOD).which
    n_ch = len(factors)
    z = trajectory.z
    n_int = z.shape[0] - 1
    positive = np.maximum(interval, 0.0)
    negative = np.maximum(-interval, 0.0)
    if totals:
        positive, negative = positive.sum(axis=0), negative.sum(axis=0)
    changes = np.zeros(n_ch, dtype=int)
    # Every factor row's crossings (those of its signal), factor after factor: each
    # signal's crossings in one block of a sort by signal.
    # The smallest integer type: numpy's stable sort is a radix sort up to 16 bits.
    signal_order = np.argsort(crossings.signal.astype(np.min_scalar_type(crossings.rows.shape[0])), kind="stable")
    counts = np.bincount(crossings.signal, minlength=crossings.rows.shape[0])
    lens = counts[which]
    n_cuts = int(lens.sum())
    if n_cuts:
        block_start = np.concatenate([[0], np.cumsum(counts)[:-1]])[which]
        picked = signal_order[np.arange(n_cuts) + np.repeat(block_start - (np.cumsum(lens) - lens), lens)]
        # Roots only in the intervals some channel needs: restrict to the distinct ones.
        mask = np.zeros(crossings.signal.size, dtype=bool)
        mask[picked] = True
        used = np.flatnonzero(mask)
        k_u, t_u = crossings.interval[used], crossings.offset_s[used]
        position = (np.cumsum(mask) - 1)[picked]
        c_all = np.repeat(every_owner, lens)
        order = _order_by_key_then_time(c_all * n_int + k_u[position], t_u[position])
        root, c_all = position[order], c_all[order]
        k_all = k_u[root]
        zk = z[k_u]
        at = integral_at(c_all, root, zk, t_u)
        changes += np.bincount(c_all, minlength=n_ch)
        # Cut each crossed interval at its roots: segments between consecutive roots,
        # the last one ending at the interval's exact integral.
        seg, last = _cut_segments(c_all * n_int + k_all, at)
        k_last, c_last = k_all[last], c_all[last]
        whole = interval[k_last, c_last]
        tail = whole - at[last]
        if totals:
            # Each cut interval's uncut parts out, its pieces in.
            def per_channel(values, channels):
                return np.bincount(channels, weights=values, minlength=n_ch)

            positive += (per_channel(np.maximum(seg, 0.0), c_all) + per_channel(np.maximum(tail, 0.0), c_last)
                         - per_channel(np.maximum(whole, 0.0), c_last))
            negative += (per_channel(np.maximum(-seg, 0.0), c_all) + per_channel(np.maximum(-tail, 0.0), c_last)
                         - per_channel(np.maximum(-whole, 0.0), c_last))
        else:
            positive[k_last, c_last] = np.maximum(tail, 0.0)
            negative[k_last, c_last] = np.maximum(-tail, 0.0)
            np.add.at(positive, (k_all, c_all), np.maximum(seg, 0.0))
            np.add.at(negative, (k_all, c_all), np.maximum(-seg, 0.0))
    if resets:
        # A held input can flip a channel's sign at a sample instant.
        rows, tiny = crossings.rows, crossings.tiny
        start_vals, end_vals = z @ rows.T, trajectory.z_end @ rows.T
        start_sign = np.where(np.abs(start_vals) <= tiny, 0.0, np.sign(start_vals))
        end_sign = np.where(np.abs(end_vals) <= tiny, 0.0, np.sign(end_vals))
        start_c = np.ones((z.shape[0], n_ch))
        end_c = np.ones((z.shape[0], n_ch))
        for f, c in enumerate(every_owner):
            start_c[:, c] *= start_sign[:, which[f]]
            end_c[:, c] *= end_sign[:, which[f]]
        changes += np.count_nonzero(end_c[:-2] * start_c[1:-1] < 0, axis=0)
    return positive, negative, changes, crossings


def _unit_directions(rows: np.ndarray) -> np.ndarray:
    """Rows scaled to a largest entry of +1 (the sign of the largest-magnitude entry)."""
    rows = np.atleast_2d(rows)
    big = rows[np.arange(rows.shape[0]), np.argmax(np.abs(rows), axis=1)][:, None]
    return rows / np.where(big == 0, 1.0, big)


def _parallel(a: np.ndarray, b: np.ndarray, *, rtol: float = DIRECTION_RTOL) -> bool:
    """Whether two rows are equal up to a nonzero factor (as :func:`_distinct_directions`)."""
    big_a, big_b = a[np.argmax(np.abs(a))], b[np.argmax(np.abs(b))]
    return bool(np.abs(a / (big_a or 1.0) - b / (big_b or 1.0)).max() <= rtol)


def _distinct_directions(rows: np.ndarray, *, rtol: float = DIRECTION_RTOL) -> tuple[np.ndarray, np.ndarray]:
    """Rows up to a nonzero factor: ``(distinct, which)`` with ``rows[i]`` parallel to
    ``distinct[which[i]]`` (a signal's sign changes do not depend on its scale)."""
    units = _unit_directions(rows)
    same = np.abs(units[:, None, :] - units[None, :, :]).max(axis=2) <= rtol
    first = np.argmax(same, axis=1)  # the first row each one is parallel to
    keep = np.flatnonzero(first == np.arange(units.shape[0]))
    which = np.searchsorted(keep, first)
    return units[keep], which


def _modal_pairs(integrator: IntervalIntegrator) -> tuple[np.ndarray, np.ndarray]:
    """``mu_ij = lam_i + lam_j`` and the pairs with ``|mu| T < 1e-2`` (cached)."""
    cache = integrator.__dict__
    if "_modal_pairs" not in cache:
        lam = integrator.modal.lam
        mu = lam[:, None] + lam[None, :]
        cache["_modal_pairs"] = (mu, np.abs(mu) * integrator.period < 1e-2)
    return cache["_modal_pairs"]


def _channel_kinds(*, integrator: IntervalIntegrator, powers: list[np.ndarray],
                   ports: list[np.ndarray | None]) -> list[tuple[int, np.ndarray | None]]:
    """:func:`sign_factors` of each channel (a port's rows when it has two distinct
    ones), in the integrator's state scaling; kept on the integrator per set of channels."""
    cache = integrator.__dict__.setdefault("_channel_kinds", {})
    key = b"".join([q.tobytes() for q in powers] + [b"-" if f is None else f.tobytes() for f in ports])
    if key in cache:
        return cache[key]
    outer = integrator.scale[:, None] * integrator.scale[None, :]
    kinds = []
    for q, port in zip(powers, ports):
        if port is not None and not _parallel(port[0], port[1]):
            kinds.append((0, port))
            continue
        # Inertia is invariant under congruence: the balanced matrix has the same signs
        # with its entries evened out (the eigenvalue threshold then means something).
        kind, rows = sign_factors(q * outer)
        kinds.append((kind, None if rows is None else rows / integrator.scale[None, :]))
    cache[key] = kinds
    return kinds


def split_quadratic(
    *, integrator: IntervalIntegrator, powers: list[np.ndarray], interval: np.ndarray, trajectory: Trajectory,
    ports: list[np.ndarray | None] | None = None, resets: bool = True,
) -> tuple[np.ndarray, np.ndarray, np.ndarray, "SignalCrossings | None"]:
    """Gross positive and negative energy of quadratic channels over the whole run.

    Semidefinite channels never change sign; port-like channels (one positive and one
    negative eigenvalue, :func:`sign_factors`) go through :func:`split_factored`; any
    other, or a loop without a usable eigendecomposition, through
    :func:`gross_energies`.

    Parameters
    ----------
    powers : list of ndarray, each shape (nz, nz)
    interval : ndarray, shape (N - 1, P)
        Each channel's exact energy over each interval [J].
    ports : list, optional
        Per channel, its port's ``[effort; flow]`` rows over ``z`` (shape (2, nz)), or
        None: the power is their product, exactly (no eigenvalue threshold).
    resets : bool
        See :func:`split_factored`.

    Returns
    -------
    positive, negative : ndarray, shape (P,)
        [J], both >= 0.
    sign_changes : ndarray of int, shape (P,)
    crossings : SignalCrossings or None
        The port signals' crossings, for reuse (:attr:`Ledger.crossings`).
    """
    n_ch = len(powers)
    changes = np.zeros(n_ch, dtype=int)
    crossings = None
    outer = integrator.scale[:, None] * integrator.scale[None, :]
    ports = ports if ports is not None else [None] * n_ch
    kinds = _channel_kinds(integrator=integrator, powers=powers, ports=ports)
    factored = [c for c, (kind, _) in enumerate(kinds) if kind == 0 and integrator.modal is not None]
    general = [c for c, (kind, _) in enumerate(kinds) if kind == 2 or (kind == 0 and integrator.modal is None)]
    # Whole intervals by their sign; split_factored sums its own channels.
    rest = [c for c in range(n_ch) if c not in factored]
    positive, negative = np.zeros(n_ch), np.zeros(n_ch)
    if rest:
        positive[rest] = np.maximum(interval[:, rest], 0.0).sum(axis=0)
        negative[rest] = np.maximum(-interval[:, rest], 0.0).sum(axis=0)
    if factored:
        modal = integrator.modal
        if integrator.method == "lyapunov":
            # int_0^t z^T Q z = z0^T X z0 - z(t)^T X z(t) = -d^T X (2 z0 + d) with
            # d = z(t) - z0 = V (expm1(lam t) w): one state per cut, no (n, n) table of
            # exponentials, and d is accurate however short t is.
            solutions = integrator._lyapunov_solutions([powers[c] for c in factored])
            vec = modal.vec * integrator.scale[:, None]

            modes, weight, to_modes = integrator.half_modes
            vec_half = (vec[:, modes] * weight[None, :]).T

            def integral_at(channel, root, zk, t):
                # Each conjugate pair once (the state is real): half the exponentials.
                d_all = np.real((np.expm1(t[:, None] * modal.lam[None, modes]) * (zk @ to_modes)) @ vec_half)
                d, z_cut = d_all[root], zk[root]
                out = np.empty(root.size)
                # The cuts come grouped by channel (split_factored sorts them so): one
                # product with each channel's X over its own block.
                bounds = np.searchsorted(channel, np.arange(len(solutions) + 1))
                for c, (lo, hi) in enumerate(zip(bounds[:-1], bounds[1:])):
                    out[lo:hi] = -((d[lo:hi] @ solutions[c]) * (2.0 * z_cut[lo:hi] + d[lo:hi])).sum(axis=1)
                return out
        else:
            mu, small = _modal_pairs(integrator)
            qm = np.stack([modal.vec.T @ (powers[c] * outer) @ modal.vec for c in factored])

            def integral_at(channel, root, zk, t):
                w, t = modal.coordinates(zk / integrator.scale)[root], t[root]
                growth = np.exp(t[:, None] * modal.lam[None, :])
                weighted = qm[channel] * _phi_matrix(mu, small, t, growth)
                return np.real(((weighted @ w[:, :, None])[:, :, 0] * w).sum(axis=1))

        pos, neg, ch, crossings = split_factored(integrator=integrator, trajectory=trajectory,
                                                 factors=[kinds[c][1] for c in factored], integral_at=integral_at,
                                                 interval=interval[:, factored], resets=resets, totals=True)
        positive[factored], negative[factored], changes[factored] = pos, neg, ch
    if general:
        fine = SubGrid(integrator=integrator, trajectory=trajectory)
        pos, neg, ch = gross_energies(integrator=integrator, powers=[powers[c] for c in general],
                                      trajectory=trajectory, grid=fine)
        positive[general], negative[general], changes[general] = pos, neg, ch
    return positive, negative, changes, crossings


def _ledger_gramians(*, loop: Loop, powers: list[np.ndarray], channels: np.ndarray) -> list[np.ndarray]:
    """The interval Gramians of the primitives ``channels`` (``powers``: theirs; every
    non-storage primitive is among them), kept on the loop's integrator."""
    integrator = loop.integrator
    cache = integrator.__dict__.setdefault("_ledger_gramians", {})
    key = b"".join(q.tobytes() for q in powers)
    if key in cache:
        return cache[key]
    gramians = integrator.gramians(powers)
    if integrator.method == "lyapunov" and integrator.modal is not None:
        # Two exact routes to the interval Gramians round differently: X - Phi^T X Phi
        # cancels when X is large (the op-amp source near a stability limit), the modal
        # formula pays the eigenvectors' conditioning. Keep the one whose Gramians satisfy
        # the conservation identity better, as matrices, on this loop (the first route's
        # is usually at rounding level already; then it stands).
        error, size = _gramian_balance_error(loop=loop, channels=channels, gramians=gramians)
        if error > GRAMIAN_ROUNDING_ULPS * np.finfo(float).eps * size:
            alternative = integrator.modal_gramians(powers)
            if _gramian_balance_error(loop=loop, channels=channels, gramians=alternative)[0] < error:
                gramians = alternative
    cache[key] = gramians
    return gramians


#: A storage channel whose power matrix is its stored energy's rate to this (relative)
#: takes its energy from its stored energy (:func:`storage_by_difference`).
STORAGE_RATE_RTOL = 1e-12


def storage_by_difference(*, loop: Loop, powers: list[np.ndarray], storage: dict[int, np.ndarray]) -> set[int]:
    """Storage primitives whose energy over any interval is the change of what they store.

    A storage channel's power is d/dt of its stored energy, ``A F + F^T A`` (to the bit
    on the thesis' models): without resets its energy over [0, t] is then exactly
    ``E(t) - E(0)``, and ``-E(0)`` over the whole transient, with no interval Gramian or
    Lyapunov solution.

    Parameters
    ----------
    loop : Loop
    powers : list of ndarray, each shape (nz, nz)
        Every primitive's power matrix over the loop state.
    storage : dict
        Storage primitive index -> its stored-energy matrix ``A`` over the loop state
        (energy ``z^T A z`` [J]).

    Returns
    -------
    set of int
        Empty for a loop with resets (a sampled controller).
    """
    if loop.sampled:
        return set()
    f = loop.generator
    out = set()
    for i, a in storage.items():
        rate = a @ f + f.T @ a
        if np.abs(powers[i] - rate).max() <= STORAGE_RATE_RTOL * np.abs(rate).max():
            out.add(i)
    return out


@dataclass(frozen=True)
class _LedgerPlan:
    """What :func:`compute_ledger` derives from a loop alone (kept on the loop: another
    run of the same loop, such as another initial condition, reuses it)."""

    generator: np.ndarray
    integrator: IntervalIntegrator
    powers: list[np.ndarray]
    #: Interval Gramians of the integrated channels (every channel of a loop with resets).
    gramians: list[np.ndarray]
    #: Pair coefficients of every power, interval Gramian and stored-energy matrix.
    coefficients: np.ndarray
    signs: np.ndarray
    nonstorage: np.ndarray
    #: Channels whose energy is the running sum of interval Gramian forms (the
    #: coefficients' second block, in this order); the others are storage channels of a
    #: loop without resets, whose energy is the change of their stored energy.
    integrated: np.ndarray
    #: Storage channels by difference: their indices, and their stored-energy columns.
    by_difference: tuple[np.ndarray, np.ndarray]
    #: Their stored-energy matrices (energy ``z^T A z`` [J]).
    stored_matrices: dict[int, np.ndarray]
    #: Channels whose power changes sign, and their ports' [effort; flow] rows.
    split: list[int]
    ports: list[np.ndarray | None]
    stable: bool

    @classmethod
    def of(cls, loop: Loop) -> "_LedgerPlan":
        if "_ledger_plan" in loop.__dict__:
            return loop.__dict__["_ledger_plan"]
        prims = loop.model.primitives
        lmap = loop.signal_map
        powers = [lmap.T @ p.power @ lmap for p in prims]
        storage_of = {i: 0.5 * (lmap.T @ p.storage @ lmap) for i, p in enumerate(prims) if p.kind is Kind.STORAGE}
        biggest = max((float(np.abs(q).max()) for q in powers), default=0.0)
        # Channels whose power changes sign: sources, couplings, aggregates. One that is
        # identically zero (an ideal transformer's net power) has only rounding for a sign.
        split = [i for i, p in enumerate(prims)
                 if p.kind in (Kind.SOURCE, Kind.COUPLING, Kind.AGGREGATE)
                 and float(np.abs(powers[i]).max()) > 1e-12 * biggest]
        ports = [None if prims[i].effort is None or prims[i].flow is None
                 else np.array([prims[i].effort @ lmap, prims[i].flow @ lmap]) for i in split]
        by_difference = storage_by_difference(loop=loop, powers=powers, storage=storage_of)
        integrated = np.array([i for i in range(len(prims)) if i not in by_difference], dtype=int)
        gramians = _ledger_gramians(loop=loop, powers=[powers[i] for i in integrated], channels=integrated)
        plan = cls(
            generator=loop.generator,
            integrator=loop.integrator,
            powers=powers,
            gramians=gramians,
            coefficients=pair_coefficients(np.array([*powers, *gramians, *storage_of.values()])),
            signs=np.array([p.kind.balance_sign for p in prims], dtype=float),
            nonstorage=np.array([p.kind is not Kind.STORAGE for p in prims]),
            integrated=integrated,
            by_difference=(np.array(sorted(by_difference), dtype=int),
                           np.array([j for j, i in enumerate(storage_of) if i in by_difference], dtype=int)),
            stored_matrices={i: storage_of[i] for i in by_difference},
            split=split,
            ports=ports,
            stable=loop_is_stable(loop),
        )
        loop.__dict__["_ledger_plan"] = plan
        return plan

    @functools.cached_property
    def energy_matrices(self) -> np.ndarray:
        """``W_p`` of each primitive over the whole transient of a stable continuous
        loop, shape (P, nz, nz) (Lyapunov solutions, kept by the integrator)."""
        nz = self.generator.shape[0]
        if not self.powers:
            return np.zeros((0, nz, nz))
        # A storage channel by difference takes -E(0) over the whole transient: -A.
        solved = iter(self.integrator._lyapunov_solutions([self.powers[i] for i in self.integrated]))
        return np.array([-self.stored_matrices[i] if i in self.stored_matrices else next(solved)
                         for i in range(len(self.powers))])


def compute_ledger(*, loop: Loop, trajectory: Trajectory, totals: bool = True) -> Ledger:
    """Evaluate the exact ledger of a simulated run.

    Parameters
    ----------
    loop : Loop
    trajectory : Trajectory
    totals : bool
        Compute the whole-transient totals here (a caller that has the run's energy
        allocation takes them from it instead).

    Returns
    -------
    Ledger
    """
    prims = loop.model.primitives
    plan = _LedgerPlan.of(loop)
    powers = plan.powers
    integrator = loop.integrator
    z = trajectory.z
    n_p = len(prims)
    # Every power, interval energy and stored energy of every sample in one product
    # (column-major: each channel's values contiguous).
    forms = quadratic_forms(z, coefficients=plan.coefficients)
    n_i = plan.integrated.size
    power_w = forms[:, :n_p]
    stored = forms[:, n_p + n_i:]
    energy = np.empty((n_p, z.shape[0])).T
    energy[0] = 0.0
    interval = forms[:-1, n_p:n_p + n_i]  # the integrated channels' interval energies
    if n_i == n_p:
        np.cumsum(interval, axis=0, out=energy[1:])
    else:
        energy[1:, plan.integrated] = np.cumsum(interval, axis=0)
        channels, columns = plan.by_difference
        for c, j in zip(channels.tolist(), columns.tolist()):  # contiguous columns, no gather
            np.subtract(stored[:, j], stored[0, j], out=energy[:, c])
    # Storage channels carry a zero sign: one product over every column, no gather.
    residual = (stored.sum(axis=1) - stored[0].sum()) + energy @ np.where(plan.nonstorage, plan.signs, 0.0)

    total = energy[-1]
    gross_pos = np.maximum(total, 0.0)
    gross_neg = np.maximum(-total, 0.0) + 0.0
    changes = np.zeros(n_p, dtype=int)
    crossings = None
    split = plan.split
    if split and z.shape[0] > 1:
        # Split channels are never storage: all of them are integrated.
        column = np.searchsorted(plan.integrated, split)
        pos, neg, ch, crossings = split_quadratic(integrator=integrator, powers=[powers[i] for i in split],
                                                  interval=interval[:, column], trajectory=trajectory,
                                                  ports=plan.ports, resets=loop.sampled)
        gross_pos[split], gross_neg[split], changes[split] = pos, neg, ch

    total_j = _transient_totals(loop=loop, plan=plan, z0=z[0], overflowed=trajectory.overflowed) if totals else None
    return Ledger(
        time_s=trajectory.time_s,
        primitives=prims,
        power_W=power_w,
        energy_J=energy,
        stored_J=stored,
        residual_J=residual,
        total_J=total_j,
        gross_supplied_J=gross_pos,
        gross_absorbed_J=gross_neg,
        sign_changes=changes,
        integrator=integrator.method,
        crossings=crossings,
    )


def loop_is_stable(loop: Loop) -> bool:
    """True when the (unsaturated) loop's state decays from every initial condition
    (kept on the loop: study checks, the allocation and the ledger all ask)."""
    if "_stable" not in loop.__dict__:
        loop.__dict__["_stable"] = _loop_is_stable(loop)
    return loop.__dict__["_stable"]


def _loop_is_stable(loop: Loop) -> bool:
    if loop.sampled:
        step = loop.reset_matrix @ loop.transition
        return bool(np.max(np.abs(np.linalg.eigvals(step))) < 1.0 - 1e-12)
    integrator = loop.__dict__.get("integrator")  # built already: its eigenvalues are F's
    if integrator is not None and integrator.modal is not None:
        eig = integrator.modal.lam
    else:
        eig = np.linalg.eigvals(loop.generator)
    # A margin relative to the spectrum: a mode decaying over 1e10 of its own periods is
    # marginal for every purpose here (its Lyapunov equation is numerically singular).
    return bool(np.max(eig.real) < -1e-10 * max(1.0, float(np.max(np.abs(eig)))))


def _transient_totals(*, loop: Loop, plan: _LedgerPlan, z0: np.ndarray, overflowed: bool) -> np.ndarray | None:
    """``z0^T W_p z0``: each primitive's energy over the whole (infinite) transient."""
    saturating = loop.sampled and loop.law.force_limit is not None
    if overflowed or saturating or not plan.stable:
        return None
    if loop.sampled:
        step = loop.reset_matrix @ loop.transition
        totals = []
        for g in plan.gramians:
            x = scipy.linalg.solve_discrete_lyapunov(step.T, g)
            totals.append(float(z0 @ x @ z0))
        return np.array(totals)
    return (plan.energy_matrices @ z0) @ z0


def total_relative_error(value: float, reference: float) -> float:
    """``|value - reference| / |reference|`` (0 for two zeros)."""
    if reference == 0:
        return 0.0 if value == 0 else math.inf
    return abs(value - reference) / abs(reference)
