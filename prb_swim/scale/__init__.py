"""Layer 4, scale: design sweeps, results files and executors (process, batch, dask)."""
