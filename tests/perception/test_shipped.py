"""The checkpoint that ships in the package, on episodes simulated with a seed it never saw."""

import numpy as np
import pytest

from mmhri.sim.episodes import EpisodeSpec, build_episode
from mmhri.dsp.pipeline import FrameProcessor
from mmhri.perception.checkpoint import load_checkpoint, shipped_checkpoint
from mmhri.perception.streaming import Perceiver
from mmhri.radar.profiles import load_profile
from mmhri.sim.scene import load_scene
from mmhri.sim.simulator import SceneSimulator

ACC_FLOOR = {"office": 0.85, "office-curtain": 0.75}  # stated floors; measured 0.98 and 0.91 with the shipped model (fine-tuned on clear + curtain)
FRESH_SEED = 987_654  # the paper preset's seeds are preset_seed * 100000 + index < 100


@pytest.fixture(scope="module", params=["office", "office-curtain"])
def fresh_run(request):
    scene = request.param
    cfg = load_profile()
    proc = FrameProcessor(cfg)
    model, meta = load_checkpoint(shipped_checkpoint())
    true, pred, valid = [], [], []
    for k in range(1):
        spec = EpisodeSpec(f"fresh{k}", "fresh", scene, f"S0{k + 1}", FRESH_SEED + 10 + k, seed=FRESH_SEED + k, duration_s=10.0)
        episode, surface = build_episode(spec)
        perceiver = Perceiver(model, *proc.rd.shape)
        for i, (frame, lab) in enumerate(SceneSimulator(cfg, load_scene(scene), seed=FRESH_SEED + k).run(episode, surface, 100)):
            res = proc(frame)
            s = perceiver.step(res.rd_db, res.cloud.points, res.cloud.valid, i * 0.1)
            true.append(lab.action), pred.append(s.action), valid.append(s.valid)
    return np.array(true), np.array(pred), np.array(valid), meta, scene


def test_shipped_checkpoint_loads_and_is_small():
    path = shipped_checkpoint()
    assert (path / "model.safetensors").stat().st_size < 5_000_000
    model, meta = load_checkpoint(path)
    assert meta["classes"] == ["static", "azimuth_wave", "radial_wave", "body_move"]
    assert model.cfg.use_mssm and model.cfg.use_rdt and model.cfg.use_points


def test_shipped_checkpoint_accuracy_on_fresh_episodes(fresh_run):
    true, pred, valid, meta, scene = fresh_run
    acc = float((true == pred).mean())
    print(f"shipped model on a fresh {scene} episode: ACC {acc:.3f}")
    assert acc >= ACC_FLOOR[scene], f"accuracy {acc:.3f} below the stated floor {ACC_FLOOR[scene]} in {scene}"
    assert valid.mean() > 0.8
