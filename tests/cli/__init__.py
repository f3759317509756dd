"""Tests of pipeline.cli and pipeline.api: the command line, batches, sweeps, launchers, bad input."""
