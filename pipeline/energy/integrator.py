"""Exact integrals over one sample interval of a linear loop ``z' = F z``.

Every port power is ``P = s^T Q s`` and the loop is linear between samples, so in loop
coordinates ``P = z^T Q_z z`` with ``Q_z = L^T Q L`` (``L`` the loop's signal map). The
energy through a port over an interval of length ``t`` that starts at ``z_k`` is exactly

    E_k = z_k^T G z_k,   G = integral_0^t exp(F^T s) Q_z exp(F s) ds,

and :class:`IntervalIntegrator` computes ``G`` for any ``Q_z`` by one of three exact routes,
chosen per loop (docs/concepts.md "How the ledger is exact"): the Lyapunov equation
``F^T X + X F = -Q_z`` (``G = X - Phi^T X Phi``), Van Loan's block exponential of
``[[-F^T, Q_z], [0, F]]``, or the eigendecomposition of ``F``
(:class:`ModalDecomposition`). No quadrature is involved.
"""

from __future__ import annotations

import functools
from dataclasses import dataclass

import numpy as np
import scipy.linalg

from pipeline.core.expm import balance_generator, expm_extended
from pipeline.core.lyapunov import solve_continuous_energy


class IntegratorError(ValueError):
    """No exact interval integrator exists for a loop at the requested sample period."""


def _lyapunov_separation(eigenvalues: np.ndarray) -> float:
    """``min |l_i + l_j|`` relative to the spectrum's size: 0 for a singular operator."""
    sums = eigenvalues[:, None] + eigenvalues[None, :]
    size = max(1.0, float(np.max(np.abs(eigenvalues))))
    return float(np.min(np.abs(sums))) / size


def _choose_method(*, eig: np.ndarray, period: float, has_modal: bool) -> str:
    """The exact route to the interval Gramians of a loop with eigenvalues ``eig`` [1/s]
    at the sample ``period`` [s] (docs/concepts.md "How the ledger is exact")."""
    separation = _lyapunov_separation(eig)
    # Van Loan's block exponential holds exp(+|Re l| T) beside exp(-|Re l| T): its
    # rounding grows like exp(2 |Re l| T) eps, so it is used only up to |Re l| T = 5
    # (about 2e-12 relative).
    van_loan_safe = float(np.max(np.abs(eig.real), initial=0.0)) * period <= 5.0
    if separation > 1e-7:
        return "lyapunov"
    if van_loan_safe:
        return "van_loan"
    if separation > 1e-12:
        # Stiff with a small but regular separation (the BPE loop: poles near -1 and
        # -1.6e9): the balanced, refined Lyapunov route is the accurate one.
        return "lyapunov"
    if has_modal:
        # Singular Lyapunov operator (a held input) and too long a period for Van
        # Loan: the eigendecomposition integrates each pair of modes in closed form.
        return "modal"
    raise IntegratorError(
        f"no exact integrator for this loop at a sample period of {period:g} s: its "
        "generator is defective with a singular Lyapunov operator and decays too fast "
        "within one period for Van Loan's method; use more samples (a shorter period)"
    )


#: Largest block exponential of Van Loan's route [states]: more power matrices than fit
#: (beside the loop's own block) are integrated in groups that do.
VAN_LOAN_MAX_BLOCK_STATES = 512


class IntervalIntegrator:
    """Exact integrals of quadratic forms of ``z(t) = exp(F t) z0`` over ``[0, t]``.

    One per loop (built by :meth:`for_loop`; a loop's
    :class:`pipeline.energy.loop_energy.LoopEnergy` holds it). It keeps what the runs of
    its loop ask for again: the transition matrix of each interval length, the Lyapunov
    solution and the one-period Gramian of each power matrix, the one-period integral map.

    Parameters
    ----------
    generator : ndarray, shape (nz, nz)
        ``F`` [1/s].
    period : float
        Default interval length [s].
    scale, balanced : ndarray, shapes (nz,) and (nz, nz)
        :func:`pipeline.core.expm.balance_generator` of ``F``.
    method : str
        ``lyapunov``, ``van_loan`` or ``modal``: the route to the Gramians.
    modal : ModalDecomposition or None
        Eigendecomposition of ``balanced`` (None when ill conditioned).
    """

    def __init__(self, *, generator: np.ndarray, period: float, scale: np.ndarray, balanced: np.ndarray,
                 method: str, modal: ModalDecomposition | None = None) -> None:
        self.generator = generator
        self.period = period
        self.scale = scale
        self.balanced = balanced
        self.method = method
        self.modal = modal
        #: ``exp(F t)`` by interval length ``t``.
        self._transitions: dict[float, np.ndarray] = {}
        #: ``(X, backward error)`` of ``F^T X + X F = -Q``, by the bytes of ``Q``.
        self._lyapunov: dict[bytes, tuple[np.ndarray, float]] = {}
        #: One-period Gramians, by the bytes of ``Q``.
        self._period_gramians: dict[bytes, np.ndarray] = {}

    @classmethod
    def for_loop(cls, *, generator: np.ndarray, period: float,
                 balancing: tuple[np.ndarray, np.ndarray] | None = None,
                 transition: np.ndarray | None = None) -> "IntervalIntegrator":
        """The integrator of ``z' = F z`` at the sample ``period`` [s].

        Parameters
        ----------
        generator : ndarray, shape (nz, nz)
            ``F`` [1/s].
        period : float
            [s].
        balancing : tuple of ndarray, optional
            :func:`pipeline.core.expm.balance_generator` of ``F``, when already at hand.
        transition : ndarray, shape (nz, nz), optional
            ``exp(F period)`` computed the same way (a loop's ``Phi``), so that it is
            neither recomputed nor different by a rounding.

        Raises
        ------
        IntegratorError
            When no exact route exists at this period (see :func:`_choose_method`).
        """
        scale, balanced = balance_generator(generator) if balancing is None else balancing
        modal = ModalDecomposition.of(balanced)
        eig = modal.lam if modal is not None else np.linalg.eigvals(balanced)
        method = _choose_method(eig=eig, period=period, has_modal=modal is not None)
        integrator = cls(generator=generator, period=period, scale=scale, balanced=balanced, method=method,
                         modal=modal)
        if transition is not None:
            integrator._transitions[period] = transition
        return integrator

    def lyapunov_solutions(self, powers: list[np.ndarray]) -> tuple[list[np.ndarray], np.ndarray]:
        """``X`` with ``F^T X + X F = -Q`` for each power matrix, and its backward error.

        Balanced, then refined with an extended-precision residual
        (:func:`pipeline.core.lyapunov.solve_continuous_energy`; a stiff loop's plain
        float64 solution costs the ledger two to three digits). Kept per power matrix: a
        run asks for the same solutions several times (Gramians, totals, cut integrals,
        the allocation); those not yet known are solved together.

        Parameters
        ----------
        powers : list of ndarray, each shape (nz, nz)
            Symmetric ``Q`` [W per squared state unit].

        Returns
        -------
        solutions : list of ndarray, each shape (nz, nz)
            Symmetric ``X`` [J per squared state unit], read-only.
        backward_errors : ndarray, shape (P,)
            As :func:`pipeline.core.lyapunov.solve_continuous_energy` [-].
        """
        keys = [q.tobytes() for q in powers]
        missing = [q for q, key in zip(powers, keys) if key not in self._lyapunov]
        if missing:
            solutions, errors = solve_continuous_energy(generator=self.generator, powers=missing,
                                                        balancing=(self.scale, self.balanced))
            for q, x, error in zip(missing, solutions, errors):
                x.setflags(write=False)
                self._lyapunov[q.tobytes()] = (x, float(error))
        found = [self._lyapunov[key] for key in keys]
        return [x for x, _ in found], np.array([error for _, error in found])

    def gramians(self, powers: list[np.ndarray], *, t: float | None = None) -> list[np.ndarray]:
        """``G(t) = int_0^t exp(F^T s) Q exp(F s) ds`` for each power matrix.

        Parameters
        ----------
        powers : list of ndarray, each shape (nz, nz)
            Symmetric ``Q`` [W per squared state unit].
        t : float, optional
            Interval length [s]; the sample period when not given. Those of a whole
            sample period are kept (the ledger and the allocation both need them); those
            not yet known are computed together (Van Loan's route puts them in one
            exponential, so a Gramian's last bits depend on the set it came with).

        Returns
        -------
        list of ndarray, each shape (nz, nz)
            Symmetric ``G`` [J per squared state unit].
        """
        if t is not None:
            return self._gramians(powers, t=t)
        missing = [p for p in powers if p.tobytes() not in self._period_gramians]
        if missing:
            for p, g in zip(missing, self._gramians(missing, t=self.period)):
                self._period_gramians[p.tobytes()] = g
        return [self._period_gramians[p.tobytes()] for p in powers]

    def _gramians(self, powers: list[np.ndarray], *, t: float) -> list[np.ndarray]:
        # The same matrix the run was propagated with (the interval energies telescope
        # along that recursion).
        if not powers:
            return []
        phib = self.transition_at(t) * self.scale[None, :] / self.scale[:, None]
        outer = self.scale[:, None] * self.scale[None, :]
        if self.method == "lyapunov":
            xb = np.array(self.lyapunov_solutions(powers)[0]) * outer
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
        transition matrix's does. Groups of power matrices each in their own exponential
        when they do not fit in :data:`VAN_LOAN_MAX_BLOCK_STATES`.
        """
        nz, n_p = self.generator.shape[0], len(powers)
        per_block = max(1, VAN_LOAN_MAX_BLOCK_STATES // nz - 1)
        if n_p > per_block:
            # The exponential's cost grows with the cube of its size: a large loop with
            # many primitives (a 100-mode structure under modal damping has some 300)
            # would need (nz (P + 1))^2 floats in one block (28 GiB there).
            return [g for start in range(0, n_p, per_block)
                    for g in self._van_loan_blocks(powers[start:start + per_block], t=t)]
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
        """The Gramians of :meth:`gramians` from the eigendecomposition (needs ``modal``;
        not kept), shape (nz, nz) each [J per squared state unit]."""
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
        """``(modes, weight, to_modes)``: :attr:`ModalDecomposition.real_half` (each
        conjugate pair once) and the map from loop states to those modes' coordinates,
        ``w = z @ to_modes``, shape (nz, M) (needs ``modal``)."""
        modes, weight = self.modal.real_half
        return modes, weight, (self.modal.inv[modes] / self.scale[None, :]).T

    def transition_at(self, t: float) -> np.ndarray:
        """``exp(F t)`` in extended precision (:func:`pipeline.core.expm.expm_extended`,
        balanced), shape (nz, nz); kept per ``t`` [s]."""
        if t not in self._transitions:
            self._transitions[t] = expm_extended(self.balanced * t) * self.scale[:, None] / self.scale[None, :]
        return self._transitions[t]

    def state_at(self, z0: np.ndarray, t: float) -> np.ndarray:
        """``exp(F t) z0`` (float64: root-finding evaluates it many times, and its
        rounding does not compound the way the run's transition matrix's does)."""
        zb = scipy.linalg.expm(self.balanced * t) @ (z0 / self.scale)
        return zb * self.scale

    def integral_map(self, *, t: float | None = None) -> np.ndarray:
        """``Psi(t) = int_0^t exp(F s) ds`` [s], shape (nz, nz): ``int z dt = Psi z0``.

        ``t`` [s] defaults to the sample period (that one is kept).
        """
        if t is None:
            return self._period_integral_map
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

    @functools.cached_property
    def _period_integral_map(self) -> np.ndarray:
        return self.integral_map(t=self.period)


@dataclass(frozen=True, eq=False)
class ModalDecomposition:
    """Eigendecomposition ``Fb = V diag(lam) V^-1`` of a balanced generator.

    With it, a channel at any time inside an interval, and its integral from the
    interval's start, cost O(n) (linear) or O(n^2) (quadratic) per state, vectorised
    over many states: root-finding at thousands of sign changes needs no matrix
    exponential per evaluation. Only built when ``V`` is well conditioned (not for
    defective or nearly defective generators, such as a critically damped mode).

    Parameters
    ----------
    lam : ndarray of complex, shape (n,)
        Eigenvalues [1/s].
    vec : ndarray of complex, shape (n, n)
        ``V``, eigenvectors as columns (balanced coordinates).
    inv : ndarray of complex, shape (n, n)
        ``V^-1``.
    """

    lam: np.ndarray
    vec: np.ndarray
    inv: np.ndarray

    @classmethod
    def of(cls, balanced: np.ndarray) -> "ModalDecomposition | None":
        """The decomposition of ``balanced`` (shape (n, n)), or None when its
        eigenvectors are not finite or their 1-norm condition number exceeds 1e6."""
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

    @property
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
