"""Training the learned root track (`root_track`) on a trained network's frozen outputs.

The network runs once over whole episodes of the training split (as `mmhri evaluate` runs it: the
memory carried through each episode); its per-frame roots and evidence (`frame_evidence`) are
kept, and the track is trained on them with backpropagation through every frame of each episode
(10–20 s of memory), `batch_episodes` episodes a batch. Loss per frame: the track's root error (m)
plus `sigma_weight` × the Laplace negative log-likelihood of that error under the track's σ (so σ
is the error's expected size). The epoch with the smallest root error on `val_split` is kept.
The network's outputs are cached beside the checkpoint (`INPUTS`), keyed by its weights and the
episodes, so a second run (another seed, more epochs) starts training at once.

The pose track (`pose_track`, `train_track(..., pose=True)`) is trained the same way after the root
track, on the frozen outputs of the network and its root track (the network's pose and the class
probabilities, what it reads of the points around the served root: `pose_track.points_seen`, the
true pose, both poses in the served root's radial frame: `pose_track_inputs`), on the MPJPE,
cached in `POSE_INPUTS`.
"""

from __future__ import annotations

import hashlib
import json
import time
from collections.abc import Callable
from dataclasses import asdict, dataclass, replace
from pathlib import Path

import numpy as np
import torch

from mmhri.data.format import Dataset
from mmhri.errors import MmhriError, check_fields
from mmhri.perception.checkpoint import (
    CONFIG,
    check_dsp_options,
    check_frame_rate,
    load_checkpoint,
    save_checkpoint,
)
from mmhri.perception.drp import NO_POSE_TRACK, DRPModel
from mmhri.perception.evaluate import predict_split
from mmhri.perception.person_frame import to_radial
from mmhri.perception.pose_track import PointsSeen, PoseTrack
from mmhri.perception.root_track import RootTrack

INPUTS = "track_inputs.npz"  # the network's cached per-frame outputs, in the output directory
POSE_INPUTS = "pose_track_inputs.npz"  # the same for the pose track


@dataclass(frozen=True)
class TrackTrainConfig:
    epochs: int = 60
    batch_episodes: int = 16
    lr: float = 3e-3
    hidden: int = 16
    points: int = 0  # a pose track's embedding of the near points (`DRPConfig.pose_track_points`; 0: cues only)
    sigma_weight: float = 0.1
    seed: int = 0

    def __post_init__(self) -> None:
        check_fields(
            self,
            {
                "epochs": self.epochs >= 1,
                "batch_episodes": self.batch_episodes >= 1,
                "lr": self.lr > 0,
                "hidden": self.hidden >= 1,
                "points": self.points >= 0,
                "sigma_weight": self.sigma_weight >= 0,
            },
        )


Episode = tuple[np.ndarray, ...]  # per-frame arrays of one episode: for the root track network roots [T, 3],
# evidence [T, E], true roots [T, 3]


def network_outputs(
    model: DRPModel, ds: Dataset, split: str, on_episode: Callable[[], None] | None = None
) -> list[Episode]:
    """The network's per-frame roots and evidence over each episode of `split`, with the true roots."""
    p = predict_split(model, ds, split, on_episode=on_episode)
    if "root_true" not in p or "evidence" not in p:
        raise MmhriError(f"{ds.root}: split {split} has no root labels, or the model no root σ (needs locate)")
    cuts = np.flatnonzero(np.diff(p["episode"])) + 1
    return list(
        zip(
            np.split(p["root_net"], cuts),
            np.split(p["evidence"], cuts),
            np.split(p["root_true"], cuts),
            strict=True,
        )
    )


def padded(episodes: list[Episode]) -> tuple[torch.Tensor, ...]:
    """Episodes of any length, each a tuple of per-frame arrays [T, ...] (e.g. roots [T, 3],
    evidence [T, E], truths [T, 3]) -> each array batched [B, T, ...] (float32; boolean arrays
    stay boolean), then the mask [B, T] (padding repeats each episode's last frame, masked out of
    the loss)."""
    t = max(len(e[0]) for e in episodes)

    def pad(a: np.ndarray) -> np.ndarray:
        return np.concatenate([a, np.repeat(a[-1:], t - len(a), axis=0)])

    stacked = (torch.from_numpy(np.stack([pad(e[i]) for e in episodes])) for i in range(len(episodes[0])))
    arrays = tuple(a if a.dtype == torch.bool else a.float() for a in stacked)
    mask = torch.from_numpy(np.stack([np.arange(t) < len(e[0]) for e in episodes]))
    return (*arrays, mask)


def track_loss(est: torch.Tensor, sigma: torch.Tensor, true: torch.Tensor, mask: torch.Tensor, sigma_weight: float):
    err = (est - true).norm(dim=-1)
    return (err + sigma_weight * (err / sigma + sigma.log()))[mask].mean()


@torch.no_grad()
def track_error_m(track: RootTrack, episodes: list[Episode]) -> float:
    """The track's mean root error (m) over every frame of the episodes."""
    root, ev, true, mask = padded(episodes)
    est, _, _ = track(root, ev)
    return float((est - true).norm(dim=-1)[mask].mean())


def fit_track(
    track: RootTrack,
    train: list[Episode],
    val: list[Episode],
    tc: TrackTrainConfig,
    on_epoch: Callable[[dict], None] | None = None,
) -> list[dict]:
    """Trains `track` in place; it ends with the weights of the epoch best on `val`. Returns the history."""

    def loss(batch: tuple[torch.Tensor, ...]) -> torch.Tensor:
        root, ev, true, mask = batch
        est, sigma, _ = track(root, ev)
        return track_loss(est, sigma, true, mask, tc.sigma_weight)

    return _fit(track, train, lambda: 100 * track_error_m(track, val), "val_TE_cm", loss, tc, on_epoch)


def _fit(
    module: torch.nn.Module,
    train: list,
    val_cm: Callable[[], float],
    val_name: str,
    loss_of: Callable[[tuple[torch.Tensor, ...]], torch.Tensor],
    tc: TrackTrainConfig,
    on_epoch: Callable[[dict], None] | None,
) -> list[dict]:
    """The tracks' training loop: Adam over batches of whole episodes (`padded`), the epoch with
    the smallest validation error (cm, `val_cm`) kept in `module`. Returns the history."""
    torch.manual_seed(tc.seed)
    rng = np.random.default_rng(tc.seed)
    opt = torch.optim.Adam(module.parameters(), lr=tc.lr)
    best, best_state, history = float("inf"), None, []
    for epoch in range(tc.epochs):
        t0, losses = time.perf_counter(), []
        module.train()
        order = rng.permutation(len(train))
        for lo in range(0, len(order), tc.batch_episodes):
            loss = loss_of(padded([train[i] for i in order[lo : lo + tc.batch_episodes]]))
            opt.zero_grad()
            loss.backward()
            torch.nn.utils.clip_grad_norm_(module.parameters(), 1.0)
            opt.step()
            losses.append(loss.item())
        module.eval()
        err_cm = val_cm()
        row = {"epoch": epoch + 1, "loss": float(np.mean(losses)), val_name: round(err_cm, 2)}
        row["seconds"] = round(time.perf_counter() - t0, 1)
        history.append(row)
        if not np.isfinite(err_cm):
            raise MmhriError(f"the track diverged at epoch {epoch + 1} (non-finite error): try a smaller --lr")
        if err_cm < best:
            best, best_state = err_cm, {k: v.clone() for k, v in module.state_dict().items()}
        if on_epoch:
            on_epoch(row)
    assert best_state is not None  # at least one epoch
    module.load_state_dict(best_state)
    return history


def _cached_outputs(
    path: Path, key: str, names: tuple[str, ...], compute: Callable[[], dict[str, list[Episode]]]
) -> dict[str, list[Episode]]:
    """The per-episode arrays (`names`, in order) of each split, from the cache file at `path` when
    its key matches, else computed and cached."""
    if path.exists():
        with np.load(path) as f:
            if str(f["key"]) == key:
                return {
                    split: [tuple(f[f"{split}/{i}/{k}"] for k in names) for i in range(int(n))]
                    for split, n in zip(f["splits"], f["counts"], strict=True)
                }
    outputs = compute()
    counts = np.array([len(v) for v in outputs.values()])
    arrays = {"key": np.array(key), "splits": np.array(list(outputs)), "counts": counts}
    for split, eps in outputs.items():
        for i, episode in enumerate(eps):
            arrays.update({f"{split}/{i}/{k}": a for k, a in zip(names, episode, strict=True)})
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(path.name + ".tmp.npz")
    np.savez(tmp, **arrays)  # pyright: ignore[reportArgumentType]  # array names, not savez's options
    tmp.replace(path)
    return outputs


def _outputs_key(network: DRPModel, ds: Dataset, split: str, val_split: str) -> str:
    """What cached outputs depend on: the weights of the network that makes them (a track being
    retrained is not part of it: another seed finds its cache), the dataset and the episodes."""
    digest = hashlib.sha256()
    for name, tensor in sorted(network.state_dict().items()):
        digest.update(name.encode())
        digest.update(tensor.detach().contiguous().numpy().tobytes())
    return (
        f"{digest.hexdigest()[:16]} {ds.root.resolve().name} {split} {val_split} "
        + hashlib.sha256(" ".join(ds.episodes(split) + ds.episodes(val_split)).encode()).hexdigest()[:16]
    )


def _with_track(network: DRPModel, meta: dict, fields: dict, prefix: str) -> tuple[DRPModel, dict]:
    """A model of the network's config with `fields` changed, holding the network's weights (the
    new module, under `prefix`, fresh), and the metadata the checkpoint keeps of the network."""
    model = DRPModel(replace(network.cfg, **fields))
    missing, unexpected = model.load_state_dict(network.state_dict(), strict=False)  # the network's weights
    assert not unexpected and all(k.startswith(prefix) for k in missing), (missing, unexpected)
    return model, {k: v for k, v in meta.items() if k not in ("model", "warm_start_fresh")}  # the config: its own


# a pose track's episode (`Episode` arrays): the network's poses [T, J, 3], the class
# probabilities [T, C], what it reads of the points (`pose_track.PointsSeen`: the cues [T, Q], the
# near returns [T, K, 6], float16, and their mask [T, K]) and the true poses [T, J, 3], the poses in
# the served root's radial frame
POSE_NAMES = ("pose", "p_class", "cues", "near", "near_mask", "true")


def pose_track_inputs(
    model: DRPModel, ds: Dataset, split: str, on_episode: Callable[[], None] | None = None
) -> list[Episode]:
    """What a pose track reads and learns over each episode of `split`, from `model` (with its
    root track, without a pose track): in the order of `POSE_NAMES`."""
    p = predict_split(model, ds, split, on_episode=on_episode)
    if "pose_true" not in p or "pose_cues" not in p:
        raise MmhriError(f"{ds.root}: split {split} has no pose labels, or the model no root track")
    root = torch.from_numpy(p["root_pred"])  # the served roots: the frame the pose is served in
    pose, true = (to_radial(torch.from_numpy(p[k]), root).numpy() for k in ("pose_pred", "pose_true"))
    # the class probabilities a pose track reads are the network's own, before the served decision's offsets
    cuts = np.flatnonzero(np.diff(p["episode"])) + 1
    seen = (p["pose_cues"], p["pose_near"], p["pose_near_mask"])
    return list(zip(*(np.split(a, cuts) for a in (pose, p["p_class_net"], *seen, true)), strict=True))


def _pose_mpjpe_m(track: PoseTrack, batch: tuple[torch.Tensor, ...]) -> torch.Tensor:
    """The served poses' MPJPE (m) over the unmasked frames of a batch (`padded` pose episodes)."""
    pose, p_class, cues, near, near_mask, true, mask = batch
    served, _ = track(pose, p_class, PointsSeen(cues, near, near_mask))
    return (served - true).norm(dim=-1).mean(-1)[mask].mean()


@torch.no_grad()
def pose_error_m(track: PoseTrack, episodes: list[Episode]) -> float:
    """The pose track's MPJPE (m) over every frame of the episodes."""
    return float(_pose_mpjpe_m(track, padded(episodes)))


def fit_pose_track(
    track: PoseTrack, train: list[Episode], val: list[Episode], tc: TrackTrainConfig, on_epoch=None
) -> list[dict]:
    """Trains the pose track in place on MPJPE over whole episodes; the epoch best on `val` kept."""
    val_cm = lambda: 100 * pose_error_m(track, val)  # noqa: E731
    return _fit(track, train, val_cm, "val_MPJPE_cm", lambda b: _pose_mpjpe_m(track, b), tc, on_epoch)


def check_pose_track_init(network: DRPModel, checkpoint: Path) -> None:
    """A pose track reads the network's pose and the served root of its root track: refuse a
    checkpoint without either, in one line."""
    if network.track is None or network.pose_head is None:
        raise MmhriError(f"{checkpoint}: a pose track needs a model with a pose and a root track (mmhri train-track)")


def train_track(
    checkpoint: str | Path,
    data_dir: str | Path,
    split: str,
    val_split: str,
    out_dir: str | Path,
    tc: TrackTrainConfig,
    on_episode: Callable[[str], None] | None = None,
    on_epoch: Callable[[dict], None] | None = None,
    pose: bool = False,
) -> Path:
    """`checkpoint`'s network with a root track trained on its outputs over `split` (chosen on
    `val_split`), written to `out_dir` as a checkpoint: the same weights, the track added (a pose
    track the checkpoint has is dropped: it was trained on the served roots of its old track).
    With `pose`: a pose track instead, for a checkpoint with its root track, which it keeps."""
    ds = Dataset(data_dir)
    checkpoint, out_dir = Path(checkpoint), Path(out_dir)
    record = "pose_track" if pose else "track"  # the checkpoint's record of the track
    if (out_dir / CONFIG).exists() and record not in json.loads((out_dir / CONFIG).read_text()):
        raise MmhriError(f"{out_dir}: holds a checkpoint without a {record.replace('_', ' ')}; write to another -o")
    # the network alone (a track of the kind trained is neither run while its outputs are gathered nor kept)
    dropped = NO_POSE_TRACK if pose else {**NO_POSE_TRACK, "root_track": False}
    network, meta = load_checkpoint(checkpoint, warm_start=True, overrides=dropped)
    check_frame_rate(meta, ds)
    check_dsp_options(meta, ds)
    for s in (split, val_split):
        if not ds.episodes(s):
            raise MmhriError(f"{ds.root}: split {s} has no episodes")
    if pose:
        check_pose_track_init(network, checkpoint)
    if not pose and not network.locating:
        raise MmhriError(f"{checkpoint}: the model has no root σ to track (locate=False)")
    gather = pose_track_inputs if pose else network_outputs

    def compute() -> dict[str, list[Episode]]:
        def told(s: str) -> Callable[[], None] | None:
            tell = on_episode
            return None if tell is None else lambda: tell(s)

        return {s: gather(network, ds, s, told(s)) for s in (split, val_split)}

    names = POSE_NAMES if pose else ("root", "evidence", "true")
    key = f"{_outputs_key(network, ds, split, val_split)} {','.join(names)}"  # an older cache's arrays: not these
    outputs = _cached_outputs(out_dir / (POSE_INPUTS if pose else INPUTS), key, names, compute)
    torch.manual_seed(tc.seed)  # the new track's first weights
    if pose:
        fields = {"pose_track": True, "pose_track_hidden": tc.hidden, "pose_track_points": tc.points}
        model, meta = _with_track(network, meta, fields, "pose_track.")
        assert model.pose_track is not None  # pose_track above
        history = fit_pose_track(model.pose_track, outputs[split], outputs[val_split], tc, on_epoch)
    else:
        model, meta = _with_track(network, meta, {"root_track": True, "track_hidden": tc.hidden}, "track.")
        assert model.track is not None  # root_track above
        history = fit_track(model.track, outputs[split], outputs[val_split], tc, on_epoch)
    meta[record] = {**asdict(tc), "split": split, "val_split": val_split, "init": checkpoint.name, "history": history}
    save_checkpoint(out_dir, model, meta)
    return out_dir
