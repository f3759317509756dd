"""``python -m pipeline.store COMMAND``: the run catalog and store maintenance
(:mod:`pipeline.cli.catalog`; the store itself is :mod:`pipeline.io.store`)."""

from pipeline.cli.catalog import main

if __name__ == "__main__":
    raise SystemExit(main())
