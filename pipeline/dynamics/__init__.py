"""Dynamics: a plant under a feedback law as a loop (``z' = F z`` between samples) and its
exact simulation at the sample instants."""
