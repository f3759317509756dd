"""Reshape store tables into the frames plots and comparisons want.

All functions take the long frames of :mod:`analysis.loaders` and return new frames;
none reads files. Signs follow the README's "Conventions": power and energy are
positive into storage, dissipators and couplings and positive out of sources, so a
source's negative energy is energy it absorbed.
"""

from __future__ import annotations

import logging
from typing import Iterable, Sequence

import numpy as np
import pandas as pd

log = logging.getLogger(__name__)

#: Kinds that enter the balance (W(t) - W(0)) + E_dissipated - E_supplied = 0.
BALANCE_KINDS = ("storage", "dissipator", "source")

#: ``measure`` -> (energy column, share column) of the totals table.
MEASURES = {
    "horizon": ("energy_end_J", "share_of_initial"),
    "transient": ("energy_total_J", "share_total_of_initial"),
}


def order_primitives(frame: pd.DataFrame) -> list[str]:
    """Primitive names in the order they first appear (the model's order).

    Parameters
    ----------
    frame : pandas.DataFrame
        Any frame with a ``primitive`` column (ledger or totals).

    Returns
    -------
    list of str
    """
    return list(dict.fromkeys(frame["primitive"].astype(str)))


def primitive_kinds(frame: pd.DataFrame) -> dict[str, str]:
    """Kind of each primitive (``storage``, ``dissipator``, ...), in the model's order.

    Parameters
    ----------
    frame : pandas.DataFrame
        Any frame with ``primitive`` and ``kind`` columns (ledger or totals).

    Returns
    -------
    dict of str to str
    """
    first = frame.drop_duplicates("primitive")
    return dict(zip(first["primitive"].astype(str), first["kind"].astype(str)))


def pivot_ledger(
    ledger: pd.DataFrame,
    *,
    value: str = "energy_J",
    primitives: Sequence[str] | None = None,
) -> pd.DataFrame:
    """Wide ledger: one column per primitive (per run and primitive for several runs).

    Parameters
    ----------
    ledger : pandas.DataFrame
        Long ledger from :func:`analysis.loaders.load_ledger`, shape (R * P * N, ...).
    value : str
        Column to spread: ``energy_J`` [J], ``power_W`` [W], ``energy_simpson_J`` [J]
        or ``stored_J`` [J].
    primitives : sequence of str, optional
        Columns to keep, in this order (default: all, in the model's order).

    Returns
    -------
    pandas.DataFrame
        Indexed by ``time_s`` [s], shape (N, P). With one run the columns are the
        primitive names; with several, a (``run_id``, ``primitive``) MultiIndex
        (runs on different time grids leave NaN where a run has no sample).
    """
    if value not in ledger.columns:
        raise KeyError(f"ledger has no column {value!r}; known: {', '.join(ledger.columns)}")
    order = list(primitives) if primitives is not None else order_primitives(ledger)
    plain = ledger.assign(run_id=ledger["run_id"].astype(str), primitive=ledger["primitive"].astype(str))
    plain = plain[plain["primitive"].isin(order)]
    runs = list(dict.fromkeys(plain["run_id"]))
    if len(runs) <= 1:
        wide = plain.pivot(index="time_s", columns="primitive", values=value)
        wide = wide.reindex(columns=pd.Index([p for p in order if p in wide.columns], name="primitive"))
    else:
        wide = plain.pivot(index="time_s", columns=["run_id", "primitive"], values=value)
        wanted = [(r, p) for r in runs for p in order if (r, p) in wide.columns]
        wide = wide.reindex(columns=pd.MultiIndex.from_tuples(wanted, names=["run_id", "primitive"]))
    return wide.sort_index()


def stored_energy(ledger: pd.DataFrame) -> pd.Series:
    """Total stored energy ``W(t)`` of one run (sum over storage primitives).

    Parameters
    ----------
    ledger : pandas.DataFrame
        Long ledger of one run.

    Returns
    -------
    pandas.Series
        ``W(t)`` [J] indexed by ``time_s`` [s], shape (N,).
    """
    storage = ledger[ledger["kind"].astype(str) == "storage"]
    if storage["run_id"].nunique() > 1:
        raise ValueError("stored_energy takes the ledger of one run")
    return storage.groupby("time_s", sort=True)["stored_J"].sum().rename("stored_J")


def energy_shares(totals: pd.DataFrame, *, measure: str = "horizon") -> pd.DataFrame:
    """Each primitive's energy and its share of the initial stored energy.

    Parameters
    ----------
    totals : pandas.DataFrame
        Totals from :func:`analysis.loaders.load_totals`, one row per run and primitive.
    measure : {"horizon", "transient"}
        ``horizon``: energy over the simulated horizon (``energy_end_J``);
        ``transient``: over the whole transient, ``t -> infinity``
        (``energy_total_J``, NaN for loops without one).

    Returns
    -------
    pandas.DataFrame
        Columns ``run_id``, ``primitive``, ``kind``, ``domain``, ``energy_J`` [J] and
        ``share`` [-] (``energy_J / W(0)``, signed as in the README: for a source,
        negative is energy absorbed; for storage, ``(W(t) - W(0)) / W(0)``).
    """
    if measure not in MEASURES:
        raise ValueError(f"measure must be one of {sorted(MEASURES)}, got {measure!r}")
    energy_col, share_col = MEASURES[measure]
    out = totals[["run_id", "primitive", "kind", "domain", energy_col, share_col]].rename(
        columns={energy_col: "energy_J", share_col: "share"}
    )
    return out.reset_index(drop=True)


def energy_budget(shares: pd.DataFrame) -> pd.DataFrame:
    """Where the initial energy went: both sides of the balance, as shares.

    From ``W(0) + E_supplied = W(t) + E_dissipated + E_absorbed`` (the README's
    balance with each source's net energy put on the side its sign says), in units of
    ``W(0)``. Couplings and aggregates do not enter.

    Parameters
    ----------
    shares : pandas.DataFrame
        From :func:`energy_shares`.

    Returns
    -------
    pandas.DataFrame
        Columns ``run_id``, ``side`` (``in`` or ``out``), ``item`` (a primitive name
        or ``initial stored`` / ``still stored``), ``kind`` and ``share`` (>= 0) [-].
        Per run, the ``in`` shares and the ``out`` shares have equal sums.
    """
    rows = []
    for run_id, run in shares.groupby("run_id", sort=False, observed=True):
        kind = run["kind"].astype(str)
        share = run["share"].astype(float)
        if not np.isfinite(share[kind.isin(BALANCE_KINDS)]).all():
            log.warning("run %s has no finite shares for this measure; skipped", run_id)
            continue
        rows.append((run_id, "in", "initial stored", "storage", 1.0))
        for prim, k, s in zip(run["primitive"].astype(str), kind, share):
            if k == "source" and s > 0:
                rows.append((run_id, "in", prim, k, s))
        rows.append((run_id, "out", "still stored", "storage", max(1.0 + float(share[kind == "storage"].sum()), 0.0)))
        for prim, k, s in zip(run["primitive"].astype(str), kind, share):
            if k == "dissipator":
                rows.append((run_id, "out", prim, k, s))
            elif k == "source" and s < 0:
                rows.append((run_id, "out", prim, k, -s))
    return pd.DataFrame(rows, columns=["run_id", "side", "item", "kind", "share"])


def sweep_frame(
    runs: pd.DataFrame,
    totals: pd.DataFrame,
    *,
    parameter: str = "zeta",
    primitive: str | Iterable[str] = "force",
    value: str = "energy_total_J",
) -> pd.DataFrame:
    """One row per value of a swept parameter with a primitive's figure beside it.

    Parameters
    ----------
    runs : pandas.DataFrame
        Runs of the sweep (must hold ``run_id`` and ``parameter``; ``created_utc``
        decides between repeated parameter values, the latest run wins).
    totals : pandas.DataFrame
        Totals of (at least) those runs.
    parameter : str
        Runs column swept, e.g. ``zeta`` [-] or ``damping_N_s_per_m`` [N s/m].
    primitive : str or iterable of str
        Primitive(s) whose figure to report; one column each, named after it.
    value : str
        Totals column, e.g. ``energy_total_J`` (whole transient) [J],
        ``energy_end_J`` (over the horizon) [J] or ``share_of_initial`` [-].

    Returns
    -------
    pandas.DataFrame
        Columns ``run_id``, ``parameter``, then one per primitive; sorted by the
        parameter, one row per distinct value, shape (K, 2 + len(primitive)).
    """
    prims = [primitive] if isinstance(primitive, str) else list(primitive)
    if parameter not in runs.columns:
        raise KeyError(f"runs frame has no column {parameter!r}")
    if value not in totals.columns:
        raise KeyError(f"totals frame has no column {value!r}")
    keep = ["run_id", parameter] + (["created_utc"] if "created_utc" in runs.columns else [])
    chosen = runs[keep].dropna(subset=[parameter])
    if "created_utc" in chosen.columns:
        chosen = chosen.sort_values("created_utc", kind="stable")
    repeated = chosen[parameter].duplicated(keep="last")
    if repeated.any():
        log.warning("%d run(s) repeat a %s value; keeping the latest run of each value",
                    int(repeated.sum()), parameter)
        chosen = chosen[~repeated]
    sub = totals[totals["primitive"].astype(str).isin(prims)]
    wide = sub.assign(primitive=sub["primitive"].astype(str), run_id=sub["run_id"].astype(str)).pivot(
        index="run_id", columns="primitive", values=value
    )
    missing = [p for p in prims if p not in wide.columns]
    if missing:
        raise KeyError(f"no totals for primitive(s) {missing} in these runs")
    frame = chosen[["run_id", parameter]].assign(run_id=chosen["run_id"].astype(str))
    frame = frame.merge(wide[prims].reset_index(), on="run_id", how="inner")
    frame.columns.name = None
    frame = frame.sort_values(parameter, kind="stable").reset_index(drop=True)
    # Lets crossover_from_sweep say which energy (horizon or transient) it was given.
    frame.attrs["value"] = value
    return frame


__all__ = [
    "BALANCE_KINDS",
    "MEASURES",
    "order_primitives",
    "primitive_kinds",
    "pivot_ledger",
    "stored_energy",
    "energy_shares",
    "energy_budget",
    "sweep_frame",
]
