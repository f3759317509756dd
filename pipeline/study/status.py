"""A run's status: the conditions it met, the most severe one's word, and every one's line.

A run that completes can meet several conditions at once (an unstable loop whose response
overflowed, an exceeded rating on a run whose balance is inexact). :class:`Status` names
them in a fixed order of severity (docs/concepts.md "Conventions", "Status"); the runs row's
``status`` is the most severe condition met (:meth:`StatusReport.status`), and its
``status_detail`` lists every condition, most severe first, each line prefixed by its
status word (``rating_exceeded: ...; inexact: ...``), then the run's other notes, each
prefixed ``note:``. Nothing here computes a condition; :mod:`pipeline.study.result` does.
"""

from __future__ import annotations

import enum
from dataclasses import dataclass, field


class Status(enum.StrEnum):
    """A run's status words, most severe first (the order of :data:`SEVERITY`).

    ``overflow``: the response left float64's range (the run is cut short there);
    ``unstable``: the loop is not asymptotically stable; ``rating_exceeded``: a rating or
    limit was exceeded (a fact of the exact peaks: the hardware would saturate);
    ``inexact``: a balance residual above the tolerance (a numerical warning); ``ok``:
    none of these. A ``StrEnum``: each member equals its word, and the store's column is
    that text.
    """

    OVERFLOW = "overflow"
    UNSTABLE = "unstable"
    RATING_EXCEEDED = "rating_exceeded"
    INEXACT = "inexact"
    OK = "ok"


#: The status words, most severe first.
SEVERITY: tuple[Status, ...] = tuple(Status)

#: Prefix of a ``status_detail`` line that is no condition (a settling time not reached,
#: an active force limit, ...).
NOTE_PREFIX = "note"


#: Between the lines of a ``status_detail``.
SEPARATOR = "; "


def _one_line(message: str) -> str:
    """``message`` without the line separator in it, so that ``status_detail`` splits
    into its lines at every :data:`SEPARATOR` (a model's note may hold one)."""
    return " ".join(message.split()).replace(SEPARATOR, ", ")


def with_note(detail: str, message: str) -> str:
    """``detail`` (a ``status_detail``, maybe empty) with one more note line (a recording
    that failed after the run was evaluated)."""
    return SEPARATOR.join(filter(None, [detail, f"{NOTE_PREFIX}: {_one_line(message)}"]))


@dataclass
class StatusReport:
    """The conditions a run met and its other notes, collected while it is evaluated."""

    conditions: list[tuple[Status, str]] = field(default_factory=list)
    notes: list[str] = field(default_factory=list)

    def add(self, status: Status, message: str) -> None:
        """Record that the run meets ``status`` (not ``ok``), with a line saying why."""
        if status is Status.OK:
            raise ValueError("ok is the absence of every condition, not a condition")
        self.conditions.append((Status(status), _one_line(message)))

    def note(self, message: str) -> None:
        """Record a line of ``status_detail`` that is no condition."""
        self.notes.append(_one_line(message))

    def met(self) -> frozenset[Status]:
        """Every condition met (empty for an ``ok`` run)."""
        return frozenset(status for status, _ in self.conditions)

    @property
    def status(self) -> Status:
        """The most severe condition met, ``ok`` when none."""
        met = self.met()
        return next((s for s in SEVERITY if s in met), Status.OK)

    @property
    def detail(self) -> str:
        """Every condition, most severe first (the order they were found within one
        word), each ``<word>: <why>``; then the notes, each ``note: <text>``;
        :data:`SEPARATOR` between lines (and nowhere else)."""
        rank = {s: i for i, s in enumerate(SEVERITY)}
        ordered = sorted(self.conditions, key=lambda item: rank[item[0]])  # stable: keeps finding order
        lines = [f"{status.value}: {message}" for status, message in ordered]
        lines += [f"{NOTE_PREFIX}: {message}" for message in self.notes]
        return SEPARATOR.join(lines)
