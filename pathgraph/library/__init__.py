"""The library: per-segment sets and transfer maps, switches between primitives (Theorem 1), the SQLite
file, the switch graph loaded for planning and the swept-volume scene index."""
