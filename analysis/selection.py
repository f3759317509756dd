"""Pick runs out of the runs table: the latest run of an experiment, the latest sweep.

All functions take a runs frame from :func:`analysis.loaders.load_runs` (sorted oldest
first) and return ids or rows; none reads files.
"""

from __future__ import annotations

import json
import logging
from typing import Any, Callable, Sequence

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


__all__ = ["read_config", "read_config_value", "select_latest_run", "select_latest_sweep"]
