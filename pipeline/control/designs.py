"""Full-state-feedback controllers of the thesis (section 3.1, ENERGY1A.M), for any
number of inputs.

Every design returns a :class:`FeedbackLaw` ``u = -K x``, either *sampled* (the input
is computed at each sample and held between samples: zero-order hold, as ENERGY1A.M
simulates it) or *continuous*. Each design is one function of a :class:`DesignProblem`,
listed by name in :data:`DESIGNS`; :func:`design_controller` looks the name up there and
adds what every design shares (the closed-loop poles, the force limit). The designs:

- ``dlqr``: discrete LQR on the ZOH plant, ``Q = I`` by default, ``R = r I_m``;
- ``place``: s-plane poles mapped by ``z = exp(s T)``, ZOH plant; by default
  (:func:`default_poles`) the thesis' ``-1, -2`` for two states (the SMD), and for a
  larger plant its own modes, each damped to a damping ratio of at least 0.7;
- ``lqr``: continuous LQR, ``Q = I`` by default, ``R = r I_m``;
- ``energy_lqr``: LQR whose state weight is the stored energy, ``x^T Q x = W`` (for the
  SMD ``Q = 1/2 diag(k, m)``; for a chain ``1/2 diag(K, M)``), derived from the model's
  storage primitives; sampled (dlqr) by default, continuous with ``discrete=False``;
- ``none``: open loop.

A plant with ``m`` inputs gets ``R = r I_m`` for the scalar input weight ``r`` (every
input in the same units, e.g. N); ``K`` has shape ``(m, n)``.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Callable

import warnings

import numpy as np
import scipy.linalg

from pipeline.core.primitives import Kind, PlantModel


class ControllerError(ValueError):
    """A controller cannot be designed for the given plant and settings."""


@dataclass(frozen=True)
class FeedbackLaw:
    """``u = -K x``, sampled with a zero-order hold or continuous.

    Parameters
    ----------
    design : str
        Name of the design (a key of :data:`DESIGNS`).
    gain : ndarray, shape (m, n)
        Feedback gain ``K`` [input units per state unit].
    sampled : bool
        True for a zero-order-hold loop updated every sample period.
    force_limit : float or None
        Symmetric saturation of every held input [N]; only for sampled loops.
    info : dict
        Design facts worth storing (weights, requested poles, closed-loop poles).
    """

    design: str
    gain: np.ndarray
    sampled: bool
    force_limit: float | None = None
    info: dict = field(default_factory=dict)


@dataclass(frozen=True)
class DesignProblem:
    """What a design function is given: the plant, its ZOH discretisation, the settings.

    Parameters
    ----------
    model : PlantModel
        The plant ``x' = A x + B u``, ``n`` states and ``m >= 1`` inputs.
    period : float
        Sample period ``T`` of the ZOH loop [s].
    phi : ndarray, shape (n, n)
        ``exp(A T)``.
    gamma : ndarray, shape (n, m)
        ``int_0^T exp(A t) dt B``.
    q : list of float or None
        Diagonal of the state weight (``dlqr``, ``lqr``); identity when None.
    r : float
        Input weight: ``R = r I_m`` [1/input unit^2], > 0.
    poles : list of float or None
        s-plane poles for ``place`` [1/s]; None for :func:`default_poles`.
    discrete : bool
        ``energy_lqr`` only: sampled (dlqr) when True, continuous when False.
    force_limit : float or None
        Saturation of the held inputs [N] (checked by :func:`design_controller`).
    """

    model: PlantModel
    period: float
    phi: np.ndarray
    gamma: np.ndarray
    q: list[float] | None = None
    r: float = 1.0
    poles: list[float] | None = None
    discrete: bool = True
    force_limit: float | None = None

    @property
    def n_states(self) -> int:
        return self.model.n_states

    @property
    def n_inputs(self) -> int:
        return self.model.n_inputs


@dataclass(frozen=True)
class DesignOutcome:
    """What a design function returns.

    Parameters
    ----------
    gain : ndarray, shape (m, n)
        ``K`` of ``u = -K x``.
    sampled : bool
        True for a ZOH loop.
    info : dict
        Design facts for ``design_json`` (the closed-loop poles are added by
        :func:`design_controller`).
    """

    gain: np.ndarray
    sampled: bool
    info: dict = field(default_factory=dict)


def discretize_zoh(*, a: np.ndarray, b: np.ndarray, period: float) -> tuple[np.ndarray, np.ndarray]:
    """Exact zero-order-hold discretisation (what MATLAB's ``c2d`` does).

    Parameters
    ----------
    a : ndarray, shape (n, n)
    b : ndarray, shape (n, m)
    period : float
        Sample period [s].

    Returns
    -------
    phi : ndarray, shape (n, n)
    gamma : ndarray, shape (n, m)
    """
    n, m = b.shape
    block = np.zeros((n + m, n + m))
    block[:n, :n] = a
    block[:n, n:] = b
    exp = scipy.linalg.expm(block * period)
    return exp[:n, :n], exp[:n, n:]


def energy_weight(model: PlantModel) -> np.ndarray:
    """State weight whose quadratic form is the model's stored energy.

    Returns
    -------
    ndarray, shape (n, n)
        ``Q = 1/2 sum(S_s)`` over the storage primitives, restricted to the states.
    """
    n = model.n_states
    total = sum(p.storage for p in model.primitives if p.kind is Kind.STORAGE)
    return 0.5 * np.asarray(total)[:n, :n]


def input_weight(*, r: float, m: int) -> np.ndarray:
    """``R = r I_m``, shape (m, m), or ControllerError for an r that is not positive.

    Parameters
    ----------
    r : float
        Input weight [1/input unit^2], > 0 and finite.
    m : int
        Number of inputs.
    """
    if np.ndim(r) != 0:
        raise ControllerError(f"controller.r must be positive definite (one number: R = r I), got {r}")
    value = float(r)
    if not np.isfinite(value) or value <= 0:
        raise ControllerError(f"controller.r must be positive definite, got {r}")
    return value * np.eye(m)


def state_weight(*, q: list[float] | None, n: int) -> np.ndarray:
    """``Q = diag(q)`` (identity when None), shape (n, n), or ControllerError."""
    qmat = np.eye(n) if q is None else np.diag(np.asarray(q, dtype=float))
    if qmat.shape != (n, n):
        raise ControllerError(f"controller.q must have {n} diagonal entries, got {len(q or [])}")
    if np.any(np.linalg.eigvalsh(qmat) < 0):
        raise ControllerError("controller.q must be positive semi-definite")
    return qmat


def _dare_doubling(a, b, q, r, *, max_iter: int = 80) -> np.ndarray | None:
    """The discrete Riccati solution by the structure-preserving doubling algorithm.

    For the small plants of a batch sweep this is several times faster than scipy's
    generalised-eigenvalue solver (each step is a few n x n products). Returns None when
    it does not converge or its residual is not at rounding level; the caller then uses
    scipy.
    """
    n = a.shape[0]
    eye = np.eye(n)
    ak, gk, hk = a.copy(), b @ np.linalg.solve(r, b.T), q.copy()
    for _ in range(max_iter):
        try:
            # (I + G H)^-1 [A, G] in one solve.
            w_ag = np.linalg.solve(eye + gk @ hk, np.concatenate([ak, gk], axis=1))
        except np.linalg.LinAlgError:
            return None
        w_a, w_g = w_ag[:, :n], w_ag[:, n:]
        h_next = hk + ak.T @ hk @ w_a
        gk = gk + ak @ w_g @ ak.T
        ak = ak @ w_a
        converged = np.abs(h_next - hk).max() <= 1e-15 * max(1.0, np.abs(h_next).max())
        hk = h_next
        if converged:
            break
    else:
        return None
    p = 0.5 * (hk + hk.T)
    resid = a.T @ p @ a - p - a.T @ p @ b @ np.linalg.solve(r + b.T @ p @ b, b.T @ p @ a) + q
    if not np.all(np.isfinite(p)) or np.abs(resid).max() > 1e-10 * max(1.0, np.abs(p).max()):
        return None
    return p


def _riccati_gain(*, a, b, q, r, discrete: bool) -> np.ndarray:
    # scipy's solvers raise on a Riccati equation with no stabilising solution, which
    # python-control would re-raise less clearly; call them directly.
    try:
        if discrete:
            p = _dare_doubling(a, b, q, r) if a.shape[0] <= 8 else None
            if p is None:
                p = scipy.linalg.solve_discrete_are(a, b, q, r)
            return np.linalg.solve(r + b.T @ p @ b, b.T @ p @ a)
        p = scipy.linalg.solve_continuous_are(a, b, q, r)
        return np.linalg.solve(r, b.T @ p)
    except (np.linalg.LinAlgError, ValueError) as exc:
        raise ControllerError(
            f"the Riccati equation has no stabilising solution for this plant and Q, R ({exc})"
        ) from None


def _linear_quadratic(problem: DesignProblem, *, qmat: np.ndarray, sampled: bool) -> DesignOutcome:
    """LQR with state weight ``qmat`` and ``R = r I_m``: on the ZOH plant when sampled."""
    rmat = input_weight(r=problem.r, m=problem.n_inputs)
    if sampled:
        gain = _riccati_gain(a=problem.phi, b=problem.gamma, q=qmat, r=rmat, discrete=True)
        closed_radius = float(np.max(np.abs(np.linalg.eigvals(problem.phi - problem.gamma @ gain))))
        stabilising = closed_radius < 1.0
    else:
        a, b = problem.model.a, problem.model.b
        gain = _riccati_gain(a=a, b=b, q=qmat, r=rmat, discrete=False)
        stabilising = float(np.max(np.linalg.eigvals(a - b @ gain).real)) < 0.0
    if not stabilising:
        # A solver can return a non-stabilising solution (P = 0 for Q = 0 on an
        # undamped plant): LQR is only defined by the stabilising one.
        raise ControllerError(
            "the Riccati equation has no stabilising solution for this plant and Q, R "
            "(is every undamped mode weighted in Q?)"
        )
    return DesignOutcome(gain=gain, sampled=sampled,
                         info={"q_diag": np.diag(qmat).tolist(), "r": float(problem.r)})


def design_dlqr(problem: DesignProblem) -> DesignOutcome:
    """Discrete LQR on the ZOH plant (ENERGY1A.M): ``Q = diag(q)`` or I, ``R = r I_m``."""
    return _linear_quadratic(problem, qmat=state_weight(q=problem.q, n=problem.n_states), sampled=True)


def design_lqr(problem: DesignProblem) -> DesignOutcome:
    """Continuous LQR in a continuous loop: ``Q = diag(q)`` or I, ``R = r I_m``."""
    return _linear_quadratic(problem, qmat=state_weight(q=problem.q, n=problem.n_states), sampled=False)


def design_energy_lqr(problem: DesignProblem) -> DesignOutcome:
    """LQR weighting the stored energy (:func:`energy_weight`), sampled unless
    ``discrete`` is False; ``controller.q`` is not used."""
    return _linear_quadratic(problem, qmat=energy_weight(problem.model), sampled=problem.discrete)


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
    if problem.poles is None:
        requested = default_poles(problem.model.a).astype(complex)
    else:
        requested = np.atleast_1d(np.asarray(problem.poles, dtype=complex))
        if requested.shape != (n,):
            default = "-1, -2" if n == 2 else f"each mode damped to {DEFAULT_PLACE_DAMPING_RATIO}"
            raise ControllerError(
                f"controller.poles must hold {n} poles (one per state), got {requested.size}; "
                f"controller.poles=null places the default ({default})"
            )
    if np.any(requested.real >= 0):
        raise ControllerError(f"controller.poles must lie in the left half-plane, got {problem.poles}")
    if _pbh_uncontrollable(problem.phi, problem.gamma):
        raise ControllerError("the (A, B) pair is not controllable: poles cannot be placed")
    zpoles = np.exp(requested * problem.period)
    # scipy.signal costs half a second to import (it pulls in scipy.stats); only
    # pole placement needs it.
    import scipy.signal

    shown = [float(v) for v in np.real(requested)] if problem.poles is not None else "(default)"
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


def design_none(problem: DesignProblem) -> DesignOutcome:
    """Open loop: ``K = 0`` (a continuous loop; no input is ever applied)."""
    if problem.force_limit is not None:
        raise ControllerError("controller.force_limit has no effect without a controller")
    return DesignOutcome(gain=np.zeros((problem.n_inputs, problem.n_states)), sampled=False)


#: Every design by name (the ``controller.design`` option).
DESIGNS: dict[str, Callable[[DesignProblem], DesignOutcome]] = {
    "dlqr": design_dlqr,
    "place": design_place,
    "lqr": design_lqr,
    "energy_lqr": design_energy_lqr,
    "none": design_none,
}


def _closed_loop_info(*, closed: np.ndarray, sampled: bool, period: float) -> dict:
    """The closed-loop poles, in the s-plane (and the z-plane for a sampled loop)."""
    eig = np.linalg.eigvals(closed)
    if sampled:
        # s = log(z) / T; a z-pole at 0 (a plant that decays completely within one
        # period) has no finite s-plane image: recorded as null.
        nonzero = np.abs(eig) > 0
        poles_s = np.full(eig.shape, np.nan, dtype=complex)
        poles_s[nonzero] = np.log(eig[nonzero].astype(complex)) / period
    else:
        poles_s = eig.astype(complex)
    return {
        "closed_loop_poles_real_per_s": [float(v) if np.isfinite(v) else None for v in poles_s.real],
        "closed_loop_poles_imag_rad_per_s": [float(v) if np.isfinite(v) else None for v in poles_s.imag],
        "closed_loop_poles_z": [[float(v.real), float(v.imag)] for v in eig.astype(complex)] if sampled else None,
    }


def design_controller(
    *,
    design: str,
    model: PlantModel,
    period: float,
    q: list[float] | None = None,
    r: float = 1.0,
    poles: list[float] | None = None,
    discrete: bool = True,
    force_limit: float | None = None,
) -> FeedbackLaw:
    """Design a full-state-feedback law for ``model`` by the design called ``design``.

    Parameters
    ----------
    design : str
        A key of :data:`DESIGNS`: ``dlqr``, ``place``, ``lqr``, ``energy_lqr``, ``none``.
    model : PlantModel
        ``n`` states, ``m`` inputs (``m >= 1`` for every design but ``none``).
    period : float
        Sample period of the ZOH loop [s] (also the simulation's sample spacing).
    q : list of float, optional
        Diagonal of the state weight (``dlqr``, ``lqr``), ``n`` entries; identity by default.
    r : float
        Input weight (LQR designs), > 0: ``R = r I_m`` [1/input unit^2].
    poles : list of float, optional
        ``n`` real s-plane poles for ``place`` [1/s] (default: :func:`default_poles`).
    discrete : bool
        ``energy_lqr`` only: sampled (dlqr) when True, continuous when False.
    force_limit : float, optional
        Saturation of every held input [N], sampled loops only.

    Returns
    -------
    FeedbackLaw
        Gain of shape (m, n); ``info`` holds the design's weights or poles and the
        closed-loop poles.

    Raises
    ------
    ControllerError
        With one line: an unknown design (naming the known ones), a plant without
        inputs, bad weights or poles, a force limit where it cannot act.
    """
    try:
        designer = DESIGNS[design]
    except (KeyError, TypeError):
        raise ControllerError(
            f"unknown controller design {design!r} (known: {', '.join(DESIGNS)})"
        ) from None
    n, m = model.n_states, model.n_inputs
    if design != "none" and m == 0:
        raise ControllerError(f"controller {design!r} needs an input; system {model.name!r} has none")
    if force_limit is not None and not force_limit > 0:
        raise ControllerError(f"controller.force_limit must be positive [N], got {force_limit}")
    phi, gamma = discretize_zoh(a=model.a, b=model.b, period=period)
    outcome = designer(DesignProblem(model=model, period=period, phi=phi, gamma=gamma, q=q, r=r,
                                     poles=poles, discrete=discrete, force_limit=force_limit))
    if force_limit is not None and not outcome.sampled:
        raise ControllerError("controller.force_limit needs a sampled (ZOH) loop")
    gain = outcome.gain
    closed = (phi - gamma @ gain) if outcome.sampled else (model.a - model.b @ gain)
    info = {**outcome.info, **_closed_loop_info(closed=closed, sampled=outcome.sampled, period=period)}
    return FeedbackLaw(design=design, gain=np.asarray(gain, float), sampled=outcome.sampled,
                       force_limit=force_limit, info=info)
