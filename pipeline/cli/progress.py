"""What the command line says while it works: stage lines, multirun job lines, batch progress.

**Stage lines.** A single run that takes more than :data:`QUIET_S` (about two seconds)
says what it did and how long each stage took (build, simulate, ledger, stage tables,
peaks, write), as INFO lines of this module's logger (Hydra's job logging
prints them and keeps them in the run's ``app.log``). A run that ends sooner stays quiet,
as before. Once the run has taken :data:`QUIET_S`, the stages so far are logged at once,
with the one running (``simulate ...``), and each later stage as it ends; the last line
gives the total. Multirun jobs say one job line each instead (:func:`job_line`), and a
batch shows its own progress (:func:`batch_progress`).

**Job lines.** ``job 3 system.zeta=0.35: run ID status=ok W0=... J sources=... J
settling=... s residual=...``: the job's swept values (its overrides of the keys the
command line sweeps, and of the ones its configuration declares in
``hydra.sweeper.params``), then its headline figures.
"""

from __future__ import annotations

import logging
import os
import sys
import threading
from typing import Any, Iterable, Iterator, Sequence

from pipeline.study.stages import Stage, StageClock

log = logging.getLogger(__name__)

#: A run shorter than this says nothing while it works [s].
QUIET_S = 2.0

#: The keys a multirun's command line sweeps, for its jobs' lines (set by the parent
#: before any worker starts; workers inherit it). Comma-separated.
SWEPT_ENV = "ENERGYFLOW_SWEPT_KEYS"

#: A batch's plain-text progress line when stderr is not a terminal: at most every [s].
PLAIN_INTERVAL_S = 5.0


class RunProgress:
    """Stage lines of one run (see the module's docstring); the ``clock`` attribute is handed to
    the study layer. :meth:`finish` at the end (also on failure)."""

    def __init__(self, *, quiet_s: float | None = None):
        quiet_s = QUIET_S if quiet_s is None else quiet_s
        self._lock = threading.Lock()
        self._pending: list[str] = []
        self._loud = False
        self.clock = StageClock(listener=self._on_stage)
        self._timer = threading.Timer(quiet_s, self._become_loud)
        self._timer.daemon = True
        self._timer.start()

    def _on_stage(self, event: str, stage: Stage, seconds: float) -> None:
        if event != "end":
            return
        line = f"{stage.value} {seconds:.2f} s"
        with self._lock:
            if self._loud:
                log.info(line)
            else:
                self._pending.append(line)

    def _become_loud(self) -> None:
        with self._lock:
            self._loud = True
            for line in self._pending:
                log.info(line)
            self._pending.clear()
            if self.clock.current is not None:
                log.info("%s ...", self.clock.current.value)

    def finish(self) -> None:
        self._timer.cancel()
        self.clock.stop()
        with self._lock:
            if self._loud:
                log.info("done in %.2f s", self.clock.elapsed_s)


def mark_swept_keys(overrides: Sequence[str]) -> None:
    """Tell a multirun's jobs which keys its command line sweeps (:data:`SWEPT_ENV`);
    before the launcher starts its workers."""
    os.environ[SWEPT_ENV] = ",".join(command_line_sweeps(overrides))


def command_line_sweeps(overrides: Sequence[str]) -> list[str]:
    """The keys of the sweep overrides (``system.zeta=0.1,0.2``) among ``overrides``."""
    from hydra.core.override_parser.overrides_parser import OverridesParser

    try:
        parsed = OverridesParser.create().parse_overrides(list(overrides))
    except Exception:  # a malformed override: validation says what is wrong
        return []
    return [ov.get_key_element().lstrip("+~") for ov in parsed if ov.is_sweep_override()]


def swept_overrides(overrides: Sequence[str], *, declared: Iterable[str] = ()) -> list[str]:
    """The job's overrides of swept keys: those of :data:`SWEPT_ENV` and ``declared``
    (its configuration's ``hydra.sweeper.params``)."""
    keys = {k for k in os.environ.get(SWEPT_ENV, "").split(",") if k} | {str(k) for k in declared}
    return [ov for ov in overrides if ov.split("=", 1)[0].lstrip("+~") in keys]


def job_line(*, job_num: int, run_id: str, result: Any, overrides: Sequence[str], declared: Iterable[str] = ()) -> str:
    """One multirun job's line: its number, swept values and headline figures."""
    swept = " ".join(swept_overrides(overrides, declared=declared))
    led = result.ledger
    settle = "none" if result.settling_time_s is None else f"{result.settling_time_s:.4g} s"
    return (f"job {job_num}{' ' + swept if swept else ''}: run {run_id} status={result.status} "
            f"W0={led.initial_energy_J:.6g} J sources={result.source_energy_J:.4g} J "
            f"dissipated={result.dissipated_energy_J:.4g} J settling={settle} "
            f"residual={led.max_relative_residual:.2e}\n")


def batch_progress(iterator: Iterator, *, total: int, desc: str, stream: Any = None) -> Iterator:
    """``iterator`` with progress on stderr: tqdm's bar on a terminal, else a plain line
    at most every :data:`PLAIN_INTERVAL_S` (and at the end)."""
    stream = sys.stderr if stream is None else stream
    if getattr(stream, "isatty", lambda: False)():
        from tqdm import tqdm

        yield from tqdm(iterator, total=total, desc=desc, unit="pt", file=stream, mininterval=0.5)
        return
    import time

    start = last = time.perf_counter()
    done, said = 0, False
    for item in iterator:
        yield item
        done += 1
        now = time.perf_counter()
        # A batch done within the first interval stays quiet, as a short run does.
        if now - last >= PLAIN_INTERVAL_S or (done == total and said):
            last, said = now, True
            stream.write(f"{desc}: {done}/{total} points ({100 * done / max(total, 1):.0f} %) "
                         f"in {now - start:.1f} s\n")
            stream.flush()


__all__ = ["PLAIN_INTERVAL_S", "QUIET_S", "RunProgress", "SWEPT_ENV", "batch_progress", "command_line_sweeps",
           "job_line", "mark_swept_keys", "swept_overrides"]
