"""``controller=none``: open loop, ``K = 0`` (no control force is ever applied)."""

from __future__ import annotations

import numpy as np

from pipeline.control.base import ControllerError, Design, DesignOutcome, DesignProblem


def design_none(problem: DesignProblem) -> DesignOutcome:
    """Open loop: ``K = 0`` (a continuous loop; no input is ever applied)."""
    if problem.force_limit is not None:
        raise ControllerError("controller.force_limit has no effect without a controller")
    return DesignOutcome(gain=np.zeros((problem.n_inputs, problem.n_states)), sampled=False)


DESIGN = Design(name="none", design=design_none, settings=None, summary="open loop (K = 0)",
                needs_input=False)
