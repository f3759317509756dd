"""Batch sweeps: many points of one parameter in one process, one commit per table.

``python -m pipeline system=smd batch.parameter=system.zeta batch.linspace=[0,1.5,1000]``
evaluates every point with the same exact ledger as a single run, in a tight loop with a
progress bar, and writes the same rows as single runs would (one runs row, ledger,
totals, ... per point, each with its own run id), but into one data file and one
commit per table for the whole batch. The files are written in row groups of
:data:`CHUNK_POINTS` points by a background thread while the next points are computed,
so memory stays bounded however long the batch; the points appear in the store only
when the batch completes (``runs`` last). Every point's ``batch_id`` is the batch's id;
its ``sweep_id`` is the batch's id too, or the multirun's when the batch is one job of a
multirun (whose summary then counts every point); ``job_num`` is the point's index. No
recordings are written for a batch.
"""

from __future__ import annotations

import gc
import logging
import math
from dataclasses import dataclass
from datetime import datetime, timezone
from typing import Any, Iterator

import numpy as np
import pyarrow as pa

from pipeline.dynamics.simulate import SimulationError
from pipeline.study.status import with_note


log = logging.getLogger(__name__)


@dataclass(frozen=True)
class BatchPoint:
    """One evaluated point: its parameter value and result."""

    index: int
    value: float | int
    run_id: str
    result: Any


def _is_number(value: Any) -> bool:
    return isinstance(value, (int, float, np.integer, np.floating)) and not isinstance(value, (bool, np.bool_))


def batch_values(batch: dict) -> np.ndarray:
    """The points of a batch from ``batch.values`` or ``batch.linspace``, as floats.

    Raises
    ------
    SimulationError
        When neither or both are given, linspace is malformed, or a value is not a number.
    """
    values, spaced = batch.get("values"), batch.get("linspace")
    if (values is None) == (spaced is None):
        raise SimulationError("batch: give exactly one of batch.values and batch.linspace")
    if spaced is not None:
        if len(spaced) != 3 or not all(_is_number(v) for v in spaced):
            raise SimulationError(f"batch.linspace must be [start, stop, count], got {list(spaced)}")
        count = spaced[2]
        if not (math.isfinite(count) and count == int(count) and count >= 1):
            raise SimulationError(f"batch.linspace count must be a whole number >= 1, got {count}")
        if not (math.isfinite(spaced[0]) and math.isfinite(spaced[1])):
            raise SimulationError(f"batch.linspace start and stop must be finite numbers, got {list(spaced)}")
        return np.linspace(float(spaced[0]), float(spaced[1]), int(count))
    values = list(values)
    if not values:
        raise SimulationError("batch.values must be a non-empty list of numbers")
    for i, value in enumerate(values, start=1):
        if not _is_number(value):
            raise SimulationError(f"batch.values point {i} of {len(values)} is {value!r}, not a number")
    return np.asarray(values, dtype=float)


def batch_points(plain: dict, *, kind: type | None = None) -> list[float | int]:
    """The points of a batch, each of the swept key's own type.

    Parameters
    ----------
    plain : dict
        The resolved configuration with ``batch.parameter`` set.
    kind : type, optional
        ``int`` or ``float``, as the key's schema declares it
        (:func:`pipeline.cli.config.declared_type`); by default the type of the key's
        value in ``plain`` (a float unless it is an integer).

    Raises
    ------
    SimulationError
        Naming the first point that is not a finite number of that type.
    """
    key = plain["batch"]["parameter"]
    if kind is None:
        current = _get_dotted(plain, key)
        kind = int if isinstance(current, int) and not isinstance(current, bool) else float
    values = batch_values(plain["batch"])
    points: list[float | int] = []
    for i, value in enumerate(values, start=1):
        where = f"batch point {i} of {values.size} ({key}={value:g})"
        if not math.isfinite(value):
            raise SimulationError(f"{where}: batch points must be finite numbers")
        if kind is int:
            if value != int(value):
                raise SimulationError(f"{where}: {key} takes whole numbers")
            points.append(int(value))
        else:
            points.append(float(value))
    return points


def _get_dotted(cfg: dict, key: str) -> Any:
    node: Any = cfg
    for part in key.split("."):
        if not isinstance(node, dict) or part not in node:
            raise SimulationError(f"batch.parameter {key!r} is not a key of the configuration")
        node = node[part]
    return node


def set_dotted(cfg: dict, key: str, value: Any) -> dict:
    """A copy of ``cfg`` with ``a.b.c`` set to ``value``; the key must exist."""
    # Copy only the mappings on the key's path: the rest is shared, read-only.
    out = dict(cfg)
    node = out
    parts = key.split(".")
    for part in parts[:-1]:
        if not isinstance(node, dict) or part not in node or not isinstance(node[part], dict):
            raise SimulationError(f"batch.parameter {key!r} is not a key of the configuration")
        node[part] = dict(node[part])
        node = node[part]
    if not isinstance(node, dict) or parts[-1] not in node:
        raise SimulationError(f"batch.parameter {key!r} is not a key of the configuration")
    node[parts[-1]] = value
    return out


def validate_batch(plain: dict, *, kind: type | None = None) -> None:
    """Check every point before any work: its type, the time grid, the size guard (with a
    batch's chunks of tables in memory), and the model's own checks; the first and last
    point's studies are built whole (controller, loop, integrator).

    Raises
    ------
    ModelError, ControllerError, SimulationError
        One line naming the first bad point.
    """
    from pipeline.study.build import InputError, build_study, check_study

    points = batch_points(plain, kind=kind)
    key = plain["batch"]["parameter"]
    held = min(len(points), 2 * CHUNK_POINTS)
    # Each check builds the point's model from the plain configuration, as the batch
    # itself does: no compose per point.
    for index, value in enumerate(points):
        cfg = set_dotted(plain, key, value)
        try:
            check_study(cfg, tables_held=held, recorded=False)
            if index in (0, len(points) - 1):
                build_study(cfg)
        except InputError as exc:
            raise SimulationError(f"batch point {index + 1} of {len(points)} ({key}={value}): {exc}") from None


def iterate_batch(plain: dict, *, batch_id: str, kind: type | None = None) -> Iterator[BatchPoint]:
    """Evaluate every point of the batch (a generator, so progress can be shown). Each
    point's ``sweep_id`` is the multirun's when the batch is a job of one, else the
    batch's own id."""
    from pipeline.io.store import new_run_id
    from pipeline.study.build import build_study
    from pipeline.study.result import execute_study

    key = plain["batch"]["parameter"]
    for index, value in enumerate(batch_points(plain, kind=kind)):
        cfg = set_dotted(plain, key, value)
        cfg["sweep_id"] = plain.get("sweep_id") or batch_id
        result = execute_study(build_study(cfg))
        yield BatchPoint(index=index, value=value, run_id=new_run_id(), result=result)


def run_batch(plain: dict, *, meta: dict, kind: type | None = None) -> dict[str, Any]:
    """Run a batch and write it to the store: one data file and commit per table.

    Parameters
    ----------
    plain : dict
        The resolved configuration with ``batch.parameter`` set.
    meta : dict
        Run metadata shared by every point (code version, overrides, ...).
    kind : type, optional
        The swept key's type (:func:`batch_points`).

    Returns
    -------
    dict
        ``batch_id``, ``points``, ``statuses`` (count per status), ``store``.
    """
    from pipeline.io.store import new_run_id, store_for_writing

    store = store_for_writing(plain["store"])
    batch_id = "batch-" + new_run_id()
    points = batch_points(plain, kind=kind)
    iterator = iterate_batch(plain, batch_id=batch_id, kind=kind)
    if plain["batch"].get("progress", True):
        from pipeline.cli.progress import batch_progress

        iterator = batch_progress(iterator, total=len(points), desc=f"batch {plain['batch']['parameter']}")
    from pipeline.io.tables import runs_table

    rows: list[dict] = []
    configs: list[dict] = []
    statuses: dict[str, int] = {}
    recording = _open_recording(plain, store=store, batch_id=batch_id)
    meta = {**meta, "recording_path": store.recording_location(batch_id) if recording is not None else None}
    writer = store.open_run(run_id=batch_id)
    # The cyclic garbage collector rescans the growing list of runs rows and the chunk's
    # tables over and over (0.5 ms a point at 1,000 points); nothing here makes reference
    # cycles, so it is paused for the loop and reference counting frees each point's
    # result.
    gc_was_enabled = gc.isenabled()
    gc.disable()
    try:
        _collect(iterator, meta=meta, batch_id=batch_id, writer=writer, rows=rows, configs=configs,
                 statuses=statuses, recording=recording, parameter=plain["batch"]["parameter"])
        if recording is not None:
            _finish_recording(recording, store=store, rows=rows)
        writer.commit(runs=runs_table(rows, configs=configs))
    except BaseException:
        writer.abort()
        if recording is not None:
            recording.abandon()
            store.remove_file(f"recordings/{batch_id}.rrd")
        raise
    finally:
        if gc_was_enabled:
            gc.enable()
    log.info("batch %s: %d points written to %s", batch_id, len(points), store.root)
    return {"batch_id": batch_id, "points": len(points), "statuses": statuses, "store": str(store.root),
            "sweep_id": plain.get("sweep_id") or batch_id}


def _open_recording(plain: dict, *, store, batch_id: str):
    """The batch's recording (one subtree per point), None when recordings are off."""
    from pipeline.io.recording import SweepRecording, live_url, recordings_enabled

    rec_cfg = plain.get("recording", {})
    if not recordings_enabled(rec_cfg):
        return None
    live = live_url(connect=rec_cfg.get("connect"), spawn=bool(rec_cfg.get("spawn", False)))
    return SweepRecording(path=store.recording_path(batch_id), sweep_id=batch_id,
                          parameters=[plain["batch"]["parameter"]], max_samples=int(rec_cfg.get("sweep_samples", 128)),
                          application_id=rec_cfg.get("application_id", "energyflow"), live=live)


def _finish_recording(recording, *, store, rows: list[dict]) -> None:
    """Close the batch's recording; if that fails, the points are kept without one (their
    ``recording_path`` null, ``status_detail`` saying why)."""
    try:
        store.publish_recording(recording.finish())
    except Exception as exc:  # the points matter more than their recording
        log.error("the batch's recording failed, its points are written: %s", exc)
        recording.abandon()
        for row in rows:
            row["recording_path"] = None
            row["status_detail"] = with_note(row.get("status_detail") or "", f"recording failed: {exc}")


#: Points per row group of a batch's files: each chunk is written by a background thread
#: while the next is computed (pyarrow encodes and compresses without the GIL), and a
#: batch of any length holds at most two chunks of tables in memory.
CHUNK_POINTS = 50


def _collect(iterator, *, meta, batch_id, writer, rows, configs, statuses, recording=None, parameter=None) -> None:
    """Each point's runs row and configuration (appended to ``rows`` and ``configs``) and
    tables (written by ``writer`` in chunks of :data:`CHUNK_POINTS` points, from one
    background thread)."""
    from concurrent.futures import ThreadPoolExecutor

    from pipeline.core.columns import concat_columns
    from pipeline.io.schema import runs_schema, table_schema
    from pipeline.io.recording import point_from_result, point_label
    from pipeline.io.tables import build_table

    def tables_of(chunk: dict[str, list]) -> dict[str, pa.Table]:
        # The points' columns are joined, then converted once per chunk (a table per
        # point cost a fifth of the point's time). In this thread: the many small steps
        # would each wait for the GIL in the writer's.
        return {name: build_table(concat_columns(parts), table_schema(name)) for name, parts in chunk.items()}

    def write(tables: dict[str, pa.Table]) -> None:
        for name, table in tables.items():
            writer.append(name, table)

    pending = None
    chunk: dict[str, list] = {}
    with ThreadPoolExecutor(max_workers=1, thread_name_prefix="batch-writer") as pool:
        for n, point in enumerate(iterator, start=1):
            result = point.result
            point_meta = {**meta, "job_num": point.index, "sweep_id": result.study.config["sweep_id"],
                          "batch_id": batch_id,
                          "created_utc": datetime.now(timezone.utc),
                          "status_detail": result.status_detail}
            # Runs rows are gathered as dicts and made one table at the end: one arrow
            # conversion for the batch instead of one per point.
            row = result.runs_row(run_id=point.run_id, meta=point_meta)
            rows.append({name: row.get(name) for name in runs_schema().names})
            configs.append(result.study.config)
            parts = result.to_columns(run_id=point.run_id) | result.stage_columns(run_id=point.run_id)
            for name, part in parts.items():
                chunk.setdefault(name, []).append(part)
            statuses[str(result.status)] = statuses.get(str(result.status), 0) + 1
            if recording is not None:
                values = {parameter: point.value}
                recording.add(point_from_result(result, run_id=point.run_id, values=values,
                                                label=point_label(values, index=point.index)))
            if n % CHUNK_POINTS == 0:
                if pending is not None:
                    pending.result()  # at most one chunk in flight; re-raises its error
                pending = pool.submit(write, tables_of(chunk))
                chunk = {}
        if pending is not None:
            pending.result()
        if chunk:
            write(tables_of(chunk))
