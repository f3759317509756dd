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
from dataclasses import dataclass

import numpy as np

from pipeline.control.designs import FeedbackLaw
from pipeline.core.expm import balance_generator, balanced_expm
from pipeline.core.primitives import PlantModel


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
        from pipeline.energy.integrator import IntervalIntegrator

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
