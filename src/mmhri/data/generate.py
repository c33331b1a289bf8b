"""Dataset generation from the simulator: episode specs, presets, parallel workers.

The unit of work is one episode (a subject, a scene, a scripted action sequence, a seed): it is
simulated, processed by the same DSP as a real capture, and written as one episode file. Every
episode is seeded from its spec alone, so a dataset is identical whatever the worker count.
"""

from __future__ import annotations

import re
from collections.abc import Callable
from concurrent.futures import as_completed
from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np

from mmhri.cluster import process_pool
from mmhri.data.format import DatasetWriter, EpisodeMeta, h5_array, write_episode
from mmhri.dsp.pipeline import FrameProcessor
from mmhri.dsp.pointcloud import DEFAULT_THRESHOLD_DB, DEFAULT_TOP_K, POINT_COLUMNS
from mmhri.dsp.range_doppler import RangeDopplerParams
from mmhri.errors import MmhriError
from mmhri.labels import ACTIONS, JOINTS
from mmhri.radar.cfg import parse_cfg_text
from mmhri.radar.profiles import profile_text
from mmhri.sim.episodes import DEFAULT_MIX, EpisodeSpec, build_episode
from mmhri.sim.scene import Scene, load_scene
from mmhri.sim.simulator import SceneSimulator


@dataclass(frozen=True)
class GenerationOptions:
    cfg_text: str
    range_min_m: float = RangeDopplerParams.range_min_m
    range_max_m: float = RangeDopplerParams.range_max_m
    top_k: int = DEFAULT_TOP_K
    threshold_db: float = DEFAULT_THRESHOLD_DB

    def writer(self, out_dir: Path, joints=(), info: dict | None = None) -> DatasetWriter:
        """A dataset writer whose manifest records this radar profile, these DSP options, the
        frame rate and the axes of the RD maps (`processor`), with the classes of `labels`."""
        cfg, proc = self.processor()
        return DatasetWriter(
            out_dir,
            classes=ACTIONS,
            joints=joints,
            radar_cfg_text=self.cfg_text,
            range_m=proc.range_m,
            velocity_mps=proc.velocity_mps,
            dsp=self.dsp(),
            info=info,
            frame_rate_hz=1.0 / cfg.frame_period_s,
        )

    def dsp(self) -> dict:
        """The DSP options, as the manifest records them (`dsp.pipeline.DSP_OPTIONS`)."""
        return {k: v for k, v in asdict(self).items() if k != "cfg_text"}

    def processor(self):
        cfg = parse_cfg_text(self.cfg_text)
        return cfg, FrameProcessor.from_options(cfg, self.dsp())


def simulate_episode(
    spec: EpisodeSpec,
    options: GenerationOptions,
    progress: Callable[[], None] | None = None,
    scene: Scene | None = None,
) -> dict[str, np.ndarray]:
    """Simulate and process one episode -> the arrays of an episode file (`scene`: the spec's, loaded)."""
    cfg, proc = options.processor()
    scene = scene or load_scene(spec.scene)
    episode, surface = build_episode(spec, scene)
    n = int(round(spec.duration_s / cfg.frame_period_s))
    sim = SceneSimulator(cfg, scene, seed=spec.seed)
    r, d = proc.rd.shape
    out = {
        "rd": np.empty((n, r, d), np.float16),
        "points": np.empty((n, options.top_k, len(POINT_COLUMNS)), np.float32),
        "points_valid": np.empty((n, options.top_k), bool),
        "action": np.empty(n, np.int8),
        "root_m": np.empty((n, 3), np.float32),
        "joints_m": np.empty((n, len(JOINTS), 3), np.float32),
        "frame_complete": np.ones(n, bool),
        "timestamp_s": np.arange(n) * cfg.frame_period_s,
    }
    for i, (frame, labels) in enumerate(sim.run(episode, surface, n)):
        res = proc(frame)
        out["rd"][i], out["points"][i], out["points_valid"][i] = res.rd_db, res.cloud.points, res.cloud.valid
        assert labels is not None  # an episode's frames carry the person's labels
        out["action"][i], out["root_m"][i], out["joints_m"][i] = labels.action, labels.root_m, labels.joints_m
        if progress is not None:
            progress()
    return out


def simulate_one_core(spec: EpisodeSpec, options: GenerationOptions, scene: Scene) -> dict[str, np.ndarray]:
    """One episode on one core (the unit of work of every backend)."""
    from threadpoolctl import threadpool_limits

    with threadpool_limits(1):
        return simulate_episode(spec, options, scene=scene)


def _episode_meta(spec: EpisodeSpec, dataset_dir: Path, n_frames: int, scene: Scene) -> EpisodeMeta:
    where = Path(spec.scene)  # a world written inside the dataset is recorded relative to it
    label = (
        where.relative_to(dataset_dir).as_posix()
        if where.is_absolute() and where.is_relative_to(dataset_dir)
        else spec.scene
    )
    visible = scene.camera_sees_person
    return EpisodeMeta(
        spec.id,
        n_frames,
        spec.subject,
        label,
        spec.seed,
        # the subject's habits are `make_subject(subject, np.random.default_rng(subject_seed))`
        {"duration_s": spec.duration_s, "camera_visible": visible, "subject_seed": spec.subject_seed},
    )


def _write(spec: EpisodeSpec, arrays: dict[str, np.ndarray], dataset_dir: Path, scene: Scene) -> EpisodeMeta:
    meta = _episode_meta(spec, dataset_dir, 0, scene)
    path = dataset_dir / "episodes" / f"{spec.id}.h5"
    meta.n_frames = write_episode(path, arrays, meta.subject, meta.scene, spec.seed)
    return meta


def _process_worker(spec: EpisodeSpec, options: GenerationOptions, scene: Scene, dataset_dir: str) -> EpisodeMeta:
    return _write(spec, simulate_one_core(spec, options, scene), Path(dataset_dir), scene)


BACKENDS = ("process", "ray")
RESUME_FILE = ".generation.json"  # in a dataset being written: what is being made (see `fingerprint`)


def fingerprint(specs: list[EpisodeSpec], options: GenerationOptions) -> str:
    """A digest of everything that decides the episodes' contents: finished episode files of a run
    with the same digest are reused when it restarts."""
    import hashlib
    import json

    doc = {"specs": [asdict(s) for s in specs], "options": asdict(options), "format": 1}
    return hashlib.sha256(json.dumps(doc, sort_keys=True).encode()).hexdigest()


def resumable(dataset_dir: Path, digest: str) -> bool:
    """Whether `dataset_dir` holds an interrupted run that made the same episodes."""
    import json

    try:
        return json.loads((dataset_dir / RESUME_FILE).read_text()).get("fingerprint") == digest
    except (OSError, ValueError, AttributeError):
        return False


def _finished_frames(path: Path) -> int | None:
    """Frame count of a complete episode file (written atomically), None if absent or unreadable."""
    import h5py

    try:
        with h5py.File(path, "r") as f:
            return int(h5_array(f, "action").shape[0])
    except (OSError, KeyError, MmhriError):
        return None


def generate(
    specs: list[EpisodeSpec],
    out_dir: Path,
    options: GenerationOptions,
    workers: int = 1,
    on_episode: Callable[[EpisodeSpec], None] | None = None,
    info: dict | None = None,
    extend: bool = False,
    backend: str = "process",
    ray_address: str | None = None,
) -> Path:
    """Generate a dataset directory from episode specs.

    `backend`: 'process' (a pool of `workers` processes on this machine; episodes are written by
    the workers) or 'ray' (episodes as Ray tasks on a local instance of `workers` CPUs or on the
    cluster at `ray_address`; results are streamed back and written here, so the workers need no
    shared filesystem). Every episode is seeded from its spec, so the files are the same bytes
    whatever the backend and worker count. A run that stopped part-way (same specs and options,
    `RESUME_FILE`) reuses the episode files it finished. `extend`: add the episodes to the
    existing dataset in `out_dir` (same radar profile and DSP options, checked); its manifest is
    rewritten atomically once all new episodes are written.
    """
    import json

    if backend not in BACKENDS:
        raise MmhriError(f"unknown backend {backend!r} (known: {', '.join(BACKENDS)})")
    writer = options.writer(out_dir, JOINTS, info)
    if extend:
        writer.extend([s.id for s in specs])
        writer.manifest.setdefault("info", {}).setdefault("extended_with", []).append(sorted({s.split for s in specs}))
    root = writer.root
    digest = fingerprint(specs, options)
    reuse = resumable(root, digest)
    (root / RESUME_FILE).write_text(json.dumps({"fingerprint": digest}))

    def done(spec: EpisodeSpec, meta: EpisodeMeta) -> None:
        writer.register(meta, spec.split)
        if on_episode:
            on_episode(spec)

    scenes = {name: load_scene(name) for name in sorted({s.scene for s in specs})}
    todo = []
    for s in specs:
        n = _finished_frames(writer.episode_path(s.id)) if reuse else None
        if n is None:
            todo.append(s)
        else:
            done(s, _episode_meta(s, root, n, scenes[s.scene]))
    if backend == "ray":
        _run_ray(
            todo,
            options,
            scenes,
            workers,
            ray_address,
            lambda s, arrays: done(s, _write(s, arrays, root, scenes[s.scene])),
        )
    elif workers <= 1:
        for s in todo:
            done(s, _process_worker(s, options, scenes[s.scene], str(root)))
    else:
        by_id = {s.id: s for s in todo}
        with process_pool(workers) as pool:
            futures = [pool.submit(_process_worker, s, options, scenes[s.scene], str(root)) for s in todo]
            for fut in as_completed(futures):
                meta = fut.result()
                done(by_id[meta.id], meta)
    writer.close()
    (root / RESUME_FILE).unlink()
    return root


def _run_ray(
    todo: list[EpisodeSpec],
    options: GenerationOptions,
    scenes: dict,
    workers: int,
    address: str | None,
    on_result: Callable[[EpisodeSpec, dict], None],
) -> None:
    """Episodes as Ray tasks (one CPU each), at most two per CPU in flight, results in completion order."""
    from mmhri.cluster import ray_session

    if not todo:
        return
    with ray_session(workers, address) as ray:
        task = ray.remote(num_cpus=1, max_retries=2)(simulate_one_core)
        options_ref = ray.put(options)
        scene_refs = {name: ray.put(sc) for name, sc in scenes.items()}
        in_flight = max(2, 2 * int(ray.available_resources().get("CPU", workers)))
        queue, pending = list(todo), {}
        while queue or pending:
            while queue and len(pending) < in_flight:
                spec = queue.pop(0)
                pending[task.remote(spec, options_ref, scene_refs[spec.scene])] = spec
            ready, _ = ray.wait(list(pending), num_returns=1)
            for ref in ready:
                on_result(pending.pop(ref), ray.get(ref))


# ------------------------------------------------------------------------------ presets
def _subject_seed(name: str, base_seed: int) -> int:
    return base_seed * 1000 + int(name.lstrip("S"))


def paper_preset(seed: int = 0, scale: float = 1.0, episode_s: float = 20.0) -> list[EpisodeSpec]:
    """The paper-shaped dataset (frame counts at scale 1):

    - clear_train / clear_test: 12K frames in `office`, subjects S01–S08 / S09–S10 (80/20);
    - occlusion_test: 2K frames in `office-curtain`, subjects S01–S10, new episodes;
    - cross_env_test: 2K frames in `ward-curtain`, subjects S01–S10;
    - unseen_subject_test: 1K frames in `office-curtain`, subjects S11–S14 (never in training);
    - unseen_clutter_test: 1K frames in the metal-box and paper-box variants of `office-curtain`.
    """
    frames_per_ep = int(round(episode_s * 10))
    specs: list[EpisodeSpec] = []

    def add(split: str, scene: str | list[str], subjects: list[str], frames: int) -> None:
        n_ep = max(1, int(round(frames * scale / frames_per_ep)))
        scenes = [scene] if isinstance(scene, str) else scene
        for k in range(n_ep):
            subj = subjects[k % len(subjects)]
            idx = len(specs)
            specs.append(
                EpisodeSpec(
                    id=f"{split}_{k:03d}",
                    split=split,
                    scene=scenes[k % len(scenes)],
                    subject=subj,
                    subject_seed=_subject_seed(subj, seed),
                    seed=seed * 100_000 + idx,
                    duration_s=episode_s,
                )
            )

    train_subj = [f"S{i:02d}" for i in range(1, 9)]
    test_subj = ["S09", "S10"]
    seen = train_subj + test_subj
    add("clear_train", "office", train_subj, 9600)
    add("clear_test", "office", test_subj, 2400)
    add("occlusion_test", "office-curtain", seen, 2000)
    add("cross_env_test", "ward-curtain", seen, 2000)
    add("unseen_subject_test", "office-curtain", ["S11", "S12", "S13", "S14"], 1000)
    add("unseen_clutter_test", ["office-curtain-metal-box", "office-curtain-paper-box"], seen, 1000)
    return specs


RANDOM_ID = re.compile(r"random_(?:train|val)_(\d+)")  # the episode ids `randomised_specs` writes


def randomised_specs(
    worlds_dir: Path,
    seed: int = 0,
    frames: int = 20_000,
    episode_s: float = 10.0,
    val_every: int = 10,
    first_world: int = 0,
) -> list[EpisodeSpec]:
    """Episodes in randomised training worlds (`mmhri.sim.worlds`), one new world and one new
    person per episode; every world is written to `worlds_dir` as a scene TOML (replayable).

    Splits: `random_train`, and `random_val` (every `val_every`-th world: validation on worlds
    the model never trained in). Subjects R00000… have seeds apart from every paper subject, and
    no world is near a test preset (`near_test_world`). World k (its scene, person, episode and
    split) depends on `seed` and k alone: `first_world` = K makes worlds K, K + 1, …, so a dataset
    grown in steps (`next_random_world`) holds the worlds one run of all its frames would.
    """
    from mmhri.sim.worlds import sample_world, world_to_toml

    worlds_dir.mkdir(parents=True, exist_ok=True)
    frames_per_ep = int(round(episode_s * 10))
    specs = []
    for k in range(first_world, first_world + max(1, int(round(frames / frames_per_ep)))):
        world_seed = seed * 1_000_000 + k
        path = worlds_dir / f"world_{world_seed:07d}.toml"
        path.write_text(world_to_toml(sample_world(world_seed, name=path.stem)))
        split = "random_val" if val_every and k % val_every == val_every - 1 else "random_train"
        specs.append(
            EpisodeSpec(
                id=f"{split}_{k:05d}",  # (`RANDOM_ID` reads it back)
                split=split,
                scene=str(path),
                subject=f"R{k:05d}",
                subject_seed=RANDOM_SUBJECT_SEED0 + seed * 100_000 + k,
                seed=RANDOM_EPISODE_SEED0 + seed * 1_000_000 + k,
                duration_s=episode_s,
            )
        )
    return specs


def next_random_world(episode_ids: list[str]) -> int:
    """The number of the first randomised world a dataset with these episodes does not hold yet
    (one past its highest `random_train_K` / `random_val_K`; 0 without any)."""
    ks = [int(m.group(1)) for i in episode_ids if (m := RANDOM_ID.fullmatch(i))]
    return max(ks) + 1 if ks else 0


RANDOM_SUBJECT_SEED0 = 1_000_000  # paper subjects use seed·1000 + n (n ≤ 14), --scene subjects seed·1000 + 500 + k
RANDOM_EPISODE_SEED0 = 1_000_000_000


def subject_seed_of(episode: dict, info: dict) -> int | None:
    """The seed of an episode's subject (its habits: `sim.motion.make_subject`) from its manifest
    record, or for a dataset written before records held it, from the presets' naming: the paper
    preset's S01–S14 and the randomised worlds' Rk. None where neither tells (--scene datasets)."""
    if "subject_seed" in episode:
        return int(episode["subject_seed"])
    name, seed = str(episode.get("subject", "")), int(info.get("seed", 0))
    if info.get("preset") in ("mmhri-paper", "randomised") and re.fullmatch(r"R\d+", name):
        return RANDOM_SUBJECT_SEED0 + seed * 100_000 + int(name[1:])
    if info.get("preset") == "mmhri-paper" and re.fullmatch(r"S\d+", name):
        return _subject_seed(name, seed)
    return None


def scene_specs(
    scene: str,
    frames: int,
    subjects: int = 4,
    seed: int = 0,
    episode_s: float = 20.0,
    mix: tuple = DEFAULT_MIX,
    split: str = "all",
) -> list[EpisodeSpec]:
    """Episodes of one scene file: `frames` frames over `subjects` random subjects."""
    frames_per_ep = int(round(episode_s * 10))
    n_ep = max(1, int(np.ceil(frames / frames_per_ep)))
    names = [f"U{i:02d}" for i in range(1, subjects + 1)]
    out = []
    for k in range(n_ep):
        dur = min(episode_s, (frames - k * frames_per_ep) / 10)
        subj = names[k % len(names)]
        out.append(
            EpisodeSpec(
                id=f"{split}_{k:03d}",
                split=split,
                scene=scene,
                subject=subj,
                subject_seed=seed * 1000 + 500 + k % len(names),
                seed=seed * 100_000 + 50_000 + k,
                duration_s=dur,
                action_mix=mix,
            )
        )
    return out


def default_options() -> GenerationOptions:
    return GenerationOptions(cfg_text=profile_text())


def camera_visible(ds, episode_id: str) -> bool:
    """Whether a camera sees the person in an episode of `ds` (a `Dataset`): its `camera_visible`
    record (written by `generate`); datasets made before the field existed: from the scene file."""
    from mmhri.sim.scene import SceneError

    meta = ds.meta(episode_id)
    if "camera_visible" in meta:
        return bool(meta["camera_visible"])
    scene = meta.get("scene", "")
    if (ds.root / scene).is_file():  # a world written inside the dataset
        scene = str(ds.root / scene)
    try:
        return load_scene(scene).camera_sees_person
    except SceneError:
        return True
