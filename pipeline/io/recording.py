"""Rerun recording of a run: states, power, energy and stored energy on a ``time`` timeline.

Each channel is sent column-wise (``send_columns``, one call per channel, not one per
sample) on the ``time`` timeline (a duration in seconds). The default layout shows
power and energy side by side above the states and stored energies. One
``RecordingStream`` per run, file sink only, written to a hidden temporary name and
renamed into place (a write that fails leaves no temporary file); nothing opens or
waits for a viewer unless ``spawn`` is asked for. ``RERUN=off`` in the environment
disables recordings. A failed write raises: rerun's native logger stays quiet unless
``RUST_LOG`` asks for it, so the run reports the failure in one line of its own.
"""

from __future__ import annotations

import logging
import os
import shutil
import subprocess
import uuid
from pathlib import Path

import numpy as np



log = logging.getLogger(__name__)


def recordings_disabled_by_env() -> bool:
    """True when ``RERUN`` is set to ``off``/``0``/``false`` (rerun's own convention)."""
    return os.environ.get("RERUN", "").strip().lower() in {"off", "0", "false", "no"}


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


def write_recording(
    *,
    result,
    path: Path,
    run_id: str,
    application_id: str = "energyflow",
) -> Path:
    """Write the recording of a :class:`pipeline.study.StudyResult` to ``path``.

    Parameters
    ----------
    result : StudyResult
    path : Path
        Final ``.rrd`` path; the file appears there only once complete.
    run_id : str
        Used as the rerun recording id, so the viewer names it like the store does.
    application_id : str

    Returns
    -------
    Path
    """
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(f".{path.name}.{uuid.uuid4().hex[:8]}.tmp")
    try:
        _record(result=result, tmp=tmp, application_id=application_id, run_id=run_id)
        os.replace(tmp, path)
    finally:
        tmp.unlink(missing_ok=True)
    return path


def _record(*, result, tmp: Path, application_id: str, run_id: str) -> None:
    """Send the run to a rerun file sink at ``tmp``; raises if the file cannot be written."""
    rr = _import_rerun()
    rrb = rr.blueprint

    led = result.ledger
    model = result.study.model
    time_s = led.time_s
    stream = rr.RecordingStream(application_id, recording_id=run_id)
    try:
        stream.save(tmp)
        stream.send_blueprint(
            rrb.Blueprint(
                rrb.Vertical(
                    rrb.Horizontal(
                        rrb.TimeSeriesView(origin="/power", name="Power [W]"),
                        rrb.TimeSeriesView(origin="/energy", name="Energy [J]"),
                    ),
                    rrb.Horizontal(
                        rrb.TimeSeriesView(origin="/states", name="States (SI)"),
                        rrb.TimeSeriesView(origin="/stored", name="Stored energy [J]"),
                    ),
                ),
                collapse_panels=True,
            )
        )
        index = [rr.TimeColumn("time", duration=time_s)]

        def send(entity: str, label: str, values: np.ndarray) -> None:
            stream.log(entity, rr.SeriesLines(names=label), static=True)
            stream.send_columns(entity, indexes=index, columns=rr.Scalars.columns(scalars=values))

        signals = result.trajectory.z @ result.study.loop.signal_map.T
        for i, name in enumerate((*model.state_names, *model.input_names)):
            send(f"/states/{name}", name, signals[:, i])
        for i, prim in enumerate(led.primitives):
            send(f"/power/{prim.kind.value}/{prim.name}", f"{prim.name} [W]", led.power_W[:, i])
            send(f"/energy/{prim.kind.value}/{prim.name}", f"{prim.name} [J]", led.energy_J[:, i])
        for j, name in enumerate(led.storage_names):
            send(f"/stored/{name}", f"{name} [J]", led.stored_J[:, j])
        send("/stored/total", "total stored [J]", led.stored_J.sum(axis=1))
        send("/energy/residual", "balance residual [J]", led.residual_J)
        stream.flush()
    finally:
        stream.disconnect()


def spawn_viewer(path: Path) -> bool:
    """Open ``path`` in a rerun viewer without waiting for it. False if none is found."""
    exe = shutil.which("rerun")
    if exe is None:
        log.warning("no 'rerun' executable on PATH; open %s with `rerun %s`", path, path)
        return False
    subprocess.Popen([exe, str(path)], stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    return True
