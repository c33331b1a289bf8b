"""Training: multi-task losses on clips of consecutive frames, AdamW, seeded, resumable.

Losses per frame: BCE for active (any class but static), cross-entropy for the action on active
frames, smooth-L1 for the root and the root-normalised pose (in decimetres, so a 5 cm error
weighs like a small classification error). Without pose labels the position losses are dropped.
"""

from __future__ import annotations

import json
import time
from collections.abc import Callable
from dataclasses import asdict, dataclass, replace
from pathlib import Path

import numpy as np
import torch
import torch.nn.functional as F

from mmhri.cluster import keep_freed_memory
from mmhri.data.format import Dataset
from mmhri.errors import MmhriError, check_fields
from mmhri.labels import static_class
from mmhri.perception.checkpoint import (
    TRAIN_STATE,
    check_frame_rate,
    input_spec,
    lineage_of,
    load_checkpoint,
    save_checkpoint,
)
from mmhri.perception.data import SplitTensors, has_roots
from mmhri.perception.distributed import Placement, leave, place, synchronise_batch_norms
from mmhri.perception.drp import NO_POSE_TRACK, DRPConfig, DRPModel
from mmhri.perception.frame_weights import class_weights, place_weights
from mmhri.perception.metrics import lower_is_better, metric_direction
from mmhri.perception.person_frame import to_radial

METHODS = {
    "drp-mssm": {},
    "drp-fusion": {"use_mssm": False},
    "rpc-mssm": {"use_rdt": False},  # ablation: the point stream and its memory alone
    "drp-rdt": {"use_points": False},  # ablation: the two U-Nets alone (Table I's RT CNN sees the RT view alone)
    "rpc-pose": {"use_rdt": False, "use_mssm": False},  # per-frame pose from the point cloud (PT + AGCN's first stage)
}


# parts of a DRP model that can be fine-tuned alone (`TrainConfig.train_only`): its top-level modules.
# "root" is the offset and σ heads, their point pooling and the root's own attention only: the point
# attention (`where`) also feeds the memory, so the classification, and stays frozen
PARTS = {
    "pose": ("pose_head", "person_pool", "pose_choice"),
    "root": ("root_head", "sigma_head", "root_pool", "root_where", "root_embed", "root_block", "range_read"),
}
PARTS["pose+root"] = PARTS["pose"] + PARTS["root"]


def set_trainable(model: DRPModel, part: str | None) -> list[torch.nn.Parameter]:
    """Train mode for the model, or for `part` alone with every other module frozen (no gradient,
    eval mode: its batch norms and dropout as when served). Returns the parameters to optimise."""
    model.train()
    if part is None:
        return list(model.parameters())
    names = PARTS[part]
    for name, child in model.named_children():
        keep = name in names
        child.train(keep)
        child.requires_grad_(keep)
    params = [p for n, p in model.named_parameters() if n.split(".", 1)[0] in names]
    if not params:
        raise MmhriError(f"--train-only {part}: this model has no {', '.join(names)}")
    return params


@dataclass(frozen=True)
class TrainConfig:
    epochs: int = 10
    batch_frames: int = 64
    # frames the memory runs over per clip (truncated BPTT: 0.4 s + the 4-frame stack; 8 costs 1.8x, docs/results.md)
    clip_len: int = 4
    scored_frames: int = 2  # the last frames of each clip get losses and the U-Nets: 32 diverse clips a batch
    lr: float = 1e-4
    weight_decay: float = 1e-2
    seed: int = 0
    position_weight: float = 1.0
    max_steps_per_epoch: int | None = None
    cosine: bool = True  # learning rate decays as a half cosine over all epochs, to 5 % of `lr`
    rotate_deg: float = 20.0  # augmentation: the point cloud and labels rotated about the radar's z axis, ±deg per clip
    amp: bool = True  # bfloat16 autocast on CUDA (no effect on the CPU)
    # bfloat16 autocast on the CPU (weights, optimiser and losses stay float32): 1.3-1.5x faster
    # training where the CPU has AVX512-BF16 or AMX (benchmarks/train.py); off, CPU runs are float32
    cpu_bf16: bool = False
    # stateful truncated BPTT: each of a batch's clips continues its stream's previous clip in the
    # same episode, the memory's state carried over (detached), so the memory learns on the states
    # it reaches over whole episodes, not only on states `clip_len` frames old (`stream_clips`)
    carry_state: bool = False
    # fine-tune only these parts of the model (a name of `PARTS`), the rest frozen and in eval mode:
    # a new pose head learns on exactly the features the model serves, leaving what it classifies
    # and locates as it was
    train_only: str | None = None
    # the classification's losses weigh 1 + onset_weight on the frames within onset_s of a label
    # change: a wave's first second, when the 2 s window holds little of it (where the shipped
    # model misses most azimuth waves: docs/results.md); 0, every frame alike
    onset_weight: float = 0.0
    onset_s: float = 1.0
    # the classification's losses weigh each frame by count ** -place_balance of the frames whose
    # person stands at its place (ground range and azimuth bins, `frame_weights.place_weights`):
    # the rare waves near, far and wide weigh more (measured: no better at one FPR, docs/results.md);
    # 0, every place alike
    place_balance: float = 0.0
    # with a validation split: after every epoch, the epoch best so far by this metric of its
    # evaluation (`metrics.lower_is_better` knows each one's direction) is also written to
    # `OUT/best`; None, the last epoch alone is kept
    keep_best: str | None = None

    def __post_init__(self) -> None:
        steps = self.max_steps_per_epoch
        checks = {
            "epochs": self.epochs >= 1,
            "batch_frames": self.batch_frames >= 1,
            "clip_len": self.clip_len >= 1,
            "scored_frames": self.scored_frames >= 0,
            "lr": self.lr > 0,
            "weight_decay": self.weight_decay >= 0,
            "position_weight": self.position_weight >= 0,
            "max_steps_per_epoch": steps is None or steps >= 1,
            "rotate_deg": 0 <= self.rotate_deg <= 180,
            # carried state: a clip is its scored frames (burn-in frames would be seen twice)
            "carry_state": not self.carry_state or self.scored_frames in (0, self.clip_len),
            "train_only": self.train_only is None or self.train_only in PARTS,
            "onset_weight": self.onset_weight >= 0,
            "onset_s": self.onset_s > 0,
            "place_balance": 0 <= self.place_balance <= 1,
            "keep_best": self.keep_best is None or lower_is_better(self.keep_best) is not None,
        }
        check_fields(self, checks)


def same_train_config(old: dict, new: dict) -> bool:
    """Two recorded training configurations (`TrainConfig` fields, maybe with other keys) alike, a
    field the older record predates read as its default: a run resumed after `TrainConfig` grew a
    field keeps what it finished."""
    defaults = asdict(TrainConfig())
    return all(old.get(k, defaults.get(k)) == new.get(k, defaults.get(k)) for k in set(old) | set(new))


def cpu_runs_bf16_natively() -> bool:
    """Whether this CPU has bfloat16 dot-product instructions (AVX512-BF16 or AMX), where
    `TrainConfig.cpu_bf16` trains faster than float32. Without them PyTorch emulates bfloat16 and
    it is several times slower (8x on a 2-core AVX2 EPYC: docs/results.md)."""
    checks = [getattr(torch.cpu, name, None) for name in ("_is_avx512_bf16_supported", "_is_amx_tile_supported")]
    return any(bool(check()) for check in checks if check is not None)


def stream_clips(
    first: np.ndarray, length: np.ndarray, n_streams: int, clip: int, rng: np.random.Generator
) -> tuple[np.ndarray, np.ndarray]:
    """The schedule of stateful truncated BPTT: `n_streams` streams, each walking whole episodes
    clip by clip. Episodes (`first` frame, `length` [E]) in a random order, each dealt to the
    stream with the fewest clips so far, each starting at a random phase in [0, clip).

    Returns (ends [steps, n_streams]: the last frame of each step's clip of each stream,
    fresh [steps, n_streams]: True where that clip is the first of its episode, so its memory
    starts empty). Steps: as many as every stream can fill (the longest streams' last clips wait
    for the next epoch's deal)."""
    streams: list[list[np.ndarray]] = [[] for _ in range(n_streams)]
    counts = np.zeros(n_streams, int)
    for e in rng.permutation(len(first)):
        phase = int(rng.integers(clip))
        start, stop = int(first[e]), int(first[e] + length[e])
        ends = np.arange(start + phase + clip - 1, stop, clip)
        if ends.size:
            i = int(counts.argmin())
            streams[i].append(ends)
            counts[i] += ends.size
    steps = int(counts.min())
    ends = np.zeros((steps, n_streams), np.int64)
    fresh = np.zeros((steps, n_streams), bool)
    for i, eps in enumerate(streams):
        if not steps:
            break
        ends[:, i] = np.concatenate(eps)[:steps]
        starts = np.cumsum([0] + [e.size for e in eps[:-1]])
        fresh[starts[starts < steps], i] = True
    return ends, fresh


class ClipSchedule:
    """Which clips each step of an epoch trains on, and their rotation.

    Plain: every frame scored once an epoch, clips in a random order, each its own rotation.
    `carry_state`: the batch's clips are streams through whole episodes (`stream_clips`), each
    stream keeping one rotation while in an episode; `fresh` marks the clips whose memory starts
    empty (the first of an episode)."""

    def __init__(
        self, scorable_ends: np.ndarray, first: np.ndarray, length: np.ndarray, clips: int, scored: int, tc: TrainConfig
    ):
        """`scorable_ends`: the last scored frame of every possible clip; `first`, `length` [frames]:
        each frame's episode start and length (global frame indices)."""
        self.scorable_ends, self.clips, self.scored, self.tc = scorable_ends, clips, scored, tc
        self.episode_first = np.unique(first)
        self.episode_length = length[self.episode_first]
        self.ends = np.zeros(0, np.int64)
        self.fresh = np.zeros((0, clips), bool)
        self.angles_deg = np.zeros(clips)

    def deal(self, rng: np.random.Generator) -> int:
        """A new epoch's clips; returns its number of steps."""
        if self.tc.carry_state:
            ends, self.fresh = stream_clips(self.episode_first, self.episode_length, self.clips, self.scored, rng)
            self.ends = ends.reshape(-1)
        else:
            phase = int(rng.integers(self.scored))  # every frame is scored once an epoch
            self.ends = rng.permutation(self.scorable_ends[(self.scorable_ends + phase) % self.scored == 0])
        return len(self.ends) // self.clips

    def step(
        self, step: int, rng: np.random.Generator, rotate: bool
    ) -> tuple[np.ndarray, np.ndarray | None, np.ndarray | None]:
        """(clip ends [clips], rotations in degrees [clips] or None, fresh [clips] or None: where a
        carried state restarts; None when no state is carried)."""
        ends = self.ends[step * self.clips : (step + 1) * self.clips]
        deg = self.tc.rotate_deg
        if not self.tc.carry_state:
            return ends, rng.uniform(-deg, deg, len(ends)) if rotate else None, None
        fresh = self.fresh[step]
        self.angles_deg[fresh] = rng.uniform(-deg, deg, int(fresh.sum()))
        return ends, self.angles_deg.copy() if rotate else None, fresh


def range_axis_of(ds: Dataset) -> dict[str, float]:
    """The dataset's RD range axis as `DRPConfig` records it: the first bin's range and the spacing (m)."""
    range_m = np.asarray(ds.manifest.get("range_m") or [], np.float64)
    if len(range_m) < 2:
        return {}
    step = np.diff(range_m)
    if not np.allclose(step, step[0], rtol=1e-4):
        raise MmhriError(f"{ds.root}: the manifest's range_m is not evenly spaced")
    return {"range_first_m": float(range_m[0]), "range_step_m": float(step[0])}


def in_pose_frame(pose_m: torch.Tensor, root_m: torch.Tensor, cfg: DRPConfig) -> torch.Tensor:
    """Root-relative poses [..., J, 3] in the radar frame, with their roots [..., 3] -> the poses in
    the pose head's frame (`DRPConfig.pose_frame`)."""
    return to_radial(pose_m, root_m) if cfg.pose_frame == "radial" else pose_m


def pose_prior(joints_m: torch.Tensor, root_m: torch.Tensor, action: torch.Tensor, cfg: DRPConfig) -> torch.Tensor:
    """The pose prior (`DRPConfig.pose_prior`): per class, each coordinate's median over the frames
    of the root-relative pose [N, J, 3] in the pose head's frame -> [n_classes, J, 3]. A class without
    frames takes the median of all frames. The median is what the head's L1-like loss converges to."""
    pose = in_pose_frame(joints_m - root_m[:, None], root_m, cfg)
    everyone = pose.median(0).values
    return torch.stack(
        [pose[action == c].median(0).values if bool((action == c).any()) else everyone for c in range(cfg.n_classes)]
    )


PROTOTYPE_CHOICE_WEIGHT = 0.1  # the choice's cross-entropy against the pose's loss (~0.5-1 at 5-10 cm errors)
PROTOTYPE_FIT_FRAMES = 60_000  # k-means of the pose prototypes runs on at most this many frames (seeded draw)


def pose_prototypes(joints_m: torch.Tensor, root_m: torch.Tensor, cfg: DRPConfig, seed: int = 0) -> torch.Tensor:
    """The pose prototypes (`DRPConfig.pose_prototypes`): k-means (scipy's `kmeans2`, k-means++
    start, seeded) of the root-relative poses in the pose head's frame -> [K, J, 3]."""
    from scipy.cluster.vq import kmeans2

    pose = in_pose_frame(joints_m - root_m[:, None], root_m, cfg).flatten(1).double().numpy()
    rng = np.random.default_rng(seed)
    if len(pose) > PROTOTYPE_FIT_FRAMES:
        pose = pose[np.sort(rng.choice(len(pose), PROTOTYPE_FIT_FRAMES, replace=False))]
    if len(pose) < cfg.pose_prototypes:
        raise MmhriError(f"{cfg.pose_prototypes} pose prototypes need as many training frames (have {len(pose)})")
    centres, _ = kmeans2(pose, cfg.pose_prototypes, iter=30, minit="++", rng=rng)
    return torch.from_numpy(centres).float().reshape(cfg.pose_prototypes, cfg.n_joints, 3)


def nearest_prototype(pose_m: torch.Tensor, root_m: torch.Tensor, prototypes_m: torch.Tensor, cfg: DRPConfig):
    """Root-relative poses [..., J, 3] (radar frame) with their roots [..., 3] -> the index [...] of
    the prototype [K, J, 3] nearest in mean joint distance, in the pose head's frame."""
    pose = in_pose_frame(pose_m, root_m, cfg)
    return (pose[..., None, :, :] - prototypes_m).norm(dim=-1).mean(-1).argmin(-1)


def keeps_track(train_only: str | None) -> bool:
    """Whether a fine-tune keeps its init's learned root track: only one that trains the pose
    alone, which leaves every output the track reads (`root_track.frame_evidence`) as it was."""
    return train_only == "pose"


def init_overrides(ds: Dataset, overrides: dict | None, train_only: str | None = None) -> dict:
    """A warm start's model overrides as `load_checkpoint` takes them: an added RT range
    (`root_range`) with the dataset's range axis, which turns its bins into metres. A learned root
    track (`root_track`) is dropped unless the pose alone is trained (`keeps_track`): it was
    trained on the outputs of the network that training now changes (`mmhri train-track` trains
    one for the new checkpoint). A pose track (`pose_track`) is always dropped: it reads the pose
    training changes. The served decision's offsets (`calibrate`) are reset: they were fitted to the
    init's logits. Added pose prototypes replace the init's class prior (`pose_prior`)."""
    dropped = {
        **NO_POSE_TRACK,
        "active_offset": 0.0,
        "action_offsets": (),
        **({} if keeps_track(train_only) else {"root_track": False}),
    }
    overrides = {**dropped, **(overrides or {})}
    if overrides.get("pose_prototypes") and "pose_prior" not in overrides:
        overrides["pose_prior"] = False  # the prototypes replace a class prior the init has
    if not overrides.get("root_range"):
        return overrides
    return {**range_axis_of(ds), **overrides}


def model_config_for(ds: Dataset, method: str, split: str) -> DRPConfig:
    if method not in METHODS:
        raise MmhriError(f"unknown method {method!r} (known: {', '.join(METHODS)})")
    classes = ds.classes
    static = static_class(classes)
    range_bins = len(ds.manifest["range_m"]) if ds.manifest.get("range_m") else 0
    doppler = len(ds.manifest["velocity_mps"]) if ds.manifest.get("velocity_mps") else 0
    kw = dict(METHODS[method])
    if not range_bins:
        kw["use_rdt"] = False
    episodes = ds.episodes(split)
    if not episodes:
        raise MmhriError(f"{ds.root}: split {split} has no episodes")
    first = ds.load(episodes[0], ("joints_m", "points"))
    return DRPConfig(
        range_bins=max(range_bins, 1),
        doppler_bins=max(doppler // 2, 1),
        n_classes=len(classes),
        static_class=static,
        with_pose="joints_m" in first,
        max_points=min(256, 4 * first["points"].shape[1]),
        **range_axis_of(ds),
        **kw,
    )


def losses(
    out: dict,
    targets: dict,
    cfg: DRPConfig,
    position_weight: float,
    active_frames: float | None = None,
    pose_prototypes_m: torch.Tensor | None = None,
    class_weight: torch.Tensor | None = None,
) -> dict[str, torch.Tensor]:
    """`active_frames`: what the action loss (a mean over the active frames) divides by; by default
    this batch's count. Under DDP each process passes the whole batch's count over the process
    count, so the averaged gradients are those of the whole batch. `pose_prototypes_m` (a model
    with `pose_prototypes`): its prototypes, whose nearest to the true pose the choice learns.
    `class_weight` [B, T]: each frame's weight in the classification's losses (`frame_weights`;
    the means still divide by the frame counts, so a weight of 1 everywhere changes nothing)."""
    action = targets["action"]
    w = torch.ones(action.shape, device=action.device) if class_weight is None else class_weight
    parts = {}
    if cfg.static_class is not None:
        active = action != cfg.static_class
        bce = F.binary_cross_entropy_with_logits(out["active_logit"], active.float(), reduction="none")
        parts["active"] = (bce * w).mean()
        # over every frame, weighted by "active" (a batch share with none still reaches the head:
        # DDP needs every parameter in every step's graph)
        idx = torch.where(active, action - (action > cfg.static_class).long(), 0)  # index among non-static classes
        logits = out["action_logits"]
        per_frame = F.cross_entropy(logits.reshape(-1, logits.shape[-1]), idx.reshape(-1), reduction="none")
        per_frame = per_frame * (active * w).reshape(-1)
        parts["action"] = per_frame.sum() / (active_frames or max(int(active.sum()), 1))
    else:
        per_frame = F.cross_entropy(out["action_logits"].flatten(0, 1), action.flatten(), reduction="none")
        parts["action"] = (per_frame * w.flatten()).mean()
    if "root_m" in targets and cfg.with_pose:
        parts["root"] = position_weight * F.smooth_l1_loss(out["root_m"] * 10, targets["root_m"] * 10, beta=0.5)
        if "root_sigma_m" in out:  # σ learns the expected error (Laplace NLL, the error held fixed)
            e = (out["root_m"] - targets["root_m"]).norm(dim=-1).detach()
            parts["sigma"] = 0.1 * (e / out["root_sigma_m"] + out["root_sigma_m"].log()).mean()
        if "root_anchor" in out:  # the root's own attention lands on the person (frames with points)
            anchor, has = out["root_anchor"][..., :3], out["root_anchor"][..., 3]
            per_frame = F.smooth_l1_loss(anchor * 10, targets["root_m"] * 10, beta=0.5, reduction="none").mean(-1)
            parts["anchor"] = position_weight * (per_frame * has).sum() / has.sum().clamp(min=1.0)
        if "root_range_m" in out:  # the RT readout lands on the person's (slant) range
            slant_m = targets["root_m"].norm(dim=-1)
            parts["range"] = position_weight * F.smooth_l1_loss(out["root_range_m"] * 10, slant_m * 10, beta=0.5)
        parts["pose"] = position_weight * F.smooth_l1_loss(out["pose_m"] * 10, targets["pose_m"] * 10, beta=0.5)
        if "pose_choice_logits" in out and pose_prototypes_m is not None:
            logits = out["pose_choice_logits"]
            nearest = nearest_prototype(targets["pose_m"], targets["root_m"], pose_prototypes_m, cfg)
            parts["choice"] = PROTOTYPE_CHOICE_WEIGHT * F.cross_entropy(logits.flatten(0, -2), nearest.flatten())
    return parts


def rotate_about_z(inputs: dict, targets: dict, angle_rad: torch.Tensor) -> None:
    """Rotate point positions [B, T, N, 6] and root/pose targets by angle [B] about the radar's z
    axis, in place. Range and radial velocity do not change, so the RD views stay consistent."""
    c, s = torch.cos(angle_rad), torch.sin(angle_rad)

    def rot(v: torch.Tensor) -> torch.Tensor:  # v [B, ..., >=2]
        shape = (-1,) + (1,) * (v.ndim - 2)
        cc, ss = c.reshape(shape), s.reshape(shape)
        x, y = v[..., 0].clone(), v[..., 1].clone()
        v[..., 0], v[..., 1] = cc * x + ss * y, -ss * x + cc * y
        return v

    rot(inputs["points"])
    for k in ("root_m", "pose_m"):
        if k in targets:
            rot(targets[k])


def train(
    data_dir: str | Path,
    split: str,
    out_dir: str | Path,
    method: str = "drp-mssm",
    tc: TrainConfig = TrainConfig(),
    resume: bool = False,
    on_step: Callable[[int, int, dict], None] | None = None,
    val_split: str | None = None,
    init: str | Path | None = None,
    device: str = "auto",
    model_overrides: dict | None = None,
    on_load: Callable[[int, int], None] | None = None,
) -> Path:
    """Train `method` on `split` of a dataset into the checkpoint directory `out_dir`.

    `init`: start from the weights of that checkpoint (fine-tuning; its model config is kept but
    for `model_overrides`, model-config fields such as {"rdt_stream": "frames"}).
    `device`: 'auto' (CUDA when present), 'cpu' or 'cuda'. Under `torchrun` every process trains
    on its share of each batch (DDP, `mmhri.perception.distributed`); the first one writes the
    checkpoint and calls `on_step`.
    """
    if tc.keep_best and not val_split:
        raise MmhriError(f"--keep-best {tc.keep_best} chooses on a validation split: give --val-split")
    keep_freed_memory()  # a step's tensors reuse the heap instead of faulting pages in: ~9 % on the CPU
    where = place(device)
    try:
        return _train(
            data_dir, split, out_dir, method, tc, resume, on_step, val_split, init, where, model_overrides, on_load
        )
    finally:
        leave(where)


def train_resumable(
    data_dir: str | Path,
    split: str,
    out_dir: str | Path,
    method: str,
    tc: TrainConfig,
    on_step: Callable[[int, int, dict], None] | None = None,
    model_overrides: dict | None = None,
) -> int:
    """`train` into `out_dir`, continuing after its last finished epoch when it holds a checkpoint;
    nothing when all `tc.epochs` are done. Returns the epochs that were already done.
    `model_overrides` shape a model that starts here (a resumed one keeps its own config)."""
    config = Path(out_dir) / "config.json"
    done = json.loads(config.read_text()).get("train", {}).get("epochs_done", 0) if config.exists() else 0
    if not config.exists() or done < tc.epochs:
        resume = config.exists()
        train(
            data_dir, split, out_dir, method, tc, resume=resume, on_step=on_step,
            model_overrides=None if resume else model_overrides,
        )  # fmt: skip
    return done


BEST_DIR = "best"  # the checkpoint directory's copy of its best epoch on the validation split (`--keep-best`)


def best_epoch(history: list[dict], metric: str) -> dict:
    """The epoch of a training history (its records, with their validation metrics) best by
    `metric`: {"epoch", "metric", "value"}; the earliest of equals. One clear error where an
    epoch's validation did not give the metric."""
    lower = metric_direction(metric)
    values = []
    for r in history:
        val = r.get("val") or {}
        if metric not in val:
            raise MmhriError(
                f"--keep-best {metric}: epoch {r['epoch']}'s validation gave no {metric} "
                f"(it gave {', '.join(sorted(val)) or 'nothing: no --val-split'})"
            )
        values.append(float(val[metric]))
    score = np.nan_to_num(np.asarray(values), nan=np.inf if lower else -np.inf)
    i = int(np.argmin(score) if lower else np.argmax(score))
    return {"epoch": int(history[i]["epoch"]), "metric": metric, "value": values[i]}


def no_roots(ds: Dataset, split: str) -> MmhriError:
    """The refusal of place weights on a split without the person's root."""
    return MmhriError(f"{ds.root}: --place-balance weighs frames by where their person stands: {split} has no roots")


def check_weights_fit(ds: Dataset, split: str, tc: TrainConfig) -> None:
    """Refuse, before the split is loaded (minutes for a large one), loss weights the dataset cannot
    give: onset weights without a frame rate, place weights without the person's root (read off
    the split's first episode; a later episode without a pose is refused once loaded)."""
    if tc.onset_weight and not ds.frame_rate_hz:
        raise MmhriError(f"{ds.root}: --onset-weight needs the dataset's frame rate (its manifest has none)")
    if tc.place_balance and not has_roots(ds, ds.episodes(split)):
        raise no_roots(ds, split)


def _train(
    data_dir: str | Path,
    split: str,
    out_dir: str | Path,
    method: str,
    tc: TrainConfig,
    resume: bool,
    on_step: Callable[[int, int, dict], None] | None,
    val_split: str | None,
    init: str | Path | None,
    where: Placement,
    model_overrides: dict | None = None,
    on_load: Callable[[int, int], None] | None = None,
) -> Path:
    from torch.nn.parallel import DistributedDataParallel

    ds = Dataset(data_dir)
    check_weights_fit(ds, split, tc)
    out_dir = Path(out_dir)
    torch.manual_seed(tc.seed)
    rng = np.random.default_rng(tc.seed)
    lineage: list[dict] = []  # the checkpoints this one was fine-tuned from (`lineage_of`)
    track: dict | None = None  # the record of a learned root track the fine-tune keeps (`keeps_track`)
    if resume:
        model, meta = load_checkpoint(out_dir)
        model.train()
        cfg = model.cfg
        if not (out_dir / TRAIN_STATE).exists():  # e.g. a checkpoint `mmhri train-track` wrote, or a copy without it
            raise MmhriError(f"{out_dir}: no {TRAIN_STATE} to resume from; fine-tune it with --init instead")
        state = torch.load(out_dir / TRAIN_STATE, weights_only=True)  # tensors, numbers and strings only
        lineage, track = meta.get("lineage", []), meta.get("track")
        init = init or meta["train"].get("init")  # a resumed fine-tune keeps the name it started from
        start_epoch = meta["train"]["epochs_done"]
        if meta["train"].get("train_only") != tc.train_only:  # the optimiser holds that part's parameters

            def said(part: str | None) -> str:
                return f"--train-only {part}" if part else "the whole model"

            raise MmhriError(
                f"{out_dir}: trained {said(meta['train'].get('train_only'))}, resumed with "
                f"{said(tc.train_only)}; resume with the same"
            )
        history = meta["train"]["history"]
        rng.bit_generator.state = state["rng"]
        torch.set_rng_state(state["torch_rng"])
    elif init is not None:
        model, init_meta = load_checkpoint(
            init, warm_start=True, overrides=init_overrides(ds, model_overrides, tc.train_only)
        )
        check_frame_rate(init_meta, ds)  # fine-tuning on another frame rate would change what the windows mean
        model.train()
        cfg = model.cfg
        method = init_meta.get("method", method)
        start_epoch, history, state = 0, [], None
        lineage = lineage_of(init_meta, Path(init).name)
        track = init_meta.get("track") if model.track is not None else None  # kept as it was trained
    else:
        cfg = replace(model_config_for(ds, method, split), **(model_overrides or {}))
        model = DRPModel(cfg)
        start_epoch, history, state = 0, [], None
    data = SplitTensors.for_model(ds, split, cfg, on_load=on_load)
    if not resume and init is None and data.root is not None and not model.locating:
        head = model.root_head
        assert isinstance(head, torch.nn.Linear)  # the direct root head (a locating model has an MLP)
        with torch.no_grad():  # start the root head at the mean position of the training people
            head.bias.copy_(data.root.mean(0))
    if model.pose_prior_m is not None and not bool(model.pose_prior_m.any()):  # a new prior: from this data
        if data.joints is None or data.root is None:
            raise MmhriError(f"{ds.root}: split {split} has no poses to set the pose prior from")
        with torch.no_grad():
            model.pose_prior_m.copy_(pose_prior(data.joints, data.root, data.action, cfg))
    if model.pose_prototypes_m is not None and not bool(model.pose_prototypes_m.any()):  # new prototypes: this data's
        if data.joints is None or data.root is None:
            raise MmhriError(f"{ds.root}: split {split} has no poses to find the pose prototypes in")
        with torch.no_grad():
            model.pose_prototypes_m.copy_(pose_prototypes(data.joints, data.root, cfg, tc.seed))
    model.to(where.device)
    set_trainable(model, tc.train_only)  # before DDP, which registers the parameters that need gradients
    net = model
    if where.distributed:
        model = synchronise_batch_norms(model, where.cuda)
        # every parameter is in every step's loss, except the root/pose heads on data without poses
        net = DistributedDataParallel(
            model,
            device_ids=[where.device.index] if where.cuda else None,
            find_unused_parameters=data.root is None or not cfg.with_pose,
        )
    opt = torch.optim.AdamW([p for p in model.parameters() if p.requires_grad], lr=tc.lr, weight_decay=tc.weight_decay)
    if state is not None:
        opt.load_state_dict(state["optimizer"])
    scored = min(tc.scored_frames, tc.clip_len) if tc.scored_frames else tc.clip_len
    clips_per_batch = max(1, tc.batch_frames // scored)
    if clips_per_batch % where.world_size:
        raise MmhriError(
            f"{clips_per_batch} clips a batch (--batch / --scored) do not split evenly over "
            f"{where.world_size} processes"
        )
    mine = where.share(clips_per_batch)  # every process draws the whole batch (one rng) and trains on its share

    def active_frames(action: torch.Tensor) -> float | None:
        if not where.distributed or cfg.static_class is None:
            return None
        n = (action != cfg.static_class).sum().to(torch.float64).reshape(1)
        torch.distributed.all_reduce(n)
        return float(n) / where.world_size

    autocast = torch.autocast(where.device.type, dtype=torch.bfloat16, enabled=tc.amp if where.cuda else tc.cpu_bf16)

    def to_device(d: dict[str, torch.Tensor]) -> dict[str, torch.Tensor]:
        if not where.cuda:
            return d
        return {k: v.pin_memory().to(where.device, non_blocking=True) for k, v in d.items()}

    schedule = ClipSchedule(
        data.clip_starts(scored) + scored - 1, data.first.numpy(), data.length.numpy(), clips_per_batch, scored, tc
    )
    onset_frames = round(tc.onset_s * (ds.frame_rate_hz or 0.0))
    if tc.place_balance and data.root is None:  # the first episode has a root, a later one no pose
        raise no_roots(ds, split)
    place = place_weights(data.root, tc.place_balance) if tc.place_balance and data.root is not None else None
    for epoch in range(start_epoch, tc.epochs):
        set_trainable(model, tc.train_only)
        if where.distributed:  # each process its own dropout masks (its share of the batch), resumable
            torch.manual_seed(int(np.random.SeedSequence([tc.seed, epoch, where.rank]).generate_state(1)[0]))
        rotate = tc.rotate_deg > 0 and cfg.use_points
        n_steps = schedule.deal(rng)
        if tc.max_steps_per_epoch:
            n_steps = min(n_steps, tc.max_steps_per_epoch)
        run: dict[str, float] = {}
        t0 = time.perf_counter()
        h_carry = None  # the memory's state at the end of the last step (`carry_state`)
        for step in range(n_steps):
            ends, angles, fresh = schedule.step(step, rng, rotate)
            h0 = None
            if fresh is not None and h_carry is not None:
                h0 = h_carry.masked_fill(torch.from_numpy(fresh[mine])[:, None], 0.0).to(where.device)
            e = torch.as_tensor(ends)[mine]
            frames = torch.maximum(
                e[:, None] - tc.clip_len + 1 + torch.arange(tc.clip_len), data.first[e][:, None]
            )  # burn-in stops at the episode start
            inputs, targets = data.batch(frames, scored=scored)
            if angles is not None:
                rotate_about_z(inputs, targets, torch.as_tensor(np.radians(angles[mine]), dtype=torch.float32))
            inputs, targets = to_device(inputs), to_device(targets)
            if tc.cosine:
                done = (epoch + step / max(n_steps, 1)) / tc.epochs
                for g in opt.param_groups:
                    g["lr"] = float(
                        tc.lr * (0.05 + 0.95 * 0.5 * (1 + np.cos(np.pi * done)))
                    )  # a Python float: the train state loads weights-only
            with autocast:
                out = net(inputs, h0=h0, head_frames=scored)
            if tc.carry_state and "h" in out:
                h_carry = out["h"].detach().float().cpu()
            out = {k: v.float() if torch.is_tensor(v) else v for k, v in out.items()}  # the losses in float32
            parts = losses(
                out,
                targets,
                cfg,
                tc.position_weight,
                active_frames(targets["action"]),
                model.pose_prototypes_m,
                class_weights(
                    targets["since_change"],
                    tc.onset_weight,
                    onset_frames,
                    None if place is None else place[frames[:, -scored:]].to(where.device),
                ),
            )
            loss = torch.stack(list(parts.values())).sum()
            opt.zero_grad(set_to_none=True)
            loss.backward()
            torch.nn.utils.clip_grad_norm_([p for p in model.parameters() if p.requires_grad], 5.0)
            opt.step()
            for k, v in parts.items():
                run[k] = 0.9 * run.get(k, float(v.detach())) + 0.1 * float(v.detach())
            if on_step and where.is_main:
                on_step(epoch, step, {**run, "n_steps": n_steps})
        record = {
            "epoch": epoch + 1,
            "steps": n_steps,
            "seconds": round(time.perf_counter() - t0, 1),
            "frames_per_s": round(n_steps * clips_per_batch * scored / max(time.perf_counter() - t0, 1e-9), 1),
            "processes": where.world_size,
            "device": where.device.type,
            **{k: round(v, 4) for k, v in run.items()},
        }
        if val_split and where.is_main:
            import copy

            from mmhri.perception.evaluate import evaluate_model

            record["val"] = evaluate_model(copy.deepcopy(model).cpu(), ds, val_split)
        history.append(record)
        if not where.is_main:
            where.barrier()  # the first process writes the checkpoint
            continue
        best = best_epoch(history, tc.keep_best) if tc.keep_best else None
        # no absolute path of this machine: the dataset and the init checkpoint by name only
        meta = {
            "classes": ds.classes,
            "joints": ds.manifest.get("joints", []),
            "method": method if not resume else meta["method"],
            "dataset": ds.root.name,
            "split": split,
            "input": input_spec(ds.manifest, cfg),
            "train": {
                **asdict(tc),
                "epochs_done": epoch + 1,
                "history": history,
                **({"init": Path(init).name} if init is not None else {}),
                **({"best": best} if best else {}),
            },
            **({"track": track} if track else {}),
            **({"lineage": lineage} if lineage else {}),
        }
        save_checkpoint(out_dir, model, meta)
        if best is not None and best["epoch"] == epoch + 1:  # this epoch leads: its copy, not resumable
            save_checkpoint(out_dir / BEST_DIR, model, meta)
        torch.save(
            {"optimizer": opt.state_dict(), "rng": rng.bit_generator.state, "torch_rng": torch.get_rng_state()},
            out_dir / TRAIN_STATE,
        )
        where.barrier()
    return out_dir
