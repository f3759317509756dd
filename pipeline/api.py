"""Run a study from Python, for notebooks and scripts: no command line, no Hydra job.

>>> from pipeline.api import run_study
>>> out = run_study(["system=smd", "controller=place", "system.zeta=0.5"])
>>> out.status, out.totals[["primitive", "energy_end_J"]]

Or a model of one's own, a python-control ``StateSpace`` and which of its signals are the
effort and flow of which component (:func:`run_model`; docs "Analyse your own
structure", "From Python"):

>>> import control, numpy as np
>>> from pipeline.api import Dissipator, Source, Storage, run_model
>>> plant = control.ss([[0, 1], [-1, -0.2]], [[0], [1]], [[0, 0.2]], [[0]],
...                    states=["x", "v"], inputs=["F"], outputs=["damper_force"])
>>> out = run_model(plant, [Storage("mass", energy=1.0, of="v"), Storage("spring", energy=1.0, of="x"),
...                         Dissipator("damper", effort="damper_force", flow="v"),
...                         Source("force", effort="F", flow="v")],
...                 controller="dlqr", x0=[0.1, 0.0], time=np.linspace(0, 4, 401))
>>> out.to_pandas("totals"); out.plot()

The overrides are the command line's (``python -m pipeline`` takes the same ones), so a
notebook and a sweep describe a study in one language. With ``store=`` the run is also
written to a store, exactly as the command line writes it (:mod:`pipeline.io.writer`);
without, nothing is written. Frames follow the store's schema (docs/concepts.md "Conventions").
The configuration is composed as the command line composes it
(:mod:`pipeline.config.composition`); nothing here imports the command line.
"""

from __future__ import annotations

import functools
from datetime import datetime, timezone
from pathlib import Path
from typing import Any, Mapping, Sequence

import numpy as np

from pipeline.study.result import StudyResult
from pipeline.systems.declared import Coupling, Dissipator, Source, Storage

__all__ = ["Coupling", "Dissipator", "Source", "Storage", "StudyOutput", "compose_config", "run_model", "run_study"]

#: The tables :meth:`StudyOutput.to_pandas` gives.
TABLES = ("totals", "ledger", "states", "allocation", "runs")


class StudyOutput:
    """A study's result and its frames (pandas), as the store would hold them.

    Attributes
    ----------
    result : StudyResult
        The simulated study and its exact ledger (arrays; see :mod:`pipeline.study.result`).
    run_id : str
        The run's id (also when it was not stored).
    store_root : Path or None
        The store it was written to, None when not stored.
    recording : Path or None
        Its rerun recording, when one was written.
    """

    def __init__(self, *, result: StudyResult, run_id: str, store_root: Path | None,
                 recording: Path | None, meta: dict):
        self.result = result
        self.run_id = run_id
        self.store_root = store_root
        self.recording = recording
        self._meta = meta

    @property
    def status(self) -> str:
        """The most severe condition the run met: ``overflow``, ``unstable``,
        ``rating_exceeded``, ``inexact`` (in that order), or ``ok`` (docs/concepts.md "Conventions",
        "Status"); :attr:`status_detail` lists every one."""
        return self.result.status

    @property
    def status_detail(self) -> str:
        """Every condition the run met, most severe first, each ``<status>: <why>``, then
        its notes (``note: ...``), joined by ``"; "``."""
        return self.result.status_detail

    @functools.cached_property
    def runs(self):
        """The run's row of the runs table, shape (1, columns)."""
        from pipeline.io.tables import runs_table

        return runs_table([self.result.runs_row(run_id=self.run_id, meta=self._meta)],
                          configs=[self.result.study.config]).to_pandas()

    @functools.cached_property
    def ledger(self):
        """The ledger table: one row per kept sample and primitive (``power_W``,
        ``energy_J``, ``energy_simpson_J``, ``stored_J``)."""
        from pipeline.io.schema import table_schema
        from pipeline.io.tables import build_table

        return build_table(self.result.ledger_columns(run_id=self.run_id), table_schema("ledger")).to_pandas()

    @functools.cached_property
    def totals(self):
        """The totals table: one row per primitive (energy at the end, whole-transient
        total, shares, gross supplied and absorbed, peak power)."""
        from pipeline.io.schema import table_schema
        from pipeline.io.tables import build_table

        return build_table(self.result.totals_columns(run_id=self.run_id), table_schema("totals")).to_pandas()

    @functools.cached_property
    def allocation(self):
        """The allocation table (whole-transient energy matrices), None for a loop
        without one (unstable, saturating, overflowed)."""
        if self.result.allocation is None:
            return None
        from pipeline.io.tables import allocation_table

        return allocation_table(self.result.allocation, run_id=self.run_id).to_pandas()

    @functools.cached_property
    def states(self):
        """The states table: one row per kept sample and channel (the states, then the
        inputs, ``value`` in each channel's unit)."""
        from pipeline.io.schema import table_schema
        from pipeline.io.tables import build_table

        return build_table(self.result.states_columns(run_id=self.run_id), table_schema("states")).to_pandas()

    def to_pandas(self, table: str = "totals"):
        """One of the run's tables as a pandas DataFrame, as the store would hold it.

        Parameters
        ----------
        table : str
            ``totals`` (one row per primitive), ``ledger`` (per sample and primitive),
            ``states``, ``allocation`` (None for a loop without one) or ``runs``.
        """
        if table not in TABLES:
            raise ValueError(f"to_pandas: no table {table!r} (tables: {', '.join(TABLES)})")
        return getattr(self, table)

    def plot(self, *, figsize: tuple[float, float] = (8.0, 6.0)):
        """The power [W] and cumulative energy [J] of every primitive of the balance
        (storage, dissipators, sources) over time, in two panels.

        Labels and colours are the system's (its ``display``: a declared component's
        ``label`` and ``color``); others get the name and a colour of the cycle.

        Returns
        -------
        matplotlib.figure.Figure
            Not shown (no pyplot): a notebook displays it, ``fig.savefig`` writes it.
        """
        from matplotlib.figure import Figure

        from pipeline.core.primitives import Kind

        led = self.result.ledger
        display = dict(getattr(self.result.study.system_plugin, "display", None) or {})
        fig = Figure(figsize=figsize, layout="constrained")
        power_ax, energy_ax = fig.subplots(2, 1, sharex=True)
        from matplotlib.colors import to_hex

        shown = [i for i, p in enumerate(led.primitives) if p.kind in (Kind.STORAGE, Kind.DISSIPATOR, Kind.SOURCE)]
        # The cycle's colours, less those the declared components take.
        taken = {to_hex(d.color) for d in display.values() if d.color}
        cycle = [c for c in (to_hex(f"C{j}") for j in range(10)) if c not in taken] or ["#7f7f7f"]
        free = iter(cycle * (len(shown) // len(cycle) + 1))
        for i in shown:
            prim = led.primitives[i]
            look = display.get(prim.name)
            label = f"{look.label if look else prim.name} ({prim.kind.value})"
            color = look.color if look and look.color else next(free)
            power_ax.plot(led.time_s, led.power_W[:, i], color=color, label=label)
            energy_ax.plot(led.time_s, led.energy_J[:, i], color=color, label=label)
        power_ax.set_ylabel("power [W]")
        energy_ax.set_ylabel("energy since t = 0 [J]")
        energy_ax.set_xlabel("time [s]")
        power_ax.legend(fontsize="small", ncol=2)
        power_ax.set_title(f"{self.result.study.system}, {self.result.study.law.design}: {self.status}")
        return fig


def compose_config(overrides: Sequence[str] = ()):
    """The resolved configuration the command line would run for ``overrides``
    (:func:`pipeline.config.composition.compose_config`).

    Raises
    ------
    ValueError
        One line naming what is wrong (an unknown option, a misspelt key, a bad value).
    """
    from pipeline.config.composition import compose_config as compose

    return compose(overrides, job_name="notebook")


def run_study(overrides: Sequence[str] = (), *, store: str | Path | None = None,
              recording: bool = False) -> StudyOutput:
    """Build, simulate and account one study; optionally write it to a store.

    Parameters
    ----------
    overrides : sequence of str
        Command-line overrides (``["system=smd", "system.zeta=0.5"]``); empty for the
        default study. A ``batch.*`` sweep is the command line's (``python -m pipeline``).
    store : str or Path, optional
        Store root to write the run to (as ``python -m pipeline store.root=...``); None
        writes nothing.
    recording : bool
        Also write the rerun recording (only with ``store``).

    Returns
    -------
    StudyOutput
        ``.result`` (arrays), ``.ledger``, ``.totals``, ``.runs``, ``.allocation`` (frames).

    Raises
    ------
    ValueError
        Bad input, with one line naming what is wrong; nothing is written.
    """
    from pipeline.config.schemas import unknown_keys
    from pipeline.io.schema import StoreError
    from pipeline.io.store import check_store_id, new_run_id, store_for_writing
    from pipeline.io.writer import run_metadata, write_result
    from pipeline.study.build import InputError, build_study
    from pipeline.study.result import execute_study, recorded_overrides
    from pipeline.study.spec import spec_from_config

    overrides = list(overrides)
    if store is not None:
        overrides.append(f"store.root={store}")
    overrides.append(f"recording.enabled={'true' if recording and store is not None else 'false'}")
    cfg = compose_config(overrides)
    if cfg.batch.parameter:
        raise ValueError("run_study runs one study; run a batch with python -m pipeline batch.parameter=...")
    unknown = unknown_keys(cfg)
    if unknown:
        raise ValueError(unknown[0])
    try:
        study = build_study(spec_from_config(cfg))
        target = store_for_writing(study.config["store"]) if store is not None else None
        if study.config.get("sweep_id") is not None:
            check_store_id(str(study.config["sweep_id"]), what="sweep_id")
    except (*InputError, StoreError) as exc:
        raise ValueError(str(exc)) from None
    result = execute_study(study)
    if target is not None:
        written = write_result(result, store=target, overrides=recorded_overrides(overrides))
        run_id, rec, meta, root = written.run_id, written.recording, written.meta, target.root
    else:
        # Not stored: the runs row the store would hold, under an id of the same form.
        created = datetime.now(timezone.utc)
        run_id, rec, root = new_run_id(now=created), None, None
        meta = run_metadata(result, created_utc=created, overrides=recorded_overrides(overrides))
    return StudyOutput(result=result, run_id=run_id, store_root=root, recording=rec, meta=meta)


# --------------------------------------------------------------------- a model of one's own
def _plant_of(plant: Any):
    """The plant's matrices and labels (a python-control ``StateSpace``, continuous)."""
    from pipeline.systems.declared import DeclarationError, plant_signals

    if not all(hasattr(plant, key) for key in ("A", "B", "C", "D")):
        raise DeclarationError(f"plant: give a control.StateSpace (A, B, C, D), got {type(plant).__name__}")
    dt = getattr(plant, "dt", 0)
    if dt not in (0, None):
        raise DeclarationError(f"plant: a continuous StateSpace is needed (dt = 0), got dt = {dt}; the time "
                               "grid's period samples the loop")
    return plant_signals(a=plant.A, b=plant.B, c=plant.C, d=plant.D,
                         states=getattr(plant, "state_labels", None), inputs=getattr(plant, "input_labels", None),
                         outputs=getattr(plant, "output_labels", None))


def _grid(time: Any):
    """The time grid as the study's (:class:`~pipeline.study.spec.SimSpec`)."""
    from pipeline.dynamics.simulate import SimulationError
    from pipeline.study.spec import SimSpec

    try:
        t = np.asarray(time, dtype=float)
    except (TypeError, ValueError):
        raise SimulationError(f"time must be an array of sample instants [s], got {time!r}") from None
    if t.ndim != 1 or t.size < 2 or not np.all(np.isfinite(t)):
        raise SimulationError(f"time must be a 1-D array of at least 2 finite instants [s], got shape {t.shape}")
    if t[0] != 0.0 or not t[-1] > 0:
        raise SimulationError(f"time must start at 0 and grow, got {t[0]:.6g} to {t[-1]:.6g} s")
    even = np.linspace(0.0, t[-1], t.size)
    if np.abs(t - even).max() > 1e-9 * t[-1]:
        raise SimulationError("time must be evenly spaced (np.linspace(0, horizon, samples)): the loop is "
                              "sampled at one period")
    return SimSpec(horizon_s=float(t[-1]), samples=int(t.size))


def _vector(values: Any, *, size: int, what: str) -> np.ndarray:
    from pipeline.dynamics.simulate import SimulationError

    try:
        arr = np.asarray(values, dtype=float).ravel()
    except (TypeError, ValueError):
        raise SimulationError(f"{what} must be {size} numbers, got {values!r}") from None
    if arr.size != size or not np.all(np.isfinite(arr)):
        raise SimulationError(f"{what} must be {size} finite numbers, got {arr.size}")
    return arr


def _controller_model(controller: Any, *, signals: Any, measured: Any, period: float):
    """A python-control StateSpace controller as a :class:`~pipeline.systems.declared.ControllerModel`."""
    from pipeline.systems.declared import ControllerModel, DeclarationError

    if measured is None:
        rows = np.hstack([signals.c, signals.d])
        if rows.shape[0] == 0:
            raise DeclarationError("controller: the plant has no outputs to measure; give measured=[signals]")
    else:
        if isinstance(measured, (str, bytes)) or not hasattr(measured, "__iter__"):
            raise DeclarationError(f"measured must be a list of signals, got {measured!r}")
        rows = np.array([signals.row(sig, what=f"measured[{i}]") for i, sig in enumerate(measured)])
        if rows.size == 0:
            raise DeclarationError("measured: give at least one signal")
    a, b, c, d = (np.atleast_2d(np.asarray(getattr(controller, key), dtype=float)) for key in ("A", "B", "C", "D"))
    nc = a.shape[0] if a.size else 0
    p, m = rows.shape[0], signals.m
    d = d.reshape(m, p) if d.size == m * p else d
    if d.shape != (m, p):
        raise DeclarationError(f"controller: it must map the {p} measured signals to the plant's {m} inputs "
                               f"(D_c {m} x {p}), got D_c of shape {d.shape} (measured=[signals] says what it reads)")
    a = a.reshape(nc, nc)
    b = b.reshape(nc, p) if nc else np.zeros((0, p))
    c = c.reshape(m, nc) if nc else np.zeros((m, 0))
    for key, arr in (("A", a), ("B", b), ("C", c), ("D", d)):
        if not np.all(np.isfinite(arr)):
            raise DeclarationError(f"controller: {key} holds NaN or infinite entries")
    dt = getattr(controller, "dt", 0)
    if dt in (0, None):
        sampled = False
    elif dt is True:
        sampled = True
    else:
        if not abs(float(dt) - period) <= 1e-9 * period:
            raise DeclarationError(f"controller: its period dt = {dt} s is not the time grid's {period:.6g} s")
        sampled = True
    states = tuple(getattr(controller, "state_labels", None) or ())
    names = tuple(f"controller_{s}" for s in states) if len(states) == nc else ()
    return ControllerModel(a=a, b=b, c=c, d=d, measured=rows, sampled=sampled, states=names)


def run_model(plant: Any, components: Sequence[Any], *, x0: Any, time: Any, controller: Any = None,
              settings: Mapping[str, Any] | None = None, sampled: bool = False, measured: Any = None,
              controller_x0: Any = None, force_limit: float | None = None,
              name: str = "statespace") -> StudyOutput:
    """The exact energy flow of a plant of one's own under a controller.

    Parameters
    ----------
    plant : control.StateSpace
        Continuous, ``x' = A x + B u``, ``y = C x + D u``, with its signals' labels
        (``states=``, ``inputs=``, ``outputs=`` of ``control.ss``).
    components : list of Storage, Dissipator, Source, Coupling
        Which signals are the effort and flow of which component, and its role
        (:mod:`pipeline.systems.declared`); they must balance.
    x0 : array_like, shape (n,)
        Initial plant state [state units].
    time : array_like, shape (N,)
        Evenly spaced sample instants from 0 [s] (``np.linspace(0, horizon, N)``); a
        sampled loop's period is their spacing.
    controller : None, str, array_like or control.StateSpace
        None (or ``"none"``): open loop. A design's name (``"dlqr"``, ``"lqr"``,
        ``"place"``, ..., with ``settings``), designed on the plant. A gain ``K``, shape
        (m, n): ``u = -K x``, continuous unless ``sampled``. A ``StateSpace`` from the
        measured signals to the plant's inputs, ``u = C_c x_c + D_c y`` (no minus sign):
        continuous (``dt = 0``) or sampled (``dt`` the grid's period, or True); its states
        store no energy.
    settings : mapping, optional
        The design's settings (``{"r": 0.5, "q": [...]}``, the ``controller.*`` keys).
    sampled : bool
        A gain ``K`` held by a zero-order hold over each period.
    measured : list of signals, optional
        What a ``StateSpace`` controller reads (default: the plant's outputs).
    controller_x0 : array_like, optional
        The controller's initial state (default zero).
    force_limit : float, optional
        Saturation of every held input (a sampled gain or design) [input units].
    name : str
        The run's ``system``.

    Returns
    -------
    StudyOutput
        ``.totals``, ``.ledger``, ``.allocation``, ``.states``, ``.runs`` (frames;
        ``.to_pandas(table)``), ``.plot()``, ``.result`` (arrays).

    Raises
    ------
    ValueError
        Bad input, one line naming what is wrong.
    """
    from pipeline.core.primitives import ModelError
    from pipeline.study.build import InputError, build_model_study
    from pipeline.study.result import execute_study
    from pipeline.study.spec import ControllerSpec, StudySpec
    from pipeline.systems.base import SystemParts
    from pipeline.systems.declared import DeclarationError, DeclaredSystem, declared_model, displays

    try:
        signals = _plant_of(plant)
        sim = _grid(time)
        model = declared_model(signals=signals, components=components, name=name)
        start = _vector(x0, size=model.n_states, what="x0")
        model, start, law, design, design_settings, config_controller = _controller_law(
            controller, model=model, signals=signals, start=start, period=sim.period_s, settings=settings,
            sampled=sampled, measured=measured, controller_x0=controller_x0, force_limit=force_limit)
        config = {"system": {"name": name, "n_states": model.n_states, "n_inputs": model.n_inputs},
                  "controller": config_controller,
                  "ic": {"name": "x0", "x0": start.tolist()},
                  "sim": {"horizon": sim.horizon_s, "samples": sim.samples, "ledger_stride": 1}}
        spec = StudySpec(system=name, sim=sim, controller=ControllerSpec(design=design, settings=design_settings,
                                                                         force_limit=force_limit),
                         supply=None, recording=False, config=config)
        plugin = DeclaredSystem(name=name, display=displays(components))
        study = build_model_study(spec, plugin=plugin, parts=SystemParts(model=model, x0=start, ic_name="x0"),
                                  law=law)
    except (*InputError, DeclarationError, ModelError) as exc:
        raise ValueError(str(exc)) from None
    result = execute_study(study)
    if model.n_inputs > signals.m and result.peak_input is not None:
        result = _plant_input_peak(result, n_inputs=signals.m)
    return _unstored(result, overrides=[])


def _controller_law(controller: Any, *, model: Any, signals: Any, start: np.ndarray, period: float,
                    settings: Mapping[str, Any] | None, sampled: bool, measured: Any, controller_x0: Any,
                    force_limit: float | None):
    """What :func:`run_model`'s ``controller`` makes: the model (with a dynamic
    controller's states appended), the initial state, the law (None: designed by name),
    the design's name and settings, and the ``controller`` block the run records."""
    from pipeline.control.base import FeedbackLaw, closed_loop_info, discretize_zoh
    from pipeline.systems.declared import DeclarationError, with_controller

    law, design, design_settings = None, "none", {}
    config_controller: dict[str, Any] = {"design": "none"}
    is_statespace = controller is not None and all(hasattr(controller, key) for key in ("A", "B", "C", "D"))
    if not is_statespace and (measured is not None or controller_x0 is not None):
        raise DeclarationError("measured and controller_x0 belong to a StateSpace controller")
    if sampled and (is_statespace or controller is None or isinstance(controller, str)):
        raise DeclarationError("sampled=True belongs to a gain K (a design says whether it samples; a "
                               "StateSpace controller by its dt)")
    if isinstance(controller, str):
        design, design_settings = controller, dict(settings or {})
        config_controller = {"design": design, **design_settings, "force_limit": force_limit}
    elif controller is not None and settings:
        raise DeclarationError("settings belong to a design's name (controller='dlqr', settings={...})")
    elif is_statespace:
        ctl = _controller_model(controller, signals=signals, measured=measured, period=period)
        if force_limit is not None:
            raise DeclarationError("force_limit: not with a StateSpace controller (saturate in its model)")
        if ctl.n_states:
            model, gain = with_controller(model, controller=ctl, period=period)
            xc0 = np.zeros(ctl.n_states) if controller_x0 is None else _vector(
                controller_x0, size=ctl.n_states, what="controller_x0")
            start = np.concatenate([start, xc0])
        else:
            gain = -np.linalg.solve(np.eye(signals.m) - ctl.d @ ctl.measured[:, signals.n:],
                                    ctl.d @ ctl.measured[:, :signals.n])
        design = "statespace"
        law = FeedbackLaw(design=design, gain=gain, sampled=ctl.sampled, info={"controller_states": ctl.n_states})
        config_controller = {"design": design, "controller_states": ctl.n_states, "sampled": ctl.sampled}
    elif controller is not None:
        try:
            gain = np.asarray(controller, dtype=float)
        except (TypeError, ValueError):
            raise DeclarationError(f"controller: a design's name, a gain K (m x n) or a control.StateSpace, "
                                   f"got {type(controller).__name__}") from None
        if gain.shape != (model.n_inputs, model.n_states) or not np.all(np.isfinite(gain)):
            raise DeclarationError(f"controller: a gain K must be {model.n_inputs} x {model.n_states} finite "
                                   f"numbers (u = -K x), got shape {gain.shape}")
        if force_limit is not None and not (sampled and force_limit > 0):
            raise DeclarationError("force_limit: a positive limit, with a sampled gain (sampled=True)")
        design = "gain"
        law = FeedbackLaw(design=design, gain=gain, sampled=bool(sampled), force_limit=force_limit)
        config_controller = {"design": design, "sampled": bool(sampled), "force_limit": force_limit}
    if law is not None:
        phi, gamma = discretize_zoh(a=model.a, b=model.b, period=period)
        closed = phi - gamma @ law.gain if law.sampled else model.a - model.b @ law.gain
        law = FeedbackLaw(design=law.design, gain=law.gain, sampled=law.sampled, force_limit=law.force_limit,
                          info={**law.info, **closed_loop_info(closed=closed, sampled=law.sampled,
                                                               period=period)})
    return model, start, law, design, design_settings, config_controller


def _plant_input_peak(result: StudyResult, *, n_inputs: int) -> StudyResult:
    """The result with ``peak_input`` over the plant's inputs only: a sampled dynamic
    controller's held rates (:func:`pipeline.systems.declared.with_controller`) are
    inputs of the loop, not of the plant."""
    import dataclasses

    from pipeline.energy.peaks import modal_path, signal_peak
    from pipeline.energy.signals import LinearSignal

    study = result.study
    integrator = study.loop_energy.integrator
    path = modal_path(integrator=integrator, trajectory=result.trajectory)
    rows = study.loop.signal_map[study.model.n_states:study.model.n_states + n_inputs]
    peak = max(signal_peak(integrator=integrator, trajectory=result.trajectory, signal=LinearSignal(row),
                           resets=study.loop.sampled, path=path).value for row in rows)
    return dataclasses.replace(result, peak_input=peak)


def _unstored(result: StudyResult, *, overrides: Sequence[str]) -> StudyOutput:
    """A result not written to a store: the runs row the store would hold, under an id of
    the same form."""
    from pipeline.io.store import new_run_id
    from pipeline.io.writer import run_metadata

    created = datetime.now(timezone.utc)
    meta = run_metadata(result, created_utc=created, overrides=overrides)
    return StudyOutput(result=result, run_id=new_run_id(now=created), store_root=None, recording=None, meta=meta)
