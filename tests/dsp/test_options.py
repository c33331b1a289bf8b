"""The DSP options a dataset records are the ones its model is served with (`FrameProcessor.from_options`)."""

import json
import shutil

import numpy as np
import pytest

from mmhri.data.generate import GenerationOptions
from mmhri.dsp.pipeline import DSP_OPTIONS, FrameProcessor
from mmhri.errors import ConfigError, MmhriError
from mmhri.radar.profiles import profile_text
from mmhri.sim.fmcw import add_noise, point_target_positions, quantize_adc, synthesize_frame


def test_recorded_options_build_the_chain_they_describe(reference_cfg):
    opts = GenerationOptions(cfg_text=profile_text(), top_k=64, threshold_db=8.0, range_max_m=4.0)
    assert set(opts.dsp()) == set(DSP_OPTIONS)  # what a manifest records is every option, and only those
    _, proc = opts.processor()
    assert (proc.pc.params.top_k, proc.pc.params.threshold_db, proc.rd.params.range_max_m) == (64, 8.0, 4.0)
    assert proc.range_m.max() <= 4.0 + proc.cfg.range_resolution_m
    default = FrameProcessor.from_options(reference_cfg, {})  # nothing recorded: the defaults
    assert default.pc.params == FrameProcessor(reference_cfg).pc.params
    with pytest.raises(ConfigError, match="unknown DSP option"):
        FrameProcessor.from_options(reference_cfg, {"threshold": 8.0})


def test_a_lower_threshold_keeps_a_weak_target_the_default_drops(reference_cfg):
    # a strong near target and a weak far one (~10 dB above the floor): 12 dB loses the weak one, 6 dB keeps it
    pos = point_target_positions(
        reference_cfg, np.array([1.5, 4.2]), np.radians([-10.0, 20.0]), np.radians([0.0, 0.0]), np.array([1.0, -0.8])
    )
    frame = quantize_adc(
        add_noise(synthesize_frame(reference_cfg, pos, np.array([300.0, 0.2])), 6.0, np.random.default_rng(0))
    )

    def near_far(threshold_db):
        cloud = FrameProcessor.from_options(reference_cfg, {"threshold_db": threshold_db})(frame).cloud
        r = np.linalg.norm(cloud.points[cloud.valid, :3], axis=1)
        return int((np.abs(r - 1.5) < 0.15).sum()), int((np.abs(r - 4.2) < 0.15).sum())

    (near12, far12), (near6, far6) = near_far(12.0), near_far(6.0)
    assert near12 >= 1 and near6 >= near12
    assert far12 == 0 and far6 >= 1


def _checkpoint_with_dsp(tmp_path, dsp):
    from mmhri.perception.checkpoint import shipped_checkpoint

    ck = tmp_path / "ck"
    shutil.copytree(shipped_checkpoint(), ck)
    meta = json.loads((ck / "config.json").read_text())
    meta["input"]["dsp"] = {**meta["input"]["dsp"], **dsp}
    (ck / "config.json").write_text(json.dumps(meta))
    return ck, meta


def test_the_session_runs_the_dsp_its_checkpoint_was_trained_on(tmp_path, reference_cfg):
    from mmhri.perception.checkpoint import shipped_checkpoint, trained_dsp_options
    from mmhri.runtime.config import RuntimeConfig

    shipped = RuntimeConfig().session(radar_cfg=reference_cfg).dsp
    recorded = trained_dsp_options(shipped_checkpoint())
    assert (shipped.pc.params.threshold_db, shipped.pc.params.top_k) == (recorded["threshold_db"], recorded["top_k"])
    ck, _ = _checkpoint_with_dsp(tmp_path, {"threshold_db": 5.5, "top_k": 96})
    served = RuntimeConfig(checkpoint=str(ck)).session(radar_cfg=reference_cfg).dsp
    assert (served.pc.params.threshold_db, served.pc.params.top_k) == (5.5, 96)
    assert RuntimeConfig(checkpoint=str(ck)).session().dsp is None  # no radar: no DSP
    assert "the 96 strongest cells 5.5 dB above the noise floor" in RuntimeConfig(checkpoint=str(ck)).describe()


def test_a_dataset_made_with_other_dsp_options_is_refused_in_one_line(tmp_path):
    from types import SimpleNamespace

    from mmhri.perception.checkpoint import check_dsp_options

    _, meta = _checkpoint_with_dsp(tmp_path, {})
    same = SimpleNamespace(root=tmp_path, manifest={"dsp": dict(meta["input"]["dsp"])})
    check_dsp_options(meta, same)
    check_dsp_options(meta, SimpleNamespace(root=tmp_path, manifest={}))  # imported point clouds: nothing to check
    _, meta = _checkpoint_with_dsp(tmp_path / "other", {"threshold_db": 12.0})
    other = SimpleNamespace(root=tmp_path, manifest={"dsp": {**meta["input"]["dsp"], "threshold_db": 8.0}})
    with pytest.raises(MmhriError, match="threshold_db = 8.0, but the checkpoint was trained on 12.0") as e:
        check_dsp_options(meta, other)
    assert "\n" not in str(e.value)
