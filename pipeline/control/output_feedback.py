"""Output feedback: the measured signals a linear controller acts on, its matrices
checked, and the loop ``u = C x_c + D y`` brought to the state-feedback form the loop
layer builds (:class:`pipeline.control.base.ControllerDynamics`).

A controller of ``n_c`` states and ``p`` measured signals ``y``,

    x_c' = A x_c + B y   (continuous)   or   x_c[k+1] = A x_c[k] + B y_k   (sampled),
    u = C x_c + D y,

acts on signals linear in the plant's state and input, ``y = C_y x + D_y u``
(:func:`measurement`): a state (``position_m``), an input (``force_N``), or a port's
effort or flow (``damper.effort``: the damper's force). With ``E = (I - D D_y)^-1`` the
loop is ``u = E C x_c + E D C_y x`` and ``x_c' = (A + B D_y E C) x_c + B (C_y + D_y E D C_y) x``
(:func:`fold_measurement`), exactly; ``I - D D_y`` singular is an algebraic loop
without a solution, refused.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, Sequence

import numpy as np

from pipeline.control.base import ControllerDynamics, ControllerError
from pipeline.core.primitives import PlantModel

#: Suffixes naming a port's signals among the measurable ones (``<primitive>.effort``).
PORT_SIGNALS = ("effort", "flow")


@dataclass(frozen=True)
class Measurement:
    """Measured signals ``y = C_y x + D_y u``.

    Parameters
    ----------
    names : tuple of str, length p
    c : ndarray, shape (p, n)
        ``C_y`` [signal units per state unit].
    d : ndarray, shape (p, m)
        ``D_y`` [signal units per input unit].
    """

    names: tuple[str, ...]
    c: np.ndarray
    d: np.ndarray

    @property
    def n_outputs(self) -> int:
        return len(self.names)

    @property
    def feedthrough(self) -> bool:
        """Whether a measured signal reads an input directly (``D_y != 0``)."""
        return bool(np.any(self.d))


def measurable_signals(model: PlantModel) -> dict[str, np.ndarray]:
    """Every signal a controller may measure by name: its row over ``s = [x; u]``, shape
    (n + m,) each (states, inputs, then each port's effort and flow)."""
    n, m = model.n_states, model.n_inputs
    rows = {name: np.eye(n + m)[i] for i, name in enumerate((*model.state_names, *model.input_names))}
    for prim in model.primitives:
        if prim.effort is not None and prim.flow is not None:
            rows[f"{prim.name}.effort"] = np.asarray(prim.effort, dtype=float)
            rows[f"{prim.name}.flow"] = np.asarray(prim.flow, dtype=float)
    return rows


def measurement(model: PlantModel, names: Sequence[str] | None, *, key: str = "controller.outputs") -> Measurement:
    """The measured signals called ``names`` (None: the full state, ``y = x``).

    Raises
    ------
    ControllerError
        An unknown name (naming the signals there are), a name listed twice, or an
        empty list.
    """
    n, m = model.n_states, model.n_inputs
    if names is None:
        return Measurement(names=tuple(model.state_names), c=np.eye(n), d=np.zeros((n, m)))
    if isinstance(names, str) or not all(isinstance(name, str) for name in names):
        raise ControllerError(f"{key} must be a list of signal names, got {names!r}")
    names = list(names)
    if not names:
        raise ControllerError(f"{key} must name at least one signal (null: the full state)")
    if len(set(names)) != len(names):
        raise ControllerError(f"{key} names a signal twice: {names}")
    rows = measurable_signals(model)
    for name in names:
        if name not in rows:
            raise ControllerError(f"{key}: no signal {name!r} in system {model.name!r} "
                                  f"(signals: {', '.join(rows)})")
    stacked = np.array([rows[name] for name in names]).reshape(len(names), n + m)
    return Measurement(names=tuple(names), c=stacked[:, :n], d=stacked[:, n:])


def matrix(value: Any, *, key: str, shape: tuple[int, int], where: str = "") -> np.ndarray:
    """``value`` as a finite float matrix of ``shape``, or ControllerError (one line).

    A scalar is a 1 x 1 matrix and a flat list a single row or column where ``shape``
    has one; ``shape`` entries of -1 are free (the other array's sizes decide them).
    """
    label = f"{where}{key}"
    try:
        arr = np.asarray(value, dtype=float)
    except (TypeError, ValueError):
        raise ControllerError(f"{label} must be a matrix of numbers, got {value!r}") from None
    rows, cols = shape
    if arr.ndim == 0:
        arr = arr.reshape(1, 1)
    elif arr.ndim == 1:
        if arr.size == 1:
            arr = arr.reshape(1, 1)
        elif rows == 1:
            arr = arr.reshape(1, -1)
        elif cols == 1:
            arr = arr.reshape(-1, 1)
        else:
            want = " x ".join("any" if s < 0 else str(s) for s in shape)
            raise ControllerError(f"{label} must be a {want} matrix (a list of rows), got a flat list of "
                                  f"{arr.size} numbers")
    if arr.ndim != 2 or (rows >= 0 and arr.shape[0] != rows) or (cols >= 0 and arr.shape[1] != cols):
        want = " x ".join("any" if s < 0 else str(s) for s in shape)
        raise ControllerError(f"{label} must be {want} (shape), got {' x '.join(map(str, arr.shape))}")
    if not np.all(np.isfinite(arr)):
        bad = int(arr.size - np.count_nonzero(np.isfinite(arr)))
        raise ControllerError(f"{label} holds {bad} NaN or infinite entries")
    return arr


@dataclass(frozen=True)
class LinearController:
    """A linear controller's matrices, checked: ``n_c`` states, ``p`` inputs (the
    measured signals), ``m`` outputs (the plant's inputs).

    Parameters
    ----------
    a : ndarray, shape (n_c, n_c)
    b : ndarray, shape (n_c, p)
    c : ndarray, shape (m, n_c)
    d : ndarray, shape (m, p)
    dt : float or None
        Sample period [s] of a sampled controller (None: continuous).
    """

    a: np.ndarray
    b: np.ndarray
    c: np.ndarray
    d: np.ndarray
    dt: float | None = None

    @property
    def n_states(self) -> int:
        return self.a.shape[0]


def linear_controller(*, a: Any, b: Any, c: Any, d: Any, dt: Any, n_outputs: int, n_inputs: int,
                      where: str = "controller.") -> LinearController:
    """Check a controller's matrices against the measured signals (``n_outputs`` = p)
    and the plant's inputs (``n_inputs`` = m): ``A`` square, ``B`` (n_c, p), ``C``
    (m, n_c), ``D`` (m, p) (zero when None); a static gain has no ``A``, ``B``, ``C``.

    Raises
    ------
    ControllerError
        One line naming the array and its shape, or NaN and infinity, or a bad ``dt``.
    """
    p, m = n_outputs, n_inputs
    given = [name for name, v in (("A", a), ("B", b), ("C", c)) if v is not None and np.size(v) > 0]
    if given and len(given) < 3:
        missing = [name for name in ("A", "B", "C") if name not in given]
        raise ControllerError(f"{where}: a dynamic controller needs A, B and C; {', '.join(missing)} missing "
                              f"(found {', '.join(given)}; a static gain gives D alone)")
    dmat = np.zeros((m, p)) if d is None else matrix(d, key="D", shape=(m, p), where=where)
    if given:
        amat = matrix(a, key="A", shape=(-1, -1), where=where)
        nc = amat.shape[0]
        if amat.shape[1] != nc:
            raise ControllerError(f"{where}A must be square, got {amat.shape[0]} x {amat.shape[1]}")
        bmat = matrix(b, key="B", shape=(nc, p), where=where)
        cmat = matrix(c, key="C", shape=(m, nc), where=where)
    else:
        amat, bmat, cmat = np.zeros((0, 0)), np.zeros((0, p)), np.zeros((m, 0))
    period = None
    if dt is not None:
        try:
            period = float(np.asarray(dt, dtype=float).reshape(()))
        except (TypeError, ValueError):
            raise ControllerError(f"{where}dt must be one sample period [s], got {dt!r}") from None
        if not (np.isfinite(period) and period >= 0):
            raise ControllerError(f"{where}dt must be a positive sample period [s] (0 or null: continuous), "
                                  f"got {dt!r}")
        # dt = 0 is a continuous controller, as in MATLAB's ss and python-control.
        period = period or None
    return LinearController(a=amat, b=bmat, c=cmat, d=dmat, dt=period)


def fold_measurement(*, controller: LinearController, measured: Measurement,
                     state_names: Sequence[str] | None = None) -> tuple[np.ndarray, ControllerDynamics | None]:
    """The loop ``u = C x_c + D y``, ``y = C_y x + D_y u`` as ``u = C_c x_c - K x`` (module
    docstring).

    Returns
    -------
    gain : ndarray, shape (m, n)
        ``K``.
    dynamics : ControllerDynamics or None
        None for a static controller (no states).

    Raises
    ------
    ControllerError
        When ``I - D D_y`` is singular (the input defined by itself).
    """
    ctl = controller
    m = ctl.d.shape[0]
    if measured.feedthrough:
        loop = np.eye(m) - ctl.d @ measured.d
        if np.linalg.cond(loop) > 1e12:
            raise ControllerError("controller: u = C x_c + D y with y reading u (D_y) is an algebraic loop "
                                  "without a solution (I - D D_y is singular)")
        inverse = np.linalg.inv(loop)
        dk = inverse @ ctl.d @ measured.c
        ck = inverse @ ctl.c
        ak = ctl.a + ctl.b @ measured.d @ ck
        bk = ctl.b @ (measured.c + measured.d @ dk)
    else:
        # y = C_y x: nothing to solve (and a static D = -K on the full state gives K
        # back to the bit).
        dk, ck, ak, bk = ctl.d @ measured.c, ctl.c, ctl.a, ctl.b @ measured.c
    if ctl.n_states == 0:
        return -dk, None
    names = tuple(state_names) if state_names is not None else tuple(
        f"controller_state_{i}" for i in range(1, ctl.n_states + 1))
    return -dk, ControllerDynamics(a=ak, b=bk, c=ck, state_names=names)
