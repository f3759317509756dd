"""Exact simulation of sampled-data (zero-order hold) and continuous linear loops.

Between samples every loop here is linear and autonomous, ``z' = F z``:

- sampled loop: ``z = [x; u]`` with the input held (``u' = 0``), ``F = [[A, B], [0, 0]]``;
  at each sample the input is recomputed, ``u_k = sat(-K x_k)``;
- continuous loop: ``z = x``, ``F = A - B K``.

So one sample period is one matrix exponential ``Phi = exp(F T)``, computed once, and
the trajectory at the samples is exact (no integration error) for any sample count.
"""

from __future__ import annotations

import functools
import logging
from dataclasses import dataclass, field

import numpy as np
import scipy.linalg

from pipeline.controllers import FeedbackLaw
from pipeline.primitives import PlantModel

log = logging.getLogger(__name__)

#: A state component beyond this magnitude ends the simulation (status ``overflow``):
#: squares of it (powers, energies) would leave float64's range.
OVERFLOW_LIMIT = 1e100


class SimulationError(ValueError):
    """Invalid simulation settings (horizon, sample count, initial condition)."""


@dataclass(frozen=True)
class Loop:
    """A closed (or open) loop ready to simulate.

    Parameters
    ----------
    model : PlantModel
    law : FeedbackLaw
    period : float
        Sample period ``T`` [s].
    generator : ndarray, shape (nz, nz)
        ``F`` with ``z' = F z`` between samples.
    signal_map : ndarray, shape (n + m, nz)
        ``L`` with ``s = [x; u] = L z``.
    transition : ndarray, shape (nz, nz)
        ``Phi = exp(F T)``.
    """

    model: PlantModel
    law: FeedbackLaw
    period: float
    generator: np.ndarray
    signal_map: np.ndarray
    transition: np.ndarray

    @property
    def sampled(self) -> bool:
        return self.law.sampled

    @functools.cached_property
    def integrator(self):
        """The loop's :class:`pipeline.ledger.IntervalIntegrator` (built once: study
        validation, the ledger, the allocation and the op-amp models all need it)."""
        from pipeline.ledger import IntervalIntegrator

        integrator = IntervalIntegrator.for_loop(generator=self.generator, period=self.period,
                                                 balancing=self.balancing)
        integrator.seed_transition(t=self.period, transition=self.transition)
        return integrator

    @functools.cached_property
    def balancing(self) -> tuple[np.ndarray, np.ndarray]:
        """:func:`balance_generator` of the generator (the transition matrix and the
        integrator both work in these coordinates)."""
        return balance_generator(self.generator)

    @property
    def n_loop_states(self) -> int:
        return self.generator.shape[0]

    def reset(self, x: np.ndarray) -> np.ndarray:
        """Loop state just after a sample instant, from the plant state ``x``."""
        if not self.sampled:
            return x
        u = -self.law.gain @ x
        if self.law.force_limit is not None:
            u = np.clip(u, -self.law.force_limit, self.law.force_limit)
        return np.concatenate([x, u])

    @property
    def reset_matrix(self) -> np.ndarray:
        """``J`` with ``z+ = J z-`` for an unsaturated loop, shape (nz, nz)."""
        nz, n = self.n_loop_states, self.model.n_states
        jmat = np.eye(nz)
        if self.sampled:
            jmat[n:, :] = 0.0
            jmat[n:, :n] = -self.law.gain
        return jmat


def build_loop(*, model: PlantModel, law: FeedbackLaw, period: float) -> Loop:
    """Assemble the between-sample generator of ``model`` under ``law``."""
    n, m = model.n_states, model.n_inputs
    if law.sampled:
        generator = model.signal_generator
        signal_map = np.eye(n + m)
    else:
        generator = model.a - model.b @ law.gain
        signal_map = np.vstack([np.eye(n), -law.gain])
    balancing = balance_generator(generator)
    loop = Loop(
        model=model,
        law=law,
        period=period,
        generator=generator,
        signal_map=signal_map,
        transition=balanced_expm(generator, period, balancing=balancing),
    )
    loop.__dict__["balancing"] = balancing  # the cached property, already at hand
    return loop


def balance_generator(generator: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Diagonal similarity ``F = D B D^-1`` (powers of two) that evens out the scales of
    a stiff loop: ``(scale, balanced)``, ``D = diag(scale)``."""
    generator = np.asarray(generator, dtype=float)
    if generator.ndim != 2 or generator.shape[0] != generator.shape[1] or generator.size == 0 \
            or not np.all(np.isfinite(generator)):
        # scipy's wrapper, for its checks and messages.
        balanced, (scale, _) = scipy.linalg.matrix_balance(generator, permute=False, separate=True)
        return scale, balanced
    # Otherwise LAPACK's gebal directly, scaling only (what matrix_balance(permute=False)
    # calls, to the bit): the wrapper costs five times the balancing of a small loop.
    balanced, _, _, scale, info = scipy.linalg.lapack.dgebal(generator, scale=1, permute=0)
    if info < 0:
        raise ValueError(f"illegal value in argument {-info} of LAPACK dgebal")
    return scale, balanced


def balanced_expm(generator: np.ndarray, t: float, *,
                  balancing: tuple[np.ndarray, np.ndarray] | None = None) -> np.ndarray:
    """``exp(F t)`` through a diagonal balancing ``F = D B D^-1``.

    A loop that mixes a ~-1.6e9 1/s electrical pole with ~1 1/s structural modes has
    entries spanning many decades; the exponential of the balanced matrix is more
    accurate (about 20 times for the thesis' BPE loop), and :func:`expm_extended` gains
    two more digits. ``balancing``: :func:`balance_generator` of ``generator``, when
    already at hand.
    """
    scale, balanced = balance_generator(generator) if balancing is None else balancing
    return expm_extended(balanced * t) * scale[:, None] / scale[None, :]


#: Largest state count for which :func:`expm_extended` works in extended precision (its
#: products run outside BLAS).
EXTENDED_EXPM_MAX_STATES = 64


@functools.lru_cache(maxsize=4)
def _taylor_blocks(degree: int, step: int) -> np.ndarray:
    """``1/k!`` for k = 0..degree as (blocks, step): row b holds k = b step .. b step + step - 1
    (zero past ``degree``), extended precision."""
    coef = np.zeros(((degree // step + 1) * step,), dtype=np.longdouble)
    coef[0] = 1
    for k in range(1, degree + 1):
        coef[k] = coef[k - 1] / k
    out = coef.reshape(-1, step)
    out.setflags(write=False)
    return out


def expm_extended(matrix: np.ndarray) -> np.ndarray:
    """``exp(M)`` by Taylor series and squaring in extended precision, rounded to float64.

    A run's states are one transition matrix raised to thousands of powers, so its
    rounding compounds: scipy's float64 ``expm`` of the stiff BPE loop (``|M|`` about 1e6)
    is good to 2e-12, which after 6000 steps is the whole error of the exact ledger
    (1.5e-12 J on the beam damping at 4 s). Here the series runs on ``M / 2^s`` with
    ``|M / 2^s|_1 <= 4`` (its terms stay below ``e^4``, so cancellation costs little of
    the 64-bit mantissa) and the ``s`` squarings round at ``1e-19``: about 1e-14 on that
    loop. Where ``numpy.longdouble`` is plain double (some platforms), or the matrix is
    large, this is scipy's ``expm``.

    Parameters
    ----------
    matrix : ndarray, shape (n, n)

    Returns
    -------
    ndarray, shape (n, n)
    """
    n = matrix.shape[0]
    if n > EXTENDED_EXPM_MAX_STATES or np.finfo(np.longdouble).eps > 1e-18 or not np.all(np.isfinite(matrix)):
        return scipy.linalg.expm(matrix)
    norm = float(np.abs(matrix).sum(axis=0).max())
    squarings = max(0, int(np.ceil(np.log2(norm / 4.0)))) if norm > 4.0 else 0
    x = matrix.astype(np.longdouble) / np.longdouble(2.0) ** squarings
    # Degree 40 (|x| <= 4: the first term left out is below 1e-24) by Paterson and
    # Stockmeyer's scheme: powers up to x^7, then Horner in x^7 (11 products, not 40).
    degree, step = 40, 7
    # np.dot, not @: for extended precision (no BLAS) its inner-product loop is twice as
    # fast as matmul's, with the same sums in the same order.
    dot = np.dot
    powers = [np.eye(n, dtype=np.longdouble), x]
    for _ in range(2, step + 1):
        powers.append(dot(powers[-1], x))
    # Every block's polynomial in x (degree < 7) in one contraction.
    parts = dot(_taylor_blocks(degree, step), np.array(powers[:step]).reshape(step, -1)).reshape(-1, n, n)
    out = parts[-1]
    for block in range(degree // step - 1, -1, -1):
        out = dot(out, powers[step]) + parts[block]
    for _ in range(squarings):
        out = dot(out, out)
    return np.asarray(out, dtype=float)


@dataclass(frozen=True)
class Trajectory:
    """Loop states at the sample instants.

    Parameters
    ----------
    time_s : ndarray, shape (N,)
        Sample times [s].
    z : ndarray, shape (N, nz)
        Loop state just after each sample instant (the held input already updated).
    transition : ndarray, shape (nz, nz)
        The loop's ``exp(F T)`` (for :attr:`z_end`).
    overflowed : bool
        True when the response left float64's useful range and was cut short.
    saturated_samples : int
        Number of samples at which the input limit was active.
    """

    time_s: np.ndarray
    z: np.ndarray
    transition: np.ndarray = field(repr=False)
    overflowed: bool
    saturated_samples: int

    @functools.cached_property
    def z_end(self) -> np.ndarray:
        """Loop state at the end of the interval that starts at each sample, shape
        (N, nz) (the last row repeats the last state; it starts no interval). Computed
        when first asked for: only loops with resets and the general sign route need it."""
        with np.errstate(over="ignore", invalid="ignore"):
            z_end = self.z @ self.transition.T
        z_end[-1] = self.z[-1]
        return z_end


def sample_times(*, horizon: float, samples: int) -> np.ndarray:
    """Sample instants ``0, T, ..., horizon`` (``samples`` of them, ends included)."""
    return np.linspace(0.0, horizon, samples)


def propagate_linear(*, step: np.ndarray, z0: np.ndarray, samples: int) -> np.ndarray:
    """``z_k = M^k z0`` for k < samples, in blocks of ``sqrt(samples)`` steps.

    ``z_{jB+i} = M^{jB} (M^i z0)``: the Python loop runs ``2 sqrt(N)`` times instead of N
    and the rest is one batched product. Within a block each state is the previous one
    times ``M``, which keeps ``z_{k+1} = M z_k`` to rounding: the ledger's interval
    energies telescope only along that recursion. (Binary powering of every ``M^k`` and
    separate exponentials ``exp(F k T)`` were both tried: each breaks the recursion and
    raised the BPE residual, to 2e-8 of W0 for the exponentials.)
    """
    block = max(1, int(np.ceil(np.sqrt(samples))))
    head = np.empty((block, z0.size))
    head[0] = z0
    # np.dot into the preallocated row: the same BLAS product as ``@``, without a
    # temporary per step (the loops are most of this function's time).
    dot = np.dot
    for i in range(1, block):
        dot(step, head[i - 1], out=head[i])
    n_blocks = -(-samples // block)
    jump = step @ np.linalg.matrix_power(step, block - 1) if block > 1 else step
    powers = np.empty((n_blocks, z0.size, z0.size))
    powers[0] = np.eye(z0.size)
    for j in range(1, n_blocks):
        dot(jump, powers[j - 1], out=powers[j])
    # z_{jB+i} = M^{jB} head_i, as head @ (M^{jB})^T for every block j: the result is
    # already in sample order (no transposed copy).
    z = np.matmul(head[None], powers.transpose(0, 2, 1)).reshape(n_blocks * block, z0.size)
    return z[:samples]


def _propagate_saturating(*, loop: "Loop", z0: np.ndarray, samples: int) -> np.ndarray:
    """One sample at a time: the saturated reset is not linear."""
    n = loop.model.n_states
    phi = loop.transition
    z = np.empty((samples, z0.size))
    z[0] = z0
    for k in range(samples - 1):
        z[k + 1] = loop.reset((phi @ z[k])[:n])
        if not np.abs(z[k + 1]).max() < OVERFLOW_LIMIT:
            z[k + 2:] = np.inf
            break
    return z


def simulate_loop(*, loop: Loop, x0: np.ndarray, samples: int) -> Trajectory:
    """Simulate ``loop`` from the plant state ``x0`` at ``samples`` instants.

    Parameters
    ----------
    loop : Loop
    x0 : ndarray, shape (n,)
        Initial plant state (see the model's ``state_names`` for order and units).
    samples : int
        Number of sample instants including ``t = 0`` and the horizon, >= 2.

    Returns
    -------
    Trajectory
    """
    n = loop.model.n_states
    x0 = np.asarray(x0, dtype=float)
    if x0.shape != (n,):
        raise SimulationError(f"ic has {x0.size} values, system {loop.model.name!r} needs {n}")
    phi = loop.transition
    z0 = loop.reset(x0)
    linear = not loop.sampled or loop.law.force_limit is None
    with np.errstate(over="ignore", invalid="ignore"):
        if linear:
            z = propagate_linear(step=loop.reset_matrix @ phi, z0=z0, samples=samples)
        else:
            z = _propagate_saturating(loop=loop, z0=z0, samples=samples)
        # Max and min (no temporary, unlike max |z|) for the usual all-finite run, where a
        # NaN fails the comparison; the row check only when it fails.
        overflowed = not (z.max(initial=0.0) < OVERFLOW_LIMIT and -z.min(initial=0.0) < OVERFLOW_LIMIT)
        if overflowed:
            bad = ~np.all(np.abs(z) < OVERFLOW_LIMIT, axis=1)
    last = int(np.argmax(bad)) - 1 if overflowed else samples - 1
    last = max(last, 0)
    z = z[: last + 1]
    saturated = 0
    if loop.sampled and loop.law.force_limit is not None:
        unsat = -(z[:, :n] @ loop.law.gain.T)
        saturated = int(np.sum(np.any(np.abs(unsat) > loop.law.force_limit, axis=1)))
    if overflowed:
        log.warning("response overflowed after %d of %d samples; the run is cut short", last + 1, samples)
    time_s = np.arange(last + 1) * loop.period
    return Trajectory(time_s=time_s, z=z, transition=phi, overflowed=overflowed, saturated_samples=saturated)
