"""Tests of pipeline.io other than the Delta store (tests/store): recordings."""
