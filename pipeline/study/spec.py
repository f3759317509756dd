"""A study's specification: its configuration validated once, typed, and carried through
build, execute and postprocess.

:func:`spec_from_config` turns a composed configuration (Hydra's DictConfig or a plain
mapping shaped like it) into a :class:`StudySpec`, refusing bad input with one line
that names the key. Everything below reads the spec's typed parts: the time grid
(:class:`SimSpec`), the controller (:class:`ControllerSpec`), the supply analysis
(:class:`~pipeline.energy.supply.SupplySpec`), the system's ``system`` and ``ic`` blocks
as instances of its plug-in's ``config_schema`` and ``ic_schema`` (:func:`typed_block`),
the ``disturbance`` block as a :class:`~pipeline.energy.disturbance.DisturbanceConfig`.
The resolved plain configuration rides along as :attr:`StudySpec.config` for one use
only: what the run records (its ``config_json``, config columns and run metadata).

:func:`with_setting` derives a study from another with one key changed (a design
study's candidate, a crossover's trial value): the typed piece the key belongs to is
replaced along the key's path (:func:`dataclasses.replace`), and the record with it; no
configuration is composed or validated again. Nothing here writes.
"""

from __future__ import annotations

import collections.abc
import dataclasses
import enum
import functools
import math
import re
import types
import typing
from dataclasses import dataclass
from typing import Any, Mapping

import numpy as np

from pipeline.control.base import ControllerError
from pipeline.control.designs import SHARED_KEYS
from pipeline.core.primitives import ModelError
from pipeline.dynamics.simulate import SimulationError
from pipeline.energy.disturbance import DisturbanceConfig, DisturbanceError
from pipeline.energy.supply import SupplyConfig, SupplySpec, supply_spec
from pipeline.systems import get_system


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
        The resolved plain configuration, read-only, kept for the record alone: the
        run's ``config_json`` and config columns, and the run metadata the writer
        reads from it (``experiment``, ``sweep_id``, ``store``, ``recording``). Nothing
        computes from it: a study's numbers come from the typed parts.
    system_config : object
        The ``system`` block, an instance of the plug-in's ``config_schema``
        (what :meth:`~pipeline.systems.base.System.build` builds the model from).
    ic_config : object
        The ``ic`` block, an instance of the plug-in's ``ic_schema``.
    disturbance_config : DisturbanceConfig
        The ``disturbance`` block (its defaults, ``kind: none``, when absent: a run
        recorded before the group existed); checked against the model by
        :func:`pipeline.study.disturbance.disturbance_spec`.
    """

    system: str
    sim: SimSpec
    controller: ControllerSpec
    supply: SupplySpec | None
    recording: bool
    config: Mapping[str, Any]
    system_config: Any = None
    ic_config: Any = None
    disturbance_config: DisturbanceConfig = dataclasses.field(default_factory=DisturbanceConfig)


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


class _Nested(enum.Enum):
    """How a field's value holds nested blocks (``_field_plan``)."""

    NONE = "none"  # a plain value, kept as it is
    BLOCK = "block"  # a dataclass (null: its defaults)
    OPTIONAL_BLOCK = "optional_block"  # Optional of a dataclass (null stays null)
    DICT = "dict"  # dict of str to a dataclass
    LIST = "list"  # list of a dataclass


def _nested(hint: Any) -> tuple[_Nested, type | None]:
    origin, args = typing.get_origin(hint), typing.get_args(hint)
    if dataclasses.is_dataclass(hint):
        return _Nested.BLOCK, hint
    if origin is typing.Union or origin is types.UnionType:  # Optional[X], X | None
        classes = [a for a in args if dataclasses.is_dataclass(a)]
        if len(classes) == 1:
            return _Nested.OPTIONAL_BLOCK, classes[0]
    if origin is dict and len(args) == 2 and dataclasses.is_dataclass(args[1]):
        return _Nested.DICT, args[1]
    if origin is list and args and dataclasses.is_dataclass(args[0]):
        return _Nested.LIST, args[0]
    return _Nested.NONE, None


@functools.cache
def _field_plan(schema: type) -> dict[str, tuple[_Nested, type | None]]:
    """A schema's fields by name, in declaration order, each with how its value holds
    nested blocks and their schema (worked out once per schema: resolving annotations
    costs far more than typing a block)."""
    hints = typing.get_type_hints(schema)
    return {f.name: _nested(hints[f.name]) for f in dataclasses.fields(schema)}


def _unknown(values: Mapping, names: Any) -> list[str]:
    return [str(key) for key in values if key not in names]


def typed_block(schema: type, values: Any, *, where: str, error: type[Exception] = ModelError) -> Any:
    """A configuration block as an instance of its schema (a dataclass).

    The block's structure is checked here: a key the schema does not declare is refused,
    and a block where a mapping belongs. A key the block lacks takes the schema's
    default (``MISSING``, ``"???"``, as Hydra leaves it: the plug-in's own checks name
    it), as does a null where a nested block belongs. Values are kept as they are (Hydra
    has converted the CLI's; their meaning is checked by what reads them), so a typed
    block builds the very model its plain mapping built.

    Parameters
    ----------
    schema : type
        A dataclass (a system's ``config_schema`` or ``ic_schema``, ...); fields typed
        by a dataclass, or a dict, list or Optional of one, are typed in turn.
    values : mapping or instance of ``schema``
        The block (an instance is returned as it is).
    where : str
        The block's dotted name for messages (``system``, ``system.beam``).
    error : type
        The exception raised (one line naming the key).
    """
    if isinstance(values, schema):
        return values
    if not isinstance(values, collections.abc.Mapping):
        raise error(f"{where} must be a mapping of settings ({schema.__name__}), got {values!r}")
    plan = _field_plan(schema)
    if not plan.keys() >= values.keys():
        unknown = _unknown(values, plan)
        raise error(f"{where}.{unknown[0]} is not a setting of {where} (settings: {', '.join(plan)})")
    kwargs = {}
    for name, value in values.items():
        nested, inner = plan[name]
        if nested is _Nested.NONE:
            kwargs[name] = value
        elif value is None:
            if nested is not _Nested.BLOCK:  # a null block (not Optional) takes its defaults
                kwargs[name] = None
        elif nested is _Nested.BLOCK or nested is _Nested.OPTIONAL_BLOCK:
            kwargs[name] = typed_block(inner, value, where=f"{where}.{name}", error=error)
        elif nested is _Nested.DICT and isinstance(value, collections.abc.Mapping):
            kwargs[name] = {key: typed_block(inner, item, where=f"{where}.{name}.{key}", error=error)
                            for key, item in value.items()}
        elif nested is _Nested.LIST and isinstance(value, (list, tuple)):
            kwargs[name] = [typed_block(inner, item, where=f"{where}.{name}[{i}]", error=error)
                            for i, item in enumerate(value)]
        else:
            kwargs[name] = value
    return schema(**kwargs)


def spec_from_config(cfg: Any) -> StudySpec:
    """Validate a composed configuration once and type it.

    Parameters
    ----------
    cfg : DictConfig or mapping
        Shaped like the CLI's composed configuration (``system``, ``controller``, ``ic``,
        ``sim``, ``supply``, ``recording``, ...).

    Raises
    ------
    ModelError, SimulationError, ControllerError, SupplyError, DisturbanceError
        With one line that names what is wrong: an unknown system, a key its schemas do
        not declare, a bad time grid, controller or supply block. What needs the
        system's model (its parameters, the supply's channel names, the disturbance's
        inputs) is checked when the study is built (:func:`pipeline.study.build.build_study`).
    """
    plain = plain_config(cfg)
    sim = sim_spec(plain["sim"])
    name = plain["system"]["name"]
    try:
        plugin = get_system(name)
    except KeyError as exc:
        raise ModelError(exc.args[0]) from None
    return StudySpec(system=name, sim=sim, controller=controller_spec(plain["controller"]),
                     supply=supply_spec(plain.get("supply")),
                     recording=bool((plain.get("recording") or {}).get("enabled", False)), config=plain,
                     system_config=typed_block(plugin.config_schema, plain["system"], where="system"),
                     ic_config=ic_block(plugin, plain["ic"]),
                     disturbance_config=typed_block(DisturbanceConfig, plain.get("disturbance") or {},
                                                    where="disturbance", error=DisturbanceError))


def ic_block(plugin: Any, ic: Any) -> Any:
    """The ``ic`` block as an instance of the system's ``ic_schema``; an ``ic`` made for
    another system (a key this one does not declare) is refused with one line
    (SimulationError) that says so."""
    if isinstance(ic, collections.abc.Mapping) and not _field_plan(plugin.ic_schema).keys() >= ic.keys():
        fields = list(_field_plan(plugin.ic_schema))
        unknown = _unknown(ic, fields)
        if unknown:
            raise SimulationError(f"ic {ic.get('name')!r} is not an initial condition of the {plugin.name} system: "
                                  f"it sets ic.{unknown[0]}, not one of {', '.join(fields)}")
    return typed_block(plugin.ic_schema, ic, where="ic", error=SimulationError)


# --------------------------------------------------------------------- derived studies
_INDEXED = re.compile(r"^(?P<key>[A-Za-z_][\w.]*)\[(?P<index>\d+)\]$")


class SettingError(SimulationError):
    """A key :func:`with_setting` cannot set (not a key of the study, or a list too short);
    its message starts with the key, for the caller to say whose key it is."""


def _replaced(node: Any, path: list[str], index: int | None, value: Any, *, key: str, create: bool = False) -> Any:
    """``node`` with the item at ``path`` (then list item ``index``) set to ``value``:
    a dataclass through :func:`dataclasses.replace`, a mapping as a copy; nothing shared
    is changed. ``create``: a mapping key missing on the way (a record's) is added."""
    if not path:
        if index is None:
            return value
        if not isinstance(node, (list, tuple)) or index >= len(node):
            dotted = key.split("[", 1)[0]
            raise SettingError(f"{key!r}: {dotted} must be a list with an item {index} (give it in full, "
                               f"e.g. {dotted}=[1.0,1.0]), got {node!r}")
        items = list(node)
        items[index] = value
        return items
    head, rest = path[0], path[1:]
    if dataclasses.is_dataclass(node) and not isinstance(node, type):
        if head not in {f.name for f in dataclasses.fields(node)}:
            raise SettingError(f"{key!r} is not a key of the configuration")
        return dataclasses.replace(node, **{head: _replaced(getattr(node, head), rest, index, value, key=key)})
    if node is None and create:
        node = {}
    if not isinstance(node, Mapping) or (head not in node and not create):
        raise SettingError(f"{key!r} is not a key of the configuration")
    out = dict(node)
    out[head] = _replaced(node.get(head), rest, index, value, key=key, create=create)
    return out


def _declares(schema: type, path: list[str]) -> bool:
    """Whether the dataclass ``schema`` declares the dotted ``path`` (through nested schemas)."""
    for i, part in enumerate(path):
        hints = typing.get_type_hints(schema) if dataclasses.is_dataclass(schema) else {}
        if part not in hints:
            return False
        schema = hints[part]
        if i < len(path) - 1 and not dataclasses.is_dataclass(schema):
            return False
    return True


def recorded_setting(spec: StudySpec, key: str) -> Any:
    """The value the record of ``spec`` (:attr:`StudySpec.config`) holds at the dotted
    ``key`` (``name[i]``: the list's item), or None where it has none (a schema default)."""
    match = _INDEXED.match(key)
    dotted, index = (match["key"], int(match["index"])) if match else (key, None)
    node: Any = spec.config
    for part in dotted.split("."):
        if not isinstance(node, Mapping) or part not in node:
            return None
        node = node[part]
    if index is not None:
        return node[index] if isinstance(node, (list, tuple)) and index < len(node) else None
    return node


def with_setting(spec: StudySpec, key: str, value: Any) -> StudySpec:
    """The study ``spec`` with the dotted ``key`` (a list item as ``key[i]``) set to ``value``.

    The typed piece the key belongs to is replaced along its path: ``system.*``,
    ``ic.*`` and ``disturbance.*`` in the typed blocks, ``controller.*`` in the
    controller's settings (``controller.force_limit`` itself); ``sim.*`` and
    ``supply.*`` are checked again from their block (:func:`sim_spec`,
    :func:`~pipeline.energy.supply.supply_spec`). The record (:attr:`StudySpec.config`)
    gets the same value, so the run records what it ran. Any other key is the record's
    alone (``sweep_id``, ``design.objective``).

    Raises
    ------
    SettingError
        The key is not one of the study's (or its list has no such item); the message
        starts with the key.
    SimulationError, SupplyError
        The new ``sim`` or ``supply`` block is refused (one line naming the key).
    """
    match = _INDEXED.match(key)
    dotted, index = (match["key"], int(match["index"])) if match else (key, None)
    group, *path = dotted.split(".")
    typed = group in ("system", "ic", "disturbance", "controller", "sim", "supply")
    if typed and not path:
        raise SettingError(f"{key!r} is not a key of the configuration")
    changes: dict[str, Any] = {}
    if group in ("system", "ic", "disturbance"):
        attr = f"{group}_config"
        changes[attr] = _replaced(getattr(spec, attr), path, index, value, key=key)
    elif group == "controller" and path[0] in SHARED_KEYS:
        if len(path) > 1 or index is not None:
            raise SettingError(f"{key!r} is not a key of the configuration")
        changes["controller"] = dataclasses.replace(spec.controller, **{path[0]: value})
    elif group == "controller":
        settings = _replaced(spec.controller.settings, path, index, value, key=key)
        changes["controller"] = dataclasses.replace(spec.controller, settings=settings)
    elif typed and not _declares(SimConfig if group == "sim" else SupplyConfig, path):
        raise SettingError(f"{key!r} is not a key of the configuration")
    # The record: a plain configuration may lack a key its schema declares (a default).
    record = _replaced(spec.config, [group, *path], index, value, key=key, create=typed)
    if group == "sim":
        changes["sim"] = sim_spec(record["sim"])
    elif group == "supply":
        changes["supply"] = supply_spec(record["supply"])
    elif group == "recording" and path == ["enabled"]:
        changes["recording"] = bool(value)
    return dataclasses.replace(spec, config=record, **changes)
