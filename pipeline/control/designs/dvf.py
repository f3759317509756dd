"""``controller=dvf``: direct velocity feedback, ``u_j = -g_j v_j`` at each input.

The classic of active structural damping (Balas 1979; Preumont, *Vibration Control of
Active Structures*, ch. 13): each actuator pushes against the velocity at its own point,
so it acts as a damper of ``g_j`` [N s/m] from that point to the ground. ``v_j`` is the
*collocated* rate of input ``j``: the rate whose product with ``u_j`` is the power out of
the model's sources, ``P_source = sum_j u_j v_j`` (for a force on a mass, that mass's
velocity), read from the source primitives' power matrices: ``v = C x`` with
``C = 2 Q_source[u, x]``. The gain is ``K = diag(g) C``, so ``u = -K x``.

Continuous loop (``discrete: false``): the closed loop is the structure with those
dampers added (``m x'' + (c + g) x' + k x = 0`` for the SMD, ``A - B diag(g) C`` in
general); the sources only absorb, ``P_source = -sum_j g_j v_j^2 <= 0``, and the loop is
stable for every ``g >= 0``.

Sampled loop (``discrete: true``, the default, as the project's other sampled designs and
ENERGY1A.M's loop): the force is ``-g`` times the velocity sampled at each instant, held
over the period (zero-order hold), closed loop ``Phi - Gamma K``. Between samples the
source can supply energy, and a gain too large for the period (``g T / m`` of order 2 and
more for a mass) makes the loop unstable: such a run completes and says so.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np

from pipeline.control.base import ControllerError, Design, DesignOutcome, DesignProblem, one_or_each
from pipeline.core.primitives import Kind, PlantModel


@dataclass
class DvfSettings:
    """Settings of ``dvf`` (``conf/controller/dvf.yaml``)."""

    # Velocity gain [N s/m] (input units per collocated rate unit): one number for every
    # input, or a list with one per input (in the order of the system's inputs).
    gain: Any = None
    discrete: bool = True  # sampled (zero-order hold of the sampled velocity) or continuous


def collocated_rates(model: PlantModel) -> np.ndarray:
    """``C`` of shape (m, n): ``(C x)_j`` is the rate conjugate to input ``j``, the rate
    whose product with ``u_j`` is the sources' power (a force's mass velocity [m/s]).

    Raises
    ------
    ControllerError
        When the sources' power is not linear in each input (a term in ``u_i u_j``) or an
        input has no collocated rate.
    """
    n, m = model.n_states, model.n_inputs
    sources = [p.power for p in model.primitives if p.kind is Kind.SOURCE]
    total = np.sum(sources, axis=0) if sources else np.zeros((n + m, n + m))
    if np.any(total[n:, n:] != 0):
        raise ControllerError(f"controller 'dvf': the sources of system {model.name!r} have power in the "
                              "inputs alone (u_i u_j terms): no velocity is collocated with an input")
    rates = 2.0 * total[n:, :n]
    for j, name in enumerate(model.input_names):
        if not np.any(rates[j]):
            raise ControllerError(f"controller 'dvf': input {name!r} of system {model.name!r} has no "
                                  "collocated velocity (no source's power is that input times a rate)")
    return rates


def velocity_gains(gain: Any, *, inputs: tuple[str, ...]) -> np.ndarray:
    """``g`` of shape (m,) [N s/m] from one number or one per input, or ControllerError."""
    return one_or_each(gain, key="gain", count=len(inputs), what="input", unit=" [N s/m]", names=inputs,
                       positive=False, why="u = -g v; a negative gain feeds energy in")


def design_dvf(problem: DesignProblem) -> DesignOutcome:
    """Direct velocity feedback ``K = diag(g) C`` (:func:`collocated_rates`), sampled unless
    ``discrete`` is False."""
    settings: DvfSettings = problem.settings
    gains = velocity_gains(settings.gain, inputs=problem.model.input_names)
    gain = gains[:, None] * collocated_rates(problem.model)
    return DesignOutcome(gain=gain, sampled=bool(settings.discrete),
                         info={"velocity_gain_N_s_per_m": gains.tolist()})


DESIGN = Design(name="dvf", design=design_dvf, settings=DvfSettings,
                summary="direct velocity feedback u = -g v at each input (active damping)")
