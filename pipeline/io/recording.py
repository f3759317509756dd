"""Rerun recordings: one per single run, one per sweep (batch or multirun) with a subtree
per point.

A run's recording holds its states, every power and energy channel, the stored
energies and the balance residual on a ``time`` timeline (a duration in seconds), each
channel sent column-wise (``send_columns``). It explains itself: the run's status,
headline figures, gross split per source and configuration are a text panel at ``/run``
and recording properties; powers and energies are grouped into views by magnitude (at
most three decades a view), so that a 1 W op-amp and a 1 uW resistor are not drawn on
one scale; values at rounding level (below 1e-12 of the run's largest power, or of its
initial energy) are recorded as zero. A run under a harmonic disturbance over a
frequency grid adds its mean-power spectrum under ``/mean_power`` on a ``frequency_Hz``
timeline.

A sweep's recording (:class:`SweepRecording`) has one subtree ``/points/<label>`` per
point (its series decimated to at most ``max_samples`` instants, its swept values,
status and headline figures as the subtree's properties) and overlay views under
``/sweep/<quantity>/<label>`` (the sources' energy, the dissipated energy and the stored
energy of every point in one view, the legend naming each point's swept values). The
store keeps the exact ledger; the recording is for looking.

Sinks: the ``.rrd`` file always (written to a hidden temporary name and renamed into
place); with ``connect`` also a viewer or server that is running (rerun's gRPC URL), and
with ``spawn`` a viewer started for the run. Nothing listening or no display: one
warning line, and the file is still written. ``RERUN=off`` in the environment disables
recordings. A failed write raises: rerun's native logger stays quiet unless
``RUST_LOG`` asks for it, so the run reports the failure in one line of its own.
"""

from __future__ import annotations

import json
import logging
import math
import os
import re
import shutil
import socket
import subprocess
import sys
import threading
import time
import uuid
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Mapping, Optional, Sequence
from urllib.parse import urlparse

import numpy as np

from pipeline.study.result import recorded_config

log = logging.getLogger(__name__)

@dataclass
class RecordingConfig:
    """The ``recording`` config block (the schema the CLI registers). Rerun recordings:
    one per single run, one per sweep (multirun or batch) with a subtree per point."""

    enabled: bool = True
    spawn: bool = False  # start a rerun viewer and stream to it live (never unless asked)
    # A rerun gRPC URL to stream to live as well, e.g. rerun+http://127.0.0.1:9876/proxy
    connect: Optional[str] = None
    sweep_samples: int = 128  # instants per series and point in a sweep's recording (size: docs/store.md)
    application_id: str = "energyflow"


#: A value whose size is below this fraction of its quantity's scale is rounding noise.
ROUNDING = 1e-12

#: Decades of magnitude one view spans at most.
DECADES_PER_VIEW = 3

#: The port a spawned viewer listens on (rerun's default).
VIEWER_PORT = 9876


def recordings_disabled_by_env() -> bool:
    """True when ``RERUN`` is set to ``off``/``0``/``false`` (rerun's own convention)."""
    return os.environ.get("RERUN", "").strip().lower() in {"off", "0", "false", "no"}


def recordings_enabled(rec_cfg: Mapping[str, Any]) -> bool:
    """Whether a run writes recordings: ``recording.enabled`` and not ``RERUN=off``."""
    return bool(rec_cfg.get("enabled", True)) and not recordings_disabled_by_env()


def _import_rerun():
    # rerun's native logger reads RUST_LOG once, at import, and would print its own
    # lines for a write that fails (disk full); the exception says it already.
    if "RUST_LOG" in os.environ:
        import rerun
    else:
        os.environ["RUST_LOG"] = "off"
        try:
            import rerun
        finally:
            del os.environ["RUST_LOG"]
    import rerun.blueprint

    return rerun


# --------------------------------------------------------------------- sinks
def _listening(url: str, *, timeout_s: float = 1.0) -> bool:
    """Whether something accepts connections at the host and port of a rerun URL."""
    parsed = urlparse(url.replace("rerun+", "", 1))
    if not parsed.hostname:
        return False
    port = parsed.port or (443 if parsed.scheme == "https" else 80)
    try:
        with socket.create_connection((parsed.hostname, port), timeout=timeout_s):
            return True
    except OSError:
        return False


def _viewer_executable() -> str | None:
    beside = Path(sys.executable).parent / "rerun"
    return str(beside) if beside.is_file() else shutil.which("rerun")


def _has_display() -> bool:
    if sys.platform.startswith("linux"):
        return bool(os.environ.get("DISPLAY") or os.environ.get("WAYLAND_DISPLAY"))
    return True


def spawn_viewer_for_streaming(*, port: int = VIEWER_PORT) -> str | None:
    """Start a rerun viewer (or find one at ``port``) and return its gRPC URL; None, with
    a warning, when there is no display or no viewer executable."""
    url = f"rerun+http://127.0.0.1:{port}/proxy"
    if _listening(url, timeout_s=0.2):
        return url
    if not _has_display():
        log.warning("recording.spawn: no display (DISPLAY is not set), so no viewer; the recording is written "
                    "to its file")
        return None
    exe = _viewer_executable()
    if exe is None:
        log.warning("recording.spawn: no 'rerun' executable found; the recording is written to its file")
        return None
    subprocess.Popen([exe, "--port", str(port)], stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
                     start_new_session=True)
    deadline = time.monotonic() + 10.0
    while time.monotonic() < deadline:
        if _listening(url, timeout_s=0.2):
            return url
        time.sleep(0.1)
    log.warning("recording.spawn: the viewer did not start listening on port %d within 10 s; the recording "
                "is written to its file", port)
    return None


def live_url(*, connect: str | None, spawn: bool) -> str | None:
    """Where to stream a recording live, or None (with one warning line) when nothing
    is there to receive it."""
    if connect:
        if _listening(connect):
            return connect
        log.warning("recording.connect: nothing is listening at %s; the recording is written to its file only",
                    connect)
        return None
    if spawn:
        return spawn_viewer_for_streaming()
    return None


class _Stream:
    """A recording stream to a file (hidden name until complete) and optionally live."""

    def __init__(self, *, path: Path, application_id: str, recording_id: str, live: str | None):
        rr = _import_rerun()
        self.rr = rr
        self.path = path
        path.parent.mkdir(parents=True, exist_ok=True)
        self.tmp = path.with_name(f".{path.name}.{uuid.uuid4().hex[:8]}.tmp")
        self.stream = rr.RecordingStream(application_id, recording_id=recording_id)
        sinks = [rr.FileSink(str(self.tmp))]
        if live is not None:
            sinks.append(rr.GrpcSink(live))
        self.stream.set_sinks(*sinks)
        if live is not None:
            log.info("streaming to %s (recording %s)", live, recording_id)

    def finish(self) -> Path:
        # A live sink that went away must not hold the run: bounded flush.
        self.stream.flush(timeout_sec=10.0)
        self.stream.disconnect()
        os.replace(self.tmp, self.path)
        return self.path

    def abandon(self) -> None:
        try:
            self._disconnect_within(DISCONNECT_TIMEOUT_S)
        finally:
            self.tmp.unlink(missing_ok=True)

    def _disconnect_within(self, seconds: float) -> None:
        """Disconnect the stream, waiting at most ``seconds`` [s].

        After its file sink failed (a full disk, a file-size limit), rerun's disconnect
        can wait for the sink forever (seen 1 time in 14 under load): the run whose
        recording failed must still end, so the stream is then left behind, and rerun's
        exit-time shutdown, which would wait on it again, is withdrawn."""
        errors: list[BaseException] = []

        def disconnect() -> None:
            try:
                self.stream.disconnect()
            except BaseException as exc:  # handed to the caller's thread
                errors.append(exc)

        thread = threading.Thread(target=disconnect, name="recording-disconnect", daemon=True)
        thread.start()
        thread.join(seconds)
        if thread.is_alive():
            log.info("the recording's writer did not stop within %g s; it is left behind", seconds)
            _LEFT_BEHIND.append(self.stream)  # never dropped: dropping it waits on the sink too
            self.rr.unregister_shutdown()
            return
        if errors:
            raise errors[0]


#: How long abandoning a failed recording waits for rerun to let go of its file [s].
DISCONNECT_TIMEOUT_S = 10.0

#: Streams whose disconnect never returned (see :meth:`_Stream._disconnect_within`).
_LEFT_BEHIND: list = []


# --------------------------------------------------------------------- shaping
def quiet(values: np.ndarray, *, scale: float) -> np.ndarray:
    """``values`` with every entry of size below ``ROUNDING * scale`` set to zero (the
    rounding noise of an exactly zero quantity, e.g. an ideal transformer's energy)."""
    values = np.asarray(values, dtype=float)
    if not math.isfinite(scale) or scale <= 0:
        return values
    return np.where(np.abs(values) < ROUNDING * scale, 0.0, values)


def magnitude_groups(peaks: Mapping[str, float], *, decades: int = DECADES_PER_VIEW) -> list[list[str]]:
    """Names grouped by the size of their peaks, largest first, each group spanning at
    most ``decades`` decades; names whose peak is zero form a last group."""
    nonzero = sorted((p, n) for n, p in peaks.items() if p > 0)[::-1]
    groups: list[list[str]] = []
    top = None
    for peak, name in nonzero:
        if top is None or peak < top * 10.0 ** (-decades):
            groups.append([])
            top = peak
        groups[-1].append(name)
    zeros = [n for n, p in peaks.items() if not p > 0]
    if zeros:
        groups.append(zeros)
    return groups


def decimate(n: int, *, max_samples: int) -> np.ndarray:
    """At most ``max_samples`` indices of ``n`` samples, evenly spread, both ends kept."""
    if n <= max_samples:
        return np.arange(n)
    return np.unique(np.linspace(0, n - 1, max_samples).round().astype(int))


# --------------------------------------------------------------------- colours and units
#: A run's primitives in this order of distinct colours (matplotlib's tab10 without its
#: grey, which is kept for totals and residuals); more primitives get evenly spaced hues.
PRIMITIVE_COLORS = ((31, 119, 180), (255, 127, 14), (44, 160, 44), (214, 39, 40), (148, 103, 189),
                    (140, 86, 75), (227, 119, 194), (188, 189, 34), (23, 190, 207))

#: Totals (the stored energy of all storages) and the balance residual: light greys, so
#: that they read on rerun's dark background and match no primitive.
TOTAL_COLOR = (220, 220, 220)
RESIDUAL_COLOR = (150, 150, 150)

#: A sweep's points coloured along this sequential map (matplotlib's plasma from 0.15 to
#: 1, anchors evenly spaced; its darkest end would vanish on the viewer's dark background).
SEQUENTIAL_ANCHORS = ((86, 1, 164), (128, 4, 168), (165, 31, 153), (196, 62, 127), (220, 93, 103),
                      (239, 126, 80), (251, 162, 56), (253, 203, 38), (240, 249, 33))

#: A time-series view shows its legend only up to this many series; past it the legend
#: would cover the curves (and rerun cuts it), so it is hidden and the curves are named on
#: hover and in the text panel.
LEGEND_MAX_ENTRIES = 8

#: Unit suffixes of column-safe names (docs/concepts.md, "Conventions", units), longest first, with
#: the unit a view's title shows.
_UNIT_SUFFIXES = (("m_per_s2", "m/s²"), ("rad_per_s", "rad/s"), ("m_per_s", "m/s"), ("N_m", "N·m"),
                  ("rad", "rad"), ("kg", "kg"), ("m", "m"), ("N", "N"), ("V", "V"), ("A", "A"), ("C", "C"),
                  ("J", "J"), ("W", "W"), ("s", "s"))


def unit_of(name: str) -> str:
    """The SI unit a column-safe name carries as its suffix (``velocity_m_per_s`` ->
    ``m/s``, ``force_N`` -> ``N``); ``"1"`` when it carries none."""
    for suffix, unit in _UNIT_SUFFIXES:
        if name.endswith(f"_{suffix}") or name == suffix:
            return unit
    return "1"


def primitive_colors(names: Sequence[str]) -> dict[str, tuple[int, int, int]]:
    """A distinct colour per name, in order (:data:`PRIMITIVE_COLORS`, then evenly
    spaced hues for the names past it)."""
    import colorsys

    out = {}
    extra = max(len(names) - len(PRIMITIVE_COLORS), 0)
    for i, name in enumerate(names):
        if i < len(PRIMITIVE_COLORS):
            out[name] = PRIMITIVE_COLORS[i]
        else:
            hue = (i - len(PRIMITIVE_COLORS) + 0.5) / extra
            out[name] = tuple(int(round(255 * c)) for c in colorsys.hsv_to_rgb(hue, 0.6, 0.95))
    return out


def sequential_color(fraction: float) -> tuple[int, int, int]:
    """The colour at ``fraction`` (0 to 1) along :data:`SEQUENTIAL_ANCHORS`."""
    x = min(max(float(fraction), 0.0), 1.0) * (len(SEQUENTIAL_ANCHORS) - 1)
    i = min(int(x), len(SEQUENTIAL_ANCHORS) - 2)
    t = x - i
    lo, hi = SEQUENTIAL_ANCHORS[i], SEQUENTIAL_ANCHORS[i + 1]
    return tuple(int(round(a + t * (b - a))) for a, b in zip(lo, hi))


def _number(value: Any) -> float | None:
    if isinstance(value, bool) or not isinstance(value, (int, float, np.integer, np.floating)):
        return None
    value = float(value)
    return value if math.isfinite(value) else None


def sweep_order_key(values: Mapping[str, Any], parameters: Sequence[str]) -> tuple:
    """A sort key of a point's swept values: numbers by value (0.15 before 0.9), then
    anything else by its text."""
    key = []
    for name in parameters:
        number = _number(values.get(name))
        key.append((0, number, "") if number is not None else (1, 0.0, json.dumps(values.get(name), default=str)))
    return tuple(key)


@dataclass(frozen=True)
class SweepColoring:
    """How a sweep's points are coloured: by the value of ``parameter`` (``log`` when
    its positive values span more than two decades), or by their rank in the sweep's
    numeric order when no swept key is a number (``parameter`` None)."""

    parameter: str | None
    low: float
    high: float
    log: bool

    @classmethod
    def of(cls, points: Sequence[Mapping[str, Any]], parameters: Sequence[str]) -> "SweepColoring":
        for name in parameters:
            numbers = [_number(p.get(name)) for p in points]
            if numbers and all(n is not None for n in numbers) and len(set(numbers)) > 1:
                low, high = min(numbers), max(numbers)
                return cls(parameter=name, low=low, high=high, log=low > 0 and high / low > 100.0)
        return cls(parameter=None, low=0.0, high=max(len(points) - 1, 1), log=False)

    def fraction(self, values: Mapping[str, Any], *, rank: int) -> float:
        value = float(rank) if self.parameter is None else _number(values.get(self.parameter))
        if value is None or self.high == self.low:
            return 0.5
        if self.log:
            return math.log(value / self.low) / math.log(self.high / self.low)
        return (value - self.low) / (self.high - self.low)

    def describe(self) -> str:
        if self.parameter is None:
            return "colour: the point's place in the sweep (dark first, bright last)"
        scale = "log" if self.log else "linear"
        return f"colour: {self.parameter} from {self.low:.4g} (dark) to {self.high:.4g} (bright), {scale} scale"


def _hex(color: Sequence[int]) -> str:
    return "#" + "".join(f"{c:02x}" for c in color)


def panels(rrb) -> tuple:
    """The viewer's side and time panels, collapsed (the views fill the window), and its
    timeline ``time``: the viewer would otherwise open on ``log_time`` (the wall clock of
    the writing), where every series is empty."""
    return (rrb.BlueprintPanel(state="collapsed"), rrb.SelectionPanel(state="collapsed"),
            rrb.TimePanel(state="collapsed", timeline="time"))


def legend(rrb, *, entries: int):
    """The legend of a time-series view of ``entries`` series: shown in a corner up to
    :data:`LEGEND_MAX_ENTRIES`, hidden past it (it would cover the curves)."""
    return rrb.PlotLegend(corner=rrb.Corner2D.RightTop, visible=entries <= LEGEND_MAX_ENTRIES)


def run_summary(result) -> dict[str, Any]:
    """A run's headline figures as plain values (the recording's properties)."""
    led = result.ledger
    out = {
        "system": result.study.system,
        "controller": result.study.law.design,
        "ic": result.study.ic_name,
        "x0": [float(v) for v in result.study.x0],
        "status": str(result.status),
        "initial_energy_J": float(led.initial_energy_J),
        "source_energy_J": float(result.source_energy_J),
        "dissipated_energy_J": float(result.dissipated_energy_J),
        "residual_max_rel": float(led.max_relative_residual),
        "residual_max_of_scale": float(led.residual_of_scale),
    }
    if result.status_detail:
        out["status_detail"] = result.status_detail
    if result.settling_time_s is not None:
        out["settling_time_1pct_s"] = float(result.settling_time_s)
    return out


def run_text(result, *, run_id: str) -> str:
    """The markdown panel of a run: status, headline figures, gross split, totals, config."""
    led = result.ledger
    w0 = led.initial_energy_J
    lines = [f"# Run {run_id}", "",
             f"**{result.study.system}**, controller **{result.study.law.design}**, ic **{result.study.ic_name}** "
             f"(x0 = {np.array2string(result.study.x0, precision=4)}); status **{result.status}**"]
    if result.status_detail:
        lines.append(f"> {result.status_detail}")
    lines += ["", f"Initial stored energy {w0:.6g} J; balance residual {led.max_relative_residual:.2e} of it, "
              f"{led.residual_of_scale:.2e} of the balance's scale {led.balance_scale_J:.4g} J.", "",
              "| primitive | kind | energy [J] | share | supplied [J] | absorbed [J] |",
              "|---|---|---:|---:|---:|---:|"]
    for i, prim in enumerate(led.primitives):
        end = float(quiet(led.energy_J[-1:, i], scale=w0)[0])
        share = f"{100 * end / w0:.2f} %" if w0 > 0 else "-"
        gross = (f"{led.gross_supplied_J[i]:.6g} | {led.gross_absorbed_J[i]:.6g}" if prim.kind.value == "source"
                 else "- | -")
        lines.append(f"| {prim.name} | {prim.kind.value} | {end:.6g} | {share} | {gross} |")
    lines += ["", "Signs: power is positive into resistors, capacitors and inertias, positive out of sources "
              "(docs/concepts.md, Conventions).", "", "## Configuration", "", "```json",
              json.dumps(recorded_config(result.study.config), indent=1, sort_keys=True, default=str), "```"]
    return "\n".join(lines)


def _properties(rr, values: Mapping[str, Any]):
    """``rr.AnyValues`` of the scalar and text entries of ``values`` (lists as text)."""
    clean = {}
    for key, value in values.items():
        if isinstance(value, (bool, int, float, str)) and not (isinstance(value, float) and not math.isfinite(value)):
            clean[key] = value
        elif value is not None:
            clean[key] = json.dumps(value, default=str)
    return rr.AnyValues(**clean)


# --------------------------------------------------------------------- one run
def write_recording(
    *,
    result,
    path: Path,
    run_id: str,
    application_id: str = "energyflow",
    live: str | None = None,
) -> Path:
    """Write the recording of a :class:`~pipeline.study.result.StudyResult` to ``path``.

    Parameters
    ----------
    result : StudyResult
    path : Path
        Final ``.rrd`` path; the file appears there only once complete.
    run_id : str
        Used as the rerun recording id, so the viewer names it like the store does.
    application_id : str
    live : str, optional
        A rerun gRPC URL to stream to as well (:func:`live_url`).

    Returns
    -------
    Path
    """
    out = _Stream(path=path, application_id=application_id, recording_id=run_id, live=live)
    try:
        _record_run(out.stream, out.rr, result=result, run_id=run_id)
        return out.finish()
    except BaseException:
        out.abandon()
        raise


def _record_run(stream, rr, *, result, run_id: str) -> None:
    rrb = rr.blueprint
    led = result.ledger
    model = result.study.model
    w0 = float(led.initial_energy_J)
    power_scale = float(np.max(np.abs(led.power_W))) if led.power_W.size else 0.0
    powers = {p.name: quiet(led.power_W[:, i], scale=power_scale) for i, p in enumerate(led.primitives)}
    energies = {p.name: quiet(led.energy_J[:, i], scale=w0) for i, p in enumerate(led.primitives)}
    kinds = {p.name: p.kind.value for p in led.primitives}
    power_groups = magnitude_groups({n: float(np.max(np.abs(v))) for n, v in powers.items()})
    energy_groups = magnitude_groups({n: float(np.max(np.abs(v))) for n, v in energies.items()})
    # One colour per primitive, the same in its power, energy and stored-energy series;
    # the states and inputs continue the sequence (no position drawn in the mass' colour).
    signal_names = (*model.state_names, *model.input_names)
    storages = [n for n in led.storage_names if n not in kinds]
    every = primitive_colors([*(p.name for p in led.primitives), *storages, *(f"signal:{n}" for n in signal_names)])
    colors = {n: every[n] for n in (*kinds, *storages)}
    signal_colors = {n: every[f"signal:{n}"] for n in signal_names}

    def views(prefix: str, unit: str, groups: list[list[str]], values: Mapping[str, np.ndarray]):
        out = []
        for group in groups:
            peak = max(float(np.max(np.abs(values[n]))) for n in group)
            title = f"{prefix} [{unit}], peaks to {peak:.2g}" if peak > 0 else f"{prefix} [{unit}], zero"
            out.append(rrb.TimeSeriesView(origin=f"/{prefix.lower()}", name=title,
                                          contents=[f"+ /{prefix.lower()}/{kinds[n]}/{n}" for n in group],
                                          plot_legend=legend(rrb, entries=len(group))))
        return out

    # States and inputs on one view per kind and unit: a position in metres, a velocity
    # in m/s and a force in newtons on one axis would flatten all but the largest.
    by_unit: dict[tuple[str, str], list[str]] = {}
    for name in model.state_names:
        by_unit.setdefault(("States", unit_of(name)), []).append(name)
    for name in model.input_names:
        by_unit.setdefault(("Inputs", unit_of(name)), []).append(name)
    signal_views = [rrb.TimeSeriesView(origin="/states", name=f"{kind} [{unit}]",
                                       contents=[f"+ /states/{n}" for n in names],
                                       plot_legend=legend(rrb, entries=len(names)))
                    for (kind, unit), names in by_unit.items()]
    stored_view = rrb.TimeSeriesView(origin="/stored", name="Stored energy [J]",
                                     plot_legend=legend(rrb, entries=len(led.storage_names) + 1))

    stream.send_blueprint(rrb.Blueprint(
        rrb.Horizontal(
            rrb.Vertical(
                rrb.Horizontal(rrb.Vertical(*views("Power", "W", power_groups, powers)),
                               rrb.Vertical(*views("Energy", "J", energy_groups, energies))),
                rrb.Horizontal(*signal_views, stored_view),
                row_shares=[2, 1],
            ),
            rrb.TextDocumentView(origin="/run", name="Run"),
            column_shares=[3, 1],
        ),
        *panels(rrb),
    ))
    stream.send_property("run", _properties(rr, {"run_id": run_id, **run_summary(result)}))
    stream.log("/run", rr.TextDocument(run_text(result, run_id=run_id), media_type=rr.MediaType.MARKDOWN),
               static=True)
    index = [rr.TimeColumn("time", duration=led.time_s)]

    def send(entity: str, label: str, values: np.ndarray, color: Sequence[int]) -> None:
        stream.log(entity, rr.SeriesLines(names=label, colors=[color]), static=True)
        stream.send_columns(entity, indexes=index, columns=rr.Scalars.columns(scalars=values))

    signals = result.trajectory.z @ result.study.loop.signal_map.T
    for i, name in enumerate(signal_names):
        send(f"/states/{name}", name, signals[:, i], signal_colors[name])
    for prim in led.primitives:
        send(f"/power/{prim.kind.value}/{prim.name}", f"{prim.name} [W]", powers[prim.name], colors[prim.name])
        send(f"/energy/{prim.kind.value}/{prim.name}", f"{prim.name} [J]", energies[prim.name], colors[prim.name])
    for j, name in enumerate(led.storage_names):
        send(f"/stored/{name}", f"{name} [J]", quiet(led.stored_J[:, j], scale=w0), colors[name])
    send("/stored/total", "total stored [J]", quiet(led.stored_J.sum(axis=1), scale=w0), TOTAL_COLOR)
    send("/energy/residual", "balance residual [J]", led.residual_J, RESIDUAL_COLOR)
    _record_spectrum(stream, rr, result=result)


def _record_spectrum(stream, rr, *, result) -> None:
    """A harmonic grid's mean powers as series over frequency: every primitive's under
    ``/mean_power/<kind>/<name>`` and the disturbance's under ``/mean_power/injected``,
    on the ``frequency_Hz`` timeline (rerun's timelines are times or integer sequences:
    this one is a duration whose seconds are hertz)."""
    disturbance = getattr(result, "disturbance", None)
    if disturbance is None or len(disturbance.rows) < 2:
        return
    rows = disturbance.rows
    index = [rr.TimeColumn("frequency_Hz", duration=np.array([r.frequency_Hz for r in rows]))]

    def send(entity: str, label: str, values: np.ndarray, color: Sequence[int]) -> None:
        stream.log(entity, rr.SeriesLines(names=label, colors=[color]), static=True)
        stream.send_columns(entity, indexes=index, columns=rr.Scalars.columns(scalars=values))

    power = np.array([r.power_W for r in rows])  # (frequencies, primitives)
    primitives = result.study.model.primitives
    colors = primitive_colors([p.name for p in primitives])
    for i, prim in enumerate(primitives):
        send(f"/mean_power/{prim.kind.value}/{prim.name}", f"{prim.name} mean power [W]", power[:, i],
             colors[prim.name])
    send("/mean_power/injected", "injected mean power [W]", np.array([r.injected_W for r in rows]), TOTAL_COLOR)


# --------------------------------------------------------------------- a sweep
#: The overlay quantities of a sweep recording: (entity, title), summed over primitives
#: of a kind (sources, dissipators) or the total stored energy.
OVERLAYS = (("source_energy_J", "Sources' energy [J]"), ("dissipated_energy_J", "Dissipated energy [J]"),
            ("stored_energy_J", "Stored energy [J]"), ("source_power_W", "Sources' power [W]"))


@dataclass
class SweepPoint:
    """One point of a sweep as its recording shows it.

    Parameters
    ----------
    label : str
        The point's swept values, e.g. ``"system.zeta=0.25"`` (its subtree and legend).
    values : dict
        The swept keys and their values.
    summary : dict
        Status and headline figures (:func:`run_summary`, plus ``run_id``).
    time_s : ndarray, shape (N,)
        Sample times [s].
    power_W, energy_J : dict of str to ndarray, shape (N,)
        Per primitive [W], [J]; ``kinds`` names each primitive's kind.
    stored_J : ndarray, shape (N,)
        Total stored energy [J].
    """

    label: str
    values: dict[str, Any]
    summary: dict[str, Any]
    time_s: np.ndarray
    power_W: dict[str, np.ndarray]
    energy_J: dict[str, np.ndarray]
    kinds: dict[str, str]
    stored_J: np.ndarray
    initial_energy_J: float = field(default=float("nan"))


def point_from_result(result, *, run_id: str, label: str, values: Mapping[str, Any]) -> SweepPoint:
    """A :class:`SweepPoint` from a run's result in memory (a batch's point)."""
    led = result.ledger
    return SweepPoint(label=label, values=dict(values), summary={"run_id": run_id, **run_summary(result)},
                      time_s=led.time_s, power_W={p.name: led.power_W[:, i] for i, p in enumerate(led.primitives)},
                      energy_J={p.name: led.energy_J[:, i] for i, p in enumerate(led.primitives)},
                      kinds={p.name: p.kind.value for p in led.primitives}, stored_J=led.stored_J.sum(axis=1),
                      initial_energy_J=float(led.initial_energy_J))


class SweepRecording:
    """A sweep's recording, written point by point (bounded memory: each point's series
    are decimated and sent as it arrives).

    The overlay views colour each point by its swept value along a sequential map
    (:class:`SweepColoring`; the colours are set when the sweep is finished, once every
    value is known) and list the points in the order they were added, each entity named
    ``<index>_<label>`` (``0003_system.zeta_0.15``) so that the viewer's text order is that order (add the points in
    the sweep's numeric order: :func:`sweep_order_key`). Their legends are hidden (a
    legend of tens of points covers the curves and is cut): hovering a curve names its
    point, and the ``Sweep`` panel lists every point with its colour. The "One point"
    view shows the first point's energies until another is picked.

    Parameters
    ----------
    path : Path
        Final ``.rrd`` path.
    sweep_id : str
    parameters : sequence of str
        The swept keys (the overlay views' legend names each point by them).
    max_samples : int
        Instants kept per series and point.
    live : str, optional
        A rerun gRPC URL to stream to as well.
    expected : sequence of mapping, optional
        The swept values of every point, in the order they will be added, when known
        ahead (a multirun read back from the store): each series then gets its colour
        as it is sent, not only when the sweep is finished.
    """

    def __init__(self, *, path: Path, sweep_id: str, parameters: Sequence[str], max_samples: int = 128,
                 application_id: str = "energyflow", live: str | None = None,
                 expected: Sequence[Mapping[str, Any]] | None = None):
        self._out = _Stream(path=path, application_id=application_id, recording_id=sweep_id, live=live)
        self.path = path
        self.sweep_id = sweep_id
        self.parameters = list(parameters)
        self.max_samples = max_samples
        self.points = 0
        self._blueprint_sent = False
        #: (entity name, label, swept values, status) of each point, in the order added.
        self._added: list[tuple[str, str, dict[str, Any], str]] = []
        self._expected = [dict(v) for v in expected] if expected is not None else None
        self._coloring = (SweepColoring.of(self._expected, self.parameters) if self._expected is not None
                          else None)
        rr = self._out.rr
        self._out.stream.send_property("sweep", _properties(rr, {"sweep_id": sweep_id,
                                                                 "parameters": self.parameters}))
        self._log_about(coloring=None)

    def _send_blueprint(self, *, first: str | None) -> None:
        # Sent once (a second blueprint in the file would leave the viewer's choice to
        # the order it reads them): at the first point, or at the end of an empty sweep.
        self._blueprint_sent = True
        rrb = self._out.rr.blueprint
        key = ", coloured by the swept value (key: Sweep panel)"
        if first is None:
            one = rrb.TimeSeriesView(origin="/points", name="One point (none yet)", contents=[])
        else:
            one = rrb.TimeSeriesView(origin=f"/points/{first}", name=f"One point: {first}, energies [J] "
                                     "(pick another in the tree)", contents=[f"+ /points/{first}/energy/**"],
                                     plot_legend=legend(rrb, entries=LEGEND_MAX_ENTRIES))
        self._out.stream.send_blueprint(rrb.Blueprint(
            rrb.Vertical(
                rrb.Grid(*(rrb.TimeSeriesView(origin=f"/sweep/{entity}", name=f"{title}, every point{key}",
                                              plot_legend=rrb.PlotLegend(visible=False))
                           for entity, title in OVERLAYS)),
                rrb.Horizontal(one, rrb.TextDocumentView(origin="/sweep/about", name="Sweep")),
                row_shares=[3, 1],
            ),
            *panels(rrb),
        ))

    def _log_about(self, *, coloring: "SweepColoring | None") -> None:
        rr = self._out.rr
        lines = [f"# Sweep {self.sweep_id}", "", f"Swept: {', '.join(self.parameters) or '-'}.", "",
                 "The overlay views hold every point, named by its swept values (hover a curve to see which); "
                 "each point's own powers and energies are under `/points/<index>_<label>`, with its status and "
                 "headline figures as the subtree's properties. Series are decimated to at most "
                 f"{self.max_samples} instants per point; the store keeps the exact ledger."]
        if coloring is not None:
            lines += ["", f"Points in order, {coloring.describe()}:", "", "| # | point | colour | status |",
                      "|---:|---|---|---|"]
            for rank, (_, label, values, status) in enumerate(self._added):
                color = sequential_color(coloring.fraction(values, rank=rank))
                lines.append(f"| {rank} | {label} | {_hex(color)} | {status} |")
        self._out.stream.log("/sweep/about", rr.TextDocument("\n".join(lines), media_type=rr.MediaType.MARKDOWN),
                             static=True)

    def add(self, point: SweepPoint) -> None:
        """Send one point (decimated)."""
        rr, stream = self._out.rr, self._out.stream
        keep = decimate(point.time_s.size, max_samples=self.max_samples)
        index = [rr.TimeColumn("time", duration=point.time_s[keep])]
        w0 = point.initial_energy_J if math.isfinite(point.initial_energy_J) else 0.0
        scale_p = max((float(np.max(np.abs(v))) for v in point.power_W.values()), default=0.0)

        color = None
        if self._coloring is not None and self.points < len(self._expected):
            color = [sequential_color(self._coloring.fraction(self._expected[self.points], rank=self.points))]

        def send(entity: str, label: str | None, values: np.ndarray, scale: float) -> None:
            # A series name costs a chunk of its own: only the overlays, whose legend
            # must name the point, get one (a point's own series are named by their entity).
            if label is not None:
                stream.log(entity, rr.SeriesLines(names=label, colors=color), static=True)
            stream.send_columns(entity, indexes=index, columns=rr.Scalars.columns(scalars=quiet(values[keep],
                                                                                               scale=scale)))

        # The index first, zero-padded: the viewer sorts entities as text, and the
        # points are to be listed in the order they were added (0.15 before 0.9; past
        # 10,000 points the text order of the indices breaks, not the colours).
        name = f"{self.points:04d}_{entity_name(point.label)}"
        if not self._blueprint_sent:
            self._send_blueprint(first=name)
        base = f"/points/{name}"
        stream.log(base, _properties(rr, {"label": point.label, **point.values, **point.summary}), static=True)
        sources = [n for n, k in point.kinds.items() if k == "source"]
        dissipators = [n for n, k in point.kinds.items() if k == "dissipator"]
        zeros = np.zeros(point.time_s.size)
        overlay = {
            "source_energy_J": sum((point.energy_J[n] for n in sources), zeros),
            "dissipated_energy_J": sum((point.energy_J[n] for n in dissipators), zeros),
            "stored_energy_J": point.stored_J,
            "source_power_W": sum((point.power_W[n] for n in sources), zeros),
        }
        for entity, _ in OVERLAYS:
            scale = scale_p if entity.endswith("_W") else w0
            send(f"/sweep/{entity}/{name}", point.label, overlay[entity], scale)
        for prim, values in point.power_W.items():
            send(f"{base}/power/{point.kinds[prim]}/{prim}", None, values, scale_p)
        for prim, values in point.energy_J.items():
            send(f"{base}/energy/{point.kinds[prim]}/{prim}", None, values, w0)
        self._added.append((name, point.label, dict(point.values), str(point.summary.get("status", ""))))
        self.points += 1

    def _color_points(self) -> None:
        """Each overlay series' colour by its point's swept value (every value known now)."""
        rr, stream = self._out.rr, self._out.stream
        values_added = [values for _, _, values, _ in self._added]
        if self._expected is not None and values_added == self._expected[:len(values_added)] \
                and len(values_added) == len(self._expected):
            # Coloured as they were sent.
            if not self._blueprint_sent:
                self._send_blueprint(first=None)
            self._log_about(coloring=self._coloring if self._added else None)
            return
        coloring = SweepColoring.of(values_added, self.parameters)
        for rank, (name, label, values, _) in enumerate(self._added):
            color = sequential_color(coloring.fraction(values, rank=rank))
            for entity, _ in OVERLAYS:
                stream.log(f"/sweep/{entity}/{name}", rr.SeriesLines(names=label, colors=[color]), static=True)
        if not self._blueprint_sent:
            self._send_blueprint(first=None)
        self._log_about(coloring=coloring if self._added else None)

    def finish(self) -> Path:
        self._color_points()
        return self._out.finish()

    def abandon(self) -> None:
        self._out.abandon()


def entity_name(label: str) -> str:
    """A point's label as one entity path part: letters, digits, ``.``, ``-`` and ``_``
    (``system.zeta=0.25`` -> ``system.zeta_0.25``; rerun would escape the others)."""
    return re.sub(r"[^A-Za-z0-9._-]", "_", label) or "point"


def point_label(values: Mapping[str, Any], *, index: int) -> str:
    """The label of a sweep point: its swept values (``system.zeta=0.25``), or its index."""
    if not values:
        return f"point{index}"

    def text(value: Any) -> str:
        return f"{value:.6g}" if isinstance(value, float) else json.dumps(value) if isinstance(value, list) else str(value)

    return ",".join(f"{key}={text(value)}" for key, value in values.items())


def sweep_parameters(runs: Sequence[Mapping[str, Any]]) -> list[str]:
    """The config keys (dotted runs columns) whose values differ between a sweep's runs."""
    keys = sorted({k for row in runs for k in row if "." in k})
    skip = {"store.root"}
    out = []
    for key in keys:
        if key in skip:
            continue
        seen = {json.dumps(row.get(key), sort_keys=True, default=str) for row in runs}
        if len(seen) > 1:
            out.append(key)
    return out


def write_sweep_recording_from_store(*, store, sweep_id: str, path: Path, max_samples: int = 128,
                                     application_id: str = "energyflow", live: str | None = None) -> int:
    """The recording of a finished sweep, read back from the store (the runs of
    ``sweep_id``, their exact ledgers, decimated); the number of points it holds.

    One point at a time is read, so memory stays bounded for sweeps of any size.
    """
    import pyarrow.compute as pc

    runs = store.scan("runs", filter=pc.field("sweep_id") == sweep_id).to_pylist()
    runs.sort(key=lambda r: (r.get("job_num") if r.get("job_num") is not None else -1, r["run_id"]))
    parameters = sweep_parameters(runs)
    # In the sweep's numeric order (the viewer lists the points as they are added).
    runs.sort(key=lambda r: sweep_order_key(r, parameters))
    recording = SweepRecording(path=path, sweep_id=sweep_id, parameters=parameters, max_samples=max_samples,
                               application_id=application_id, live=live,
                               expected=[{key: row.get(key) for key in parameters} for row in runs])
    try:
        for index, row in enumerate(runs):
            ledger = store.scan("ledger", run_ids=[row["run_id"]],
                                filter=pc.field("run_id").cast("string") == row["run_id"]).to_pandas()
            values = {key: row.get(key) for key in parameters}
            summary = {k: row.get(k) for k in ("run_id", "system", "controller", "ic", "status", "status_detail",
                                              "initial_energy_J", "source_energy_J", "dissipated_energy_J",
                                              "residual_max_rel", "settling_time_1pct_s")}
            recording.add(_point_from_ledger(ledger, label=point_label(values, index=index), values=values,
                                             summary=summary, initial_energy_J=row.get("initial_energy_J")))
        recording.finish()
        return recording.points
    except BaseException:
        recording.abandon()
        raise


def _point_from_ledger(ledger, *, label: str, values: Mapping[str, Any], summary: Mapping[str, Any],
                       initial_energy_J) -> SweepPoint:
    """A :class:`SweepPoint` from one run's stored ledger rows (long format)."""
    ledger = ledger.astype({"primitive": str, "kind": str})
    power, energy, kinds = {}, {}, {}
    time_s = np.zeros(0)
    stored = None
    for name, rows in ledger.groupby("primitive", sort=False):
        rows = rows.sort_values("sample", kind="stable")
        time_s = rows["time_s"].to_numpy()
        power[name] = rows["power_W"].to_numpy(dtype=float, na_value=np.nan)
        energy[name] = rows["energy_J"].to_numpy(dtype=float, na_value=np.nan)
        kinds[name] = rows["kind"].iloc[0]
        if kinds[name] == "storage":
            values_j = rows["stored_J"].to_numpy(dtype=float, na_value=0.0)
            stored = values_j if stored is None else stored + values_j
    return SweepPoint(label=label, values=dict(values), summary=dict(summary), time_s=time_s, power_W=power,
                      energy_J=energy, kinds=kinds, stored_J=stored if stored is not None else np.zeros(time_s.size),
                      initial_energy_J=float(initial_energy_J) if initial_energy_J is not None else float("nan"))
