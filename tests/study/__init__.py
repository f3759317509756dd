"""Tests of pipeline.study: building, executing and judging a study."""
