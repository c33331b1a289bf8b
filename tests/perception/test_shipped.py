"""The checkpoint that ships in the package: trained in randomised worlds and the clear office,
never in a test world, judged on fresh episodes of test worlds it never saw."""

import numpy as np
import pytest

from mmhri.dsp.pipeline import FrameProcessor
from mmhri.perception.checkpoint import check_radar_profile, load_checkpoint, shipped_checkpoint, trained_dsp_options
from mmhri.perception.streaming import Perceiver
from mmhri.radar.profiles import load_profile
from mmhri.sim.episodes import EpisodeSpec, build_episode
from mmhri.sim.scene import load_scene
from mmhri.sim.simulator import SceneSimulator

# stated floors on 150 fresh frames (one person, seed below) of each test world; what the shipped
# model measured on them (at this code, its tracked root and its pose track) is in the comment, its
# full evaluation in docs/results.md ("A pose track that reads the returns (session 33)" and before).
# Session 33's pose track: this episode's MPJPE 8.8 -> 9.2 and 10.3 -> 11.6 cm, while on ten other
# fresh seeds of the two worlds the served path's MPJPE went 9.06 -> 6.93 cm (better in all ten)
FLOORS = {
    "office-curtain": {"acc": 0.75, "root_cm": 30.0, "mpjpe_cm": 11.0},  # measured: ACC 0.960, 17.2 cm, MPJPE 9.2
    "ward-curtain": {"acc": 0.75, "root_cm": 55.0, "mpjpe_cm": 12.5},  # measured: ACC 0.920, 35.2 cm, MPJPE 11.6
}
FRESH_SEED = 987_654  # no dataset of the project uses it


@pytest.fixture(scope="module", params=sorted(FLOORS))
def fresh_run(request):
    scene = request.param
    cfg = load_profile()
    proc = FrameProcessor.from_options(cfg, trained_dsp_options(shipped_checkpoint()))  # as the robot serves it
    model, meta = load_checkpoint(shipped_checkpoint())
    spec = EpisodeSpec("fresh", "fresh", scene, "F01", FRESH_SEED + 10, seed=FRESH_SEED, duration_s=15.0)
    episode, surface = build_episode(spec)
    perceiver = Perceiver(model, *proc.rd.shape)
    true, pred, valid, root_err, pose_err = [], [], [], [], []
    for i, (frame, lab) in enumerate(
        SceneSimulator(cfg, load_scene(scene), seed=FRESH_SEED).run(episode, surface, 150)
    ):
        res = proc(frame)
        s = perceiver.step(res.rd_db, res.cloud.points, res.cloud.valid, i * 0.1)
        true.append(lab.action), pred.append(s.action), valid.append(s.valid)
        root_err.append(float(np.linalg.norm(s.root_m - lab.root_m)))
        pose_true = lab.joints_m - lab.root_m[None]  # root-normalised, as MPJPE is scored
        pose_err.append(float(np.linalg.norm(s.joints_m - s.root_m - pose_true, axis=-1).mean()))
    return np.array(true), np.array(pred), np.array(valid), np.array(root_err), np.array(pose_err), scene


def test_shipped_checkpoint_is_small_and_never_trained_in_a_test_world():
    path = shipped_checkpoint()
    assert (path / "model.safetensors").stat().st_size < 5_000_000
    model, meta = load_checkpoint(path)
    assert meta["classes"] == ["static", "azimuth_wave", "radial_wave", "body_move"]
    assert model.cfg.use_mssm and model.cfg.use_rdt and model.cfg.use_points and model.cfg.locate
    assert set(meta["split"].split("+")) <= {"clear_train", "random_train"}  # office (clear) + randomised worlds only
    assert meta["input"]["rdt_frames"] == 20 and meta["input"]["point_stack"] == 4
    check_radar_profile(meta, load_profile())  # trained for the reference profile
    assert "/" not in meta["dataset"]  # no path of the training machine
    for track in ("track", "pose_track"):  # its learned tracks too: trained on training worlds, chosen on validation
        if track in meta:
            assert set(meta[track]["split"].split("+")) <= {"clear_train", "random_train"}
            assert meta[track]["val_split"] in {"random_val", "clear_train", "random_train"}
            assert "/" not in meta[track]["init"]
    for part in meta["train"].get("average_of", []):  # every network its weights are the mean of (`mmhri average`)
        assert set(part["split"].split("+")) <= {"clear_train", "random_train"} and "/" not in part["checkpoint"]
    for step in meta.get("lineage", []):  # and so was every checkpoint it was fine-tuned from
        assert set(step["split"].split("+")) <= {"clear_train", "random_train"} and "/" not in step["checkpoint"]


@pytest.mark.slow
def test_shipped_checkpoint_on_fresh_episodes_of_unseen_test_worlds(fresh_run):
    true, pred, valid, root_err, pose_err, scene = fresh_run
    acc = float((true == pred).mean())
    te_cm = 100 * float(root_err.mean())
    mpjpe_cm = 100 * float(pose_err.mean())
    print(f"shipped model on a fresh {scene} episode: ACC {acc:.3f}, root error {te_cm:.1f} cm, MPJPE {mpjpe_cm:.1f}")
    assert acc >= FLOORS[scene]["acc"], f"accuracy {acc:.3f} below the stated floor in {scene}"
    assert te_cm <= FLOORS[scene]["root_cm"], f"root error {te_cm:.1f} cm above the stated floor in {scene}"
    assert mpjpe_cm <= FLOORS[scene]["mpjpe_cm"], f"MPJPE {mpjpe_cm:.1f} cm above the stated floor in {scene}"
    assert valid.mean() > 0.8
