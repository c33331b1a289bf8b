"""Datasets: the on-disk format, generation from the simulator, loaders, reports."""
