"""Input and output at the edges: the store's schema, its tables, the store and the rerun
recording."""
