"""Full-state-feedback controllers of the thesis (section 3.1, ENERGY1A.M).

Every design returns a :class:`FeedbackLaw` ``u = -K x``, either *sampled* (the force
is computed at each sample and held between samples: zero-order hold, as ENERGY1A.M
simulates it) or *continuous*. The designs:

- ``dlqr``: discrete LQR on the ZOH plant, ``Q = I`` by default, ``R = r``;
- ``place``: s-plane poles (default -1, -2) mapped by ``z = exp(s T)``, ZOH plant;
- ``lqr``: continuous LQR;
- ``energy_lqr``: LQR whose state weight is the stored energy, ``x^T Q x = W`` (for the
  SMD ``Q = 1/2 diag(k, m)``), derived from the model's storage primitives; sampled
  (dlqr) by default, continuous with ``discrete=False``;
- ``none``: open loop.
"""

from __future__ import annotations

from dataclasses import dataclass, field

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
        Name of the design (``dlqr``, ``place``, ``lqr``, ``energy_lqr``, ``none``).
    gain : ndarray, shape (m, n)
        Feedback gain ``K`` [input units per state unit].
    sampled : bool
        True for a zero-order-hold loop updated every sample period.
    force_limit : float or None
        Symmetric saturation of the held input [N]; only for sampled loops.
    info : dict
        Design facts worth storing (weights, requested poles, closed-loop poles).
    """

    design: str
    gain: np.ndarray
    sampled: bool
    force_limit: float | None = None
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


def _weights(*, q: list[float] | None, r: float, n: int) -> tuple[np.ndarray, np.ndarray]:
    qmat = np.eye(n) if q is None else np.diag(np.asarray(q, dtype=float))
    if qmat.shape != (n, n):
        raise ControllerError(f"controller.q must have {n} diagonal entries, got {len(q or [])}")
    if np.any(np.linalg.eigvalsh(qmat) < 0):
        raise ControllerError("controller.q must be positive semi-definite")
    rmat = np.atleast_2d(np.asarray(r, dtype=float))
    if not np.all(np.isfinite(rmat)) or np.any(np.linalg.eigvalsh(rmat) <= 0):
        raise ControllerError(f"controller.r must be positive definite, got {r}")
    return qmat, rmat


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


def _check_controllable(a: np.ndarray, b: np.ndarray) -> None:
    n = a.shape[0]
    ctrb = np.hstack([np.linalg.matrix_power(a, i) @ b for i in range(n)])
    if np.linalg.matrix_rank(ctrb) < n:
        raise ControllerError("the (A, B) pair is not controllable: poles cannot be placed")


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
    """Design a full-state-feedback law for ``model``.

    Parameters
    ----------
    design : {"dlqr", "place", "lqr", "energy_lqr", "none"}
    model : PlantModel
    period : float
        Sample period of the ZOH loop [s] (also the simulation's sample spacing).
    q : list of float, optional
        Diagonal of the state weight (``dlqr``, ``lqr``); identity by default.
    r : float
        Input weight (LQR designs), > 0.
    poles : list of float, optional
        s-plane poles for ``place`` [1/s] (real; default ``[-1, -2]``).
    discrete : bool
        ``energy_lqr`` only: sampled (dlqr) when True, continuous when False.
    force_limit : float, optional
        Saturation of the held input [N], sampled loops only.

    Returns
    -------
    FeedbackLaw
    """
    n, m = model.n_states, model.n_inputs
    if design != "none" and m == 0:
        raise ControllerError(f"controller {design!r} needs an input; system {model.name!r} has none")
    if force_limit is not None and not force_limit > 0:
        raise ControllerError(f"controller.force_limit must be positive [N], got {force_limit}")
    a, b = model.a, model.b
    phi, gamma = discretize_zoh(a=a, b=b, period=period)
    info: dict = {}
    if design == "none":
        gain, sampled = np.zeros((m, n)), False
        if force_limit is not None:
            raise ControllerError("controller.force_limit has no effect without a controller")
    elif design in ("dlqr", "lqr", "energy_lqr"):
        if design == "energy_lqr":
            qmat = energy_weight(model)
            _, rmat = _weights(q=None, r=r, n=n)
            sampled = discrete
        else:
            qmat, rmat = _weights(q=q, r=r, n=n)
            sampled = design == "dlqr"
        if sampled:
            gain = _riccati_gain(a=phi, b=gamma, q=qmat, r=rmat, discrete=True)
            closed_radius = float(np.max(np.abs(np.linalg.eigvals(phi - gamma @ gain))))
            stabilising = closed_radius < 1.0
        else:
            gain = _riccati_gain(a=a, b=b, q=qmat, r=rmat, discrete=False)
            stabilising = float(np.max(np.linalg.eigvals(a - b @ gain).real)) < 0.0
        if not stabilising:
            # A solver can return a non-stabilising solution (P = 0 for Q = 0 on an
            # undamped plant): LQR is only defined by the stabilising one.
            raise ControllerError(
                "the Riccati equation has no stabilising solution for this plant and Q, R "
                "(is every undamped mode weighted in Q?)"
            )
        info.update(q_diag=np.diag(qmat).tolist(), r=float(r))
    elif design == "place":
        requested = np.asarray([-1.0, -2.0] if poles is None else poles, dtype=complex)
        if requested.shape != (n,):
            raise ControllerError(f"controller.poles must hold {n} poles, got {len(requested)}")
        if np.any(requested.real >= 0):
            raise ControllerError(f"controller.poles must lie in the left half-plane, got {poles}")
        _check_controllable(phi, gamma)
        zpoles = np.exp(requested * period)
        # scipy.signal costs half a second to import (it pulls in scipy.stats); only
        # pole placement needs it.
        import scipy.signal

        try:
            placed = scipy.signal.place_poles(phi, gamma, zpoles).gain_matrix
        except (ValueError, np.linalg.LinAlgError) as exc:
            raise ControllerError(
                f"controller.poles {[float(v) for v in np.real(requested)]} cannot be placed: {exc}"
            ) from None
        gain, sampled = placed, True
        info.update(poles_s=np.real(requested).tolist())
    else:
        raise ControllerError(f"unknown controller design {design!r}")
    if force_limit is not None and not sampled:
        raise ControllerError("controller.force_limit needs a sampled (ZOH) loop")
    closed = (phi - gamma @ gain) if sampled else (a - b @ gain)
    eig = np.linalg.eigvals(closed)
    if sampled:
        # s = log(z) / T; a z-pole at 0 (a plant that decays completely within one
        # period) has no finite s-plane image: recorded as null.
        nonzero = np.abs(eig) > 0
        poles_s = np.full(eig.shape, np.nan, dtype=complex)
        poles_s[nonzero] = np.log(eig[nonzero].astype(complex)) / period
    else:
        poles_s = eig.astype(complex)
    info["closed_loop_poles_real_per_s"] = [float(v) if np.isfinite(v) else None for v in poles_s.real]
    info["closed_loop_poles_imag_rad_per_s"] = [float(v) if np.isfinite(v) else None for v in poles_s.imag]
    info["closed_loop_poles_z"] = [[float(v.real), float(v.imag)] for v in eig.astype(complex)] if sampled else None
    return FeedbackLaw(design=design, gain=np.asarray(gain, float), sampled=sampled,
                       force_limit=force_limit, info=info)
