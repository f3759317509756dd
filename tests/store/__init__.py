"""Tests of the Delta store (pipeline.io.store and python -m pipeline.store): writes, readers, maintenance, S3."""
