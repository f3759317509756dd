"""Command line: the Hydra app (``python -m pipeline``), batches, reruns of stored runs, and
the typed configuration schemas."""
