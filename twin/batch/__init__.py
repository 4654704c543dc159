"""Batches of designs and runs as Dask tasks on a local cluster or an existing scheduler."""
