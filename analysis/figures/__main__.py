"""``python -m analysis.figures``."""

from analysis.figures.cli import main

raise SystemExit(main())
