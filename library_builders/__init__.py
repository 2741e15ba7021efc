"""Offline builders of primitive libraries, local or on Dask (issue 4)."""
