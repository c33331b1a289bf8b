import numpy as np
import pytest

from mmhri.data.format import DatasetWriter
from mmhri.labels import ACTIONS, JOINTS

R, D, K = 12, 16, 16


@pytest.fixture(scope="session")
def tiny_dataset(tmp_path_factory):
    """Random radar-shaped episodes whose class is readable from the data (so a model can learn)."""
    root = tmp_path_factory.mktemp("tiny") / "ds"
    rng = np.random.default_rng(0)
    from mmhri.radar.profiles import profile_text

    w = DatasetWriter(
        root,
        classes=ACTIONS,
        joints=JOINTS,
        radar_cfg_text=profile_text(),
        range_m=np.linspace(0.5, 5, R),
        velocity_mps=np.linspace(-4, 4, D, endpoint=False),
    )
    for e in range(6):
        n = 40
        action = np.repeat(rng.integers(0, 4, n // 10), 10).astype(np.int8)
        rd = rng.normal(50, 2, (n, R, D)).astype(np.float32)
        rd[np.arange(n), 3, 4 + 3 * action] += 30  # the class shows up as a Doppler line
        pts = rng.normal(0, 0.3, (n, K, 5)).astype(np.float32)
        pts[..., 1] += 2.0
        pts[..., 3] = action[:, None] * 0.5
        pts[..., 4] = rng.uniform(60, 90, (n, K))
        valid = rng.random((n, K)) > 0.3
        valid[5] = False  # a frame without points
        root_m = np.tile([0.0, 2.0, -0.5], (n, 1)).astype(np.float32) + rng.normal(0, 0.05, (n, 3)).astype(np.float32)
        joints = root_m[:, None] + rng.normal(0, 0.2, (1, 8, 3)).astype(np.float32)
        split = "train" if e < 4 else "test"
        w.add_episode(
            f"{split}_{e}",
            {"rd": rd, "points": pts, "points_valid": valid, "action": action, "root_m": root_m, "joints_m": joints},
            split=split,
            subject=f"P{e % 2}",  # two people, each in both splits
        )
    w.close()
    return root


def tiny_config(**kw):
    from mmhri.perception.drp import DRPConfig

    base = dict(range_bins=R, doppler_bins=D // 2, max_points=32, unet_width=4, feature_dim=16, point_dim=8, knn=4)
    base.update(kw)
    return DRPConfig(**base)


@pytest.fixture(scope="session")
def fine_tunes(tiny_dataset, tmp_path_factory):
    """A tiny base network (no tracks) and two fine-tunes of it that differ in their seed (and so in
    their weights): base/, seed1/, seed2/."""
    from mmhri.perception import train as train_mod
    from mmhri.perception.train import TrainConfig, train

    root = tmp_path_factory.mktemp("soup")
    with pytest.MonkeyPatch.context() as mp:
        mp.setattr(train_mod, "model_config_for", lambda ds, method, split: tiny_config())
        train(tiny_dataset, "train", root / "base", tc=TrainConfig(epochs=1, batch_frames=16, clip_len=4, seed=0))
        for seed in (1, 2):
            tc = TrainConfig(epochs=1, batch_frames=16, clip_len=4, lr=1e-2, seed=seed, max_steps_per_epoch=4)
            train(tiny_dataset, "train", root / f"seed{seed}", tc=tc, init=root / "base")
    return root


def grow(dataset, init, out):
    """One step of a fine-tune of `init` (a checkpoint) on the tiny dataset, written to `out`."""
    from mmhri.perception.train import TrainConfig, train

    train(
        dataset, "train", out, tc=TrainConfig(epochs=1, batch_frames=16, clip_len=4, max_steps_per_epoch=1), init=init
    )
