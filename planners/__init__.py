"""Planners over pathgraph's core: interval-propagation search, OMPL sampling, fallback."""
