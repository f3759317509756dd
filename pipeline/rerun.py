"""``python -m pipeline.rerun RUN_ID``: run a stored run again (:mod:`pipeline.cli.replay`)."""

from pipeline.cli.replay import main

if __name__ == "__main__":
    raise SystemExit(main())
