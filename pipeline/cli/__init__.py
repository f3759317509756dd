"""Command line: the Hydra app (``python -m pipeline``), batches, design studies, reruns of
stored runs, the run catalog and store maintenance."""
