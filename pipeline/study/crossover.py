"""Where a primitive's net energy changes sign along a study parameter (thesis Fig. 4.3).

In the SMD under dlqr (Q = I, R = 1), the force source absorbs net energy at low
damping ratio and adds net energy at high damping ratio: "there is a point
(zeta ~ 0.7) where the force begins to add energy to the system because the control
design requires a response that is faster than possible with the inherent damping".
With the sign convention of docs/concepts.md (positive out of a source) that point is the zero
of the source's net energy as a function of zeta.

:func:`crossover_by_root` finds it by Brent's method on the exact energy, building and
executing the study in-process for each trial value (:func:`compute_energy`; nothing is
written). The configuration is validated once into a
:class:`~pipeline.study.spec.StudySpec`; each trial is derived from it with the parameter
replaced (:func:`pipeline.study.spec.with_setting`). Its result, :class:`Crossover`, is also what the store's readers return for
the same question asked of a stored sweep (:func:`analysis.crossover.crossover_from_sweep`,
which reaches the type through :mod:`pipeline.io.results`).

Which energy (``measure``, :data:`MEASURE_COLUMNS`):

- ``"horizon"``: the energy over the simulated horizon, ``E(t_end)`` (ledger
  ``energy_J`` at the last sample; totals ``energy_end_J``). Fig. 4.3 plots the
  energies ENERGY1A.M integrates over its 0-4 s grid, so this is the thesis' figure.
- ``"transient"``: the exact whole-transient energy ``x0^T W x0`` (ledger ``total_J``;
  totals ``energy_total_J``), independent of the horizon; undefined for unstable or
  saturating loops.
"""

from __future__ import annotations

import logging
import math
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any, Mapping

if TYPE_CHECKING:
    from pipeline.study.spec import StudySpec

log = logging.getLogger(__name__)

#: ``measure`` -> the totals column holding the same figure.
MEASURE_COLUMNS = {"horizon": "energy_end_J", "transient": "energy_total_J"}


@dataclass(frozen=True)
class Crossover:
    """A sign change of a primitive's energy along a parameter.

    Parameters
    ----------
    parameter : str
        The parameter varied (a runs column such as ``zeta``, or a dotted config key
        such as ``system.zeta``).
    primitive : str
        The primitive whose energy changes sign.
    measure : str
        ``horizon`` or ``transient`` (see the module docstring), or the name of the
        column the sweep values came from when that is all that is known.
    method : str
        ``sweep_interpolation`` or ``brentq``.
    estimate : float
        Parameter value at which the energy is zero [unit of the parameter].
    lower, upper : float
        Parameter values bracketing the sign change (the sweep points either side,
        or the bracket handed to the root finder) [unit of the parameter].
    value_lower, value_upper : float
        The energy at ``lower`` and ``upper`` [J] (opposite signs, or one is zero).
    direction : str
        ``rising`` when the energy goes from negative to positive as the parameter
        grows (a source that stops absorbing net energy and starts adding it),
        ``falling`` for the reverse.
    evaluations : int
        Energies evaluated to find it (sweep points used, or root-finder calls).
    """

    parameter: str
    primitive: str
    measure: str
    method: str
    estimate: float
    lower: float
    upper: float
    value_lower: float
    value_upper: float
    direction: str
    evaluations: int

    @property
    def width(self) -> float:
        """Width of the bracket, ``upper - lower`` [unit of the parameter]."""
        return self.upper - self.lower


def _direction(first: float, second: float) -> str:
    """``rising`` when the energy grows from ``first`` to ``second`` [J], else ``falling``."""
    return "rising" if second > first else "falling"


def _study_spec(config: Any) -> "StudySpec":
    """``config`` validated once (a StudySpec is returned as it is)."""
    from pipeline.study.spec import StudySpec, spec_from_config

    return config if isinstance(config, StudySpec) else spec_from_config(config)


def compute_energy(
    *,
    config: "StudySpec | Mapping[str, Any]",
    parameter: str,
    value: float,
    primitive: str,
    measure: str = "horizon",
) -> float:
    """Exact energy of one primitive for one parameter value, simulated in-process.

    Parameters
    ----------
    config : StudySpec, mapping or DictConfig
        The study (:func:`pipeline.study.spec.spec_from_config`), or a full configuration
        to make it from (what Hydra composes); not modified.
    parameter : str
        Dotted config key to set, e.g. ``system.zeta``.
    value : float
        Value to give it [unit of the parameter].
    primitive : str
        Ledger name of the primitive, e.g. ``force``.
    measure : {"horizon", "transient"}
        Energy over the simulated horizon, or over the whole transient.

    Returns
    -------
    float
        The primitive's energy [J] (sign convention of docs/concepts.md).

    Raises
    ------
    ValueError
        For an unknown measure or primitive, or ``transient`` on a loop that has no
        whole-transient total (unstable, overflowing or saturating).
    """
    # Imported here, not at the top: the store's readers import this module for
    # Crossover alone (through pipeline.io.results) and need not load the study builder.
    from pipeline.study.build import build_study
    from pipeline.study.result import execute_study
    from pipeline.study.spec import with_setting

    if measure not in MEASURE_COLUMNS:
        raise ValueError(f"measure must be one of {sorted(MEASURE_COLUMNS)}, got {measure!r}")
    result = execute_study(build_study(with_setting(_study_spec(config), parameter, float(value))))
    ledger = result.ledger
    if primitive not in ledger.names:
        raise ValueError(f"model has no primitive {primitive!r}; it has {', '.join(ledger.names)}")
    index = ledger.index(primitive)
    if measure == "horizon":
        return float(ledger.energy_J[-1, index])
    if ledger.total_J is None:
        raise ValueError(
            f"no whole-transient energy at {parameter} = {value:g} (status {result.status}); "
            "use measure='horizon'"
        )
    return float(ledger.total_J[index])


def crossover_by_root(
    *,
    config: "StudySpec | Mapping[str, Any]",
    parameter: str = "system.zeta",
    primitive: str = "force",
    measure: str = "horizon",
    bracket: tuple[float, float] = (0.0, 1.5),
    xtol: float = 1e-10,
) -> Crossover:
    """Zero of a primitive's exact energy along a parameter, by Brent's method.

    Every trial value builds and executes the study in-process
    (:func:`pipeline.study.build.build_study`, :func:`pipeline.study.result.execute_study`,
    a few milliseconds each for the SMD); nothing is written.

    Parameters
    ----------
    config : StudySpec, mapping or DictConfig
        The study, or its configuration (validated once), e.g. the thesis' Fig. 4.3
        settings: SMD, dlqr (Q = I, R = 1), x0 = (0.1 m, 0 m/s), 4 s over 501 samples.
    parameter : str
        Dotted config key, e.g. ``system.zeta`` [-].
    primitive : str
        Ledger name of the primitive, e.g. ``force``.
    measure : {"horizon", "transient"}
        See the module docstring.
    bracket : tuple of float
        Parameter values between which the energy changes sign [unit of the parameter].
    xtol : float
        Absolute tolerance on the parameter [unit of the parameter].

    Returns
    -------
    Crossover
        ``method="brentq"``; ``lower``/``upper`` are the bracket handed in.

    Raises
    ------
    ValueError
        If the energy has the same sign at both ends of ``bracket``.
    """
    import scipy.optimize

    lower, upper = (float(b) for b in bracket)
    calls = 0
    study = _study_spec(config)

    def energy(x: float) -> float:
        nonlocal calls
        calls += 1
        return compute_energy(config=study, parameter=parameter, value=x, primitive=primitive, measure=measure)

    v_lo, v_hi = energy(lower), energy(upper)
    if v_lo == 0.0 or v_hi == 0.0:
        root = lower if v_lo == 0.0 else upper
    elif math.copysign(1.0, v_lo) == math.copysign(1.0, v_hi):
        raise ValueError(
            f"{primitive} energy ({measure}) has the same sign at {parameter} = {lower:g} "
            f"({v_lo:.4g} J) and {upper:g} ({v_hi:.4g} J); give a bracket around the sign change"
        )
    else:
        root = scipy.optimize.brentq(energy, lower, upper, xtol=xtol)
    log.info("crossover of %s (%s) at %s = %.10g after %d evaluations", primitive, measure, parameter, root, calls)
    return Crossover(
        parameter=parameter,
        primitive=primitive,
        measure=measure,
        method="brentq",
        estimate=float(root),
        lower=lower,
        upper=upper,
        value_lower=v_lo,
        value_upper=v_hi,
        direction=_direction(v_lo, v_hi),
        evaluations=calls,
    )


__all__ = ["Crossover", "MEASURE_COLUMNS", "compute_energy", "crossover_by_root"]
