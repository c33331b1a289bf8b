import numpy as np
import pytest

from mmhri.radar.profiles import load_profile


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
