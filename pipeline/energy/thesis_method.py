"""The thesis' own numerical method, kept as a reference to compare against.

ENERGY1A.M steps the sampled loop one sample at a time, evaluates each power at the
samples and integrates it with Simpson's 1/3 rule; BEAM2.M evaluates ``expm(A t) x0``
at every time step. These functions do the same (vectorised where the scripts are, in a
loop where they loop), so that benchmarks and tests can show the exact ledger's gain in
time and accuracy on the same run.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import scipy.linalg

from pipeline.core.quadrature import simpson_cumulative


@dataclass(frozen=True)
class ThesisSMDResult:
    """ENERGY1A.M's outputs: states, force, source and damper power and energy.

    Parameters
    ----------
    states : ndarray, shape (N, 2)
        ``[position_m, velocity_m_per_s]`` at the samples.
    force_N : ndarray, shape (N,)
    source_power_W, damper_power_W : ndarray, shape (N,)
    source_energy_J, damper_energy_J : float
        Simpson's rule at the last sample [J].
    """

    states: np.ndarray
    force_N: np.ndarray
    source_power_W: np.ndarray
    damper_power_W: np.ndarray
    source_energy_J: float
    damper_energy_J: float


def thesis_smd_energy(
    *, phi: np.ndarray, gamma: np.ndarray, gain: np.ndarray, damping: float,
    x0: np.ndarray, samples: int, period: float,
) -> ThesisSMDResult:
    """ENERGY1A.M's simulation loop and Simpson integration.

    Parameters
    ----------
    phi, gamma : ndarray, shapes (2, 2) and (2, 1)
        ZOH plant (``c2d``).
    gain : ndarray, shape (1, 2)
        Feedback gain ``K``.
    damping : float
        Damping coefficient [N s/m].
    x0 : ndarray, shape (2,)
    samples : int
    period : float
        [s].
    """
    x = np.empty((samples, 2))
    force = np.empty(samples)
    p = np.empty(samples)
    u = np.empty(samples)
    x[0] = x0
    for i in range(samples):
        force[i] = float(-(gain @ x[i])[0])
        p[i] = force[i] * x[i, 1]
        u[i] = damping * x[i, 1] ** 2
        if i != samples - 1:
            x[i + 1] = phi @ x[i] + gamma[:, 0] * force[i]
    intp = simpson_cumulative(p, period)
    intu = simpson_cumulative(u, period)
    return ThesisSMDResult(states=x, force_N=force, source_power_W=p, damper_power_W=u,
                           source_energy_J=float(intp[-1]), damper_energy_J=float(intu[-1]))


def thesis_expm_trajectory(*, a: np.ndarray, x0: np.ndarray, time_s: np.ndarray) -> np.ndarray:
    """BEAM2.M's solution: ``X(:, k) = expm(A t_k) X(:, 1)`` for every time step.

    Returns
    -------
    ndarray, shape (N, n)
    """
    return np.stack([scipy.linalg.expm(a * t) @ x0 for t in time_s])
