import subprocess
import sys

import pytest

from mmhri.sim.scene import SceneError, load_scene, preset_names


def test_presets_load_with_their_elements():
    names = preset_names()
    for n in ("office", "office-curtain", "ward-curtain", "office-curtain-metal-box", "office-curtain-paper-box"):
        assert n in names
    assert not load_scene("office").curtains
    assert load_scene("office-curtain").curtains[0].one_pass_loss_db > 0
    ward = load_scene("ward-curtain")
    assert (
        any(b.kind == "bed" for b in ward.boxes)
        and ward.room.reflection.side != load_scene("office").room.reflection.side
    )
    assert any(b.kind == "metal_box" and b.reflection > 0 for b in load_scene("office-curtain-metal-box").boxes)
    assert any(b.kind == "paper_box" and b.one_pass_loss_db > 0 for b in load_scene("office-curtain-paper-box").boxes)


@pytest.mark.parametrize(
    "text,message",
    [
        ("[room]\nwidht = 3\n", "unknown key 'widht'"),
        ("[room.reflection]\nsid = 0.3\n", "room.reflection: unknown key 'sid'"),
        ("[radar]\nheight_m = 'tall'\n", "radar.height_m: expected a number"),
        ("[room]\nx_m = [1.0]\n", "room.x_m: expected 2 numbers"),
        ("[[curtains]]\ny_m = -2.0\n", "curtains[0].y_m"),
        ("[room.reflection]\nfloor = 1.5\n", "room.reflection.floor: must be in [0, 1]"),
        ("[arms]\nmotion = 'dance'\n", "arms.motion"),
        ("[room\n", "not valid TOML"),
    ],
)
def test_bad_scene_files_name_the_bad_key(tmp_path, text, message):
    path = tmp_path / "bad.toml"
    path.write_text(text)
    with pytest.raises(SceneError, match=message.replace("[", r"\[").replace("]", r"\]")) as e:
        load_scene(path)
    assert "\n" not in str(e.value) and "bad.toml" in str(e.value)


def test_cli_capture_with_a_bad_scene_is_one_line(tmp_path):
    path = tmp_path / "bad.toml"
    path.write_text("[room]\nwidht = 3\n")
    res = subprocess.run(
        [sys.executable, "-m", "mmhri.cli", "sim", "capture", "--scene", str(path), "-o", str(tmp_path / "cap")],
        capture_output=True,
        text=True,
    )
    assert res.returncode == 2
    assert res.stderr.strip().count("\n") == 0 and "unknown key 'widht'" in res.stderr
    assert not (tmp_path / "cap").exists()


def test_cli_capture_writes_a_recording_session(tmp_path):
    import numpy as np

    from mmhri.radar.cfg import load_cfg
    from mmhri.radar.dca1000 import Dca1000File

    out = tmp_path / "cap"
    res = subprocess.run(
        [
            sys.executable,
            "-m",
            "mmhri.cli",
            "sim",
            "capture",
            "--scene",
            "office-curtain",
            "--script",
            "static:0.3,radial_wave:0.3",
            "-o",
            str(out),
            "--seed",
            "3",
        ],
        capture_output=True,
        text=True,
    )
    assert res.returncode == 0, res.stderr
    cfg = load_cfg(out / "adc_data.cfg")
    with Dca1000File(out / "adc_data.bin", cfg) as cap:
        assert cap.n_frames == 6 and cap.frame_complete.all()
        frame = cap.frame(0)
    assert np.abs(frame).max() > 10  # real signal, int16 values
    with np.load(out / "labels.npz") as lab:
        assert lab["action"].tolist() == [0, 0, 0, 2, 2, 2]
        assert lab["joints_m"].shape == (6, 8, 3) and lab["root_m"].shape == (6, 3)
        assert list(lab["joints"][:2]) == ["head", "neck"]
