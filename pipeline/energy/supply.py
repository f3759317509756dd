"""Supply analysis: how much of a source's external energy a storage buffer saves, and how large it must be.

The thesis (section 5.2) recommends a capacitive device beside the controller's source,
to store the energy that flows *into* the source and give it back. This module answers
that for any run, from the source's exact power history.

Model (docs/studies.md "Supply analysis"). A source's power ``p(t)`` [W] is positive out of the
source into the loop and negative when the source absorbs (docs/concepts.md "Conventions").

- Without a buffer the external supply provides ``p`` whenever ``p > 0``, and what the
  source absorbs (``p < 0``) is lost to it: external energy = gross supplied energy.
- With a buffer of usable capacity ``C`` [J] and round-trip efficiency ``eta`` beside the
  source, starting empty: while ``p < 0`` the buffer charges, its stored energy ``b``
  rising at ``sqrt(eta) |p|`` until ``b = C`` (the rest is spilled, as without a
  buffer); while ``p > 0`` it discharges first, ``b`` falling at ``p / sqrt(eta)`` until
  ``b = 0``, and only then does the external supply provide ``p``.

The efficiency is split evenly (``sqrt(eta)`` charging, ``sqrt(eta)`` discharging): a
joule absorbed comes back as ``eta`` joule, and the state of charge ``b`` is the energy
actually held, between the two losses. The buffer takes and gives any power (an ideal
capacitor behind a lossless converter); a capacitor ``C_F`` at nominal voltage ``V``
holds ``1/2 C_F V^2`` usable (discharged to 0 V).

Exactness. Between consecutive *breakpoints* (the samples and the exact sign changes of
``p`` inside intervals: the crossings of the port's effort and flow,
:mod:`pipeline.energy.crossings`) ``p`` keeps its sign, and the source's cumulative
energy at each breakpoint is exact (the ledger's, plus the exact integral from the
interval's start, :func:`pipeline.energy.gross_split.cut_integrals`). The buffer's
recursion then works on whole segments of one sign and is exact in energy: no
quadrature, no time step.

- *Smallest buffer* that captures all absorbed energy that is reused later in the run:
  with an unbounded buffer the level ``b_j`` at the breakpoints; the charge at ``j``
  that is used later is ``b_j - min_{k >= j} b_k``, so ``C* = max_j (b_j - min_{k>=j}
  b_k)`` (``b`` is monotone inside a segment, so the breakpoints hold its extremes). Any
  ``C >= C*`` saves what the unbounded buffer saves; any smaller saves less.
- *Peak external power*: the largest power the external supply delivers, ``max p(t)``
  over the instants where ``p > 0`` and the buffer is empty (with no buffer: the peak of
  ``max(p, 0)``). Candidates: the samples (and the left limits before resets), each
  buffer-emptying instant (located by bisection on the exact cumulative energy) and every
  interior stationary point of ``p``
  (:func:`pipeline.energy.peaks.interior_stationary_points`) inside such a stretch.

A channel without an exact route (no eigendecomposition, or a non-quadratic appended
channel that changes sign) is analysed on its samples alone and flagged ``exact=False``.
"""

from __future__ import annotations

import enum
import logging
import math
from dataclasses import dataclass, field
from typing import Any, Mapping, Optional, Sequence

import numpy as np

from pipeline.core.columns import Categorical, Nullable
from pipeline.core.primitives import Kind
from pipeline.dynamics.simulate import Trajectory
from pipeline.energy.crossings import crossing_setup, find_crossings
from pipeline.energy.gross_split import SignClass, cut_integrals
from pipeline.energy.ledger import Ledger
from pipeline.energy.loop_energy import LoopEnergy
from pipeline.energy.peaks import ModalPath, interior_stationary_points
from pipeline.energy.signals import QuadraticSignal


log = logging.getLogger(__name__)


class BufferKind(enum.Enum):
    """What stores the energy beside a source."""

    #: An ideal capacitor of capacitance C [F] at nominal voltage V [V]: 1/2 C V^2 usable.
    CAPACITOR = "capacitor"
    #: An energy buffer of usable capacity E [J] (unbounded when not given).
    ENERGY = "energy"


class SupplyError(ValueError):
    """A supply configuration that cannot be analysed (its message is one line)."""


@dataclass(frozen=True)
class Buffer:
    """A storage element beside a source.

    Parameters
    ----------
    kind : BufferKind
    capacity_J : float
        Usable energy [J]; ``inf`` for an unbounded buffer.
    efficiency : float
        Round-trip efficiency ``eta`` in (0, 1] [-]; ``sqrt(eta)`` each way.
    capacitance_F, voltage_V : float, optional
        The capacitor's capacitance [F] and nominal voltage [V] (capacitor kind).
    """

    kind: BufferKind
    capacity_J: float
    efficiency: float
    capacitance_F: float | None = None
    voltage_V: float | None = None

    def __post_init__(self) -> None:
        if not (isinstance(self.efficiency, (int, float)) and 0.0 < self.efficiency <= 1.0):
            raise SupplyError(f"supply.efficiency must be a round-trip efficiency in (0, 1], got {self.efficiency}")
        if not (self.capacity_J >= 0.0):  # NaN fails too
            raise SupplyError(f"supply.buffer.capacity_J must be a usable energy >= 0 [J], got {self.capacity_J}")

    @property
    def charge_efficiency(self) -> float:
        """Fraction of the absorbed power that reaches the buffer [-]."""
        return math.sqrt(self.efficiency)

    @property
    def discharge_efficiency(self) -> float:
        """Fraction of the buffer's energy that reaches the loop [-]."""
        return math.sqrt(self.efficiency)

    def capacitance_for(self, energy_J: float) -> float | None:
        """The capacitance that holds ``energy_J`` [J] usable at this buffer's nominal
        voltage, ``2 E / V^2`` [F]; None for an energy buffer."""
        if self.kind is not BufferKind.CAPACITOR or not self.voltage_V:
            return None
        return 2.0 * energy_J / self.voltage_V ** 2


def _positive(value, *, key: str, unit: str) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value) or value <= 0:
        raise SupplyError(f"{key} must be a positive {unit}, got {value}")
    return float(value)


def buffer_from_config(supply: Mapping) -> Buffer:
    """The :class:`Buffer` a ``supply`` config block describes (validated).

    Parameters
    ----------
    supply : mapping
        ``{"buffer": {"kind", "capacitance_F", "voltage_V", "capacity_J"}, "efficiency"}``.

    Raises
    ------
    SupplyError
        One line naming the bad key.
    """
    spec = supply.get("buffer") or {}
    efficiency = supply.get("efficiency", 1.0)
    if isinstance(efficiency, bool) or not isinstance(efficiency, (int, float)) or not 0.0 < efficiency <= 1.0:
        raise SupplyError(f"supply.efficiency must be a round-trip efficiency in (0, 1], got {efficiency}")
    raw = spec.get("kind", BufferKind.ENERGY.value)
    try:
        kind = BufferKind(raw)
    except ValueError:
        raise SupplyError(f"supply.buffer.kind must be one of {', '.join(k.value for k in BufferKind)}, "
                          f"got {raw!r}") from None
    if kind is BufferKind.CAPACITOR:
        capacitance = _positive(spec.get("capacitance_F"), key="supply.buffer.capacitance_F", unit="capacitance [F]")
        voltage = _positive(spec.get("voltage_V"), key="supply.buffer.voltage_V", unit="voltage [V]")
        return Buffer(kind=kind, capacity_J=0.5 * capacitance * voltage ** 2, efficiency=float(efficiency),
                      capacitance_F=capacitance, voltage_V=voltage)
    capacity = spec.get("capacity_J")
    if capacity is None:
        return Buffer(kind=kind, capacity_J=math.inf, efficiency=float(efficiency))
    if isinstance(capacity, bool) or not isinstance(capacity, (int, float)) or not capacity >= 0:
        raise SupplyError(f"supply.buffer.capacity_J must be a usable energy >= 0 [J] (null: unbounded), "
                          f"got {capacity}")
    return Buffer(kind=kind, capacity_J=float(capacity), efficiency=float(efficiency))


@dataclass
class BufferConfig:
    """The ``supply.buffer`` config block: the storage element beside each source."""

    kind: str = "energy"  # capacitor | energy (BufferKind)
    capacitance_F: Optional[float] = None  # capacitor: capacitance [F]
    voltage_V: Optional[float] = None  # capacitor: nominal voltage [V]; usable 1/2 C V^2
    capacity_J: Optional[float] = None  # energy buffer: usable capacity [J]; null: unbounded


@dataclass
class SupplyConfig:
    """The ``supply`` config block (the schema the CLI registers): supply analysis of a
    run's sources, external energy with and without a buffer, the smallest buffer, the
    peak external power (docs/studies.md "Supply analysis"). Off by default: a run without it
    writes exactly what it wrote before."""

    enabled: bool = False
    buffer: BufferConfig = field(default_factory=BufferConfig)
    efficiency: float = 1.0  # round trip, in (0, 1]; sqrt(efficiency) each way
    # Ledger channels to analyse; null: every source primitive and the system's supply
    # channels (the BPE's opamp_rails).
    channels: Optional[list[str]] = None


@dataclass(frozen=True)
class SupplySpec:
    """A validated, enabled ``supply`` block: what the supply analysis of a run needs.

    Parameters
    ----------
    buffer : Buffer
    channels : tuple of str, optional
        Ledger channels to analyse; None: every source primitive and the system's supply
        channels.
    """

    buffer: Buffer
    channels: tuple[str, ...] | None = None


def supply_spec(supply: Mapping[str, Any] | None) -> SupplySpec | None:
    """The :class:`SupplySpec` of a plain ``supply`` block, validated once; None when the
    block is absent or not enabled (a run recorded before the block existed has none).

    Raises
    ------
    SupplyError
        One line naming the bad key.
    """
    supply = supply or {}
    if not supply.get("enabled", False):
        return None
    names = supply.get("channels")
    return SupplySpec(buffer=buffer_from_config(supply),
                      channels=None if names is None else tuple(names))


# --------------------------------------------------------------------- the pure recursion
@dataclass(frozen=True, eq=False)
class PowerHistory:
    """A source's exact energy at its breakpoints: between two, its power keeps one sign.

    Parameters
    ----------
    time_s : ndarray, shape (B,)
        Breakpoints, nondecreasing [s]: the samples and the sign changes between them.
    energy_J : ndarray, shape (B,)
        Energy out of the source since ``t = 0`` at each breakpoint [J].
    interval : ndarray of int, shape (B - 1,)
        The sample interval that holds each segment.
    start_s, end_s : ndarray, shape (B - 1,)
        Each segment's ends as offsets into its interval [s].
    sample_breakpoint : ndarray of int, shape (N,)
        Index of each sample among the breakpoints.
    exact : bool
        False when the sign changes between samples could not be located (samples only).
    """

    time_s: np.ndarray
    energy_J: np.ndarray
    interval: np.ndarray
    start_s: np.ndarray
    end_s: np.ndarray
    sample_breakpoint: np.ndarray
    exact: bool

    @property
    def segment_J(self) -> np.ndarray:
        """Energy out of the source over each segment, shape (B - 1,) [J]."""
        return np.diff(self.energy_J)

    @property
    def supplied_J(self) -> float:
        """Gross energy out of the source [J]."""
        return float(np.clip(self.segment_J, 0.0, None).sum())

    @property
    def absorbed_J(self) -> float:
        """Gross energy into the source [J] (>= 0)."""
        return float(np.clip(-self.segment_J, 0.0, None).sum())


@dataclass(frozen=True, eq=False)
class BufferRun:
    """The buffer's course over a :class:`PowerHistory`.

    Parameters
    ----------
    level_J : ndarray, shape (B,)
        Stored energy (state of charge) at each breakpoint [J].
    external_J : ndarray, shape (B,)
        Energy the external supply has delivered since ``t = 0`` [J].
    spilled_J : ndarray, shape (B,)
        Absorbed energy that found the buffer full, since ``t = 0`` [J].
    """

    level_J: np.ndarray
    external_J: np.ndarray
    spilled_J: np.ndarray


def run_buffer(*, segment_J: np.ndarray, capacity_J: float, charge_efficiency: float,
               discharge_efficiency: float) -> BufferRun:
    """The buffer's recursion over segments of one sign each (see the module docstring).

    Parameters
    ----------
    segment_J : ndarray, shape (B - 1,)
        Energy out of the source over each segment [J] (negative: absorbed).
    capacity_J : float
        Usable capacity [J] (``inf``: unbounded).
    charge_efficiency, discharge_efficiency : float
        [-], each in (0, 1].

    Returns
    -------
    BufferRun
    """
    n = segment_J.size
    level = np.zeros(n + 1)
    external = np.zeros(n + 1)
    spilled = np.zeros(n + 1)
    b, ext, spill = 0.0, 0.0, 0.0
    # A plain loop: each step depends on the last through the buffer's two bounds; a
    # run has at most a few 10^4 segments.
    for j, d in enumerate(segment_J.tolist()):
        if d > 0.0:
            available = b * discharge_efficiency
            if available >= d:
                b = max(b - d / discharge_efficiency, 0.0)
            else:
                ext += d - available
                b = 0.0
        elif d < 0.0:
            gain = -d * charge_efficiency
            room = capacity_J - b
            if gain <= room:
                b += gain
            else:
                spill += (gain - room) / charge_efficiency
                b = capacity_J
        level[j + 1], external[j + 1], spilled[j + 1] = b, ext, spill
    return BufferRun(level_J=level, external_J=external, spilled_J=spilled)


def minimum_buffer_J(level_J: np.ndarray) -> float:
    """The smallest capacity that saves what an unbounded buffer saves [J].

    Parameters
    ----------
    level_J : ndarray, shape (B,)
        The unbounded buffer's level at the breakpoints [J].

    Returns
    -------
    float
        ``max_j (b_j - min_{k >= j} b_k)``: the most charge held at once that is used
        later (charge never drawn again need not be held).
    """
    if not level_J.size:
        return 0.0
    future_min = np.minimum.accumulate(level_J[::-1])[::-1]
    return float(np.max(level_J - future_min))


# --------------------------------------------------------------------- exact histories
class _SourcePath:
    """A quadratic channel's power and integral at any offset inside an interval, from
    the loop's eigendecomposition."""

    def __init__(self, *, loop_energy: LoopEnergy, trajectory: Trajectory, power: np.ndarray, path: ModalPath):
        self.integrator = loop_energy.integrator
        self.trajectory = trajectory
        self.power_matrix = power
        self.signal = QuadraticSignal(power)
        self.path = path

    def power(self, k: np.ndarray, t: np.ndarray) -> np.ndarray:
        """``p`` at offset ``t`` into interval ``k`` [W] (the left limit at ``t = T``)."""
        if not k.size:
            return np.zeros(0)
        z, _, _ = self.path.states(k, t)
        return self.signal.values(z)

    def integral(self, k: np.ndarray, t: np.ndarray) -> np.ndarray:
        """``int_0^t p`` from the start of interval ``k`` [J]."""
        return cut_integrals(integrator=self.integrator, power=self.power_matrix, starts=self.trajectory.z[k],
                             offsets_s=t)

    def stationary(self, intervals: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Every interior stationary point of ``p`` in ``intervals``: ``(k, t, p)``."""
        return interior_stationary_points(signal=self.signal, path=self.path, intervals=intervals)


def _samples_only(*, time_s: np.ndarray, energy_J: np.ndarray, exact: bool) -> PowerHistory:
    n = time_s.size
    period = float(time_s[1] - time_s[0]) if n > 1 else 0.0
    return PowerHistory(time_s=time_s, energy_J=energy_J, interval=np.arange(n - 1),
                        start_s=np.zeros(n - 1), end_s=np.full(n - 1, period),
                        sample_breakpoint=np.arange(n), exact=exact)


def _history_with_crossings(*, time_s: np.ndarray, energy_J: np.ndarray, cross_k: np.ndarray,
                            cross_t: np.ndarray, integral, period: float) -> PowerHistory:
    """Samples and crossings merged into breakpoints, each with its exact energy."""
    n = time_s.size
    keep = (cross_t > 0.0) & (cross_t < period)
    cross_k, cross_t = cross_k[keep], cross_t[keep]
    # Breakpoints as (interval, offset): sample k is (k, 0), the last sample (N-2, T).
    bk = np.concatenate([np.arange(n - 1), [n - 2], cross_k])
    bt = np.concatenate([np.zeros(n - 1), [period], cross_t])
    is_sample = np.concatenate([np.ones(n, dtype=bool), np.zeros(cross_k.size, dtype=bool)])
    order = np.lexsort((bt, bk))
    bk, bt, is_sample = bk[order], bt[order], is_sample[order]
    energy = np.empty(bk.size)
    sample_index = np.where(bt >= period, bk + 1, bk)  # which sample a sample breakpoint is
    energy[is_sample] = energy_J[sample_index[is_sample]]
    crossing = ~is_sample
    energy[crossing] = energy_J[bk[crossing]] + integral(bk[crossing], bt[crossing])
    seg_k = bk[:-1]
    end = np.where(bk[1:] == bk[:-1], bt[1:], period)
    return PowerHistory(time_s=time_s[bk] + bt, energy_J=energy, interval=seg_k, start_s=bt[:-1], end_s=end,
                        sample_breakpoint=np.flatnonzero(is_sample), exact=True)


def source_history(*, loop_energy: LoopEnergy, trajectory: Trajectory, ledger: Ledger,
                   channel: int) -> tuple[PowerHistory, _SourcePath | None]:
    """The exact :class:`PowerHistory` of one ledger channel, and its exact path (None
    when the channel is analysed on its samples).

    Parameters
    ----------
    loop_energy : LoopEnergy
    trajectory : Trajectory
    ledger : Ledger
    channel : int
        Index of the channel in the ledger.
    """
    time_s = ledger.time_s
    energy = np.asarray(ledger.energy_J[:, channel], dtype=float)
    powers = loop_energy.powers
    if channel >= len(powers):
        # An appended channel (the constant-source op-amp's rails): exact when it never
        # absorbs (nothing to split); else its samples are all there is.
        never_absorbs = bool(ledger.gross_absorbed_J[channel] == 0.0 and np.all(ledger.power_W[:, channel] >= 0))
        return _samples_only(time_s=time_s, energy_J=energy, exact=never_absorbs), None
    integrator = loop_energy.integrator
    plan = loop_energy.ledger_plan
    if time_s.size < 2:
        return _samples_only(time_s=time_s, energy_J=energy, exact=True), None
    path = ModalPath(integrator=integrator, trajectory=trajectory) if integrator.modal is not None else None
    source_path = (_SourcePath(loop_energy=loop_energy, trajectory=trajectory, power=powers[channel], path=path)
                   if path is not None else None)
    if channel not in plan.split:
        return _samples_only(time_s=time_s, energy_J=energy, exact=True), source_path
    sign_class, rows = loop_energy.split_plan.classes[plan.split.index(channel)]
    if sign_class in (SignClass.NONNEGATIVE, SignClass.NONPOSITIVE):
        return _samples_only(time_s=time_s, energy_J=energy, exact=True), source_path
    if sign_class is not SignClass.PRODUCT or source_path is None:
        log.warning("supply analysis of %r on its samples only: its sign changes between samples have no "
                    "exact route (%s)", ledger.names[channel], sign_class.value)
        return _samples_only(time_s=time_s, energy_J=energy, exact=False), source_path
    crossings = find_crossings(integrator=integrator, trajectory=trajectory,
                               setup=crossing_setup(integrator=integrator, rows=rows),
                               resets=loop_energy.loop.sampled)
    history = _history_with_crossings(time_s=time_s, energy_J=energy, cross_k=crossings.interval,
                                      cross_t=crossings.offset_s, integral=source_path.integral,
                                      period=float(loop_energy.loop.period))
    return history, source_path


# --------------------------------------------------------------------- peaks
def _emptying_offsets(*, source_path: _SourcePath, k: np.ndarray, start: np.ndarray, end: np.ndarray,
                      target_J: np.ndarray) -> np.ndarray:
    """Offsets in ``(start, end)`` where the energy out since ``start`` reaches
    ``target_J`` (the buffer's deliverable charge): bisection on the exact integral."""
    if not k.size:
        return np.zeros(0)
    base = source_path.integral(k, start)
    lo, hi = start.copy(), end.copy()
    # 60 halvings take a bracket of one period to below 1e-18 of it: rounding.
    for _ in range(60):
        mid = 0.5 * (lo + hi)
        below = source_path.integral(k, mid) - base < target_J
        lo, hi = np.where(below, mid, lo), np.where(below, hi, mid)
    return 0.5 * (lo + hi)


def external_peak(*, history: PowerHistory, start_level_J: np.ndarray, discharge_efficiency: float,
                  source_path: _SourcePath | None, sample_power_W: np.ndarray) -> tuple[float, float]:
    """The peak power the external supply delivers, and when (see the module docstring).

    Parameters
    ----------
    history : PowerHistory
    start_level_J : ndarray, shape (B - 1,)
        The buffer's level at each segment's start [J] (zeros: no buffer).
    discharge_efficiency : float
    source_path : _SourcePath or None
        The channel's exact path; None: the samples alone.
    sample_power_W : ndarray, shape (N,)
        The channel's power at the samples [W].

    Returns
    -------
    peak_W : float
        0 when the external supply never delivers power.
    time_s : float
        When (NaN when never).
    """
    seg = history.segment_J
    deliverable = start_level_J * discharge_efficiency
    external = (seg > 0.0) & (deliverable < seg)
    if not external.any():
        return 0.0, math.nan
    if source_path is None:
        # Samples alone: a sample counts when it starts or ends an external segment.
        idx = np.flatnonzero(external)
        bps = np.concatenate([idx, idx + 1])
        times = history.time_s[bps]
        on_sample = np.isin(bps, history.sample_breakpoint)
        values = np.interp(times, history.time_s[history.sample_breakpoint], sample_power_W)
        values = np.where(on_sample, values, 0.0)
        at = int(np.argmax(values))
        return max(float(values[at]), 0.0), float(times[at])
    idx = np.flatnonzero(external)
    k, start, end = history.interval[idx], history.start_s[idx], history.end_s[idx]
    partial = deliverable[idx] > 0.0
    te = start.copy()
    te[partial] = _emptying_offsets(source_path=source_path, k=k[partial], start=start[partial], end=end[partial],
                                    target_J=deliverable[idx][partial])
    cand_k = [k, k]
    cand_t = [te, end]
    sample_t = history.time_s[history.sample_breakpoint]
    sk, st, _ = source_path.stationary(np.unique(k))
    if sk.size:
        # A stationary point counts when it lies in an external stretch of its interval
        # (the stretches come in time order and never overlap).
        lo_abs, hi_abs = sample_t[k] + te, sample_t[k] + end
        s_abs = sample_t[sk] + st
        j = np.clip(np.searchsorted(lo_abs, s_abs, side="right") - 1, 0, None)
        inside = (lo_abs[j] <= s_abs) & (k[j] == sk) & (s_abs <= hi_abs[j])
        cand_k.append(sk[inside])
        cand_t.append(st[inside])
    ck, ct = np.concatenate(cand_k), np.concatenate(cand_t)
    values = source_path.power(ck, ct)
    at = int(np.argmax(values))
    return max(float(values[at]), 0.0), float(sample_t[ck[at]] + ct[at])


# --------------------------------------------------------------------- one channel, one run
@dataclass(frozen=True, eq=False)
class SupplyResult:
    """The supply analysis of one source over one run (docs/studies.md "Supply analysis").

    Energies [J], powers [W]; traces at the samples, shape (N,) each.
    """

    primitive: str
    buffer: Buffer
    supplied_J: float
    absorbed_J: float
    external_energy_J: float
    reusable_energy_J: float
    min_buffer_J: float
    final_buffer_J: float
    spilled_J: float
    peak_power_no_buffer_W: float
    peak_external_power_W: float
    peak_external_time_s: float
    breakpoints: int
    exact: bool
    time_s: np.ndarray
    power_W: np.ndarray
    buffer_J: np.ndarray
    external_power_W: np.ndarray
    external_cumulative_J: np.ndarray

    @property
    def external_energy_no_buffer_J(self) -> float:
        """What the external supply delivers without a buffer: the gross supplied [J]."""
        return self.supplied_J

    @property
    def saved_energy_J(self) -> float:
        """External energy the buffer saves [J]."""
        return self.supplied_J - self.external_energy_J

    @property
    def saved_fraction(self) -> float:
        """Saved share of the external energy without a buffer [-] (NaN when none is needed)."""
        return self.saved_energy_J / self.supplied_J if self.supplied_J > 0 else math.nan


def analyse_channel(*, history: PowerHistory, source_path: _SourcePath | None, buffer: Buffer, primitive: str,
                    sample_power_W: np.ndarray, exact_peak_W: float | None = None,
                    exact_peak_time_s: float | None = None) -> SupplyResult:
    """The :class:`SupplyResult` of one channel's history with ``buffer``.

    Parameters
    ----------
    history : PowerHistory
    source_path : _SourcePath or None
        For the exact peaks between samples.
    buffer : Buffer
    primitive : str
    sample_power_W : ndarray, shape (N,)
        The channel's power at the samples [W].
    exact_peak_W : float, optional
        The channel's exact peak of ``|p|`` [W], used for a channel that never absorbs
        and has no path (its peak without a buffer is that peak).
    exact_peak_time_s : float, optional
        When that peak occurs [s] (NaN when not given).
    """
    seg = history.segment_J
    eta_c, eta_d = buffer.charge_efficiency, buffer.discharge_efficiency
    bounded = run_buffer(segment_J=seg, capacity_J=buffer.capacity_J, charge_efficiency=eta_c,
                         discharge_efficiency=eta_d)
    unbounded = (bounded if math.isinf(buffer.capacity_J) else
                 run_buffer(segment_J=seg, capacity_J=math.inf, charge_efficiency=eta_c,
                            discharge_efficiency=eta_d))
    zero = np.zeros(seg.size)
    never_absorbs = history.absorbed_J == 0.0
    if never_absorbs and source_path is None and exact_peak_W is not None:
        peak0 = float(exact_peak_W)
        t0 = math.nan if exact_peak_time_s is None else float(exact_peak_time_s)
    else:
        peak0, t0 = external_peak(history=history, start_level_J=zero, discharge_efficiency=eta_d,
                                  source_path=source_path, sample_power_W=sample_power_W)
    if never_absorbs:
        peak, peak_t = peak0, t0  # the buffer stays empty
    else:
        peak, peak_t = external_peak(history=history, start_level_J=bounded.level_J[:-1],
                                     discharge_efficiency=eta_d, source_path=source_path,
                                     sample_power_W=sample_power_W)
    at = history.sample_breakpoint
    level = bounded.level_J[at]
    power = np.asarray(sample_power_W, dtype=float)
    # At a sample the external supply delivers p when p > 0 and the buffer holds nothing.
    external_power = np.where((power > 0) & (level <= 0.0), power, 0.0)
    return SupplyResult(
        primitive=primitive, buffer=buffer, supplied_J=history.supplied_J, absorbed_J=history.absorbed_J,
        external_energy_J=float(bounded.external_J[-1]),
        reusable_energy_J=float(history.supplied_J - unbounded.external_J[-1]),
        min_buffer_J=minimum_buffer_J(unbounded.level_J), final_buffer_J=float(bounded.level_J[-1]),
        spilled_J=float(bounded.spilled_J[-1]), peak_power_no_buffer_W=peak0, peak_external_power_W=peak,
        peak_external_time_s=peak_t, breakpoints=int(history.time_s.size), exact=history.exact,
        time_s=history.time_s[at], power_W=power, buffer_J=level, external_power_W=external_power,
        external_cumulative_J=bounded.external_J[at],
    )


def supply_channels(*, ledger: Ledger, names: Sequence[str] | None, extra: Sequence[str] = ()) -> list[int]:
    """The ledger channels a supply analysis covers: ``names``, or by default every
    source primitive and every supply channel a system appends (``extra``) that is in
    the ledger.

    Raises
    ------
    SupplyError
        For a name that is not a channel of the run.
    """
    if names is None:
        return [i for i, p in enumerate(ledger.primitives) if p.kind is Kind.SOURCE or p.name in extra]
    out = []
    for name in names:
        if name not in ledger.names:
            raise SupplyError(f"supply.channels: no channel {name!r} in the run (channels: {', '.join(ledger.names)})")
        out.append(ledger.index(name))
    return out


def analyse_supply(*, loop_energy: LoopEnergy, trajectory: Trajectory, ledger: Ledger, buffer: Buffer,
                   channels: Sequence[int], peaks_W: np.ndarray | None = None,
                   peak_times_s: np.ndarray | None = None) -> list[SupplyResult]:
    """The supply analysis of each channel of a run.

    Parameters
    ----------
    loop_energy : LoopEnergy
    trajectory : Trajectory
    ledger : Ledger
    buffer : Buffer
    channels : sequence of int
        Ledger channels (:func:`supply_channels`).
    peaks_W : ndarray, shape (P,), optional
        The channels' exact peaks of ``|p|`` [W] (the run's ``peak_power_W``).
    peak_times_s : ndarray, shape (P,), optional
        When each of those peaks occurs [s] (:func:`pipeline.energy.peaks.channel_peak_points`):
        the time of a peak taken from ``peaks_W``.

    Returns
    -------
    list of SupplyResult
    """
    out = []
    for c in channels:
        history, source_path = source_history(loop_energy=loop_energy, trajectory=trajectory, ledger=ledger,
                                              channel=c)
        out.append(analyse_channel(history=history, source_path=source_path, buffer=buffer,
                                   primitive=ledger.names[c], sample_power_W=ledger.power_W[:, c],
                                   exact_peak_W=None if peaks_W is None else float(peaks_W[c]),
                                   exact_peak_time_s=None if peak_times_s is None else float(peak_times_s[c])))
    return out


# --------------------------------------------------------------------- tables
def supply_columns(results: Sequence[SupplyResult], *, run_id: str) -> dict:
    """The ``supply`` table as columns: one row per analysed channel."""
    n = len(results)
    items = np.arange(n, dtype=np.int32)

    def col(name: str) -> np.ndarray:
        return np.array([getattr(r, name) for r in results], dtype=float)

    capacitance = [r.buffer.capacitance_for(r.min_buffer_J) for r in results]
    return {
        "run_id": Categorical.constant(run_id, n),
        "primitive": Categorical(codes=items, levels=tuple(r.primitive for r in results)),
        "buffer_kind": Categorical.of([r.buffer.kind.value for r in results], items),
        # inf (unbounded) is stored as null: the loader reads it back as NaN.
        "capacity_J": Nullable(np.array([r.buffer.capacity_J for r in results], dtype=float)),
        "capacitance_F": Nullable(np.array([np.nan if r.buffer.capacitance_F is None else r.buffer.capacitance_F
                                            for r in results], dtype=float)),
        "voltage_V": Nullable(np.array([np.nan if r.buffer.voltage_V is None else r.buffer.voltage_V
                                        for r in results], dtype=float)),
        "efficiency": np.array([r.buffer.efficiency for r in results], dtype=float),
        "supplied_J": col("supplied_J"),
        "absorbed_J": col("absorbed_J"),
        "external_energy_no_buffer_J": col("external_energy_no_buffer_J"),
        "external_energy_J": col("external_energy_J"),
        "saved_energy_J": col("saved_energy_J"),
        "saved_fraction": Nullable(col("saved_fraction")),
        "reusable_energy_J": col("reusable_energy_J"),
        "min_buffer_J": col("min_buffer_J"),
        "min_capacitance_F": Nullable(np.array([np.nan if c is None else c for c in capacitance], dtype=float)),
        "final_buffer_J": col("final_buffer_J"),
        "spilled_J": col("spilled_J"),
        "peak_power_no_buffer_W": col("peak_power_no_buffer_W"),
        "peak_external_power_W": col("peak_external_power_W"),
        "peak_external_time_s": Nullable(col("peak_external_time_s")),
        "breakpoints": np.array([r.breakpoints for r in results], dtype=np.int64),
        "exact": np.array([r.exact for r in results], dtype=bool),
    }


def supply_trace_columns(results: Sequence[SupplyResult], *, run_id: str) -> dict:
    """The ``supply_trace`` table as columns: one row per analysed channel and sample."""
    if not results:
        sizes = np.zeros(0, dtype=int)
    else:
        sizes = np.array([r.time_s.size for r in results])
    total = int(sizes.sum())
    codes = np.repeat(np.arange(len(results), dtype=np.int32), sizes)

    def cat(name: str) -> np.ndarray:
        return np.concatenate([getattr(r, name) for r in results]) if results else np.zeros(0)

    return {
        "run_id": Categorical.constant(run_id, total),
        "primitive": Categorical(codes=codes, levels=tuple(r.primitive for r in results)),
        "sample": np.concatenate([np.arange(s, dtype=np.int64) for s in sizes]) if results else np.zeros(0, np.int64),
        "time_s": cat("time_s"),
        "source_power_W": cat("power_W"),
        "buffer_energy_J": cat("buffer_J"),
        "external_power_W": cat("external_power_W"),
        "external_energy_J": cat("external_cumulative_J"),
    }
