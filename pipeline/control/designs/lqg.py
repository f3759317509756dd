"""``controller=lqg``: a Kalman filter on chosen sensors and LQR on its estimate.

The plant ``x' = A x + B (u + w) `` with white force noise ``w`` on its inputs of
intensity ``W = diag(controller.process_noise)`` [input units^2 s], and the measured
signals ``y = C_y x + D_y u + v`` (``controller.outputs``, default the full state) with
white sensor noise of intensity ``V = diag(controller.sensor_noise)`` [signal units^2 s].
The controller is the observer

    x_hat' = A x_hat + B u + L (y - C_y x_hat - D_y u),   u = -K x_hat

with ``K`` the LQR gain of ``Q = diag(q)`` (identity when null) and ``R = r I``, and ``L``
the Kalman gain, ``L = P C_y^T V^-1`` with ``P`` the stabilising solution of the filter's
Riccati equation ``A P + P A^T - P C_y^T V^-1 C_y P + B W B^T = 0`` (the separation
principle: the closed loop's poles are the regulator's and the filter's).

Sampled (``discrete: true``, the default, the thesis' zero-order-hold loop): on the ZOH
plant ``(Phi, Gamma)``, ``K`` is ``dlqr``'s and ``L`` the one-step predictor's,
``x_hat[k+1] = Phi x_hat[k] + Gamma u_k + L (y_k - C_y x_hat[k] - D_y u_k)``,
``L = Phi P C_y^T (V_d + C_y P C_y^T)^-1``, with the noise sampled exactly: ``W_d =
int_0^T e^{A s} B W B^T e^{A^T s} ds`` (Van Loan) and ``V_d = V / T``. The input
``u_k = -K x_hat[k]`` depends on the samples before ``k`` only (a computation delay of
one sample costs nothing).

The controller's states are the estimates ``estimate_<state>``; the loop is the augmented
one (:mod:`pipeline.control.designs.statespace`). Refused in one line: a plant not
stabilisable from its inputs (LQR) or not detectable from the sensors (the filter), and
bad weights or intensities.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, Optional

import numpy as np
import scipy.linalg

from pipeline.control.base import (
    ControllerError,
    Design,
    DesignOutcome,
    DesignProblem,
    one_or_each,
    linear_quadratic,
    require_stabilisable,
    riccati_gain,
    state_weight,
)
from pipeline.control.designs.statespace import controller_outcome
from pipeline.control.output_feedback import LinearController, Measurement, measurement


@dataclass
class LqgSettings:
    """Settings of ``lqg`` (``conf/controller/lqg.yaml``)."""

    q: Optional[list[float]] = None  # diagonal state weight, one entry per state; identity when null
    r: float = 1.0  # input weight, R = r I [1/N^2]
    discrete: bool = True  # sampled (ZOH; discrete filter and dlqr) or continuous
    outputs: Optional[list[str]] = None  # the measured signals y (null: the full state)
    # White force noise on each input [input units^2 s]: one number or one per input.
    process_noise: Any = None
    # White noise on each measured signal [signal units^2 s]: one number or one per signal.
    sensor_noise: Any = None


def intensities(value: Any, *, key: str, count: int, what: str) -> np.ndarray:
    """``diag`` of a noise intensity from one number or ``count``, all positive, or ControllerError."""
    return one_or_each(value, key=key, count=count, what=what, noun="intensity")


def sampled_noise(*, a: np.ndarray, noise: np.ndarray, period: float) -> np.ndarray:
    """``int_0^T e^{A s} N e^{A^T s} ds``: white noise of intensity ``N`` over one
    period as a discrete covariance (Van Loan 1978), shape (n, n)."""
    n = a.shape[0]
    block = np.zeros((2 * n, 2 * n))
    block[:n, :n] = -a
    block[:n, n:] = noise
    block[n:, n:] = a.T
    big = scipy.linalg.expm(block * period)
    cov = big[n:, n:].T @ big[:n, n:]
    return 0.5 * (cov + cov.T)


def lqg_controller(problem: DesignProblem) -> tuple[LinearController, Measurement, dict]:
    """The LQG controller's matrices on the measured signals, the signals, and its facts.

    Returns
    -------
    controller : LinearController
        ``A_c = A - B K - L (C_y - D_y K)``, ``B_c = L``, ``C_c = -K``, ``D_c = 0`` (the
        ZOH pair for ``A``, ``B`` when sampled; ``dt`` the loop's period then).
    measured : Measurement
    info : dict
    """
    settings: LqgSettings = problem.settings
    model = problem.model
    sampled = bool(settings.discrete)
    measured = measurement(model, settings.outputs)
    w = intensities(settings.process_noise, key="process_noise", count=problem.n_inputs, what="input")
    v = intensities(settings.sensor_noise, key="sensor_noise", count=measured.n_outputs, what="measured signal")
    a, b = (problem.phi, problem.gamma) if sampled else (model.a, model.b)
    # On the plant's own pairs, as the LQR designs check (sampling keeps a mode reachable
    # and visible but at pathological periods, which the Riccati equations then refuse).
    require_stabilisable(a=model.a, b=model.b, discrete=False, period=problem.period,
                         what=f"controller 'lqg' (LQR) on system {model.name!r} from its inputs")
    require_stabilisable(a=model.a.T, b=measured.c.T, discrete=False, period=problem.period,
                         what=f"controller 'lqg' (Kalman filter): system {model.name!r} is not detectable from "
                              f"controller.outputs ({', '.join(measured.names)})")
    regulator = linear_quadratic(problem, qmat=state_weight(q=settings.q, n=problem.n_states), r=settings.r,
                                 sampled=sampled)
    gain = regulator.gain
    noise = model.b @ np.diag(w) @ model.b.T
    if sampled:
        process, sensor = sampled_noise(a=model.a, noise=noise, period=problem.period), np.diag(v) / problem.period
    else:
        process, sensor = noise, np.diag(v)
    try:
        filter_gain = riccati_gain(a=a.T, b=measured.c.T, q=process, r=sensor, discrete=sampled).T
    except ControllerError:
        raise ControllerError("controller 'lqg': the Kalman filter's Riccati equation has no stabilising solution "
                              "(is every undamped mode driven by the process noise through the inputs?)") from None
    error = a - filter_gain @ measured.c
    eig = np.linalg.eigvals(error)
    if not (np.all(np.abs(eig) < 1.0) if sampled else np.all(eig.real < 0.0)):
        raise ControllerError("controller 'lqg': the Kalman filter is not stable (is every undamped mode driven by "
                              "the process noise through the inputs?)")
    controller = LinearController(a=a - b @ gain - filter_gain @ (measured.c - measured.d @ gain), b=filter_gain,
                                  c=-gain, d=np.zeros((problem.n_inputs, measured.n_outputs)),
                                  dt=problem.period if sampled else None)
    info = {**regulator.info, "process_noise": w.tolist(), "sensor_noise": v.tolist(),
            "regulator_gain": gain.tolist(), "filter_gain": filter_gain.tolist()}
    return controller, measured, info


def design_lqg(problem: DesignProblem) -> DesignOutcome:
    """LQR on a Kalman filter's estimate, sampled unless ``discrete`` is False."""
    controller, measured, info = lqg_controller(problem)
    names = [f"estimate_{name}" for name in problem.model.state_names]
    return controller_outcome(period=problem.period, controller=controller, measured=measured,
                              force_limit=problem.force_limit, state_names=names, info=info, design="lqg")


DESIGN = Design(name="lqg", design=design_lqg, settings=LqgSettings,
                summary="LQR on a Kalman filter's estimate from chosen sensors (observer-based output feedback)")
