"""A plant under a feedback law as one linear loop between samples.

Between samples every loop here is linear and autonomous, ``z' = F z``:

- sampled loop: ``z = [x; u]`` with the input held (``u' = 0``), ``F = [[A, B], [0, 0]]``;
  at each sample the input is recomputed, ``u_k = sat(-K x_k)`` (:meth:`Loop.reset`);
- continuous loop: ``z = x``, ``F = A - B K``.

So one sample period is one matrix exponential ``Phi = exp(F T)``, computed once by
:func:`build_loop` (:mod:`pipeline.dynamics.simulate` applies it).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from pipeline.control.base import FeedbackLaw
from pipeline.core.expm import balance_generator, balanced_expm
from pipeline.core.primitives import PlantModel


@dataclass(frozen=True)
class Loop:
    """A closed (or open) loop ready to simulate (built by :func:`build_loop`).

    What the energy layer derives from a loop (its interval integrator, ledger plan,
    stability) is kept by :class:`pipeline.energy.loop_energy.LoopEnergy`, not here.

    Parameters
    ----------
    model : PlantModel
    law : FeedbackLaw
    period : float
        Sample period ``T`` [s].
    generator : ndarray, shape (nz, nz)
        ``F`` with ``z' = F z`` between samples [1/s].
    signal_map : ndarray, shape (n + m, nz)
        ``L`` with ``s = [x; u] = L z``.
    transition : ndarray, shape (nz, nz)
        ``Phi = exp(F T)``.
    balancing : tuple of ndarray
        ``(scale, balanced)``, :func:`pipeline.core.expm.balance_generator` of
        ``generator``: the coordinates ``Phi`` was computed in, which the interval
        integrator and the Lyapunov solvers use too.
    """

    model: PlantModel
    law: FeedbackLaw
    period: float
    generator: np.ndarray
    signal_map: np.ndarray
    transition: np.ndarray
    balancing: tuple[np.ndarray, np.ndarray]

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
    """Assemble the between-sample generator of ``model`` under ``law``.

    Parameters
    ----------
    model : PlantModel
    law : FeedbackLaw
    period : float
        Sample period ``T`` [s].

    Returns
    -------
    Loop
        With its generator balanced and ``Phi = exp(F T)`` computed in extended
        precision (:func:`pipeline.core.expm.balanced_expm`).
    """
    n, m = model.n_states, model.n_inputs
    if law.sampled:
        generator = model.signal_generator
        signal_map = np.eye(n + m)
    else:
        generator = model.a - model.b @ law.gain
        signal_map = np.vstack([np.eye(n), -law.gain])
    balancing = balance_generator(generator)
    return Loop(
        model=model,
        law=law,
        period=period,
        generator=generator,
        signal_map=signal_map,
        transition=balanced_expm(generator, period, balancing=balancing),
        balancing=balancing,
    )
