"""``controller=dlqr``: discrete LQR on the ZOH plant, as ENERGY1A.M (thesis section 3.1).

``Q = diag(q)`` (identity when ``q`` is null), ``R = r I_m``; a sampled loop.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Optional

from pipeline.control.base import Design, DesignOutcome, DesignProblem, linear_quadratic, state_weight


@dataclass
class DlqrSettings:
    """Settings of ``dlqr`` (``conf/controller/dlqr.yaml``)."""

    q: Optional[list[float]] = None  # diagonal state weight, one entry per state; identity when null
    r: float = 1.0  # input weight, R = r I [1/N^2]


def design_dlqr(problem: DesignProblem) -> DesignOutcome:
    """Discrete LQR on the ZOH plant (ENERGY1A.M): ``Q = diag(q)`` or I, ``R = r I_m``."""
    settings: DlqrSettings = problem.settings
    return linear_quadratic(problem, qmat=state_weight(q=settings.q, n=problem.n_states), r=settings.r,
                            sampled=True)


DESIGN = Design(name="dlqr", design=design_dlqr, settings=DlqrSettings,
                summary="discrete LQR on the zero-order-hold plant (Q = diag(q), R = r I)")
