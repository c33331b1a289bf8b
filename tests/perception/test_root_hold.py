import numpy as np
import pytest

from mmhri.perception.root_hold import RootHold, hold_roots


def test_hold_keeps_the_most_trusted_estimate_and_ages_it():
    h = RootHold(growth_mps=0.5)
    r, s = h.step(np.array([1.0, 2.0, 0.0]), 0.1)
    assert s == pytest.approx(0.1) and r.tolist() == [1.0, 2.0, 0.0]
    r, s = h.step(np.array([3.0, 3.0, 0.0]), 1.0)  # a poor estimate: the held one (aged 0.05 m) stays
    assert r.tolist() == [1.0, 2.0, 0.0] and s == pytest.approx(0.15)
    for _ in range(3):  # aged to 0.3 m
        r, s = h.step(np.array([3.0, 3.0, 0.0]), 1.0)
    assert s == pytest.approx(0.3) and r[0] == 1.0
    r, s = h.step(np.array([2.0, 2.5, 0.0]), 0.2)  # better than the aged one: taken
    assert r.tolist() == [2.0, 2.5, 0.0] and s == pytest.approx(0.2)
    h.reset()
    r, s = h.step(np.array([5.0, 5.0, 0.0]), 2.0)
    assert r[0] == 5.0 and s == pytest.approx(2.0)


def test_batched_hold_restarts_per_episode_and_equals_streaming():
    rng = np.random.default_rng(0)
    roots = rng.normal(size=(30, 3)).astype(np.float32)
    sigma = rng.uniform(0.05, 1.0, 30).astype(np.float32)
    episode = np.repeat([0, 1, 2], 10)
    held, held_sigma = hold_roots(roots, sigma, episode, growth_mps=0.2)
    for e in range(3):
        h = RootHold(0.2)
        for i in range(10 * e, 10 * e + 10):
            r, s = h.step(roots[i], sigma[i])
            np.testing.assert_allclose(held[i], r)
            assert held_sigma[i] == pytest.approx(s, rel=1e-6)
    assert (held[[0, 10, 20]] == roots[[0, 10, 20]]).all()  # no hold across episodes
    assert (held_sigma <= sigma + 1e-6).all()  # never less trusted than the new estimate


def test_hold_rejects_a_bad_growth():
    with pytest.raises(ValueError):
        RootHold(float("nan"))
    with pytest.raises(ValueError):
        RootHold(-1.0)
