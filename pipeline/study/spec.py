"""A study's specification: its configuration validated once, typed, and carried through
build, execute and postprocess.

:func:`spec_from_config` turns a composed configuration (Hydra's DictConfig or a plain
mapping shaped like it) into a :class:`StudySpec`, refusing bad input with one line
that names the key. Everything below reads the spec's typed parts: the time grid
(:class:`SimSpec`), the controller (:class:`ControllerSpec`), the supply analysis
(:class:`~pipeline.energy.supply.SupplySpec`). The resolved plain configuration rides
along as :attr:`StudySpec.config`: what a system plug-in builds its model from and what
the run records (its ``config_json`` and config columns). Nothing here writes.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any, Mapping

import numpy as np

from pipeline.control.base import ControllerError
from pipeline.control.designs import SHARED_KEYS
from pipeline.dynamics.simulate import SimulationError
from pipeline.energy.supply import SupplySpec, supply_spec


@dataclass
class SimConfig:
    """The ``sim`` config block (the schema the CLI registers): ``samples`` instants from
    0 to ``horizon`` inclusive; checked into a :class:`SimSpec` by :func:`sim_spec`."""

    horizon: float = 4.0  # [s]
    samples: int = 501  # [-], >= 2; any count, odd or even
    ledger_stride: int = 1  # keep every k-th sample in the ledger/states tables (totals stay exact)


@dataclass(frozen=True)
class SimSpec:
    """The time grid: ``samples`` instants from 0 to ``horizon_s`` inclusive.

    Parameters
    ----------
    horizon_s : float
        [s], > 0.
    samples : int
        [-], >= 2.
    ledger_stride : int
        Keep every k-th sample in the ledger and states tables (totals stay exact), >= 1.
    """

    horizon_s: float
    samples: int
    ledger_stride: int = 1

    @property
    def period_s(self) -> float:
        """The sample period [s]."""
        return self.horizon_s / (self.samples - 1)


@dataclass(frozen=True)
class ControllerSpec:
    """The ``controller`` block, checked.

    Parameters
    ----------
    design : str
        The design asked for (``auto``: the system's default, resolved by the build).
    settings : mapping
        The design's own settings (every key but the shared ``design`` and
        ``force_limit``; :mod:`pipeline.control.designs` types them).
    force_limit : float, optional
        Saturation of a held force [N]; None: none.
    """

    design: str
    settings: Mapping[str, Any]
    force_limit: float | None = None


@dataclass(frozen=True, eq=False)
class StudySpec:
    """One study's configuration, validated once.

    Parameters
    ----------
    system : str
        The system's name (a registered plug-in; checked by the build).
    sim : SimSpec
    controller : ControllerSpec
    supply : SupplySpec or None
        The supply analysis the run adds (None: ``supply.enabled`` false).
    recording : bool
        A recording is written (``recording.enabled``).
    config : dict
        The resolved plain configuration, read-only: what the system's plug-in builds
        from (its ``system`` and ``ic`` blocks, the ``disturbance`` block its inputs
        read) and what the run records.
    """

    system: str
    sim: SimSpec
    controller: ControllerSpec
    supply: SupplySpec | None
    recording: bool
    config: Mapping[str, Any]


def plain_config(cfg: Any) -> dict:
    """A composed configuration as a plain dict, resolved (a plain mapping is returned as
    a dict without a copy of its values: it is only read)."""
    try:
        from omegaconf import DictConfig, OmegaConf

        if isinstance(cfg, DictConfig):
            return OmegaConf.to_container(cfg, resolve=True)  # type: ignore[return-value]
    except ImportError:  # pragma: no cover - omegaconf is a dependency
        pass
    return dict(cfg)


def sim_spec(sim: Mapping[str, Any]) -> SimSpec:
    """The ``sim`` block, checked (SimulationError: one line naming the key)."""
    horizon, samples = sim["horizon"], sim["samples"]
    if not (isinstance(horizon, (int, float)) and math.isfinite(horizon) and horizon > 0):
        raise SimulationError(f"sim.horizon must be a positive time [s], got {horizon}")
    if not isinstance(samples, int) or samples < 2:
        raise SimulationError(f"sim.samples must be an integer >= 2 (t = 0 and the horizon), got {samples}")
    stride = sim.get("ledger_stride", 1)
    if not isinstance(stride, int) or stride < 1:
        raise SimulationError(f"sim.ledger_stride must be an integer >= 1, got {stride}")
    return SimSpec(horizon_s=float(horizon), samples=int(samples), ledger_stride=int(stride))


def controller_spec(ctl: Mapping[str, Any]) -> ControllerSpec:
    """The ``controller`` block, checked (ControllerError: one line naming the key)."""
    for key in ("q", "poles"):
        values = ctl.get(key)
        if values is None:
            continue
        try:
            finite = bool(np.all(np.isfinite(np.asarray(values, dtype=float))))
        except (TypeError, ValueError):
            finite = False
        if not finite:
            raise ControllerError(f"controller.{key} must hold finite numbers, got {values}")
    # The design takes its own settings from the block (pipeline.control.designs).
    settings = {key: value for key, value in ctl.items() if key not in SHARED_KEYS}
    return ControllerSpec(design=ctl["design"], settings=settings, force_limit=ctl.get("force_limit"))


def spec_from_config(cfg: Any) -> StudySpec:
    """Validate a composed configuration once and type it.

    Parameters
    ----------
    cfg : DictConfig or mapping
        Shaped like the CLI's composed configuration (``system``, ``controller``, ``ic``,
        ``sim``, ``supply``, ``recording``, ...).

    Raises
    ------
    SimulationError, ControllerError, SupplyError
        With one line that names what is wrong. What needs the system's model (its
        parameters, the supply's channel names, the disturbance's inputs) is checked when
        the study is built (:func:`pipeline.study.build.build_study`).
    """
    plain = plain_config(cfg)
    sim = sim_spec(plain["sim"])
    return StudySpec(system=plain["system"]["name"], sim=sim, controller=controller_spec(plain["controller"]),
                     supply=supply_spec(plain.get("supply")),
                     recording=bool((plain.get("recording") or {}).get("enabled", False)), config=plain)
