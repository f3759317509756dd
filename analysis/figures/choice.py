"""Which run a figure reads, and how its caption names it (run choice, x0 and point
labels, sweep captions)."""

from __future__ import annotations

import math
from pathlib import Path
from typing import Callable, Sequence

import numpy as np
import pandas as pd

from analysis import plots
from analysis.figures.registry import MissingRunError
from analysis.loaders import load_runs
from analysis.selection import (latest_experiment_sweep, read_config_value, select_latest_run, select_latest_sweep,
                                sweep_members, x0_key)


def experiment_hint(experiments: Sequence[str]) -> str:
    """How to make a run of the first of ``experiments`` (every experiment a figure
    names has its ``conf/experiment/<name>.yaml``: tests/analysis/test_analysis_figures.py)."""
    return f"run `python -m pipeline +experiment={experiments[0]}` first"


def pick_run(
    root: Path,
    *,
    experiments: Sequence[str],
    predicate: Callable[[pd.Series], bool] | None = None,
    hint: str | None = None,
) -> pd.Series:
    """The runs row a figure is drawn from (see the module docstring).

    Raises
    ------
    MissingRunError
        With ``hint`` (default: :func:`experiment_hint`).
    """
    runs = load_runs(root)
    row = select_latest_run(runs, experiments=experiments, predicate=predicate)
    if row is None:
        raise MissingRunError(hint or experiment_hint(experiments))
    return row


def describe_run(run: pd.Series) -> str:
    """One line naming a run and its settings, for captions (the actual x0, not the
    name of the ``ic`` option it started from: a sweep over ``ic.x0`` keeps the name)."""
    parts = [f"run {run['run_id']}"]
    if isinstance(run.get("experiment"), str):
        parts.append(f"experiment {run['experiment']}")
    parts.append(f"{run['system']}, controller {run['controller']}")
    x0 = format_x0(run)
    if x0:
        parts.append(x0)
    zeta = run.get("zeta")
    if zeta is not None and not (isinstance(zeta, float) and math.isnan(zeta)):
        parts.append(f"\u03b6 = {zeta:g}")
    ratio = run.get("n_ratio")
    if ratio is not None and not (isinstance(ratio, float) and math.isnan(ratio)):
        parts.append(f"N = {ratio:g}")
    if isinstance(run.get("opamp_model"), str):
        parts.append(f"op-amp {run['opamp_model']}")
    parts.append(f"{int(run['samples'])} samples over {run['horizon_s']:g} s")
    if run.get("status") != "ok":
        parts.append(f"status {run.get('status')}")
    return " \u00b7 ".join(parts)


def _state_symbols(run: pd.Series, size: int) -> list[tuple[str, str]] | None:
    """(symbol, SI unit) of each entry of a run's plant state, when its system is known."""
    system = run.get("system")
    if system == "smd" and size == 2:
        return [("x", "m"), ("v", "m/s")]
    if system == "chain" and size % 2 == 0:
        half = size // 2
        return [(f"x{i + 1}", "m") for i in range(half)] + [(f"v{i + 1}", "m/s") for i in range(half)]
    modes = run.get("n_modes")
    if system == "bpe" and modes is not None and np.isfinite(modes) and 2 * int(modes) <= size:
        m = int(modes)
        return ([(f"q{i + 1}", "m") for i in range(m)] + [(f"q\u0307{i + 1}", "m/s") for i in range(m)]
                + [(f"v{i + 1}", "V") for i in range(size - 2 * m)])
    return None


def format_x0(run: pd.Series, *, prefix: bool = True, rest: bool = True) -> str:
    """The initial state a run started from, from its ``x0`` column.

    Parameters
    ----------
    run : pandas.Series
        One row of the runs table.
    prefix : bool
        Start with ``x0 = `` / ``x0: ``.
    rest : bool
        Say ``(other states 0)`` when entries were left out.

    Returns
    -------
    str
        ``x0 = (0.1 m, 0 m/s)`` for the SMD; for a larger state its non-zero entries,
        ``x0: q1 = 12.5 mm (other states 0)`` (BPE: modal displacements q, velocities
        q\u0307, voltages v; chain: positions x, velocities v); ``""`` without an x0.
    """
    x0 = run.get("x0")
    if x0 is None or (isinstance(x0, float) and math.isnan(x0)):
        return ""
    values = np.ravel(np.asarray(x0, dtype=float))
    if values.size == 0:
        return ""
    symbols = _state_symbols(run, values.size)
    if symbols is None:
        return ("x0 = " if prefix else "") + f"({x0_key(values)})"
    if values.size == 2:
        text = ", ".join(f"{v:g} {unit}" for v, (_, unit) in zip(values, symbols))
        return ("x0 = " if prefix else "") + f"({text})"
    shown = [f"{sym} = {plots.format_quantity(float(v), unit=unit)}" for v, (sym, unit) in zip(values, symbols) if v]
    if not shown:
        return ("x0 = " if prefix else "") + "0"
    note = " (other states 0)" if rest and len(shown) < values.size else ""
    return ("x0: " if prefix else "") + ", ".join(shown) + note


#: Suffix of a state name -> its unit, for axis labels (``position_m`` -> ``position [m]``).
_STATE_UNITS = (("_m_per_s", "m/s"), ("_V", "V"), ("_m", "m"))


def state_label(name: str) -> str:
    """An axis label for a state name of the store (``modal_velocity_1_m_per_s`` ->
    ``modal velocity 1 [m/s]``)."""
    for suffix, unit in _STATE_UNITS:
        if name.endswith(suffix):
            return f"{name[:-len(suffix)].replace('_', ' ')} [{unit}]"
    return name.replace("_", " ")


def format_w0(run: pd.Series) -> str:
    """``W(0) = 5 mJ`` for a runs row."""
    return f"W(0) = {plots.format_quantity(float(run['initial_energy_J']), unit='J')}"


def is_bpe_loop(run: pd.Series, *, loop: str) -> bool:
    if run.get("system") != "bpe":
        return False
    return read_config_value(run, "system.loop", "closed") == loop


def opamp_model(run: pd.Series) -> str | None:
    model = run.get("opamp_model")
    if isinstance(model, str):
        return model
    return read_config_value(run, "system.opamp.model")


def with_note(caption: str, note: str) -> str:
    return f"{caption} \u00b7 {note}" if note else caption


#: Short names of swept keys in point labels (others: their last dotted part).
PARAMETER_SYMBOLS = {"system.circuit.n_ratio": "N", "system.zeta": "\u03b6", "controller.design": "",
                     "ic.mode": "mode"}


def multirun_hint(experiment: str) -> str:
    return f"run `python -m pipeline -m +experiment={experiment}` first"


def point_label(run: pd.Series, parameters: Sequence[str]) -> str:
    """A sweep point named by its swept values (``N = -5``, ``dlqr · \u03b6 = 0.5 · x0 = (0.1 m, 0 m/s)``)."""
    parts = []
    for key in parameters:
        if key == "x0":
            parts.append(format_x0(run, rest=False))
            continue
        value = run.get(key)
        symbol = PARAMETER_SYMBOLS.get(key, key.rsplit(".", 1)[-1])
        text = f"{value:g}" if isinstance(value, (float, np.floating)) else str(value)
        parts.append(f"{symbol} = {text}" if symbol else text)
    return " \u00b7 ".join(parts) if parts else str(run["run_id"])


def sweep_caption(sweep: str, members: pd.DataFrame, parameters: Sequence[str]) -> str:
    first = members.iloc[0]
    varies = ", ".join(parameters) if parameters else "nothing (repeated runs)"
    statuses = ", ".join(f"{count} {status}" for status, count in members["status"].value_counts().items())
    return (f"sweep {sweep}: {len(members)} runs ({members['run_id'].iloc[0]} .. {members['run_id'].iloc[-1]}), "
            f"varying {varies} \u00b7 {first['system']}, {int(first['samples'])} samples over "
            f"{first['horizon_s']:g} s \u00b7 status: {statuses}")


def find_sweep(root: Path, *, experiment: str, system: str, parameter: str, min_points: int = 3
                ) -> tuple[pd.DataFrame, str]:
    """The runs of the newest sweep of ``experiment``, else the newest sweep of ``system``
    over ``parameter`` (a runs column); raises :class:`MissingRunError`."""
    runs = load_runs(root, system=system)
    if runs.empty:
        raise MissingRunError(multirun_hint(experiment))
    runs = runs.assign(x0_text=runs["x0"].map(x0_key))
    sweep = latest_experiment_sweep(runs, experiment) or select_latest_sweep(
        runs, parameter=parameter, system=system, min_points=min_points)
    if sweep is None:
        raise MissingRunError(multirun_hint(experiment) + f" (a {system} sweep over {parameter})")
    return sweep_members(runs, sweep), sweep
