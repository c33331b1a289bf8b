"""People in the simulator: labels, gestures seen through the DSP, point-cloud density."""

import numpy as np
import pytest

from mmhri.dsp.pipeline import FrameProcessor
from mmhri.sim.body import BodyShape, SurfaceModel
from mmhri.sim.capture import parse_script
from mmhri.sim.motion import Episode, Subject
from mmhri.sim.simulator import SceneSimulator

SUBJECT = Subject(
    "T01", BodyShape(height_m=1.75), hand="right", wave_hz=1.5, wave_amplitude_m=0.2, radial_amplitude_m=0.15
)


def _run(cfg, scene, script, subject=SUBJECT, start=(0.0, 2.2), seed=0):
    episode = Episode(subject, parse_script(script), start, 0.0, seed=seed)
    surface = SurfaceModel.build(subject.shape, np.random.default_rng(seed))
    n = int(round(episode.duration_s * 10))
    sim = SceneSimulator(cfg, scene, seed=seed)
    proc = FrameProcessor(cfg)
    frames = []
    for frame, lab in sim.run(episode, surface, n):
        res = proc(frame)
        frames.append((res.cloud.points[res.cloud.valid], lab))
    return frames


def test_labels_follow_the_script_and_the_body(reference_cfg, anechoic):
    episode = Episode(SUBJECT, parse_script("static:1,azimuth_wave:1,radial_wave:1"), (0.0, 2.2), 0.0)
    sim = SceneSimulator(reference_cfg, anechoic)
    labels = [sim.frame(episode, None, f)[1] for f in range(1)]  # no surface: radar sees nothing human
    assert labels == [None]
    t = np.arange(30) * 0.1 + 0.014
    assert episode.label_at(t).tolist() == [0] * 10 + [1] * 10 + [2] * 10
    joints, fwd = episode.pose(0.5)
    root = joints[0]
    assert root[2] == pytest.approx(0.53 * 1.75, abs=0.01)  # pelvis height above the floor
    assert fwd[1] == pytest.approx(-1.0, abs=1e-6)  # facing the radar
    head, lsh, rsh = joints[3], joints[4], joints[8]
    assert head[2] > lsh[2] > root[2]
    assert rsh[0] < lsh[0]  # facing the radar, the person's right hand side is the radar's left (-x)


def test_azimuth_wave_sweeps_in_azimuth_with_small_radial_velocity(reference_cfg, anechoic):
    frames = _run(reference_cfg, anechoic, "azimuth_wave:3")
    wrist_x = np.array([lab.joints_m[7, 0] for _, lab in frames])
    assert np.ptp(wrist_x[5:]) > 0.25  # the label sweeps ~ ±0.2 m
    hand_x, speeds = [], []
    for pts, lab in frames[5:]:
        near = pts[np.linalg.norm(pts[:, :3] - lab.joints_m[7], axis=1) < 0.3]
        if len(near):
            hand_x.append(np.average(near[:, 0], weights=10 ** (near[:, 4] / 20)))
            speeds.append(np.abs(near[:, 3]))
    assert len(hand_x) > 15
    assert np.std(hand_x) > 0.05  # the detected hand moves sideways
    assert np.median(np.concatenate(speeds)) < 0.5  # mostly across the line of sight


def test_radial_wave_gives_periodic_doppler_at_the_waving_frequency(reference_cfg, anechoic):
    frames = _run(reference_cfg, anechoic, "radial_wave:6.4")
    v = []
    for pts, lab in frames:
        near = pts[np.linalg.norm(pts[:, :3] - lab.joints_m[7], axis=1) < 0.35]
        v.append(np.average(near[:, 3], weights=10 ** (near[:, 4] / 20)) if len(near) else 0.0)
    v = np.array(v[10:])
    spectrum = np.abs(np.fft.rfft(v - v.mean()))
    freqs = np.fft.rfftfreq(len(v), 0.1)
    expected_hz = SUBJECT.wave_hz * 0.8  # the radial wave's rate in mmhri.sim.motion
    assert freqs[np.argmax(spectrum)] == pytest.approx(expected_hz, abs=0.25)
    peak = np.max(np.abs(v))
    assert 0.3 < peak < 3.0  # a hand waved 15 cm at 1.2 Hz peaks near 2π·f·A ≈ 1.1 m/s


def test_standing_person_gives_tens_of_points_over_the_body(reference_cfg, anechoic):
    frames = _run(reference_cfg, anechoic, "static:3", start=(0.2, 2.0))
    counts, z = [], []
    for pts, lab in frames:
        near = pts[np.linalg.norm(pts[:, :3] - lab.root_m, axis=1) < 1.0]
        counts.append(len(near))
        z.append(near[:, 2])
    z = np.concatenate(z)
    assert 5 <= np.median(counts) <= 100
    assert max(counts) < 128
    assert np.percentile(z, 95) - np.percentile(z, 5) > 0.5  # spread over the body, not one spot


def test_same_seed_gives_identical_frames(reference_cfg):
    from mmhri.sim.scene import load_scene

    scene = load_scene("office-curtain")
    a = _raw(reference_cfg, scene, 7)
    b = _raw(reference_cfg, scene, 7)
    c = _raw(reference_cfg, scene, 8)
    assert a.tobytes() == b.tobytes()
    assert a.tobytes() != c.tobytes()


def _raw(cfg, scene, seed):
    episode = Episode(SUBJECT, parse_script("azimuth_wave:0.3"), (0.0, 2.2), 0.0, seed=seed)
    surface = SurfaceModel.build(SUBJECT.shape, np.random.default_rng(seed))
    return np.stack([f for f, _ in SceneSimulator(cfg, scene, seed=seed).run(episode, surface, 3)])


def test_a_walking_person_stays_inside_the_walls():
    """Body moves (approach, leave, sidestep) slide along the walls instead of walking through
    them: over many scripted episodes of the test presets the root stays `BODY_CLEARANCE_M` off
    every wall (a person beyond a wall would be seen through it: the simulator has no wall
    between them and the radar). That the walks meet the walls at all is checked too."""
    from mmhri.sim.episodes import EpisodeSpec, build_episode
    from mmhri.sim.scene import load_scene

    reached = 0
    for scene_name in ("office-curtain", "ward-curtain"):
        scene = load_scene(scene_name)
        (x0, x1), (_, y1) = scene.room.walkable_xy_m()
        for seed in range(40):
            spec = EpisodeSpec("w", "w", scene_name, "S01", seed, seed=seed, duration_s=20.0)
            episode, _ = build_episode(spec, scene)
            root = np.stack([episode.pose(t)[0][0, :2] for t in np.arange(0, 20.0, 0.1)])  # the pelvis (the root)
            step = 0.01 + 0.012  # one 10 ms integration step at under 1 m/s past the edge, and the body's sway
            assert (root[:, 0] >= x0 - step).all() and (root[:, 0] <= x1 + step).all(), (scene_name, seed)
            assert (root[:, 1] <= y1 + step).all(), (scene_name, seed)
            reached += int((root[:, 0] < x0 + 0.05).any() or (root[:, 0] > x1 - 0.05).any())
    assert reached >= 1  # the walls were met, not just never approached
