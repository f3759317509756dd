"""Tests of pipeline.systems: the plant models (SMD, chain, BPE)."""
