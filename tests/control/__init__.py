"""Tests of pipeline.control: the controller registry and the designs."""
