"""``controller=energy_lqr``: LQR whose state weight is the stored energy, ``x^T Q x = W``.

For the SMD ``Q = 1/2 diag(k, m)``, for a chain ``1/2 diag(K, M)`` (thesis section 3.1),
derived from the model's storage primitives (:func:`pipeline.control.base.energy_weight`);
sampled (dlqr on the ZOH plant) by default, continuous with ``discrete=False``.
"""

from __future__ import annotations

from dataclasses import dataclass

from pipeline.control.base import Design, DesignOutcome, DesignProblem, energy_weight, linear_quadratic


@dataclass
class EnergyLqrSettings:
    """Settings of ``energy_lqr`` (``conf/controller/energy_lqr.yaml``)."""

    r: float = 1.0  # input weight, R = r I [1/N^2]
    discrete: bool = True  # sampled (dlqr on the ZOH plant) or continuous (lqr)


def design_energy_lqr(problem: DesignProblem) -> DesignOutcome:
    """LQR weighting the stored energy, sampled unless ``discrete`` is False;
    ``controller.q`` is not used."""
    settings: EnergyLqrSettings = problem.settings
    return linear_quadratic(problem, qmat=energy_weight(problem.model), r=settings.r, sampled=settings.discrete)


DESIGN = Design(name="energy_lqr", design=design_energy_lqr, settings=EnergyLqrSettings,
                summary="LQR weighting the stored energy (sampled unless discrete=false)")
