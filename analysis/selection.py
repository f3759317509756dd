"""Pick runs out of the runs table: the latest run of an experiment, the latest sweep,
a sweep's points and what they vary, a run's configuration and closed-loop poles.

All functions take a runs frame from :func:`analysis.loaders.load_runs` (sorted oldest
first) and return ids, rows or plain values; none reads files.
"""

from __future__ import annotations

import json
import logging
from typing import Any, Callable, Sequence

import numpy as np
import pandas as pd

log = logging.getLogger(__name__)


def read_config(run: pd.Series) -> dict:
    """The resolved configuration a run was made with (its ``config_json``).

    Parameters
    ----------
    run : pandas.Series
        One row of the runs table.

    Returns
    -------
    dict
        Empty when the row has no configuration.
    """
    text = run.get("config_json")
    if not isinstance(text, str) or not text:
        return {}
    return json.loads(text)


def read_config_value(run: pd.Series, key: str, default: Any = None) -> Any:
    """A dotted key (``system.opamp.power_rating``) of a run's configuration.

    Read from the row's ``config_json``, as recorded. The runs table also holds every
    scalar and list key as a column of that dotted name (``run["system.opamp.power_rating"]``),
    typed as the store first typed it; this reads the value the run itself recorded.

    Parameters
    ----------
    run : pandas.Series
        One row of the runs table.
    key : str
        Dotted path into the configuration.
    default : object
        Returned when the key is absent.
    """
    node: Any = read_config(run)
    for part in key.split("."):
        if not isinstance(node, dict) or part not in node:
            return default
        node = node[part]
    return node


def _latest(frame: pd.DataFrame) -> pd.Series | None:
    if frame.empty:
        return None
    if "created_utc" in frame.columns:
        frame = frame.sort_values(["created_utc", "run_id"], kind="stable")
    return frame.iloc[-1]


def select_latest_run(
    runs: pd.DataFrame,
    *,
    experiments: str | Sequence[str] = (),
    predicate: Callable[[pd.Series], bool] | None = None,
    prefer_single: bool = True,
) -> pd.Series | None:
    """The latest run of the first experiment (in order) that has one.

    Parameters
    ----------
    runs : pandas.DataFrame
        Runs table (needs ``run_id``, ``experiment``, ``sweep_id``, ``created_utc``).
    experiments : str or sequence of str
        Experiment names in order of preference (e.g. ``("fig4_6", "fig4_5")`` when
        Fig. 4.6 can be drawn from Fig. 4.5's run).
    predicate : callable, optional
        Fallback when no run of those experiments exists: the latest run for which
        ``predicate(row)`` is true.
    prefer_single : bool
        Prefer runs outside a sweep (a sweep over zeta started from
        ``+experiment=fig4_1`` also carries ``experiment = fig4_1``).

    Returns
    -------
    pandas.Series or None
        The runs row, or None when no run qualifies.
    """
    names = [experiments] if isinstance(experiments, str) else list(experiments)
    for name in names:
        chosen = runs[runs["experiment"] == name]
        if prefer_single and "sweep_id" in chosen.columns and chosen["sweep_id"].isna().any():
            chosen = chosen[chosen["sweep_id"].isna()]
        row = _latest(chosen)
        if row is not None:
            return row
    if predicate is not None and not runs.empty:
        mask = runs.apply(predicate, axis=1).astype(bool)
        return _latest(runs[mask])
    return None


def select_latest_sweep(
    runs: pd.DataFrame,
    *,
    parameter: str = "zeta",
    system: str | None = None,
    min_points: int = 3,
    prefer_experiment: str | None = None,
) -> str | None:
    """The latest sweep whose runs take several values of ``parameter``.

    Parameters
    ----------
    runs : pandas.DataFrame
        Runs table.
    parameter : str
        Runs column that must vary within the sweep, e.g. ``zeta``.
    system : str, optional
        Only sweeps of this system (e.g. ``smd``).
    min_points : int
        Fewest distinct parameter values that make a sweep worth plotting.
    prefer_experiment : str, optional
        When some qualifying sweep carries this experiment name, pick among those.

    Returns
    -------
    str or None
        The ``sweep_id`` whose newest run is the newest of the qualifying sweeps.
    """
    pool = runs[runs["sweep_id"].notna()]
    if system is not None:
        pool = pool[pool["system"] == system]
    if pool.empty or parameter not in pool.columns:
        return None
    stats = pool.groupby("sweep_id").agg(points=(parameter, "nunique"), newest=("created_utc", "max"))
    stats = stats[stats["points"] >= min_points]
    if prefer_experiment is not None:
        tagged = set(pool.loc[pool["experiment"] == prefer_experiment, "sweep_id"])
        if tagged & set(stats.index):
            stats = stats[stats.index.isin(tagged)]
    if stats.empty:
        return None
    return str(stats.sort_values("newest", kind="stable").index[-1])


def read_poles(run: pd.Series) -> np.ndarray:
    """The closed-loop poles a run's design reports (its ``design_json``).

    Parameters
    ----------
    run : pandas.Series
        One row of the runs table.

    Returns
    -------
    ndarray of complex, shape (n,)
        The poles of the simulated loop [1/s] (for a sampled loop, ``ln(z) / T`` of its
        one-period map); empty when the row names none.
    """
    text = run.get("design_json")
    if not isinstance(text, str) or not text:
        return np.array([], dtype=complex)
    design = json.loads(text)
    real = design.get("closed_loop_poles_real_per_s")
    imag = design.get("closed_loop_poles_imag_rad_per_s")
    if real is None or imag is None:
        return np.array([], dtype=complex)
    return np.asarray(real, dtype=float) + 1j * np.asarray(imag, dtype=float)


def x0_key(value: Any) -> str:
    """A hashable text of an initial state (``x0`` column), ``""`` when there is none."""
    if value is None or (isinstance(value, float) and np.isnan(value)):
        return ""
    return ", ".join(f"{float(v):g}" for v in np.ravel(np.asarray(value, dtype=float)))


def latest_experiment_sweep(runs: pd.DataFrame, experiment: str) -> str | None:
    """The ``sweep_id`` of the newest sweep whose runs name ``experiment``.

    Parameters
    ----------
    runs : pandas.DataFrame
        Runs table (needs ``experiment``, ``sweep_id``, ``created_utc``).
    experiment : str
        Experiment name, e.g. ``n_sweep``.

    Returns
    -------
    str or None
        None when no run of a sweep names the experiment.
    """
    tagged = runs[(runs["experiment"] == experiment) & runs["sweep_id"].notna()]
    if tagged.empty:
        return None
    return str(_latest(tagged)["sweep_id"])


def sweep_members(runs: pd.DataFrame, sweep_id: str) -> pd.DataFrame:
    """The runs of one sweep in the sweep's own order.

    Parameters
    ----------
    runs : pandas.DataFrame
        Runs table.
    sweep_id : str

    Returns
    -------
    pandas.DataFrame
        The sweep's rows, by Hydra's job number when every run has one (the order of
        the sweep's parameter lists), else by creation time; index reset.
    """
    members = runs[runs["sweep_id"] == sweep_id]
    if "job_num" in members.columns and members["job_num"].notna().all():
        members = members.sort_values(["job_num", "created_utc"], kind="stable")
    elif "created_utc" in members.columns:
        members = members.sort_values(["created_utc", "run_id"], kind="stable")
    return members.reset_index(drop=True)


#: Config columns that never describe a sweep point (where a run was written, how it
#: was recorded, the sweep it belongs to).
_NOT_SWEPT = ("store.", "recording.", "batch.", "sweep_id", "experiment")


def _hashable(value: Any) -> Any:
    if isinstance(value, (list, tuple, np.ndarray)):
        return json.dumps(np.asarray(value).tolist(), default=str)
    if isinstance(value, float) and np.isnan(value):
        return None
    return value


def swept_parameters(members: pd.DataFrame) -> list[str]:
    """The configuration keys that vary across the runs of a sweep.

    Every dotted config column (``system.zeta``, ``controller.design``, ...) that takes
    more than one value, except those a run's storage and recording set; the
    initial-condition keys (``ic``, ``ic.*``) are one parameter, ``x0`` (the state
    each run started from, the runs table's ``x0``). A key whose value follows from
    another swept key (``controller.discrete`` from ``controller.design``) is left out.

    Parameters
    ----------
    members : pandas.DataFrame
        The runs of one sweep.

    Returns
    -------
    list of str
        In the runs table's column order, ``x0`` last.
    """
    keys, ic_varies = [], False
    for column in members.columns:
        if "." not in column or column.startswith(_NOT_SWEPT):
            continue
        if members[column].map(_hashable).nunique(dropna=False) > 1:
            if column.startswith("ic."):
                ic_varies = True
            else:
                keys.append(column)
    if "x0" in members.columns and members["x0"].map(x0_key).nunique() > 1:
        ic_varies = True
    values = pd.DataFrame({k: members[k].map(_hashable) for k in keys})
    if ic_varies:
        keys.append("x0")
        values["x0"] = members["x0"].map(x0_key)
    counts = {k: values[k].nunique(dropna=False) for k in keys}
    dependent = set()
    for i, key in enumerate(keys):
        for j, other in enumerate(keys):
            if other == key or other in dependent:
                continue
            # Of two keys in one-to-one correspondence the first stays.
            finer = counts[other] > counts[key] or (counts[other] == counts[key] and j < i)
            if finer and values.groupby(other, dropna=False)[key].nunique(dropna=False).max() == 1:
                dependent.add(key)
                break
    return [k for k in keys if k not in dependent]


__all__ = ["read_config", "read_config_value", "read_poles", "select_latest_run", "select_latest_sweep",
           "latest_experiment_sweep", "sweep_members", "swept_parameters", "x0_key"]
