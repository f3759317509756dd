"""``controller=statespace``: any linear controller, given by its matrices.

The controller (docs "Your own controller"), with ``n_c`` states and the ``p`` measured
signals ``y`` as its inputs:

    x_c' = A x_c + B y,  u = C x_c + D y        (continuous: no ``dt``)
    x_c[k+1] = A x_c[k] + B y_k,  u_k = C x_c[k] + D y_k   (sampled: ``dt`` [s])

A sampled controller reads ``y`` at each sample instant and its output is held until the
next (zero-order hold); its ``dt`` must be the loop's sample period
``sim.horizon / (sim.samples - 1)``. A static gain is ``D`` alone (no ``A``, ``B``,
``C``): ``u = D y``, the same loop as a state-feedback design with ``K = -D C_y``. The
controller starts at ``x_c = 0``.

The matrices come from ``controller.file`` (a ``.npz`` or MATLAB ``.mat`` file holding
``A``, ``B``, ``C``, ``D`` and optionally ``dt`` or ``Ts`` [s]; ``D`` alone for a gain; a
missing ``D`` is zero), or from ``controller.a``, ``controller.b``, ``controller.c``,
``controller.d``, ``controller.dt`` in the configuration (lists of rows), never both.
``dt`` 0 or absent is a continuous controller, as in MATLAB and python-control.

``controller.outputs`` names the measured signals (default: the full state, in the
order of the system's ``state_names``): states, inputs, or a port's ``<primitive>.effort``
or ``<primitive>.flow`` (:func:`pipeline.control.output_feedback.measurable_signals`).
The loop the study builds is the augmented one, ``[x; x_c]`` (with the held input when
sampled, :mod:`pipeline.dynamics.loop`): the controller's states store no physical
energy, and the actuators' power is the sources' as for every design.

:func:`statespace_law` is the same design from matrices in Python (for the library API).
"""

from __future__ import annotations

import hashlib
import logging
import os
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Optional, Sequence

import numpy as np

from pipeline.control.base import ControllerError, Design, DesignOutcome, DesignProblem, FeedbackLaw
from pipeline.control.output_feedback import (
    LinearController,
    Measurement,
    fold_measurement,
    linear_controller,
    measurement,
)
from pipeline.core.primitives import PlantModel

log = logging.getLogger(__name__)

#: The arrays a controller file may hold (``Ts``: MATLAB's name of the sample time).
FILE_ARRAYS = ("A", "B", "C", "D", "dt", "Ts")

#: A sampled controller's ``dt`` may differ from the loop's period by this much (relative) [-].
PERIOD_RTOL = 1e-9


@dataclass
class StatespaceSettings:
    """Settings of ``statespace`` (``conf/controller/statespace.yaml``)."""

    file: Optional[str] = None  # .npz or .mat holding A, B, C, D (and dt [s]); or give a, b, c, d here
    a: Any = None  # A, n_c x n_c (a list of rows) [1/s continuous, - sampled]
    b: Any = None  # B, n_c x p (p measured signals)
    c: Any = None  # C, m x n_c (m plant inputs)
    d: Any = None  # D, m x p [input units per signal unit]; D alone is a static gain
    dt: Optional[float] = None  # sample period of a sampled controller [s]; null or 0: continuous
    outputs: Optional[list[str]] = None  # the measured signals y (null: the full state)


def read_controller_file(file: Any) -> tuple[dict[str, np.ndarray], str]:
    """The controller arrays of ``controller.file`` and the path read.

    Raises
    ------
    ControllerError
        A missing, unreadable or unsupported file, or one with none of ``A``, ``B``,
        ``C``, ``D`` (naming what it holds).
    """
    if not isinstance(file, (str, os.PathLike)) or not str(file):
        raise ControllerError(f"controller.file must be the path of an .npz or .mat file, got {file!r}")
    path = Path(file)
    if not path.is_file():
        raise ControllerError(f"controller.file: no file {path}")
    suffix = path.suffix.lower()
    if suffix not in (".npz", ".mat"):
        raise ControllerError(f"controller.file: {path} is not an .npz or .mat file")
    try:
        if suffix == ".npz":
            with np.load(path, allow_pickle=False) as data:
                arrays = {key: data[key] for key in data.files}
        else:
            import scipy.io

            arrays = {key: value for key, value in scipy.io.loadmat(str(path)).items() if not key.startswith("__")}
    except Exception as exc:  # noqa: BLE001 - any reader failure is an unreadable file
        raise ControllerError(f"controller.file: cannot read {path} as {suffix} ({type(exc).__name__}: {exc})"
                              .replace("\n", " ")) from None
    if not any(key in arrays for key in ("A", "B", "C", "D")):
        found = ", ".join(sorted(arrays)) or "nothing"
        raise ControllerError(f"controller.file {path}: no array A, B, C or D (found: {found}); give D for a "
                              "static gain, or A, B, C (and D) for a dynamic controller")
    return arrays, str(path)


def _content_hash(ctl: LinearController) -> str:
    """SHA-256 of the controller's matrices and period as float64 (what the run used)."""
    digest = hashlib.sha256()
    for arr in (ctl.a, ctl.b, ctl.c, ctl.d, np.array([ctl.dt or 0.0])):
        digest.update(str(arr.shape).encode())
        digest.update(np.ascontiguousarray(arr, dtype=np.float64).tobytes())
    return digest.hexdigest()


def _matrices(settings: StatespaceSettings) -> tuple[dict[str, Any], str | None]:
    inline = {key: getattr(settings, key.lower()) for key in ("A", "B", "C", "D")}
    inline["dt"] = settings.dt
    given = [f"controller.{key.lower()}" for key, value in inline.items() if value is not None]
    if settings.file is not None:
        if given:
            raise ControllerError(f"controller.file and {', '.join(given)} both given: the matrices come from one "
                                  "place (set the others to null)")
        arrays, where = read_controller_file(settings.file)
        dt = arrays.get("dt", arrays.get("Ts"))
        return {"A": arrays.get("A"), "B": arrays.get("B"), "C": arrays.get("C"), "D": arrays.get("D"),
                "dt": dt}, where
    if not any(inline[key] is not None for key in ("A", "B", "C", "D")):
        raise ControllerError("controller=statespace needs controller.file, or the matrices controller.d (a static "
                              "gain) or controller.a, controller.b, controller.c (and controller.d)")
    return inline, None


def controller_outcome(*, period: float, controller: LinearController, measured: Measurement,
                       force_limit: float | None = None, state_names: Sequence[str] | None = None,
                       info: dict | None = None, design: str = "statespace") -> DesignOutcome:
    """The design outcome of a checked controller acting on ``measured``: the loop
    ``u = C_c x_c - K x`` (:func:`pipeline.control.output_feedback.fold_measurement`),
    sampled when the controller has a ``dt`` (which must be ``period``).

    Raises
    ------
    ControllerError
        A ``dt`` that is not the loop's period, or a force limit on a controller whose
        measured signals read the input.
    """
    if controller.dt is not None and abs(controller.dt - period) > PERIOD_RTOL * period:
        raise ControllerError(f"controller {design!r}: its sample period dt = {controller.dt:g} s is not the loop's "
                              f"{period:g} s (sim.horizon / (sim.samples - 1)); choose sim.samples to match")
    if force_limit is not None and measured.feedthrough:
        raise ControllerError(f"controller.force_limit with controller.outputs reading an input "
                              f"({', '.join(n for n, row in zip(measured.names, measured.d) if np.any(row))}): "
                              "the saturated loop is not defined; measure states or ports without the input")
    gain, dynamics = fold_measurement(controller=controller, measured=measured, state_names=state_names)
    sampled = controller.dt is not None
    own = np.linalg.eigvals(controller.a) if controller.n_states else np.zeros(0, complex)
    stable = bool(np.all(np.abs(own) < 1.0)) if sampled else bool(np.all(own.real < 0.0))
    if controller.n_states and not stable:
        log.warning("controller %r is unstable on its own (a pole at %s)", design,
                    own[np.argmax(np.abs(own) if sampled else own.real)])
    facts = {
        "outputs": list(measured.names),
        "controller_states": int(controller.n_states),
        "controller_dt_s": controller.dt,
        "controller_poles": [[float(v.real), float(v.imag)] for v in own],
        "controller_stable": stable,
        "controller_sha256": _content_hash(controller),
        **(info or {}),
    }
    return DesignOutcome(gain=gain, sampled=sampled, info=facts, dynamics=dynamics)


def design_statespace(problem: DesignProblem) -> DesignOutcome:
    """The controller of ``controller.file`` or of ``controller.a`` .. ``controller.dt``,
    on the signals ``controller.outputs``."""
    settings: StatespaceSettings = problem.settings
    arrays, where = _matrices(settings)
    measured = measurement(problem.model, settings.outputs)
    controller = linear_controller(a=arrays["A"], b=arrays["B"], c=arrays["C"], d=arrays["D"], dt=arrays["dt"],
                                   n_outputs=measured.n_outputs, n_inputs=problem.n_inputs,
                                   where=f"controller.file {where}: " if where else "controller.")
    return controller_outcome(period=problem.period, controller=controller, measured=measured,
                              force_limit=problem.force_limit, info={"file": where})


def statespace_law(*, model: PlantModel, period: float, d: Any = None, a: Any = None, b: Any = None,
                   c: Any = None, dt: float | None = None, outputs: Sequence[str] | None = None,
                   force_limit: float | None = None) -> FeedbackLaw:
    """The ``statespace`` design from matrices (the library API's route).

    Parameters
    ----------
    model : PlantModel
    period : float
        The loop's sample period [s] (a sampled controller's ``dt`` must equal it).
    d : array_like, shape (m, p)
        ``D`` [input units per signal unit]; zero when None (then ``a``, ``b``, ``c`` are needed).
    a, b, c : array_like, optional
        ``A`` (n_c, n_c), ``B`` (n_c, p), ``C`` (m, n_c) of a dynamic controller.
    dt : float, optional
        Sample period of a sampled controller [s]; None: continuous.
    outputs : sequence of str, optional
        The measured signals (None: the full state).
    force_limit : float, optional
        Saturation of the held inputs [N] (sampled only).

    Returns
    -------
    FeedbackLaw
        With :attr:`~pipeline.control.base.FeedbackLaw.dynamics` for a dynamic controller.
    """
    from pipeline.control.designs import design_controller

    def plain(value):
        return None if value is None else np.asarray(value, dtype=float)

    settings = StatespaceSettings(a=plain(a), b=plain(b), c=plain(c), d=plain(d), dt=dt,
                                  outputs=None if outputs is None else list(outputs))
    return design_controller(design="statespace", model=model, period=period, settings=settings,
                             force_limit=force_limit)


DESIGN = Design(name="statespace", design=design_statespace, settings=StatespaceSettings,
                summary="any linear controller from its matrices A, B, C, D (a file or the config), on measured signals")
