"""Offline builders of primitive libraries, local or on Dask."""
