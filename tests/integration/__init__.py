"""Tests across the layers: golden stores, reproducibility, properties, the layering, docstrings, the installed package."""
