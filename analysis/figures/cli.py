"""``python -m analysis.figures``: the command line of the figure registry."""

from __future__ import annotations

import argparse
import logging
import sys
from pathlib import Path
from typing import Sequence

from analysis.figures.registry import FIGURES, RUN_FIGURES, write_figures
from pipeline.io.schema import DEFAULT_STORE_ROOT


#: First line of ``--help``.
DESCRIPTION = "The thesis' figures, regenerated from runs already in the store."


DEFAULT_STORE = Path(DEFAULT_STORE_ROOT)


DEFAULT_OUT = Path("outputs/figures")


def main(argv: Sequence[str] | None = None) -> int:
    """``python -m analysis.figures``: regenerate the figures; returns the exit status."""
    parser = argparse.ArgumentParser(prog="python -m analysis.figures", description=DESCRIPTION)
    parser.add_argument("--store", type=Path, default=DEFAULT_STORE, help="store root (default: %(default)s)")
    parser.add_argument("--out", type=Path, default=DEFAULT_OUT, help="output folder (default: %(default)s)")
    parser.add_argument("--only", nargs="+", metavar="NAME", help="draw only these figures (see --list)")
    parser.add_argument("--run", nargs="+", metavar="RUN_ID", dest="run_ids",
                        help="draw the per-run figures for these runs (default: latest run of each experiment)")
    parser.add_argument("--no-run-figures", action="store_true", help="skip the per-run figures")
    parser.add_argument("--list", action="store_true", help="list the figures and exit")
    args = parser.parse_args(argv)
    if args.list:
        for spec in FIGURES.values():
            print(f"{spec.name:<13} {spec.title}")
        print("per run: " + ", ".join(f"{k}_<experiment>" for k in RUN_FIGURES))
        return 0
    logging.basicConfig(level=logging.WARNING, format="%(levelname)s %(name)s: %(message)s")
    try:
        report = write_figures(root=args.store, out=args.out, names=args.only, run_ids=args.run_ids,
                               per_run=not args.no_run_figures)
    except KeyError as exc:
        print(f"error: {exc.args[0]}", file=sys.stderr)
        return 2
    for name, path in report.written.items():
        print(f"wrote   {path}")
    for name, reason in report.skipped.items():
        print(f"skipped {name}: {reason}")
    for name, reason in report.failed.items():
        print(f"FAILED  {name}: {reason}", file=sys.stderr)
    print(count_line(report))
    if not report.written:
        print("nothing could be drawn", file=sys.stderr)
        return 1
    return 1 if report.failed else 0


def count_line(report) -> str:
    """``drew 23 of 28 figures; 5 skipped (their runs are missing): a, b, ...; 1 failed: c``."""
    total = len(report.written) + len(report.skipped) + len(report.failed)
    parts = [f"drew {len(report.written)} of {total} figure{'s' if total != 1 else ''}"]
    if report.skipped:
        parts.append(f"{len(report.skipped)} skipped (their runs are missing): {', '.join(report.skipped)}")
    if report.failed:
        parts.append(f"{len(report.failed)} failed: {', '.join(report.failed)}")
    return "; ".join(parts)
