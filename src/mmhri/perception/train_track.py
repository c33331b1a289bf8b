"""Training the learned root track (`root_track`) on a trained network's frozen outputs.

The network runs once over whole episodes of the training split (as `mmhri evaluate` runs it: the
memory carried through each episode); its per-frame roots and evidence (`frame_evidence`) are
kept, and the track is trained on them with backpropagation through every frame of each episode
(10–20 s of memory), `batch_episodes` episodes a batch. Loss per frame: the track's root error (m)
plus `sigma_weight` × the Laplace negative log-likelihood of that error under the track's σ (so σ
is the error's expected size). The epoch with the smallest root error on `val_split` is kept.
The network's outputs are cached beside the checkpoint (`INPUTS`), keyed by its weights and the
episodes, so a second run (another seed, more epochs) starts training at once.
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
    WEIGHTS,
    check_dsp_options,
    check_frame_rate,
    load_checkpoint,
    save_checkpoint,
)
from mmhri.perception.drp import DRPModel
from mmhri.perception.evaluate import predict_split
from mmhri.perception.root_track import RootTrack

INPUTS = "track_inputs.npz"  # the network's cached per-frame outputs, in the output directory


@dataclass(frozen=True)
class TrackTrainConfig:
    epochs: int = 60
    batch_episodes: int = 16
    lr: float = 3e-3
    hidden: int = 16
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
                "sigma_weight": self.sigma_weight >= 0,
            },
        )


Episode = tuple[np.ndarray, np.ndarray, np.ndarray]  # network roots [T, 3], evidence [T, E], true roots [T, 3]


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


def padded(episodes: list[Episode]) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor, torch.Tensor]:
    """Episodes of any length -> roots [B, T, 3], evidence [B, T, E], truths [B, T, 3], mask [B, T]
    (padding repeats each episode's last frame, masked out of the loss)."""
    t = max(len(r) for r, _, _ in episodes)

    def pad(a: np.ndarray) -> np.ndarray:
        return np.concatenate([a, np.repeat(a[-1:], t - len(a), axis=0)])

    root, ev, true = (torch.from_numpy(np.stack([pad(e[i]) for e in episodes])).float() for i in range(3))
    mask = torch.from_numpy(np.stack([np.arange(t) < len(r) for r, _, _ in episodes]))
    return root, ev, true, mask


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
    torch.manual_seed(tc.seed)
    rng = np.random.default_rng(tc.seed)
    opt = torch.optim.Adam(track.parameters(), lr=tc.lr)
    best, best_state, history = float("inf"), None, []
    for epoch in range(tc.epochs):
        t0, losses = time.perf_counter(), []
        track.train()
        order = rng.permutation(len(train))
        for lo in range(0, len(order), tc.batch_episodes):
            root, ev, true, mask = padded([train[i] for i in order[lo : lo + tc.batch_episodes]])
            est, sigma, _ = track(root, ev)
            loss = track_loss(est, sigma, true, mask, tc.sigma_weight)
            opt.zero_grad()
            loss.backward()
            torch.nn.utils.clip_grad_norm_(track.parameters(), 1.0)
            opt.step()
            losses.append(loss.item())
        track.eval()
        val_cm = 100 * track_error_m(track, val)
        row = {"epoch": epoch + 1, "loss": float(np.mean(losses)), "val_TE_cm": round(val_cm, 2)}
        row["seconds"] = round(time.perf_counter() - t0, 1)
        history.append(row)
        if not np.isfinite(val_cm):
            raise MmhriError(f"the track diverged at epoch {epoch + 1} (non-finite root error): try a smaller --lr")
        if val_cm < best:
            best, best_state = val_cm, {k: v.clone() for k, v in track.state_dict().items()}
        if on_epoch:
            on_epoch(row)
    assert best_state is not None  # at least one epoch
    track.load_state_dict(best_state)
    return history


def _cached_outputs(
    out_dir: Path, key: str, compute: Callable[[], dict[str, list[Episode]]]
) -> dict[str, list[Episode]]:
    path = out_dir / INPUTS
    if path.exists():
        with np.load(path) as f:
            if str(f["key"]) == key:
                return {
                    split: [tuple(f[f"{split}/{i}/{k}"] for k in ("root", "evidence", "true")) for i in range(int(n))]
                    for split, n in zip(f["splits"], f["counts"], strict=True)
                }  # type: ignore[misc]  # three arrays each
    outputs = compute()
    counts = np.array([len(v) for v in outputs.values()])
    arrays = {"key": np.array(key), "splits": np.array(list(outputs)), "counts": counts}
    for split, eps in outputs.items():
        for i, (root, ev, true) in enumerate(eps):
            arrays.update({f"{split}/{i}/root": root, f"{split}/{i}/evidence": ev, f"{split}/{i}/true": true})
    out_dir.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(path.name + ".tmp.npz")
    np.savez(tmp, **arrays)  # pyright: ignore[reportArgumentType]  # array names, not savez's options
    tmp.replace(path)
    return outputs


def train_track(
    checkpoint: str | Path,
    data_dir: str | Path,
    split: str,
    val_split: str,
    out_dir: str | Path,
    tc: TrackTrainConfig,
    on_episode: Callable[[str], None] | None = None,
    on_epoch: Callable[[dict], None] | None = None,
) -> Path:
    """`checkpoint`'s network with a root track trained on its outputs over `split` (chosen on
    `val_split`), written to `out_dir` as a checkpoint: the same weights, the track added."""
    ds = Dataset(data_dir)
    checkpoint, out_dir = Path(checkpoint), Path(out_dir)
    if (out_dir / CONFIG).exists() and "track" not in json.loads((out_dir / CONFIG).read_text()):
        raise MmhriError(f"{out_dir}: holds a checkpoint without a track (mmhri train's); write to another -o")
    # the network alone (a track the checkpoint may have is neither run while its outputs are gathered nor kept)
    network, meta = load_checkpoint(checkpoint, warm_start=True, overrides={"root_track": False})
    check_frame_rate(meta, ds)
    check_dsp_options(meta, ds)
    if not network.locating:
        raise MmhriError(f"{checkpoint}: the model has no root σ to track (locate=False)")
    for s in (split, val_split):
        if not ds.episodes(s):
            raise MmhriError(f"{ds.root}: split {s} has no episodes")
    weights = hashlib.sha256((checkpoint / WEIGHTS).read_bytes()).hexdigest()[:16]
    key = (
        f"{weights} {ds.root.resolve().name} {split} {val_split} "
        + hashlib.sha256(" ".join(ds.episodes(split) + ds.episodes(val_split)).encode()).hexdigest()[:16]
    )

    def compute() -> dict[str, list[Episode]]:
        def told(s: str) -> Callable[[], None] | None:
            tell = on_episode
            return None if tell is None else lambda: tell(s)

        return {s: network_outputs(network, ds, s, on_episode=told(s)) for s in (split, val_split)}

    outputs = _cached_outputs(out_dir, key, compute)
    torch.manual_seed(tc.seed)  # the new track's first weights
    model = DRPModel(replace(network.cfg, root_track=True, track_hidden=tc.hidden))
    missing, unexpected = model.load_state_dict(network.state_dict(), strict=False)  # the network's weights
    assert not unexpected and all(k.startswith("track.") for k in missing), (missing, unexpected)
    assert model.track is not None  # root_track above
    history = fit_track(model.track, outputs[split], outputs[val_split], tc, on_epoch)
    meta = {k: v for k, v in meta.items() if k not in ("model", "warm_start_fresh")}  # the model's config: its own
    meta["track"] = {**asdict(tc), "split": split, "val_split": val_split, "init": checkpoint.name, "history": history}
    save_checkpoint(out_dir, model, meta)
    return out_dir
