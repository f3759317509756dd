"""``controller=lqr``: continuous LQR in a continuous loop (no sampling of the force).

``Q = diag(q)`` (identity when ``q`` is null), ``R = r I_m``.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Optional

from pipeline.control.base import Design, DesignOutcome, DesignProblem, linear_quadratic, state_weight


@dataclass
class LqrSettings:
    """Settings of ``lqr`` (``conf/controller/lqr.yaml``)."""

    q: Optional[list[float]] = None  # diagonal state weight, one entry per state; identity when null
    r: float = 1.0  # input weight, R = r I [1/N^2]


def design_lqr(problem: DesignProblem) -> DesignOutcome:
    """Continuous LQR in a continuous loop: ``Q = diag(q)`` or I, ``R = r I_m``."""
    settings: LqrSettings = problem.settings
    return linear_quadratic(problem, qmat=state_weight(q=settings.q, n=problem.n_states), r=settings.r,
                            sampled=False)


DESIGN = Design(name="lqr", design=design_lqr, settings=LqrSettings,
                summary="continuous LQR in a continuous loop (Q = diag(q), R = r I)")
