"""A learned, instruction-conditioned visuomotor policy: action chunks cloned from demonstrations.

It sees what a real robot's policy sees and nothing else — the three camera images, the 14 joint
positions and the instruction text (`obs["prompt"]`, which the session sets to the structured
instruction's text). It never reads the simulator's table oracle (`obs["task"]`) or the structured
instruction fields: `infer` takes those three keys only (tested with an observation without them).

    cam_high, cam_left_wrist, cam_right_wrist  uint8 [3, 224, 224]
        -> 4 x 4 area mean to 56 x 56 -> a small CNN (shared, one learned embedding per camera)
        -> spatial soft-argmax: 2 image coordinates per feature map, and a pooled colour feature
    prompt -> hashed word unigrams and bigrams -> EmbeddingBag (mean) -> MLP
    state [14] (normalised by the demonstrations' statistics) -> MLP
    [cameras; text; state] -> MLP -> 20 x 14: the 12 arm joints' targets as offsets from the
    current state (normalised per joint by the demonstrations' offsets: they move a few
    centiradians a step), and per gripper a logit of "open" (the expert's gripper commands are
    open or closed: a regression would average the two near a grasp and never cross the
    closing threshold)

The spatial soft-argmax (keypoints, as in deep visuomotor policies and robomimic's image
encoders) gives the network positions — the object, the box, the zones, the grippers in the
images — not just what is present. The text encoder is trained with the policy: nothing can be
downloaded at run time, and the instructions are a small closed language (`reasoning.instruction`
templates), where hashed n-grams separate every stage and side. Trained on the squared error of
the joints' normalised offsets plus the grippers' cross-entropy, `mmhri.policy.learned_train`.
"""

from __future__ import annotations

import zlib
from dataclasses import asdict, dataclass, field
from pathlib import Path

import numpy as np
import torch
from jaxtyping import Float, UInt8
from torch import nn
from torch.nn import functional as F

from mmhri.errors import MmhriError
from mmhri.policy.protocol import (
    ACTION_DIM,
    ACTION_HORIZON,
    ARMS,
    GRIPPER,
    GRIPPER_CLOSED,
    GRIPPER_OPEN,
    IMAGE_KEYS,
    IMAGE_SHAPE,
    JOINTS_PER_ARM,
)

KIND = "learned_policy"
IMAGE_POOL = 4  # 224 -> 56 pixels a side
GRIPPERS = [i * JOINTS_PER_ARM + GRIPPER for i in range(len(ARMS))]  # their commands: open or closed
JOINTS = [i for i in range(ACTION_DIM) if i not in GRIPPERS]
GRIPPER_HALF = (GRIPPER_OPEN + GRIPPER_CLOSED) / 2
# The grippers' cross-entropy, weighted against the joints' squared error: at 1 it drew the shared
# layers away from the joints on the toy task of tests/policy/test_learned.py (the image position
# learnt with correlation 0.50 against 0.97 at 0.1, 200 steps).
GRIPPER_LOSS_WEIGHT = 0.1


@dataclass(frozen=True)
class LearnedPolicyConfig:
    horizon: int = ACTION_HORIZON
    image_pool: int = IMAGE_POOL
    text_buckets: int = 4096
    text_dim: int = 64
    conv_width: int = 32
    keypoints: int = 32  # feature maps whose soft-argmax is a keypoint, per camera
    hidden: int = 256
    dropout: float = 0.1

    def __post_init__(self) -> None:
        for name in ("horizon", "image_pool", "text_buckets", "text_dim", "conv_width", "keypoints", "hidden"):
            if getattr(self, name) < 1:
                raise ValueError(f"LearnedPolicyConfig.{name} must be >= 1, got {getattr(self, name)}")
        if IMAGE_SHAPE[1] % self.image_pool:
            raise ValueError(f"LearnedPolicyConfig.image_pool must divide {IMAGE_SHAPE[1]}, got {self.image_pool}")
        if not 0 <= self.dropout < 1:
            raise ValueError(f"LearnedPolicyConfig.dropout must be in [0, 1), got {self.dropout}")


@dataclass
class Normaliser:
    """Per-feature mean and std of the demonstrations: the state, and the chunk's offsets from it."""

    state_mean: list[float] = field(default_factory=lambda: [0.0] * ACTION_DIM)
    state_std: list[float] = field(default_factory=lambda: [1.0] * ACTION_DIM)
    delta_mean: list[float] = field(default_factory=lambda: [0.0] * ACTION_DIM)
    delta_std: list[float] = field(default_factory=lambda: [1.0] * ACTION_DIM)

    @classmethod
    def fit(cls, state: np.ndarray, delta: np.ndarray) -> Normaliser:
        """From states [N, 14] and chunk offsets [N, H, 14] (a floor on the std: a joint that
        never moved in the demonstrations is not blown up)."""
        d = delta.reshape(-1, ACTION_DIM)
        return cls(
            state.mean(0).tolist(),
            np.maximum(state.std(0), 1e-2).tolist(),
            d.mean(0).tolist(),
            np.maximum(d.std(0), 1e-3).tolist(),
        )

    def tensors(self) -> dict[str, torch.Tensor]:
        return {k: torch.tensor(v, dtype=torch.float32) for k, v in asdict(self).items()}


# ---------------------------------------------------------------------- inputs
def tokens(text: str, buckets: int) -> list[int]:
    """Hashed word unigrams and bigrams of `text` (lower case, punctuation split off), each in
    [1, buckets); 0 pads. CRC32, not Python's `hash`: the same ids in every process."""
    words = "".join(c if c.isalnum() else f" {c} " if c in ",.;:" else " " for c in text.lower()).split()
    grams = words + [f"{a} {b}" for a, b in zip(words, words[1:], strict=False)]
    return [1 + zlib.crc32(g.encode()) % (buckets - 1) for g in grams] or [0]


def pool_images(images: UInt8[np.ndarray, "... 3 h w"], pool: int) -> UInt8[np.ndarray, "... 3 h2 w2"]:
    """Area mean over `pool` x `pool` pixels, uint8 kept (what the network and the training cache hold)."""
    *lead, c, h, w = images.shape
    x = images.reshape(*lead, c, h // pool, pool, w // pool, pool).astype(np.float32).mean((-1, -3))
    return np.round(x).astype(np.uint8)


def camera_stack(obs_images: dict, pool: int) -> UInt8[np.ndarray, "3 3 h w"]:
    """The three cameras of an observation, pooled: uint8 [camera, 3, H/pool, W/pool]."""
    return np.stack([pool_images(np.asarray(obs_images[k]), pool) for k in IMAGE_KEYS])


# ---------------------------------------------------------------------- network
class SpatialSoftArgmax(nn.Module):
    """Feature maps [B, K, H, W] -> expected (x, y) in [-1, 1] of each map's softmax [B, 2K]."""

    grid: torch.Tensor  # [H W, 2] pixel centres (a buffer)

    def __init__(self, h: int, w: int):
        super().__init__()
        ys, xs = torch.meshgrid(torch.linspace(-1, 1, h), torch.linspace(-1, 1, w), indexing="ij")
        self.register_buffer("grid", torch.stack([xs.flatten(), ys.flatten()], -1), persistent=False)  # [HW, 2]
        self.log_temperature = nn.Parameter(torch.zeros(()))

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        b, k = x.shape[:2]
        p = torch.softmax(x.flatten(2) / self.log_temperature.exp(), dim=-1)  # [B, K, HW]
        return (p @ self.grid).reshape(b, 2 * k)


class CameraEncoder(nn.Module):
    """One camera, [B, 3, S, S] in [-1, 1] -> [B, 2K + C] (keypoints; pooled features)."""

    def __init__(self, side: int, width: int, keypoints: int):
        super().__init__()

        def block(i: int, o: int, kernel: int, stride: int) -> list[nn.Module]:
            return [nn.Conv2d(i, o, kernel, stride, kernel // 2), nn.GroupNorm(4, o), nn.ReLU(inplace=True)]

        # 56 -> 28 -> 14 pixels: ~4 M multiply-adds a camera (a CPU trains it in minutes)
        self.body = nn.Sequential(
            *block(3, width // 2, 5, 2), *block(width // 2, width, 3, 2), *block(width, width, 3, 1)
        )
        self.to_keypoints = nn.Conv2d(width, keypoints, 1)
        s = (side + 3) // 4
        self.soft_argmax = SpatialSoftArgmax(s, s)
        self.out_dim = 2 * keypoints + width

    def forward(self, img: torch.Tensor) -> torch.Tensor:
        x = self.body(img)
        return torch.cat([self.soft_argmax(self.to_keypoints(x)), x.mean((-1, -2))], -1)


class VisuomotorPolicyNet(nn.Module):
    state_mean: torch.Tensor  # buffers: the `Normaliser`, saved with the weights
    state_std: torch.Tensor
    delta_mean: torch.Tensor
    delta_std: torch.Tensor

    def __init__(self, cfg: LearnedPolicyConfig, norm: Normaliser):
        super().__init__()
        self.cfg = cfg
        side = IMAGE_SHAPE[1] // cfg.image_pool
        self.camera = CameraEncoder(side, cfg.conv_width, cfg.keypoints)
        self.camera_embedding = nn.Parameter(torch.zeros(len(IMAGE_KEYS), 3, 1, 1))
        self.text = nn.EmbeddingBag(cfg.text_buckets, cfg.text_dim, mode="mean", padding_idx=0)
        self.text_mlp = nn.Sequential(nn.Linear(cfg.text_dim, cfg.text_dim), nn.ReLU(inplace=True))
        self.state_mlp = nn.Sequential(nn.Linear(ACTION_DIM, 64), nn.ReLU(inplace=True))
        fused = len(IMAGE_KEYS) * self.camera.out_dim + cfg.text_dim + 64
        self.head = nn.Sequential(
            nn.Linear(fused, cfg.hidden),
            nn.ReLU(inplace=True),
            nn.Dropout(cfg.dropout),
            nn.Linear(cfg.hidden, cfg.hidden),
            nn.ReLU(inplace=True),
            nn.Linear(cfg.hidden, cfg.horizon * ACTION_DIM),
        )
        for name, value in norm.tensors().items():
            self.register_buffer(name, value)

    def forward(
        self,
        images: UInt8[torch.Tensor, "b 3 3 s s"],
        state: Float[torch.Tensor, "b 14"],
        text_ids: torch.Tensor,
        text_offsets: torch.Tensor,
    ) -> Float[torch.Tensor, "b h 14"]:
        """-> normalised chunk offsets from the state [B, H, 14] (`targets` and `actions` convert)."""
        b = images.shape[0]
        cams = images.float() / 127.5 - 1.0 + self.camera_embedding  # which camera, as a colour offset
        x_img = self.camera(cams.flatten(0, 1)).reshape(b, -1)
        x_txt = self.text_mlp(self.text(text_ids, text_offsets))
        x_state = self.state_mlp((state - self.state_mean) / self.state_std)
        z = torch.cat([x_img, x_txt, x_state], -1)
        return self.head(z).reshape(b, self.cfg.horizon, ACTION_DIM)

    def targets(self, state: torch.Tensor, chunk: torch.Tensor) -> torch.Tensor:
        """Absolute chunks [B, H, 14] -> what `forward` is trained to output: the joints' normalised
        offsets, and for each gripper 1 (open) or 0 (closed)."""
        t = (chunk - state[:, None] - self.delta_mean) / self.delta_std
        t[..., GRIPPERS] = (chunk[..., GRIPPERS] > GRIPPER_HALF).float()
        return t

    def loss(self, out: torch.Tensor, target: torch.Tensor) -> torch.Tensor:
        """Squared error of the joints' offsets + `GRIPPER_LOSS_WEIGHT` x the cross-entropy of the
        grippers' open / closed."""
        joints = (out[..., JOINTS] - target[..., JOINTS]).square().mean()
        grippers = F.binary_cross_entropy_with_logits(out[..., GRIPPERS], target[..., GRIPPERS])
        return joints + GRIPPER_LOSS_WEIGHT * grippers

    def actions(self, state: torch.Tensor, out: torch.Tensor) -> torch.Tensor:
        """`forward`'s output -> absolute joint targets [B, H, 14] (each gripper open or closed)."""
        a = state[:, None] + out * self.delta_std + self.delta_mean
        a[..., GRIPPERS] = torch.where(out[..., GRIPPERS] >= 0, GRIPPER_OPEN, GRIPPER_CLOSED)
        return a


def text_batch(prompts: list[str], buckets: int) -> tuple[torch.Tensor, torch.Tensor]:
    """EmbeddingBag's flat ids and offsets for a batch of prompts."""
    ids = [tokens(p, buckets) for p in prompts]
    offsets = np.cumsum([0] + [len(t) for t in ids[:-1]])
    return torch.tensor([i for t in ids for i in t]), torch.as_tensor(offsets)


# ---------------------------------------------------------------------- checkpoint and policy
SHIPPED = Path(__file__).parent / "checkpoints" / "learned"


def save_policy(out_dir: str | Path, net: VisuomotorPolicyNet, record: dict) -> Path:
    from mmhri.perception.checkpoint import save_module_checkpoint

    norm = {k: getattr(net, k).tolist() for k in asdict(Normaliser())}
    return save_module_checkpoint(out_dir, net, {"kind": KIND, "config": asdict(net.cfg), "norm": norm, **record})


def load_policy_net(path: str | Path) -> tuple[VisuomotorPolicyNet, dict]:
    from mmhri.perception.checkpoint import load_module_checkpoint

    def build(meta: dict) -> nn.Module:
        return VisuomotorPolicyNet(LearnedPolicyConfig(**meta["config"]), Normaliser(**meta["norm"]))

    net, meta = load_module_checkpoint(path, KIND, build)
    assert isinstance(net, VisuomotorPolicyNet)  # what `build` makes
    return net, meta


def policy_path(spec: str) -> Path:
    """'learned' (the shipped policy) or 'learned:DIR' -> the checkpoint directory."""
    if spec == "learned":
        return SHIPPED
    if spec.startswith("learned:") and spec.removeprefix("learned:"):
        return Path(spec.removeprefix("learned:"))
    raise MmhriError(f"a learned policy is 'learned' (the shipped one) or 'learned:CHECKPOINT_DIR', got {spec!r}")


class LearnedPolicy:
    """The policy protocol (`infer`, `reset`) over a trained `VisuomotorPolicyNet`.

    `infer(obs)` reads obs["images"], obs["state"], obs["prompt"] only and returns
    {"actions": float32 [horizon, 14]}. One thread by default (the server runs one per robot)."""

    def __init__(self, checkpoint: str | Path = SHIPPED, net: VisuomotorPolicyNet | None = None):
        self.net, self.meta = (net, {}) if net is not None else load_policy_net(checkpoint)
        self.net.eval()
        self.pool = self.net.cfg.image_pool

    def reset(self) -> None:
        """Nothing to forget: each chunk comes from the current observation alone."""

    @torch.inference_mode()
    def infer(self, obs: dict) -> dict:
        if not isinstance(obs.get("images"), dict) or not isinstance(obs.get("prompt"), str):
            raise MmhriError("the learned policy needs observation['images'] (3 cameras) and a text 'prompt'")
        imgs = torch.from_numpy(camera_stack(obs["images"], self.pool))[None]
        state = torch.tensor(np.asarray(obs["state"], np.float32))[None]  # a copy: wire arrays are read-only
        ids, offsets = text_batch([obs["prompt"]], self.net.cfg.text_buckets)
        out = self.net(imgs, state, ids, offsets)
        return {"actions": self.net.actions(state, out)[0].numpy().astype(np.float32)}
