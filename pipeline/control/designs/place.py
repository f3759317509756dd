"""``controller=place``: pole placement on the ZOH plant, s-plane poles mapped by
``z = exp(s T)`` as ENERGY1A.M; by default (:func:`default_poles`) the thesis' ``-1, -2``
for two states (the SMD), and for a larger plant its own modes, each damped to a damping
ratio of at least 0.7.
"""

from __future__ import annotations

import warnings
from dataclasses import dataclass
from typing import Optional

import numpy as np

from pipeline.control.base import ControllerError, Design, DesignOutcome, DesignProblem


@dataclass
class PlaceSettings:
    """Settings of ``place`` (``conf/controller/place.yaml``)."""

    # s-plane poles, one per state [1/s]; null: default_poles (-1, -2 for two states, else
    # every mode damped to a damping ratio of at least 0.7)
    poles: Optional[list[float]] = None


#: Damping ratio the default ``place`` poles give every lightly damped mode [-].
DEFAULT_PLACE_DAMPING_RATIO = 0.7

#: Largest accepted distance of a placed pole from the requested one, relative to the
#: largest requested pole [-] (scipy's placement can stop short of its poles).
PLACE_TOLERANCE = 1e-6


def default_poles(a: np.ndarray) -> np.ndarray:
    """The s-plane poles ``place`` uses when none are given, shape (n,) [1/s].

    - Two states (the SMD): ``-1, -2``, the thesis' (ENERGY1A.M) choice.
    - Any other plant: every open-loop mode keeps its natural frequency ``w = |lambda|``
      and gets a damping ratio of at least :data:`DEFAULT_PLACE_DAMPING_RATIO`
      (``lambda -> w (-0.7 +- j sqrt(1 - 0.7^2))``; better damped pairs and stable real
      poles stay where they are); a real pole at or right of 0 goes to ``-|lambda|``,
      and a pole at 0 to ``-1, -2, ...`` [1/s] in turn. Moving only the damping keeps
      the gain small: with one input, ``-1, ..., -n`` for a 5-mass chain needs gains of
      1e7 and is placed only to 1e-5.

    Parameters
    ----------
    a : ndarray, shape (n, n)
        The continuous plant's state matrix [1/s].
    """
    n = a.shape[0]
    if n == 2:
        return np.array([-1.0, -2.0], dtype=complex)
    zd = DEFAULT_PLACE_DAMPING_RATIO
    eig = np.linalg.eigvals(a)
    # A rigid-body mode's double pole at 0 comes out of eig as two poles of rounding size.
    zero = np.abs(eig) <= 1e-9 * max(1.0, float(np.abs(eig).max(initial=0.0)))
    poles: list[complex] = [complex(-float(k)) for k in range(1, int(zero.sum()) + 1)]
    for lam in eig[~zero]:
        if lam.imag > 0:
            w = abs(lam)
            if -lam.real / w < zd:
                lam = complex(-zd * w, w * np.sqrt(1.0 - zd * zd))
            poles += [complex(lam), complex(lam).conjugate()]
        elif lam.imag == 0:
            poles.append(complex(-abs(lam.real)))
    return np.asarray(poles, dtype=complex)


def _pbh_uncontrollable(a: np.ndarray, b: np.ndarray) -> bool:
    """Popov-Belevitch-Hautus test: True when ``[A - lambda I, B]`` loses rank at an
    eigenvalue. (The Kalman matrix ``[B, AB, ...]`` of a ZOH pair loses rank in float64
    for a few masses and a short period, where ``A`` is close to I.)"""
    n = a.shape[0]
    eye = np.eye(n)
    for lam in np.linalg.eigvals(a):
        sv = np.linalg.svd(np.hstack([a - lam * eye, b.astype(complex)]), compute_uv=False)
        if sv[-1] <= 1e-12 * sv[0]:
            return True
    return False


def _placement_error(*, closed: np.ndarray, requested_z: np.ndarray, period: float) -> float:
    """How far the poles of ``closed`` are from ``requested_z``, paired one to one.

    Returns the largest z-plane distance over ``min(1, T max|s|)``: near ``z = 1``
    (``|dz| = T |z| |ds|``) about the s-plane error relative to the largest requested
    pole, without taking the logarithm of poles that decay within a period.
    """
    import scipy.optimize

    got = np.linalg.eigvals(closed)
    cost = np.abs(got[:, None] - requested_z[None, :])
    rows, cols = scipy.optimize.linear_sum_assignment(cost)
    s_size = float(np.abs(np.log(requested_z.astype(complex))).max()) / period
    scale = min(1.0, period * s_size) or 1.0
    return float(cost[rows, cols].max() / scale)


def design_place(problem: DesignProblem) -> DesignOutcome:
    """Pole placement on the ZOH plant: s-plane poles mapped by ``z = exp(s T)``
    (:func:`default_poles` when none are given)."""
    n = problem.n_states
    poles = problem.settings.poles
    if poles is None:
        requested = default_poles(problem.model.a).astype(complex)
    else:
        requested = np.atleast_1d(np.asarray(poles, dtype=complex))
        if requested.shape != (n,):
            default = "-1, -2" if n == 2 else f"each mode damped to {DEFAULT_PLACE_DAMPING_RATIO}"
            raise ControllerError(
                f"controller.poles must hold {n} poles (one per state), got {requested.size}; "
                f"controller.poles=null places the default ({default})"
            )
    if np.any(requested.real >= 0):
        raise ControllerError(f"controller.poles must lie in the left half-plane, got {poles}")
    if _pbh_uncontrollable(problem.phi, problem.gamma):
        raise ControllerError("the (A, B) pair is not controllable: poles cannot be placed")
    zpoles = np.exp(requested * problem.period)
    # scipy.signal costs half a second to import (it pulls in scipy.stats); only
    # pole placement needs it.
    import scipy.signal

    shown = [float(v) for v in np.real(requested)] if poles is not None else "(default)"
    try:
        with warnings.catch_warnings():
            # Its "convergence was not reached" is judged below, on the poles themselves.
            warnings.simplefilter("ignore", UserWarning)
            placed = scipy.signal.place_poles(problem.phi, problem.gamma, zpoles).gain_matrix
    except (ValueError, np.linalg.LinAlgError) as exc:
        raise ControllerError(f"controller.poles {shown} cannot be placed: {exc}") from None
    error = _placement_error(closed=problem.phi - problem.gamma @ placed, requested_z=zpoles,
                             period=problem.period)
    if not error <= PLACE_TOLERANCE:
        raise ControllerError(
            f"controller.poles {shown} cannot be placed accurately (poles off by {error:.1e} "
            "of their size): too many poles to move that far with these inputs"
        )
    info = {"poles_s": np.real(requested).tolist()}
    if np.any(requested.imag != 0):
        info["poles_s_imag"] = np.imag(requested).tolist()
    return DesignOutcome(gain=placed, sampled=True, info=info)



DESIGN = Design(name="place", design=design_place, settings=PlaceSettings,
                summary="pole placement on the zero-order-hold plant (z = exp(s T))")
