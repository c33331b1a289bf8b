"""Guided labelled recording (`mmhri record`, `live.guided`): labels follow the protocol by the
radar's frame clock, lost frames keep the rate, a recording joins (or starts) a dataset."""

import subprocess
import sys
from types import SimpleNamespace

import numpy as np
import pytest

from mmhri.data.format import Dataset
from mmhri.errors import MmhriError
from mmhri.labels import ACTIONS
from mmhri.live.guided import GuidedRecording, ProtocolStep, load_protocol
from mmhri.radar.profiles import load_profile


def fake_processor(frame, received=1.0):
    """Stands in for the DSP: the frame's first sample as the RD map level, 3 valid points."""
    level = float(frame.flat[0].real)
    cloud = SimpleNamespace(points=np.full((4, 5), level, np.float32), valid=np.array([1, 1, 1, 0], bool))
    return SimpleNamespace(rd_db=np.full((2, 3), level, np.float32), cloud=cloud)


def test_frames_are_labelled_by_the_step_their_time_falls_in_and_lost_frames_keep_the_rate():
    steps = (ProtocolStep("static", 0.3, "still"), ProtocolStep("radial_wave", 0.2, "wave"))
    rec = GuidedRecording(steps, 0.1, fake_processor)
    assert rec.n_frames == 5 and rec.current()[0].action == "static"
    for index in (10, 11, 11, 13, 14, 15, 16):  # 11 repeated, 12 never arrived, 15 and 16 beyond the protocol
        rec.add(index, np.full((1, 1), index, np.complex64))
    a = rec.arrays()
    assert rec.done and rec.lost_frames == 1
    assert a["action"].tolist() == [0, 0, 0, 2, 2]
    assert a["rd"][:, 0, 0].tolist() == [10, 11, 11, 13, 14]  # the lost frame repeats the previous map
    assert a["points_valid"].sum(1).tolist() == [3, 3, 0, 3, 3]  # ... with no points
    now, left, nxt = GuidedRecording(steps, 0.1, fake_processor).current()
    assert (now.action, round(left, 6), nxt.action) == ("static", 0.3, "radial_wave")


@pytest.mark.parametrize(
    ("text", "message"),
    [
        ('[[step]]\naction = "jump"\nseconds = 2\n', "action must be one of static"),
        ('[[step]]\naction = "static"\nseconds = 0\n', "seconds must be a number in (0, 3600)"),
        ('title = "no steps"\n', "no [[step]] tables"),
        ("[[step]\n", "not valid TOML"),
    ],
)
def test_bad_protocols_are_one_clear_error(tmp_path, text, message):
    p = tmp_path / "p.toml"
    p.write_text(text)
    with pytest.raises(MmhriError, match=message.replace("(", r"\(").replace(")", r"\)").replace("[", r"\[")):
        load_protocol(p)


def _record(*args, env=None):
    return subprocess.run(
        [sys.executable, "-m", "mmhri.cli", "record", "--source", "sim", *map(str, args)],
        capture_output=True,
        text=True,
        timeout=300,
        env=env,
    )


def test_record_from_the_simulator_writes_a_labelled_episode_and_extends_the_dataset(tmp_path):
    proto = tmp_path / "p.toml"
    proto.write_text(
        '[[step]]\naction = "static"\nseconds = 0.4\nprompt = "Stand still"\n\n'
        '[[step]]\naction = "azimuth_wave"\nseconds = 0.6\nprompt = "Wave sideways"\n'
    )
    ds_dir = tmp_path / "ds"
    res = _record("-o", ds_dir, "--episode", "r1", "--protocol", proto, "--subject", "P1")
    assert res.returncode == 0, res.stderr
    assert "NOW: Stand still" in res.stdout and "NOW: Wave sideways" in res.stdout
    ds = Dataset(ds_dir)
    a = ds.load("r1")
    assert a["action"].tolist() == [0] * 4 + [ACTIONS.index("azimuth_wave")] * 6
    assert a["rd"].shape == (10, 92, 128) and a["points"].shape == (10, 128, 5)
    assert a["points_valid"].any()  # the simulated person is seen
    meta = ds.meta("r1")
    assert meta["complete"] and meta["subject"] == "P1" and ds.frame_rate_hz == 10.0
    raw = ds_dir / "raw" / "r1"
    assert (raw / "adc_data.bin").stat().st_size >= 10 * load_profile().bytes_per_frame  # the raw frames kept
    assert (raw / "protocol.toml").read_text() == proto.read_text()
    res = _record("-o", ds_dir, "--episode", "r2", "--protocol", proto, "--split", "test")
    assert res.returncode == 0, res.stderr
    assert Dataset(ds_dir).splits == {"test": ["r2"], "train": ["r1"]}
    again = _record("-o", ds_dir, "--episode", "r2", "--protocol", proto)
    assert again.returncode == 2 and "already has an episode 'r2'" in again.stderr
    assert again.stderr.strip().count("\n") == 0
    bad = _record("-o", ds_dir, "--episode", "../x")
    assert bad.returncode == 2 and "--episode must be" in bad.stderr


def test_record_from_a_dca1000_over_udp(tmp_path):
    """The board path: config commands, the UDP stream of `mmhri radar emulate`'s emulator."""
    import socket

    from mmhri.radar.dca1000 import frame_to_words
    from mmhri.radar.emulator import Dca1000Emulator
    from mmhri.sim.capture import parse_script, scripted_episode
    from mmhri.sim.scene import load_scene
    from mmhri.sim.simulator import SceneSimulator

    cfg = load_profile()
    episode, surface = scripted_episode("office-curtain", parse_script("static:1.5"), 0, subject="S01")
    frames = [frame_to_words(f).tobytes() for f, _ in SceneSimulator(cfg, load_scene("office-curtain")).run(
        episode, surface, 15
    )]  # fmt: skip
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    emu = Dca1000Emulator(iter(frames), cfg.frame_period_s, host_data_port=port).start()
    proto = tmp_path / "p.toml"
    proto.write_text('[[step]]\naction = "body_move"\nseconds = 1.0\n')
    try:
        res = subprocess.run(
            [sys.executable, "-m", "mmhri.cli", "record", "-o", tmp_path / "ds", "--episode", "board1",
             "--protocol", proto, "--source", "udp", "--host-ip", "127.0.0.1", "--fpga-ip", "127.0.0.1",
             "--data-port", str(port), "--config-port", "0", "--fpga-config-port", str(emu.config_address[1])],
            capture_output=True, text=True, timeout=300,
        )  # fmt: skip
    finally:
        emu.close()
    assert res.returncode == 0, res.stderr
    ds = Dataset(tmp_path / "ds")
    assert ds.load("board1")["action"].tolist() == [ACTIONS.index("body_move")] * 10
    received = (tmp_path / "ds" / "raw" / "board1" / "frames.jsonl").read_text().count("\n")
    assert received + ds.meta("board1")["lost_frames"] >= 10  # every frame recorded raw, or counted lost


def test_prompts_are_spoken_where_the_machine_has_a_speech_command(tmp_path):
    """`--speak on`: each prompt said once, in order, as its step starts (a stand-in `espeak-ng`
    on PATH writes what it was asked to say); no speech command: one line, exit 2."""
    import os

    bin_dir = tmp_path / "bin"
    bin_dir.mkdir()
    said = tmp_path / "said.txt"
    fake = bin_dir / "espeak-ng"
    fake.write_text(f'#!/bin/sh\nprintf "%s\\n" "$1" >> "{said}"\n')
    fake.chmod(0o755)
    proto = tmp_path / "p.toml"
    proto.write_text(
        '[[step]]\naction = "static"\nseconds = 0.3\nprompt = "Stand still"\n\n'
        '[[step]]\naction = "body_move"\nseconds = 0.3\nprompt = "Step to the side"\n'
    )
    env = {**os.environ, "PATH": f"{bin_dir}{os.pathsep}{os.environ['PATH']}"}
    res = _record("-o", tmp_path / "ds", "--episode", "s1", "--protocol", proto, "--speak", "on", env=env)
    assert res.returncode == 0, res.stderr
    for _ in range(50):  # the voice runs beside the recording: give the last one a moment
        if said.exists() and len(said.read_text().splitlines()) == 2:
            break
        __import__("time").sleep(0.1)
    assert said.read_text().splitlines() == ["Stand still", "Step to the side"]
    quiet = {**os.environ, "PATH": str(tmp_path / "empty")}
    res = _record("-o", tmp_path / "ds2", "--episode", "s1", "--protocol", proto, "--speak", "on", env=quiet)
    assert res.returncode == 2 and "no speech command" in res.stderr
