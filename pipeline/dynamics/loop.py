"""A plant under a feedback law as one linear loop between samples.

Between samples every loop here is linear and autonomous, ``z' = F z``:

- sampled loop: ``z = [x; u]`` with the input held (``u' = 0``), ``F = [[A, B], [0, 0]]``;
  at each sample the input is recomputed, ``u_k = sat(-K x_k)`` (:meth:`Loop.reset`);
- continuous loop: ``z = x``, ``F = A - B K``.

A dynamic controller (:class:`pipeline.control.base.ControllerDynamics`, ``u = C_c x_c - K x``)
adds its states ``x_c`` at the end of ``z``:

- sampled: ``z = [x; u; x_c]``, the controller's state held between samples like the
  input; at sample ``k`` the reset computes ``u_k = C_c x_c[k] - K x_k`` and the state
  ``x_c[k+1] = A_c x_c[k] + B_c x_k`` it holds until the next sample;
- continuous: ``z = [x; x_c]``, ``F = [[A - B K, B C_c], [B_c, A_c]]``.

The controller starts at ``x_c = 0``. No primitive reads ``x_c`` (the signal map gives
``s = [x; u]`` only): the controller's states store no physical energy.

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
        (``nz``: ``n + m`` sampled or ``n`` continuous, plus the controller's ``n_c``.)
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

    @property
    def dynamics(self):
        """The controller's own states (:class:`pipeline.control.base.ControllerDynamics`), or None."""
        return self.law.dynamics

    @property
    def n_controller_states(self) -> int:
        """``n_c``: the controller's states, the last entries of ``z``."""
        return 0 if self.law.dynamics is None else self.law.dynamics.n_states

    def controller_states(self, z: np.ndarray) -> np.ndarray:
        """The controller's states in loop states ``z`` (shape (..., nz)), shape (..., n_c)."""
        return z[..., self.n_loop_states - self.n_controller_states:]

    def reset(self, x: np.ndarray) -> np.ndarray:
        """Loop state just after a sample instant, from the plant state ``x`` (the
        controller, if it has states, at zero: the start of a run)."""
        if self.law.dynamics is not None:
            before = np.zeros(self.n_loop_states)
            before[:x.size] = x
            return self.reset_from(before)
        if not self.sampled:
            return x
        u = -self.law.gain @ x
        if self.law.force_limit is not None:
            u = np.clip(u, -self.law.force_limit, self.law.force_limit)
        return np.concatenate([x, u])

    def reset_from(self, z: np.ndarray) -> np.ndarray:
        """Loop state just after a sample instant, from the loop state ``z`` just before
        it (saturating the input when the law has a force limit)."""
        dyn = self.law.dynamics
        n = self.model.n_states
        if dyn is None:
            return self.reset(z[:n])
        if not self.sampled:
            return z
        x, xc = z[:n], self.controller_states(z)
        u = dyn.c @ xc - self.law.gain @ x
        if self.law.force_limit is not None:
            u = np.clip(u, -self.law.force_limit, self.law.force_limit)
        return np.concatenate([x, u, dyn.a @ xc + dyn.b @ x])

    def unsaturated_inputs(self, z: np.ndarray) -> np.ndarray:
        """The inputs the law asks for at each sample, before any force limit, from the
        post-reset loop states ``z`` of a trajectory (shape (N, nz)), shape (N, m)."""
        n = self.model.n_states
        demand = -(z[:, :n] @ self.law.gain.T)
        dyn = self.law.dynamics
        if dyn is not None and self.sampled:
            # Sample k used x_c[k], which the previous reset stored (zero at the start).
            held = self.controller_states(z)
            before = np.vstack([np.zeros((1, dyn.n_states)), held[:-1]])
            demand = demand + before @ dyn.c.T
        elif dyn is not None:
            demand = demand + self.controller_states(z) @ dyn.c.T
        return demand

    @property
    def reset_matrix(self) -> np.ndarray:
        """``J`` with ``z+ = J z-`` for an unsaturated loop, shape (nz, nz)."""
        nz, n = self.n_loop_states, self.model.n_states
        jmat = np.eye(nz)
        if self.sampled:
            dyn = self.law.dynamics
            if dyn is None:
                jmat[n:, :] = 0.0
                jmat[n:, :n] = -self.law.gain
            else:
                m = self.model.n_inputs
                jmat[n:, :] = 0.0
                jmat[n:n + m, :n] = -self.law.gain
                jmat[n:n + m, n + m:] = dyn.c
                jmat[n + m:, :n] = dyn.b
                jmat[n + m:, n + m:] = dyn.a
        return jmat

    @property
    def initial_map(self) -> np.ndarray:
        """``R`` with ``z(0+) = R x0`` (the controller's states start at zero), shape (nz, n)."""
        n = self.model.n_states
        if not self.sampled:
            return np.eye(self.n_loop_states, n)
        return self.reset_matrix[:, :n]

    @property
    def carried(self) -> np.ndarray:
        """Indices of ``z`` that a reset reads (the plant state, and the controller's
        states of a sampled dynamic loop): ``J z = J[:, carried] z[carried]``; all of
        ``z`` for a continuous loop."""
        nz, n = self.n_loop_states, self.model.n_states
        if not self.sampled:
            return np.arange(nz)
        return np.concatenate([np.arange(n), np.arange(nz - self.n_controller_states, nz)])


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
    dyn = law.dynamics
    if dyn is not None:
        generator, signal_map = _augmented(model=model, law=law)
    elif law.sampled:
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


def _augmented(*, model: PlantModel, law: FeedbackLaw) -> tuple[np.ndarray, np.ndarray]:
    """Generator and signal map of a loop with a dynamic controller (module docstring)."""
    n, m = model.n_states, model.n_inputs
    dyn = law.dynamics
    nc = dyn.n_states
    if law.sampled:
        # z = [x; u; x_c]: the plant moves under the held input, u and x_c are held.
        generator = np.zeros((n + m + nc, n + m + nc))
        generator[:n + m, :n + m] = model.signal_generator
        signal_map = np.eye(n + m, n + m + nc)
        return generator, signal_map
    generator = np.block([[model.a - model.b @ law.gain, model.b @ dyn.c], [dyn.b, dyn.a]])
    signal_map = np.block([[np.eye(n), np.zeros((n, nc))], [-law.gain, dyn.c]])
    return generator, signal_map
