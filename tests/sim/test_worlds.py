"""Randomised training worlds: reproducible, valid, replayable, never a test world."""

from __future__ import annotations

import dataclasses
from pathlib import Path

import numpy as np
import pytest

from mmhri.data.generate import next_random_world, paper_preset, randomised_specs
from mmhri.sim.scene import Box, Curtain, Scene, load_scene
from mmhri.sim.worlds import TEST_WORLDS, near_test_world, sample_world, world_to_toml

SEEDS = range(400)


@pytest.fixture(scope="module")
def worlds() -> list[Scene]:
    return [sample_world(s) for s in SEEDS]


def test_reproducible_and_varied(worlds):
    assert sample_world(17) == worlds[17]
    rooms = {w.room.x_m + w.room.y_m for w in worlds}
    assert len(rooms) == len(worlds)
    heights = np.array([w.radar.height_m for w in worlds])
    tilts = np.array([w.radar.tilt_deg for w in worlds])
    assert heights.min() < 0.8 and heights.max() > 1.5 and tilts.min() < -8 and tilts.max() > 8
    n_occ = np.array(
        [
            len(w.curtains) + sum(b.one_pass_loss_db > 0 and b.kind in ("partition", "screen") for b in w.boxes)
            for w in worlds
        ]
    )
    assert {0, 1, 2} <= set(n_occ.tolist())
    losses = [c.one_pass_loss_db for w in worlds for c in w.curtains]
    assert min(losses) < 1.5 and max(losses) > 10.5
    kinds = {b.kind for w in worlds for b in w.boxes}
    assert {"table", "partition", "screen", "metal_box", "sofa", "cabinet"} <= kinds


def test_never_a_test_world(worlds):
    assert [near_test_world(w) for w in worlds] == [None] * len(worlds)
    # ... and the check can fail: the test worlds, and close copies of them, are caught
    for name in TEST_WORLDS:
        scene = load_scene(name)
        assert near_test_world(scene) == name
        nudged = dataclasses.replace(
            scene,
            radar=dataclasses.replace(scene.radar, height_m=scene.radar.height_m + 0.08),
            room=dataclasses.replace(scene.room, y_m=(scene.room.y_m[0], scene.room.y_m[1] - 0.2)),
        )
        assert near_test_world(nudged) == name
    assert near_test_world(load_scene("office")) is None  # the paper's clear training scene


def _crossing(w: Scene, target: np.ndarray, y_m: float) -> np.ndarray:
    radar = np.array([0.0, 0.0, w.radar.height_m])
    return radar + (target - radar) * (y_m / target[1])


def test_worlds_are_valid(worlds):
    for w in worlds:
        r, p = w.room, w.person
        assert r.x_m[0] < p.x_m[0] <= p.x_m[1] < r.x_m[1] and 0.9 < p.y_m[0] <= p.y_m[1] <= 4.5 and p.y_m[1] < r.y_m[1]
        assert 0.7 <= w.radar.height_m <= 1.6 and w.radar.height_m < r.height_m
        target = np.array([(p.x_m[0] + p.x_m[1]) / 2, p.y_m[0], 1.0])  # the person's chest, nearest edge of the area
        occluders: list[Curtain | Box] = list(w.curtains) + [b for b in w.boxes if b.kind in ("partition", "screen")]
        for o in occluders:  # every occluder stands between the radar and the person
            if isinstance(o, Curtain):
                x, _, z = _crossing(w, target, o.y_m)
                assert o.x_m[0] <= x <= o.x_m[1] and o.bottom_m <= z <= o.top_m, (w.name, o)
            else:
                x, _, z = _crossing(w, target, o.centre_m[1])
                lo, hi = np.subtract(o.centre_m, np.divide(o.size_m, 2)), np.add(o.centre_m, np.divide(o.size_m, 2))
                assert 0 < o.centre_m[1] < p.y_m[0] and lo[2] <= z <= hi[2] and o.one_pass_loss_db > 0, (w.name, o)
                assert lo[0] <= x <= hi[0] or hi[0] - lo[0] >= 0.4 + (p.x_m[1] - p.x_m[0]) * 0.5, (w.name, o)
        for b in w.boxes:  # furniture never stands in the person's area
            if b.kind in ("partition", "screen", "table"):
                continue
            lo, hi = np.subtract(b.centre_m, np.divide(b.size_m, 2)), np.add(b.centre_m, np.divide(b.size_m, 2))
            assert hi[0] < p.x_m[0] or lo[0] > p.x_m[1] or hi[1] < p.y_m[0] or lo[1] > p.y_m[1], (w.name, b)


def test_toml_replays_the_world(worlds, tmp_path):
    for w in worlds[:40]:
        path = tmp_path / f"{w.name}.toml"
        path.write_text(world_to_toml(w))
        assert load_scene(path) == w


def test_randomised_specs_apart_from_the_paper(tmp_path):
    specs = randomised_specs(tmp_path / "worlds", seed=0, frames=400, episode_s=2.0)
    assert len(specs) == 20 and {s.split for s in specs} == {"random_train", "random_val"}
    assert sum(s.split == "random_val" for s in specs) == 2
    paper = paper_preset(seed=0)
    assert not {s.subject_seed for s in specs} & {s.subject_seed for s in paper}
    assert not {s.seed for s in specs} & {s.seed for s in paper}
    for s in specs:
        assert near_test_world(load_scene(s.scene)) is None
    assert (
        randomised_specs(tmp_path / "again", seed=0, frames=400, episode_s=2.0)[3].subject_seed == specs[3].subject_seed
    )
    assert (tmp_path / "worlds" / "world_0000003.toml").read_text() == (
        tmp_path / "again" / "world_0000003.toml"
    ).read_text()


def test_a_dataset_grown_in_steps_holds_the_worlds_of_one_run(tmp_path):
    once = randomised_specs(tmp_path / "once", seed=3, frames=600, episode_s=2.0)  # worlds 0-29
    first = randomised_specs(tmp_path / "steps", seed=3, frames=200, episode_s=2.0)  # worlds 0-9
    start = next_random_world([s.id for s in first] + ["clear_train_000", "random_trainX_00099"])
    assert start == 10
    more = randomised_specs(tmp_path / "steps", seed=3, frames=400, episode_s=2.0, first_world=start)
    assert [s.id for s in more][:2] == ["random_train_00010", "random_train_00011"]

    def named(specs):  # the worlds' file names (the directories differ)
        return [dataclasses.replace(s, scene=Path(s.scene).name) for s in specs]

    assert named(first + more) == named(once)  # the same ids, splits, people, seeds and episode lengths...
    for name in ("world_3000010.toml", "world_3000029.toml"):  # ... and the same worlds
        assert (tmp_path / "steps" / name).read_text() == (tmp_path / "once" / name).read_text()
    assert next_random_world(["clear_train_000"]) == 0


def test_a_world_renders_through_the_dsp():
    from mmhri.dsp.pipeline import FrameProcessor
    from mmhri.radar.cfg import parse_cfg_text
    from mmhri.radar.profiles import profile_text
    from mmhri.sim.episodes import EpisodeSpec, build_episode
    from mmhri.sim.simulator import SceneSimulator

    cfg = parse_cfg_text(profile_text())
    proc = FrameProcessor(cfg)
    w = sample_world(3)
    import tempfile
    from pathlib import Path

    with tempfile.TemporaryDirectory() as d:
        path = Path(d) / "w.toml"
        path.write_text(world_to_toml(w))
        episode, surface = build_episode(EpisodeSpec("e", "t", str(path), "R0", 1, 2, 1.0))
        frames = list(SceneSimulator(cfg, w, seed=2).run(episode, surface, 3))
    labels = frames[-1][1]
    assert w.person.x_m[0] - 0.5 < labels.root_m[0] < w.person.x_m[1] + 0.5
    res = proc(frames[-1][0])
    assert np.isfinite(res.rd_db).all() and res.cloud.valid.sum() > 5
