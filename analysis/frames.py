"""Reshape store tables into the frames plots and comparisons want.

All functions take the long frames of :mod:`analysis.loaders` and return new frames;
none reads files. Signs follow "Conventions" in docs/concepts.md: power and energy are
positive into storage, dissipators and couplings and positive out of sources, so a
source's negative energy is energy it absorbed.
"""

from __future__ import annotations

import logging
from dataclasses import dataclass
from typing import Iterable, Sequence

import numpy as np
import pandas as pd

log = logging.getLogger(__name__)

#: Kinds that enter the balance (W(t) - W(0)) + E_dissipated - E_supplied = 0.
BALANCE_KINDS = ("storage", "dissipator", "source")

#: Energies below this fraction of a run's initial energy are rounding, drawn and
#: written as 0 (e.g. the ideal transformer's -6e-19 J in a loop of 0.05 J).
ROUNDING_RTOL = 1e-12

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
    return [str(p) for p in pd.unique(frame["primitive"])]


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
    first = frame[["primitive", "kind"]].drop_duplicates("primitive")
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
        ``share`` [-] (``energy_J / W(0)``, signed as in docs/concepts.md: for a source,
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

    From ``W(0) + E_supplied = W(t) + E_dissipated + E_absorbed`` (docs/concepts.md's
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


def zero_rounding(values: np.ndarray | float, *, scale: float) -> np.ndarray:
    """Values with rounding-level entries set to 0.

    Parameters
    ----------
    values : array_like
        Energies [J], or powers [W].
    scale : float
        The run's initial energy ``W(0)`` [J] for energies; ``W(0) / horizon`` [W] for
        powers (a power below the threshold moves less than ``ROUNDING_RTOL * W(0)``
        over the whole horizon).

    Returns
    -------
    ndarray
        A copy, ``0.0`` where ``|value| < ROUNDING_RTOL * scale``; NaN stays NaN.
    """
    arr = np.array(values, dtype=float)
    arr[np.abs(arr) < ROUNDING_RTOL * abs(float(scale))] = 0.0
    return arr


@dataclass(frozen=True)
class ShareBounds:
    """The extreme whole-transient shares of one primitive over every initial state.

    Parameters
    ----------
    primitive : str
    min_share, max_share : float
        Smallest and largest ``x0^T W_p x0 / x0^T E x0`` over all initial states [-].
    min_state, max_state : ndarray, shape (n,)
        Initial states of unit stored energy (1 J) that reach them (units:
        ``state_names``), signed so that the largest energy-scaled entry is positive.
    state_names : tuple of str
    energy_diagonal : ndarray, shape (n,)
        ``diag(E)``: the energy each state stores alone, per unit squared [J / unit^2].
    """

    primitive: str
    min_share: float
    max_share: float
    min_state: np.ndarray
    max_state: np.ndarray
    state_names: tuple[str, ...]
    energy_diagonal: np.ndarray


def share_bounds(allocation, *, primitive: str) -> ShareBounds:
    """Bounds of a primitive's share of the initial energy over every initial state
    (:func:`pipeline.energy.allocation.extreme_initial_conditions`, through
    :mod:`pipeline.io.results`), with what a figure needs beside them.

    Parameters
    ----------
    allocation : pipeline.energy.allocation.EnergyAllocation
        From :func:`analysis.loaders.load_energy_allocation`.
    primitive : str
        One of ``allocation.names``.

    Returns
    -------
    ShareBounds
    """
    from pipeline.io.results import extreme_initial_conditions

    extremes = extreme_initial_conditions(allocation=allocation, primitive=primitive)
    return ShareBounds(primitive=primitive, min_share=float(extremes.shares[0]),
                       max_share=float(extremes.shares[-1]), min_state=extremes.states[0],
                       max_state=extremes.states[-1], state_names=tuple(extremes.state_names),
                       energy_diagonal=np.diag(np.asarray(allocation.stored_energy, dtype=float)).copy())


def resample_quadratic(
    *,
    time_s: np.ndarray,
    values: np.ndarray,
    poles: np.ndarray,
    times: np.ndarray,
) -> tuple[np.ndarray, float]:
    """A quadratic form of a linear loop's state, between its samples.

    The state of a continuous linear loop with distinct poles ``lambda_k`` is
    ``sum_k c_k v_k exp(lambda_k t)``, so every power of the ledger (a quadratic form
    of the state) is a sum of ``exp((lambda_j + lambda_k) t)`` over the pairs
    ``j <= k``. Fitting those coefficients to the samples (linear least squares; the
    exponents are known) gives the exact signal at any time, also where its
    frequencies are above the samples' Nyquist rate, as long as no two exponents
    alias to one (``residual`` says when the fit is not exact).

    Parameters
    ----------
    time_s : ndarray, shape (N,)
        Sample times of the run [s].
    values : ndarray, shape (N,)
        The quadratic form at those samples (e.g. a ledger's ``power_W``) [any unit].
    poles : ndarray of complex, shape (n,)
        The loop's closed-loop poles [1/s] (:func:`analysis.selection.read_poles`).
    times : ndarray, shape (M,)
        Where to evaluate [s].

    Returns
    -------
    dense : ndarray, shape (M,)
        The signal at ``times`` [unit of ``values``].
    residual : float
        Largest misfit at the samples relative to the largest ``|value|`` [-].
    """
    time_s = np.asarray(time_s, dtype=float)
    values = np.asarray(values, dtype=float)
    j, k = np.triu_indices(len(poles))
    exponents = np.asarray(poles)[j] + np.asarray(poles)[k]
    # Poles far beyond the horizon's resolution decay within one sample: their
    # columns vanish after t = 0 and only make the fit ill-posed.
    step = float(np.median(np.diff(time_s))) if time_s.size > 1 else 1.0
    exponents = exponents[exponents.real * step > -30.0]
    basis = np.exp(np.outer(time_s - time_s[0], exponents))
    coefficients, *_ = np.linalg.lstsq(basis, values.astype(complex), rcond=None)
    peak = float(np.max(np.abs(values), initial=0.0)) or 1.0
    residual = float(np.max(np.abs((basis @ coefficients).real - values), initial=0.0)) / peak
    dense = (np.exp(np.outer(np.asarray(times, dtype=float) - time_s[0], exponents)) @ coefficients).real
    return dense, residual


__all__ = [
    "BALANCE_KINDS",
    "MEASURES",
    "ROUNDING_RTOL",
    "zero_rounding",
    "ShareBounds",
    "share_bounds",
    "resample_quadratic",
    "order_primitives",
    "primitive_kinds",
    "pivot_ledger",
    "stored_energy",
    "energy_shares",
    "energy_budget",
    "sweep_frame",
]
