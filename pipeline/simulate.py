"""Exact simulation of sampled-data (zero-order hold) and continuous linear loops.

Between samples every loop here is linear and autonomous, ``z' = F z``:

- sampled loop: ``z = [x; u]`` with the input held (``u' = 0``), ``F = [[A, B], [0, 0]]``;
  at each sample the input is recomputed, ``u_k = sat(-K x_k)``;
- continuous loop: ``z = x``, ``F = A - B K``.

So one sample period is one matrix exponential ``Phi = exp(F T)``, computed once, and
the trajectory at the samples is exact (no integration error) for any sample count.
"""

from __future__ import annotations

import logging
from dataclasses import dataclass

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
    return Loop(
        model=model,
        law=law,
        period=period,
        generator=generator,
        signal_map=signal_map,
        transition=scipy.linalg.expm(generator * period),
    )


@dataclass(frozen=True)
class Trajectory:
    """Loop states at the sample instants.

    Parameters
    ----------
    time_s : ndarray, shape (N,)
        Sample times [s].
    z : ndarray, shape (N, nz)
        Loop state just after each sample instant (the held input already updated).
    z_end : ndarray, shape (N, nz)
        Loop state at the end of the interval that starts at each sample (the last row
        repeats the last state; it starts no interval).
    overflowed : bool
        True when the response left float64's useful range and was cut short.
    saturated_samples : int
        Number of samples at which the input limit was active.
    """

    time_s: np.ndarray
    z: np.ndarray
    z_end: np.ndarray
    overflowed: bool
    saturated_samples: int


def sample_times(*, horizon: float, samples: int) -> np.ndarray:
    """Sample instants ``0, T, ..., horizon`` (``samples`` of them, ends included)."""
    return np.linspace(0.0, horizon, samples)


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
    z = np.empty((samples, loop.n_loop_states))
    z_end = np.empty_like(z)
    linear = not loop.sampled or loop.law.force_limit is None
    step = loop.reset_matrix @ phi if linear else None
    z[0] = loop.reset(x0)
    saturated = 0
    overflowed = False
    last = samples - 1
    for k in range(samples - 1):
        z_end[k] = phi @ z[k]
        z[k + 1] = step @ z[k] if linear else loop.reset(z_end[k][:n])
        if not np.all(np.abs(z[k + 1]) < OVERFLOW_LIMIT):
            overflowed, last = True, k
            break
    if loop.sampled and loop.law.force_limit is not None:
        unsat = -(z[: last + 1, :n] @ loop.law.gain.T)
        saturated = int(np.sum(np.any(np.abs(unsat) > loop.law.force_limit, axis=1)))
    z, z_end = z[: last + 1], z_end[: last + 1]
    z_end[last] = z[last]
    if overflowed:
        log.warning("response overflowed after %d of %d samples; the run is cut short", last + 1, samples)
    time_s = np.arange(last + 1) * loop.period
    return Trajectory(time_s=time_s, z=z, z_end=z_end, overflowed=overflowed, saturated_samples=saturated)
