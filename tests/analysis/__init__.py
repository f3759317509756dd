"""Tests of analysis/: loaders, figures and notebooks over real stores."""
