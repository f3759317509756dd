"""Loaders and plots over the results store (see the README)."""
