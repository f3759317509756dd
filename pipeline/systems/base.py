"""What a system is to the rest of the project: the :class:`System` protocol.

A system is one physical model offered as a plug-in: the study layer builds it from its
configuration, the store derives the runs table's columns from its :attr:`System.run_fields`,
and nothing else in the package knows its name. See :mod:`pipeline.systems` for the
registry and "Adding a system" in docs/own-structure.md for a walk through the chain system's files.
"""

from __future__ import annotations

import enum
from dataclasses import dataclass, field
from typing import Any, Mapping, Protocol

import numpy as np

from pipeline.core.primitives import PlantModel
from pipeline.dynamics.simulate import SimulationError, Trajectory
from pipeline.energy.ledger import Ledger
from pipeline.energy.loop_energy import LoopEnergy


class FieldType(str, enum.Enum):
    """Type of a runs-table column a system contributes (the store maps it to arrow)."""

    FLOAT = "float64"
    INT = "int32"
    TEXT = "string"
    BOOL = "bool"
    FLOAT_LIST = "list<float64>"
    INT_LIST = "list<int32>"
    TEXT_LIST = "list<string>"


@dataclass(frozen=True)
class RunField:
    """One runs-table column that a system fills for its runs.

    Parameters
    ----------
    name : str
        Column name, with its SI unit as a suffix (``mass_kg``, ``r_f_ohm``).
    type : FieldType
    description : str
        One line for the documentation and ``--help``.
    """

    name: str
    type: FieldType
    description: str = ""


@dataclass(frozen=True)
class SystemParts:
    """What a system builds for one study: its plant model and initial state.

    Parameters
    ----------
    model : PlantModel
    x0 : ndarray, shape (n,)
        Initial plant state (order and units: the model's ``state_names``).
    ic_name : str
        Name of the initial condition (the ``ic`` option).
    context : object, optional
        The system's own data for :meth:`System.postprocess` (geometry, circuit, ...).
    """

    model: PlantModel
    x0: np.ndarray
    ic_name: str
    context: Any = None


@dataclass(frozen=True)
class PostProcessed:
    """What a system adds to a run after the generic ledger.

    Parameters
    ----------
    ledger : Ledger
        The ledger, with any channels the system appends.
    run_fields : dict
        Values of the system's :attr:`System.run_fields` (others go to ``design_json``).
    tables : dict of str to dict
        Stage tables as plain columns (name -> {column: ndarray}), written beside the run.
    notes : list of str
        Lines for ``status_detail`` that are no condition (each shown as ``note: ...``).
    rating_exceeded : bool
        A rating or limit was exceeded (status ``rating_exceeded``).
    rating_notes : list of str
        What was exceeded, one line each (each shown as ``rating_exceeded: ...``).
    extra_states : dict of str to ndarray
        More channels for the states table, each shape (N,).
    """

    ledger: Ledger
    run_fields: dict = field(default_factory=dict)
    tables: dict = field(default_factory=dict)
    notes: list = field(default_factory=list)
    rating_exceeded: bool = False
    rating_notes: list = field(default_factory=list)
    extra_states: dict = field(default_factory=dict)


@dataclass(frozen=True)
class PrimitiveDisplay:
    """How figures show one primitive of a system (its legend label and its colour).

    Parameters
    ----------
    label : str
        Legend and panel text, e.g. ``"op-amp output resistor R_o"``.
    color : str
        A matplotlib colour, e.g. ``"#1f77b4"``; kept across figures.
    """

    label: str
    color: str


class System(Protocol):
    """A physical model as a plug-in.

    Attributes
    ----------
    name : str
        The ``system`` option (``conf/system/<name>.yaml``).
    config_schema : type
        Dataclass that types the ``system`` block (registered as ``<name>_schema``); the
        study makes one instance of it (:func:`pipeline.study.spec.typed_block`) and
        hands it to :meth:`build`.
    ic_schema : type
        Dataclass that types the ``ic`` block for this system (``<name>_ic_schema``).
    default_design : str
        The controller design ``controller=auto`` means for this system.
    run_fields : tuple of RunField
        The runs-table columns this system fills (from its model's ``parameters`` and
        from :meth:`postprocess`); every key the system reports must be declared here.
    stage_tables : dict of str to tuple of RunField
        The stage tables :meth:`postprocess` writes (name -> columns; the store adds a
        ``run_id`` column first). Empty for a system without stage outputs.
    """

    name: str
    config_schema: type
    ic_schema: type
    default_design: str
    run_fields: tuple[RunField, ...]
    stage_tables: Mapping[str, tuple[RunField, ...]]

    # Optional: ``display``, a mapping of primitive name -> PrimitiveDisplay: the label and
    # colour figures give the primitives the system names (read by the analysis through
    # pipeline.io.display); a primitive without one is drawn with a colour made from its
    # name and the name as its label.
    #
    # Optional: ``size_hint(*, system) -> dict | None`` (``states``, ``inputs``, ``channels``,
    # ``model_bytes``), from the typed ``system`` block alone, lets the study refuse, before
    # the build, a model that would not fit in memory (pipeline.study.build).
    #
    # Optional: ``disturbance_inputs(*, disturbance, parts) -> DisturbanceInputs``
    # (pipeline.energy.disturbance; ``disturbance`` the typed DisturbanceConfig block, for a
    # setting such as the BPE's ``position_m``): every external force the system can be
    # driven by, with its plant input matrix E (n, d) and its point's velocity rows (d, n).
    # A system without it refuses a ``disturbance`` other than ``none`` with one line.

    def build(self, *, system: Any, ic: Any) -> SystemParts:
        """Model and initial state from the typed blocks: ``system`` an instance of
        :attr:`config_schema`, ``ic`` of :attr:`ic_schema` (raises ModelError or
        SimulationError with one line naming the bad setting)."""
        ...

    def postprocess(self, *, parts: SystemParts, loop_energy: LoopEnergy, trajectory: Trajectory,
                    ledger: Ledger) -> PostProcessed | None:
        """What the system adds to a simulated run (None: nothing); ``loop_energy`` is the
        study's (its loop, integrator and crossings, already built)."""
        ...


def float_list(values: Any, *, label: str) -> np.ndarray:
    """``values`` as a finite float array, or SimulationError naming ``label``."""
    try:
        arr = np.asarray(list(values), dtype=float)
    except (TypeError, ValueError):
        raise SimulationError(f"{label} must be a list of numbers, got {values!r}") from None
    if not np.all(np.isfinite(arr)):
        raise SimulationError(f"{label} must be finite, got {values!r}")
    return arr


def recorded_ic_name(*, name: Any, choice: str, option_choices: Mapping[str, str]) -> str:
    """The ``ic`` a run records: the option's name, unless the state came from another
    choice than the one that option makes (docs/quickstart.md "What a study is", ``ic``).

    An option such as ``chain_mode`` names a kind of initial state; a run of it given
    ``ic.x0`` (and ``ic.mode=null``) was not started in a mode, and recording
    ``chain_mode`` would say it was. Such a run records the key that set its state
    (``x0``, ``mass``, ``modal_displacement``, ...); the values are in the runs row's
    ``ic.*`` and ``x0`` columns either way.

    Parameters
    ----------
    name : str
        The configuration's ``ic.name``.
    choice : str
        The key that set the state.
    option_choices : mapping
        The system's shipped options (``conf/ic``) and the choice each makes. A name not
        in it (a user's own option) is kept.
    """
    name = str(name)
    return name if option_choices.get(name, choice) == choice else choice
