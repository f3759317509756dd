"""Tests of pipeline.energy: the ledger, allocation, disturbances, peaks and the supply."""
