"""Training the learned policy (`mmhri policy train`): behaviour cloning of action chunks.

A sample is what the policy sees and what it should answer: the three cameras (pooled, uint8),
the joint state, the instruction text, and a chunk of `horizon` absolute joint targets.
- From a LeRobot demonstration dataset (`mmhri demos record`): the chunk at frame i is the
  actions of frames i .. i + H − 1 of its episode, padded with the episode's last action (the
  robot holds), as ACT and LeRobot's action chunks are read.
- From DAgger rounds (`mmhri.robot.dagger`): the expert's own chunk at a state the learned policy
  reached — the states a cloned policy drifts into are labelled too, which plain cloning never sees.

The loss is the squared error of the joints' normalised offsets (ACT's L1 was tried first: on a toy task
where an image position sets the target (`tests/policy/test_learned.py`) L1 learnt the prompt but
not the position in 300 steps (correlation 0.24), the squared error did (0.997) — the L1 gradient
does not grow with the error, and most of a chunk's 280 numbers are near-constant) plus the
cross-entropy of each gripper's open / closed command. Training is
resumable per epoch (`train_state.pt` beside the checkpoint), seeded, and reports the loss on
held-out episodes.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import torch
from torch.nn import functional as F

from mmhri.errors import MmhriError
from mmhri.policy.learned import (
    IMAGE_POOL,
    LearnedPolicyConfig,
    Normaliser,
    VisuomotorPolicyNet,
    pool_images,
    save_policy,
    text_batch,
)
from mmhri.policy.protocol import ACTION_DIM, ACTION_HORIZON, IMAGE_KEYS

TRAIN_STATE = "train_state.pt"
SHIFT_PX = 2  # random image shifts while training (pooled pixels), as DrQ / robomimic augment


@dataclass
class Samples:
    images: np.ndarray  # uint8 [N, camera, 3, S, S]
    state: np.ndarray  # float32 [N, 14]
    prompt_index: np.ndarray  # int64 [N] into `prompts`
    prompts: list[str]
    chunk: np.ndarray  # float32 [N, H, 14] absolute joint targets
    episode: np.ndarray  # int64 [N]: which episode (held-out validation splits by it)

    def __len__(self) -> int:
        return len(self.state)

    def take(self, rows: np.ndarray) -> Samples:
        s = self
        return Samples(s.images[rows], s.state[rows], s.prompt_index[rows], s.prompts, s.chunk[rows], s.episode[rows])

    @classmethod
    def concat(cls, parts: Sequence[Samples]) -> Samples:
        prompts: list[str] = []
        index, offset = [], 0
        for p in parts:
            for t in p.prompts:
                if t not in prompts:
                    prompts.append(t)
            index.append(np.array([prompts.index(t) for t in p.prompts], np.int64)[p.prompt_index])
        episodes = []
        for p in parts:
            episodes.append(p.episode + offset)
            offset += int(p.episode.max(initial=-1)) + 1
        return cls(
            np.concatenate([p.images for p in parts]),
            np.concatenate([p.state for p in parts]),
            np.concatenate(index),
            prompts,
            np.concatenate([p.chunk for p in parts]),
            np.concatenate(episodes),
        )

    def save(self, path: str | Path) -> None:
        np.savez(
            path,
            images=self.images,
            state=self.state,
            prompt_index=self.prompt_index,
            prompts=np.array(self.prompts),
            chunk=self.chunk,
            episode=self.episode,
        )

    @classmethod
    def load(cls, path: str | Path) -> Samples:
        with np.load(path) as z:
            return cls(
                z["images"], z["state"], z["prompt_index"], [str(t) for t in z["prompts"]], z["chunk"], z["episode"]
            )


def chunks_of_episode(actions: np.ndarray, horizon: int) -> np.ndarray:
    """Actions [T, 14] of one episode -> chunks [T, H, 14]: frame i's next H actions, the last repeated."""
    idx = np.minimum(np.arange(len(actions))[:, None] + np.arange(horizon)[None], len(actions) - 1)
    return actions[idx]


def demo_samples(
    root: str | Path,
    horizon: int = ACTION_HORIZON,
    pool: int = IMAGE_POOL,
    stride: int = 1,
    on_camera: Callable[[str], None] | None = None,
) -> Samples:
    """Every `stride`-th frame of each episode of a LeRobot demonstration dataset (`mmhri demos
    record` layout) as samples (the chunks are cut from every frame's action)."""
    from mmhri.data.lerobot import LeRobotReader

    try:
        reader = LeRobotReader(root)
    except FileNotFoundError as e:
        raise MmhriError(f"{root}: not a LeRobot dataset ({e.filename} missing)") from None
    need = ["observation.state", "action", "episode_index", "task_index"]
    missing = [k for k in need if k not in reader.data.columns] + [
        f"observation.images.{k}" for k in IMAGE_KEYS if f"observation.images.{k}" not in reader.info["features"]
    ]
    if missing:
        raise MmhriError(f"{root}: no {', '.join(missing)} (a policy learns from cameras, state and action)")
    state = np.stack(list(reader.data["observation.state"])).astype(np.float32)
    action = np.stack(list(reader.data["action"])).astype(np.float32)
    if state.shape[1:] != (ACTION_DIM,) or action.shape[1:] != (ACTION_DIM,):
        raise MmhriError(f"{root}: state and action must be [{ACTION_DIM}] a frame")
    episode = reader.data["episode_index"].to_numpy().astype(np.int64)
    chunk = np.empty((len(action), horizon, ACTION_DIM), np.float32)
    for e in np.unique(episode):
        rows = np.flatnonzero(episode == e)
        chunk[rows] = chunks_of_episode(action[rows], horizon)
    keep = reader.data["frame_index"].to_numpy() % stride == 0
    cams = []
    for k in IMAGE_KEYS:
        frames, n = [], 0
        for img in reader.iter_video(f"observation.images.{k}"):
            if n < len(keep) and keep[n]:
                frames.append(pool_images(img.transpose(2, 0, 1), pool))
            n += 1
        if n != len(keep):
            raise MmhriError(f"{root}: camera {k} has {n} video frames, the dataset {len(keep)} rows")
        cams.append(np.stack(frames))
        if on_camera:
            on_camera(k)
    task_ids = reader.data["task_index"].to_numpy().astype(np.int64)
    ids = sorted(set(task_ids.tolist()))
    prompts = [reader.task(i) for i in ids]
    remap = {t: i for i, t in enumerate(ids)}
    index = np.array([remap[t] for t in task_ids], np.int64)
    return Samples(np.stack(cams, 1), state[keep], index[keep], prompts, chunk[keep], episode[keep])


def shift_images(images: torch.Tensor, gen: torch.Generator, px: int = SHIFT_PX) -> torch.Tensor:
    """A random shift of up to `px` pixels per sample and camera (edges repeated): uint8 kept."""
    b, c = images.shape[:2]
    x = images.flatten(0, 1).float()
    s = x.shape[-1]
    padded = F.pad(x, (px, px, px, px), mode="replicate")
    dx = torch.randint(0, 2 * px + 1, (len(x),), generator=gen)
    dy = torch.randint(0, 2 * px + 1, (len(x),), generator=gen)
    rows = (dy[:, None] + torch.arange(s)[None])[:, None, :, None].expand(-1, 3, -1, s + 2 * px)
    out = padded.gather(2, rows)
    cols = (dx[:, None] + torch.arange(s)[None])[:, None, None, :].expand(-1, 3, s, -1)
    return out.gather(3, cols).to(torch.uint8).reshape(b, c, 3, s, s)


def split_episodes(samples: Samples, val_share: float, seed: int) -> tuple[np.ndarray, np.ndarray]:
    """Row indices (train, validation): whole episodes held out."""
    eps = np.unique(samples.episode)
    rng = np.random.default_rng(seed)
    n_val = int(round(val_share * len(eps))) if len(eps) > 1 else 0
    val_eps = rng.choice(eps, n_val, replace=False) if n_val else np.array([], np.int64)
    is_val = np.isin(samples.episode, val_eps)
    return np.flatnonzero(~is_val), np.flatnonzero(is_val)


@dataclass(frozen=True)
class TrainOptions:
    epochs: int = 20
    lr: float = 1e-3
    batch: int = 128
    seed: int = 0
    val_share: float = 0.1
    weight_decay: float = 1e-4


def new_net(samples: Samples, cfg: LearnedPolicyConfig | None = None) -> VisuomotorPolicyNet:
    cfg = cfg or LearnedPolicyConfig(horizon=samples.chunk.shape[1])
    return VisuomotorPolicyNet(cfg, Normaliser.fit(samples.state, samples.chunk - samples.state[:, None]))


def _batch(net: VisuomotorPolicyNet, s: Samples, rows: np.ndarray, gen: torch.Generator | None):
    images = torch.from_numpy(s.images[rows])
    if gen is not None:
        images = shift_images(images, gen)
    state = torch.from_numpy(s.state[rows])
    ids, offsets = text_batch([s.prompts[i] for i in s.prompt_index[rows]], net.cfg.text_buckets)
    target = net.targets(state, torch.from_numpy(s.chunk[rows]))
    return images, state, ids, offsets, target


@torch.no_grad()
def validation_loss(net: VisuomotorPolicyNet, s: Samples, rows: np.ndarray, batch: int = 256) -> float:
    """The training loss (`VisuomotorPolicyNet.loss`) on `rows` (eval mode, no augmentation)."""
    if len(rows) == 0:
        return float("nan")
    net.eval()
    total = 0.0
    for i in range(0, len(rows), batch):
        images, state, ids, offsets, target = _batch(net, s, rows[i : i + batch], None)
        total += float(net.loss(net(images, state, ids, offsets), target)) * len(target)
    return total / len(rows)


def train(
    net: VisuomotorPolicyNet,
    samples: Samples,
    out_dir: str | Path,
    opts: TrainOptions,
    record: dict | None = None,
    resume: bool = False,
    on_step: Callable[[int, int, float], None] | None = None,
    on_epoch: Callable[[int, dict], None] | None = None,
    until_epoch: int | None = None,
) -> dict:
    """Train `net` on `samples` for `opts.epochs` (AdamW, cosine schedule, `net.loss`), writing the
    checkpoint and `train_state.pt` after every epoch; `resume` continues from them. Returns the
    training record (per-epoch train and held-out loss). `until_epoch`: stop after that epoch (a
    time-boxed run, continued later with `resume`; the schedule is that of `opts.epochs`)."""
    out_dir = Path(out_dir)
    torch.manual_seed(opts.seed)
    gen = torch.Generator()
    train_rows, val_rows = split_episodes(samples, opts.val_share, opts.seed)
    if len(train_rows) < opts.batch:
        raise MmhriError(f"{len(train_rows)} training samples, fewer than one batch of {opts.batch}")
    steps_per_epoch = len(train_rows) // opts.batch
    opt = torch.optim.AdamW(net.parameters(), lr=opts.lr, weight_decay=opts.weight_decay)
    total = opts.epochs * steps_per_epoch
    sched = torch.optim.lr_scheduler.LambdaLR(opt, lambda k: 0.5 * (1 + math.cos(math.pi * min(k, total) / total)))
    history: list[dict] = []
    start = 0
    state_path = out_dir / TRAIN_STATE
    if resume and state_path.exists():
        st = torch.load(state_path, weights_only=True)
        net.load_state_dict(st["net"])
        opt.load_state_dict(st["opt"])
        sched.load_state_dict(st["sched"])
        start, history = int(st["epoch"]), list(st["history"])
    for epoch in range(start, min(opts.epochs, until_epoch or opts.epochs)):
        net.train()
        gen.manual_seed(opts.seed * 100_003 + epoch)  # each epoch its own seeds: a resumed run repeats them
        torch.manual_seed(opts.seed * 100_003 + epoch)  # (dropout)
        order = np.random.default_rng([opts.seed, epoch]).permutation(train_rows)
        running = 0.0
        for k in range(steps_per_epoch):
            rows = order[k * opts.batch : (k + 1) * opts.batch]
            images, state, ids, offsets, target = _batch(net, samples, rows, gen)
            loss = net.loss(net(images, state, ids, offsets), target)
            opt.zero_grad(set_to_none=True)
            loss.backward()
            torch.nn.utils.clip_grad_norm_(net.parameters(), 1.0)
            opt.step()
            sched.step()
            running += float(loss.detach())
            if on_step:
                on_step(epoch, k, float(loss.detach()))
        entry = {
            "epoch": epoch + 1,
            "train_loss": running / steps_per_epoch,
            "val_loss": validation_loss(net, samples, val_rows),
        }
        history.append(entry)
        rec = {
            **(record or {}),
            "train": {**vars(opts), "samples": len(samples), "val_samples": len(val_rows)},
            "history": history,
        }
        save_policy(out_dir, net, rec)
        torch.save(
            {
                "net": net.state_dict(),
                "opt": opt.state_dict(),
                "sched": sched.state_dict(),
                "epoch": epoch + 1,
                "history": history,
            },
            state_path,
        )
        if on_epoch:
            on_epoch(epoch + 1, entry)
    return {"history": history}
