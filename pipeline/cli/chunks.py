"""A batch in chunks: one sweep too large for one process, computed as parts of one batch.

``batch.chunks=K batch.chunk=i`` makes a batch (:mod:`pipeline.cli.batch`) compute only
its ``i``-th of ``K`` contiguous parts; a multirun over ``batch.chunk=range(K)`` fans the
parts out over a launcher's workers (joblib on one machine, Ray over a cluster), each job
computing its chunk in-process as a batch does and writing it in one commit per table.

What makes a chunked sweep resumable is the identity of its points: a point is its sweep
(``sweep_id``, the multirun's, or the one given) and its index in the whole batch (the
runs row's ``job_num``), with its swept value as a check. Before it computes anything, a
chunk reads which of its points its sweep already holds in the store
(:func:`written_points`) and computes only the others. So a chunk a launcher runs again
(Ray retries a task whose node died), or a sweep run again with the same ``sweep_id``
after an interruption, writes each point once: a chunk's points are committed together
or not at all, so a chunk that died left none of its points, and one that finished left
all. Two attempts of the same chunk running *at the same time* are not guarded against
(the store has no unique key): no launcher does that, and neither should a user.
"""

from __future__ import annotations

import logging
from typing import Any, Mapping

from pipeline.dynamics.simulate import SimulationError

log = logging.getLogger(__name__)


def _whole(value: Any) -> bool:
    return isinstance(value, int) and not isinstance(value, bool)


def chunk_range(batch: Mapping[str, Any], *, points: int) -> range:
    """The indices of the batch's points that its chunk computes.

    Parameters
    ----------
    batch : mapping
        The ``batch`` block: ``chunks`` (K, default 1) and ``chunk`` (i, None for the
        whole batch).
    points : int
        How many points the whole batch has (N).

    Returns
    -------
    range
        ``range(i * N // K, (i + 1) * N // K)``: contiguous parts whose sizes differ by
        one at most; ``range(N)`` without a chunk.

    Raises
    ------
    SimulationError
        One line naming the bad key: K not a whole number >= 1 or larger than N, i
        outside 0 to K - 1, or K > 1 without i.
    """
    chunks, chunk = batch.get("chunks", 1), batch.get("chunk")
    chunks = 1 if chunks is None else chunks
    if not _whole(chunks) or chunks < 1:
        raise SimulationError(f"batch.chunks must be a whole number >= 1, got {chunks!r}")
    if chunks > points:
        raise SimulationError(f"batch.chunks={chunks} is more than the batch's {points} points")
    if chunk is None:
        if chunks > 1:
            raise SimulationError(f"batch.chunks={chunks} splits the batch: give each job its part, "
                                  f"batch.chunk=0 to {chunks - 1} (a multirun: -m 'batch.chunk=range({chunks})')")
        return range(points)
    if not _whole(chunk) or not 0 <= chunk < chunks:
        raise SimulationError(f"batch.chunk must be a whole number from 0 to {chunks - 1} "
                              f"(batch.chunks={chunks}), got {chunk!r}")
    return range(chunk * points // chunks, (chunk + 1) * points // chunks)


def is_chunked(batch: Mapping[str, Any]) -> bool:
    """Whether the batch is a chunk of a sweep (``batch.chunk`` given): its points are
    then checked against the store before they are computed (:func:`written_points`)."""
    return batch.get("chunk") is not None


def written_points(store, *, sweep_id: str, parameter: str, wanted: Mapping[int, Any]) -> set[int]:
    """Which of ``wanted``'s points the sweep already holds in the store.

    Parameters
    ----------
    store : pipeline.io.store.Store
    sweep_id : str
        The sweep the points belong to.
    parameter : str
        The swept key (dotted), whose runs-table column holds each point's value.
    wanted : mapping of int to value
        The chunk's points: index in the whole batch (``job_num``) to swept value.

    Returns
    -------
    set of int
        The indices of ``wanted`` that a runs row of the sweep has.

    Raises
    ------
    SimulationError
        A runs row of the sweep has one of the indices with another value of the swept
        key: the sweep id names another batch (a resumed sweep is the same batch, or a
        new ``sweep_id``).
    """
    import pyarrow.dataset as ds

    schema = store.read_schema("runs")
    columns = ["job_num", parameter] if parameter in schema.names else ["job_num"]
    rows = store.scan("runs", columns=columns, filter=ds.field("sweep_id") == sweep_id).to_pydict()
    values = rows.get(parameter, [None] * len(rows["job_num"]))
    found: set[int] = set()
    for index, value in zip(rows["job_num"], values):
        if index not in wanted:
            continue
        if value is not None and value != wanted[index]:
            raise SimulationError(f"sweep {sweep_id} already holds point {index + 1} with {parameter}={value!r}, "
                                  f"where this batch's is {wanted[index]!r}: resume a sweep with the same batch, or "
                                  f"give a new sweep_id")
        found.add(index)
    return found


def chunk_text(out: Mapping[str, Any]) -> str:
    """What a chunk's console line adds: its part, and the points it found written."""
    return (f"  chunk {out['chunk']} of {out['chunks']} (points {out['first'] + 1} to {out['last']}) of sweep "
            f"{out['sweep_id']}: {out['skipped']} of its points were written already, {out['points']} computed")


__all__ = ["chunk_range", "chunk_text", "is_chunked", "written_points"]
