"""``python -m pipeline.store``: store maintenance (:mod:`pipeline.io.store`)."""

from pipeline.io.store import main

if __name__ == "__main__":
    raise SystemExit(main())
