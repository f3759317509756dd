"""``python -m pipeline``: the Hydra app (see :mod:`pipeline.cli.app`)."""

from pipeline.cli.app import main

if __name__ == "__main__":
    main()
