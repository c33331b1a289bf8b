import os

import numpy as np
import pytest

from mmhri.cluster import cpu_count
from mmhri.radar.profiles import load_profile


def pytest_configure(config):
    """Under pytest-xdist (the README's test command runs `-n 2`), each worker gets its share of
    the cores for its math libraries, and so do the commands its tests start, unless the caller set
    OMP_NUM_THREADS: two workers each running torch on every core slow both (measured 2.5x on two
    cores for two training jobs)."""
    workers = os.environ.get("PYTEST_XDIST_WORKER_COUNT")
    if workers and "OMP_NUM_THREADS" not in os.environ:
        share = str(max(1, cpu_count() // int(workers)))
        os.environ.update(OMP_NUM_THREADS=share, MKL_NUM_THREADS=share)
        import torch

        torch.set_num_threads(int(share))


@pytest.fixture(scope="session")
def reference_cfg():
    """The 128-loop x 3 TX x 4 RX x 256-sample reference profile."""
    return load_profile("hri_reference")


@pytest.fixture(scope="session")
def small_cfg(reference_cfg):
    """A small but physical config (16 loops x 64 samples) for fast file/CLI tests."""
    p = reference_cfg.profile
    import dataclasses

    return reference_cfg.replace(profile=dataclasses.replace(p, n_samples=64, sample_rate_hz=2e6), n_loops=16)


@pytest.fixture
def rng():
    return np.random.default_rng(1234)
