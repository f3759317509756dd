"""Timing a run's stages (build, simulate, ledger, ...) for the command line's progress.

Library code reports no progress itself: a :class:`StageClock` records when each stage
starts and how long it took, and tells its listener (the CLI's
:mod:`pipeline.cli.progress`, which logs). Without a listener it only records.
"""

from __future__ import annotations

import enum
import time
from typing import Callable, Optional


class Stage(str, enum.Enum):
    """A run's stages, in their order."""

    BUILD = "build"
    SIMULATE = "simulate"
    LEDGER = "ledger"
    STAGE_TABLES = "stage tables"
    MEAN_POWER = "mean power"
    PEAKS = "peaks"
    SUPPLY = "supply"
    WRITE = "write"  # the recording and the store's tables


#: ``listener(event, stage, seconds)``: ``event`` is ``"start"`` (seconds: the time since
#: the clock started [s]) or ``"end"`` (seconds: the stage's duration [s]).
Listener = Callable[[str, Stage, float], None]


class StageClock:
    """Times consecutive stages: :meth:`start` ends the stage running, if any, and
    starts the next; :meth:`stop` ends the last.

    Attributes
    ----------
    durations : list of (Stage, float)
        Each finished stage and its wall time [s], in order.
    """

    def __init__(self, listener: Optional[Listener] = None):
        self._listener = listener
        self._origin = time.perf_counter()
        self._current: Optional[Stage] = None
        self._since = self._origin
        self.durations: list[tuple[Stage, float]] = []

    @property
    def elapsed_s(self) -> float:
        """Wall time since the clock was made [s]."""
        return time.perf_counter() - self._origin

    @property
    def current(self) -> Optional[Stage]:
        return self._current

    def start(self, stage: Stage) -> None:
        self.stop()
        self._current, self._since = stage, time.perf_counter()
        if self._listener is not None:
            self._listener("start", stage, self._since - self._origin)

    def stop(self) -> None:
        if self._current is None:
            return
        stage, seconds = self._current, time.perf_counter() - self._since
        self._current = None
        self.durations.append((stage, seconds))
        if self._listener is not None:
            self._listener("end", stage, seconds)


__all__ = ["Listener", "Stage", "StageClock"]
