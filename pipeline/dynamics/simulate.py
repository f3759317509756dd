"""Exact simulation of a loop at its sample instants.

A loop (:mod:`pipeline.dynamics.loop`) is linear between samples, so one sample period
is one matrix exponential ``Phi = exp(F T)``, computed once, and the trajectory at the
samples is exact (no integration error) for any sample count: ``z_{k+1} = J Phi z_k``
with the reset ``J`` of a sampled controller (one sample at a time when the input
saturates).
"""

from __future__ import annotations

import logging
from dataclasses import dataclass, field

import numpy as np

from pipeline.dynamics.loop import Loop


log = logging.getLogger(__name__)


#: A state component beyond this magnitude ends the simulation (status ``overflow``):
#: squares of it (powers, energies) would leave float64's range.
OVERFLOW_LIMIT = 1e100


class SimulationError(ValueError):
    """Invalid simulation settings (horizon, sample count, initial condition)."""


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

    @property
    def z_end(self) -> np.ndarray:
        """Loop state at the end of the interval that starts at each sample, shape
        (N, nz) (the last row repeats the last state; it starts no interval).

        Computed on each access (one product; not kept): only loops with resets and the
        general sign route ask for it, once per use.
        """
        with np.errstate(over="ignore", invalid="ignore"):
            z_end = self.z @ self.transition.T
        z_end[-1] = self.z[-1]
        return z_end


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
    for i in range(1, block):
        head[i] = step @ head[i - 1]
    n_blocks = -(-samples // block)
    jump = step @ np.linalg.matrix_power(step, block - 1) if block > 1 else step
    powers = np.empty((n_blocks, z0.size, z0.size))
    powers[0] = np.eye(z0.size)
    for j in range(1, n_blocks):
        powers[j] = jump @ powers[j - 1]
    # z_{jB+i} = M^{jB} head_i, as head @ (M^{jB})^T for every block j: the result is
    # already in sample order (no transposed copy).
    z = np.matmul(head[None], powers.transpose(0, 2, 1)).reshape(n_blocks * block, z0.size)
    return z[:samples]


def _propagate_saturating(*, loop: "Loop", z0: np.ndarray, samples: int) -> np.ndarray:
    """One sample at a time: the saturated reset is not linear."""
    phi = loop.transition
    z = np.empty((samples, z0.size))
    z[0] = z0
    for k in range(samples - 1):
        z[k + 1] = loop.reset_from(phi @ z[k])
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
        unsat = loop.unsaturated_inputs(z)
        saturated = int(np.sum(np.any(np.abs(unsat) > loop.law.force_limit, axis=1)))
    if overflowed:
        log.warning("response overflowed after %d of %d samples; the run is cut short", last + 1, samples)
    time_s = np.arange(last + 1) * loop.period
    return Trajectory(time_s=time_s, z=z, transition=phi, overflowed=overflowed, saturated_samples=saturated)
