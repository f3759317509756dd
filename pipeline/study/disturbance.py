"""A study's disturbance: the ``disturbance`` config group, checked, and its mean powers.

:func:`disturbance_spec` turns the typed ``disturbance`` block
(:class:`~pipeline.energy.disturbance.DisturbanceConfig`, :attr:`pipeline.study.spec.StudySpec.disturbance_config`)
into a :class:`DisturbanceSpec` (or None for ``kind: none``) and refuses, with one line, anything that cannot be
computed exactly: an unknown input, a negative spectral density, a harmonic without a
frequency, a saturating controller. :func:`mean_powers` computes the stationary mean
powers of a built study (:mod:`pipeline.energy.disturbance`). Nothing here writes.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np

from pipeline.core.primitives import Kind
from pipeline.dynamics.loop import Loop
from pipeline.energy.disturbance import (DisturbanceConfig, DisturbanceError, DisturbanceInputs, DisturbanceKind,
                                         ExtremeDirections, FrequencySpacing, MeanPowers, NYQUIST_LOCK_RTOL,
                                         extreme_disturbance_directions, frequency_grid, harmonic_mean_powers,
                                         white_noise_mean_powers)
from pipeline.systems.base import SystemParts


@dataclass(frozen=True)
class DisturbanceSpec:
    """A validated disturbance (one of white noise or harmonic).

    Parameters
    ----------
    kind : DisturbanceKind
    inputs : DisturbanceInputs
        The ``d`` forces named by ``disturbance.inputs``, in that order.
    density : ndarray or None, shape (d, d)
        White noise: two-sided spectral density matrix over angular frequency
        [N^2 s/rad].
    amplitude : ndarray or None, shape (d,)
        Harmonic: each force's amplitude [N].
    frequencies_Hz : ndarray or None, shape (K,)
        Harmonic: the forcing frequencies [Hz].
    """

    kind: DisturbanceKind
    inputs: DisturbanceInputs
    density: np.ndarray | None = None
    amplitude: np.ndarray | None = None
    frequencies_Hz: np.ndarray | None = None


@dataclass(frozen=True)
class DisturbanceResult:
    """What a study's disturbance gives: a :class:`MeanPowers` per frequency (one for
    white noise) and, for white noise over several inputs, the directions that make the
    sources absorb the largest and smallest share of the injected power."""

    spec: DisturbanceSpec
    rows: list[MeanPowers]
    source_directions: ExtremeDirections | None = None

    @property
    def max_relative_residual(self) -> float:
        """Worst balance residual over the rows, relative to the injected power [-]."""
        return max((r.relative_residual for r in self.rows), default=0.0)

    @property
    def max_residual_of_scale(self) -> float:
        """Worst balance residual over the rows, relative to each row's balance scale
        (:attr:`MeanPowers.balance_scale_W`) [-]: the figure the ``inexact`` status judges."""
        return max((r.residual_of_scale for r in self.rows), default=0.0)


def _number(value: Any, *, key: str) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value):
        raise DisturbanceError(f"disturbance.{key} must be a finite number, got {value!r}")
    return float(value)


def disturbance_spec(*, config: DisturbanceConfig, plugin: Any, parts: SystemParts,
                     loop: Loop) -> DisturbanceSpec | None:
    """The study's disturbance from its typed block, checked; None for ``kind: none``.

    Parameters
    ----------
    config : DisturbanceConfig
        The ``disturbance`` block (its defaults when the configuration had none: a run
        recorded before the group existed).
    plugin : System
    parts : SystemParts
    loop : Loop

    Raises
    ------
    DisturbanceError
        One line naming the bad setting.
    """
    cfg = config
    try:
        kind = DisturbanceKind(cfg.kind)
    except ValueError:
        raise DisturbanceError(f"disturbance.kind must be one of {', '.join(k.value for k in DisturbanceKind)}, "
                               f"got {cfg.kind!r}") from None
    if kind is DisturbanceKind.NONE:
        return None
    system = plugin.name
    offer = getattr(plugin, "disturbance_inputs", None)
    if offer is None:
        raise DisturbanceError(f"system {system!r} declares no disturbance inputs: use disturbance=none")
    available = offer(disturbance=cfg, parts=parts)
    names = list(cfg.inputs or [])
    if not names:
        raise DisturbanceError(f"disturbance.inputs must name at least one input of system {system!r} "
                               f"(available: {', '.join(available.names)})")
    if len(set(names)) != len(names):
        raise DisturbanceError(f"disturbance.inputs names an input twice: {names}")
    try:
        inputs = available.select(names)
    except KeyError as exc:
        raise DisturbanceError(f"disturbance.inputs: unknown input {exc.args[0]!r} for system {system!r} "
                               f"(available: {', '.join(available.names)})") from None
    if loop.sampled and loop.law.force_limit is not None:
        raise DisturbanceError("controller.force_limit makes the loop nonlinear: a disturbance's mean power is "
                               "exact only without it")
    d = len(names)
    if kind is DisturbanceKind.WHITE_NOISE:
        return DisturbanceSpec(kind=kind, inputs=inputs, density=_density(cfg, d))
    amplitude = _number(cfg.amplitude_N, key="amplitude_N") if cfg.amplitude_N is not None else None
    if amplitude is None or amplitude <= 0:
        raise DisturbanceError(f"disturbance.amplitude_N must be a positive force amplitude [N], got "
                               f"{cfg.amplitude_N!r}")
    frequencies = _frequencies(cfg)
    if loop.sampled:
        turns = 2.0 * frequencies * loop.period
        locked = np.abs(turns - np.round(turns)) <= NYQUIST_LOCK_RTOL * np.maximum(1.0, turns)
        if locked.any():
            raise DisturbanceError(
                f"disturbance: {frequencies[locked][0]:g} Hz is a multiple of the sampled loop's Nyquist frequency "
                f"{0.5 / loop.period:g} Hz, where the mean power depends on the forcing's phase to the samples")
    return DisturbanceSpec(kind=kind, inputs=inputs, amplitude=np.full(d, amplitude), frequencies_Hz=frequencies)


def _density(cfg: DisturbanceConfig, d: int) -> np.ndarray:
    s0, matrix = cfg.s0_N2_s_per_rad, cfg.density_N2_s_per_rad
    if (s0 is None) == (matrix is None):
        raise DisturbanceError("white noise needs exactly one of disturbance.s0_N2_s_per_rad (each input's "
                               "two-sided spectral density [N^2 s/rad]) and disturbance.density_N2_s_per_rad")
    if s0 is not None:
        value = _number(s0, key="s0_N2_s_per_rad")
        if value <= 0:
            raise DisturbanceError(f"disturbance.s0_N2_s_per_rad must be a positive spectral density "
                                   f"[N^2 s/rad], got {s0}")
        return value * np.eye(d)
    try:
        density = np.asarray(matrix, dtype=float)
    except (TypeError, ValueError):
        raise DisturbanceError(f"disturbance.density_N2_s_per_rad must be a {d} x {d} matrix of numbers") from None
    if density.shape != (d, d):
        raise DisturbanceError(f"disturbance.density_N2_s_per_rad must be a {d} x {d} matrix "
                               f"(one row per input), got shape {density.shape}")
    if not np.all(np.isfinite(density)):
        bad = tuple(int(i) for i in np.argwhere(~np.isfinite(density))[0])
        raise DisturbanceError(f"disturbance.density_N2_s_per_rad must hold finite numbers, got "
                               f"{float(density[bad])} at row {bad[0]}, column {bad[1]} (0-based)")
    scale = float(np.abs(density).max())
    if scale == 0 or np.abs(density - density.T).max() > 1e-12 * scale:
        raise DisturbanceError("disturbance.density_N2_s_per_rad must be symmetric and not zero")
    if np.linalg.eigvalsh(density).min() < -1e-12 * scale:
        raise DisturbanceError("disturbance.density_N2_s_per_rad must be positive semi-definite "
                               "(a spectral density matrix)")
    return 0.5 * (density + density.T)


def _frequencies(cfg: DisturbanceConfig) -> np.ndarray:
    grid = cfg.grid
    given = [getattr(grid, k) is not None for k in ("start_Hz", "stop_Hz", "count")]
    single = cfg.frequency_Hz
    if single is None and not any(given):
        raise DisturbanceError("a harmonic disturbance needs disturbance.frequency_Hz or disturbance.grid "
                               "(start_Hz, stop_Hz, count)")
    if single is not None and any(given):
        raise DisturbanceError("give one of disturbance.frequency_Hz and disturbance.grid, not both")
    if single is not None:
        value = _number(single, key="frequency_Hz")
        if value <= 0:
            raise DisturbanceError(f"disturbance.frequency_Hz must be positive [Hz], got {single}")
        return np.array([value])
    if not all(given):
        raise DisturbanceError("disturbance.grid needs all of start_Hz, stop_Hz and count")
    count = grid.count
    if isinstance(count, bool) or not isinstance(count, int):
        raise DisturbanceError(f"disturbance.grid.count must be an integer, got {count!r}")
    try:
        spacing = FrequencySpacing(grid.spacing)
    except ValueError:
        raise DisturbanceError(f"disturbance.grid.spacing must be one of "
                               f"{', '.join(s.value for s in FrequencySpacing)}, got {grid.spacing!r}") from None
    return frequency_grid(start_Hz=_number(grid.start_Hz, key="grid.start_Hz"),
                          stop_Hz=_number(grid.stop_Hz, key="grid.stop_Hz"), count=count, spacing=spacing)


def mean_powers(*, spec: DisturbanceSpec, loop: Loop) -> DisturbanceResult:
    """Every primitive's exact mean power under the study's disturbance.

    Parameters
    ----------
    spec : DisturbanceSpec
    loop : Loop
        Asymptotically stable (the caller checks).

    Returns
    -------
    DisturbanceResult
    """
    if spec.kind is DisturbanceKind.WHITE_NOISE:
        rows = [white_noise_mean_powers(loop=loop, inputs=spec.inputs, density=spec.density)]
        directions = None
        has_source = any(p.kind is Kind.SOURCE for p in loop.model.primitives)
        if len(spec.inputs.names) > 1 and has_source:
            directions = extreme_disturbance_directions(loop=loop, inputs=spec.inputs, primitive=Kind.SOURCE)
        return DisturbanceResult(spec=spec, rows=rows, source_directions=directions)
    rows = harmonic_mean_powers(loop=loop, inputs=spec.inputs, amplitude=spec.amplitude,
                                frequencies_Hz=spec.frequencies_Hz)
    return DisturbanceResult(spec=spec, rows=rows)
