"""Frames and numbers of the studies' figures, computed from the store's frames.

What a figure shows beside the ledger: a BPE sweep's row per turns ratio and its
stability limits, a root locus as arrays, the 5 % settling of a modal displacement, the
exact power between a run's samples, whether two runs are one study. Nothing here draws
or reads files (:mod:`analysis.figures` reads the store, :mod:`analysis.plots` draws).
"""

from __future__ import annotations

import json
import logging

import numpy as np
import pandas as pd

from analysis.frames import resample_quadratic
from analysis.selection import read_config, read_poles


log = logging.getLogger(__name__)


#: Largest misfit at the samples (relative to the peak) with which a resampled power
#: counts as exact (:func:`analysis.frames.resample_quadratic`).
DENSE_FIT_RTOL = 1e-9


#: Points per period of the fastest component in a densely resampled zoom.
DENSE_POINTS_PER_PERIOD = 24


def dense_zoom(run: pd.Series, power: pd.Series, *, zoom_s: float) -> tuple[tuple[np.ndarray, np.ndarray] | None, str]:
    """A run's power between its samples over ``[0, zoom_s]``, and a sentence saying how.

    The loop's closed-loop poles (the runs row's ``design_json``) give the exponents of
    every power (:func:`analysis.frames.resample_quadratic`): the stored samples fix
    the coefficients, so the zoom is the exact response, not a new simulation.

    Parameters
    ----------
    run : pandas.Series
        The runs row.
    power : pandas.Series
        Its power at the samples [W], indexed by ``time_s`` [s].
    zoom_s : float
        Window from ``t = 0`` [s].

    Returns
    -------
    dense : (ndarray, ndarray) or None
        ``(times [s], power [W])``, or None when the samples are all there is.
    note : str
        For the caption: how the zoom was drawn, or why only from the samples.
    """
    t = power.index.to_numpy()
    step = float(t[1] - t[0])
    nyquist = 0.5 / step
    poles = read_poles(run)
    if poles.size == 0 or bool(run.get("sampled_loop")):
        why = "the run names no closed-loop poles" if poles.size == 0 else "the loop is sampled (a held input)"
        return None, (f"the zoom shows the {t.size} samples only ({why}, so its power between samples is not a "
                      f"known sum of exponentials); components above {nyquist:.4g} Hz are aliased")
    slow = poles[poles.real * step > -30.0]
    fastest = float(2 * np.abs(slow.imag).max() / (2 * np.pi)) if slow.size else 0.0
    count = max(2001, int(zoom_s * fastest * DENSE_POINTS_PER_PERIOD) + 1)
    times = np.linspace(t[0], t[0] + zoom_s, count)
    values, residual = resample_quadratic(time_s=t, values=power.to_numpy(), poles=poles, times=times)
    if not residual <= DENSE_FIT_RTOL:
        return None, (f"the zoom shows the {t.size} samples only: the power is not a sum of exponentials of the "
                      f"run's poles to {DENSE_FIT_RTOL:g} (misfit {residual:.2g} of its peak), so it cannot be "
                      f"resampled exactly; components above {nyquist:.4g} Hz are aliased")
    return (times, values), (
        f"the zoom is the exact power at {count} points, from the stored run alone (no new simulation): the power "
        f"of a linear loop is a sum of exponentials at the pairwise sums of its {poles.size} closed-loop poles "
        f"(design_json), fitted to the {t.size} stored samples (misfit {residual:.1g} of its peak); its fastest "
        f"component, {fastest:.4g} Hz (twice the highest mode), lies above the samples' Nyquist rate of "
        f"{nyquist:.4g} Hz, where the samples alone alias it (dots)")


def settling_5pct(run: pd.Series, states: pd.DataFrame, channel: str) -> tuple[float, float, bool] | None:
    """5 % settling as BEAM2.M: the time of the last sample with r1 >= 0.05 r1(0)."""
    series = states[states["channel"].astype(str) == channel].sort_values("time_s")
    values = series["value"].to_numpy()
    times = series["time_s"].to_numpy()
    if values.size < 3 or values[0] == 0:
        return None
    stored = run.get("settling_time_5pct_s")
    above = np.nonzero(values >= 0.05 * values[0])[0]
    last = int(above[-1]) if above.size else 0
    settled = last < values.size - 2
    time_s = float(stored) if stored is not None and np.isfinite(stored) else float(times[last])
    return time_s, float(values[0]), settled


#: Configuration keys that do not change what a run computes.
_NOT_STUDY_KEYS = ("experiment", "store", "recording", "sweep_id")


def study_key(run: pd.Series) -> str:
    """A run's configuration without where it was written and under which name (two
    runs with equal keys are the same study)."""
    config = {k: v for k, v in read_config(run).items() if k not in _NOT_STUDY_KEYS}
    return json.dumps(config, sort_keys=True, default=str)


def complex_poles(frame: pd.DataFrame) -> np.ndarray:
    return frame["real_per_s"].to_numpy() + 1j * frame["imag_rad_per_s"].to_numpy()


def locus_arrays(locus: pd.DataFrame, *, sign: float) -> tuple[np.ndarray, np.ndarray]:
    """One side of a run's ``root_locus`` table as arrays, nearest N = 0 first.

    Parameters
    ----------
    locus : pandas.DataFrame
        The ``root_locus`` rows of one run (:func:`analysis.loaders.load_root_locus`).
    sign : float
        ``+1`` for N > 0, ``-1`` for N < 0.

    Returns
    -------
    ratios : ndarray, shape (G,)
        Turns ratios N on that side, by growing ``|N|`` [-].
    poles : ndarray of complex, shape (G, n)
        Closed-loop poles at each ratio [1/s].
    """
    side = locus[np.sign(locus["n_ratio"].to_numpy()) == np.sign(sign)].copy()
    side["abs_n"] = side["n_ratio"].abs()
    side = side.sort_values(["abs_n", "pole"], kind="stable")
    ratios = side["n_ratio"].drop_duplicates().to_numpy()
    if ratios.size == 0 or len(side) % ratios.size:
        raise ValueError(f"root locus has {len(side)} rows for {ratios.size} turns ratios on the side N {sign:+g}")
    return ratios, complex_poles(side).reshape(ratios.size, -1)


def slowest_pole(run: pd.Series) -> complex:
    poles = read_poles(run)
    return complex(poles[np.argmax(poles.real)]) if poles.size else complex(np.nan, np.nan)


def n_sweep_frame(members: pd.DataFrame, totals: pd.DataFrame) -> pd.DataFrame:
    """One row per turns ratio of a BPE sweep: the columns of :func:`analysis.plots.plot_turns_ratio_sweep`."""
    energy = totals.assign(primitive=totals["primitive"].astype(str), run_id=totals["run_id"].astype(str)).pivot(
        index="run_id", columns="primitive", values="energy_end_J")
    rows = []
    for _, run in members.iterrows():
        pole = slowest_pole(run)
        row = energy.loc[str(run["run_id"])] if str(run["run_id"]) in energy.index else pd.Series(dtype=float)
        rows.append({
            "run_id": run["run_id"], "n_ratio": float(run["n_ratio"]), "stable": bool(run["stable"]),
            "status": run["status"],
            "settling_5pct_s": run.get("settling_time_5pct_s"), "settling_1pct_s": run.get("settling_time_1pct_s"),
            "slowest_damping": -pole.real / abs(pole), "slowest_decay_per_s": -pole.real,
            "opamp_source_J": row.get("opamp_source", np.nan), "opamp_J": row.get("opamp", np.nan),
            "opamp_constant_source_J": row.get("opamp_constant_source", np.nan),
            "opamp_peak_power_W": run.get("opamp_peak_power_W"),
            "opamp_cs_peak_power_W": run.get("opamp_cs_peak_power_W"),
            "actuator_peak_voltage_V": run.get("actuator_peak_voltage_V"),
        })
    frame = pd.DataFrame(rows).sort_values("n_ratio", kind="stable").reset_index(drop=True)
    return frame.astype({c: float for c in frame.columns if c not in ("run_id", "stable", "status")})


def stability_limits(members: pd.DataFrame) -> tuple[float | None, float | None]:
    """The negative and positive turns ratios beyond which a sweep's loop is unstable.

    From the runs' ``stability_limit_negative`` / ``_positive`` columns (each BPE run
    finds them by root-finding on its loop's poles); the sweep's runs share one model,
    so they agree, and the first run's are taken (a warning when they do not agree).
    """
    limits = []
    for column in ("stability_limit_negative", "stability_limit_positive"):
        values = members[column].to_numpy(dtype=float) if column in members.columns else np.array([np.nan])
        finite = values[np.isfinite(values)]
        if finite.size and not np.allclose(finite, finite[0], rtol=1e-9):
            log.warning("the sweep's runs disagree on %s (%s); the first is drawn", column, finite)
        limits.append(float(finite[0]) if finite.size else None)
    return limits[0], limits[1]
