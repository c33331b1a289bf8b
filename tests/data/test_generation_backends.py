"""Generation backends and resuming: Ray tasks write the same bytes as the process pool, and a
run that stopped part-way reuses the episodes it finished."""

import signal
import subprocess
import sys
import time

import pytest

from mmhri.data.format import Dataset
from mmhri.data.generate import RANDOM_SUBJECT_SEED0, RESUME_FILE, GenerationOptions, generate, subject_seed_of
from mmhri.radar.profiles import profile_text
from mmhri.sim.episodes import EpisodeSpec


def _specs(n=3, frames=6):
    scenes = ["office-curtain", "office", "ward-curtain"]
    return [
        EpisodeSpec(f"e{i}", "train" if i else "test", scenes[i % 3], f"S0{i + 1}", 11 + i, 200 + i, frames / 10)
        for i in range(n)
    ]


def _episode_bytes(root):
    return {p.name: p.read_bytes() for p in sorted((root / "episodes").glob("*.h5"))}


@pytest.mark.xdist_group("ray")  # one local Ray instance at a time (pytest -n: one worker runs these)
def test_ray_backend_writes_the_same_bytes_as_the_process_pool(tmp_path):
    pytest.importorskip("ray")
    specs, opts = _specs(), GenerationOptions(cfg_text=profile_text())
    generate(specs, tmp_path / "pool", opts, workers=2)
    seen = []
    generate(specs, tmp_path / "ray", opts, workers=2, backend="ray", on_episode=lambda s: seen.append(s.id))
    assert sorted(seen) == ["e0", "e1", "e2"]
    pool, ray_ = _episode_bytes(tmp_path / "pool"), _episode_bytes(tmp_path / "ray")
    assert sorted(pool) == ["e0.h5", "e1.h5", "e2.h5"] and pool == ray_
    assert (tmp_path / "pool" / "manifest.json").read_bytes() == (tmp_path / "ray" / "manifest.json").read_bytes()
    assert not (tmp_path / "ray" / RESUME_FILE).exists()
    ds = Dataset(tmp_path / "ray")  # whether a camera would see the person, from the scene: curtains hide
    assert [ds.meta(e)["camera_visible"] for e in ("e0", "e1", "e2")] == [False, True, False]
    # and whose habits each subject has: their seed (`sim.motion.make_subject`)
    assert [subject_seed_of(ds.meta(e), {}) for e in ("e0", "e1", "e2")] == [11, 12, 13]


def test_a_subject_seed_is_read_back_from_older_datasets_by_the_presets_naming():
    paper = {"preset": "mmhri-paper", "seed": 3}
    assert subject_seed_of({"subject": "S07"}, paper) == 3007  # the paper preset's subjects
    assert subject_seed_of({"subject": "R00042"}, paper) == RANDOM_SUBJECT_SEED0 + 300_000 + 42  # its worlds'
    assert subject_seed_of({"subject": "S07", "subject_seed": 5}, paper) == 5  # a record that says it
    assert subject_seed_of({"subject": "S07"}, {"preset": None, "seed": 3}) is None  # --scene: not told


def test_a_stopped_generation_resumes_with_its_finished_episodes(tmp_path):
    specs, opts = _specs(), GenerationOptions(cfg_text=profile_text())
    generate(specs, tmp_path / "fresh", opts)

    class Stop(Exception):
        pass

    def stop_after_two(spec):
        if spec.id == "e1":
            raise Stop

    with pytest.raises(Stop):
        generate(specs, tmp_path / "ds", opts, on_episode=stop_after_two)
    assert not (tmp_path / "ds" / "manifest.json").exists() and (tmp_path / "ds" / RESUME_FILE).exists()
    kept = {p.name: p.stat().st_mtime_ns for p in (tmp_path / "ds" / "episodes").glob("*.h5")}
    assert sorted(kept) == ["e0.h5", "e1.h5"]
    generate(specs, tmp_path / "ds", opts)
    assert {p: (tmp_path / "ds" / "episodes" / p).stat().st_mtime_ns for p in kept} == kept  # reused, not redone
    assert _episode_bytes(tmp_path / "ds") == _episode_bytes(tmp_path / "fresh")
    assert (tmp_path / "ds" / "manifest.json").read_bytes() == (tmp_path / "fresh" / "manifest.json").read_bytes()
    # other specs (a changed episode) do not reuse the files of the stopped run
    changed = [specs[0], specs[1].__class__(**{**specs[1].__dict__, "seed": 999}), specs[2]]
    with pytest.raises(Stop):
        generate(changed, tmp_path / "other", opts, on_episode=stop_after_two)
    generate(specs, tmp_path / "other", opts)
    assert _episode_bytes(tmp_path / "other") == _episode_bytes(tmp_path / "fresh")


def test_cli_generation_killed_then_rerun_resumes(tmp_path):
    out = tmp_path / "ds"
    cmd = [sys.executable, "-m", "mmhri.cli", "data", "generate", "--preset", "randomised", "--frames", "60"]
    cmd += ["--episode-seconds", "2", "-o", str(out), "--workers", "1"]
    proc = subprocess.Popen(cmd, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
    partial = tmp_path / ".ds.partial" / "episodes"
    deadline = time.monotonic() + 300
    while time.monotonic() < deadline and proc.poll() is None and len(list(partial.glob("*.h5"))) < 1:
        time.sleep(0.05)
    if proc.poll() is not None:
        pytest.skip("the generation finished before it could be killed")  # cannot happen at 3 episodes of 20 frames
    proc.send_signal(signal.SIGKILL)
    proc.wait(timeout=60)
    first = sorted(p.name for p in partial.glob("*.h5"))
    assert first and not out.exists()
    res = subprocess.run(cmd, capture_output=True, text=True, timeout=600)
    assert res.returncode == 0, res.stderr
    assert "resuming" in res.stderr
    ds = Dataset(out)
    assert len(ds.episodes()) == 3 and sum(ds.meta(e)["n_frames"] for e in ds.episodes()) == 60
    assert not (tmp_path / ".ds.partial").exists() and not (out / RESUME_FILE).exists()
