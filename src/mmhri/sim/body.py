"""A kinematic human body: skeleton scaled by anthropometry, ellipsoid segments, surface scatterers.

Segment lengths are fractions of body height (Drillis & Contini / Winter's anthropometric table):
shoulder height 0.818 H, hip 0.530 H, knee 0.285 H, ankle 0.039 H, upper arm 0.186 H,
forearm 0.146 H, hand 0.108 H, shoulder width 0.259 H, hip width 0.191 H, chin 0.870 H.

Each segment is an ellipsoid between two joints; its radar cross-section at an aspect is the
ellipsoid RCS formula

    σ = π a² b² c² / (a² sin²θ cos²φ + b² sin²θ sin²φ + c² cos²θ)²

(θ, φ: direction to the radar in the ellipsoid's frame, c along the segment), shared by scatterers
sampled on the half of its surface that faces the radar.
"""

from __future__ import annotations

import functools
from dataclasses import dataclass

import numpy as np

from mmhri.labels import JOINTS

# Skeleton joints of the simulator (upper and lower body). Labels use a subset (mmhri.labels).
SKELETON = (
    "pelvis",
    "chest",
    "neck",
    "head",
    "left_shoulder",
    "left_elbow",
    "left_wrist",
    "left_hand",
    "right_shoulder",
    "right_elbow",
    "right_wrist",
    "right_hand",
    "left_hip",
    "left_knee",
    "left_ankle",
    "right_hip",
    "right_knee",
    "right_ankle",
)
J = {name: i for i, name in enumerate(SKELETON)}
LABEL_JOINTS = JOINTS  # the labelled joints (mmhri.labels), a subset of the skeleton
LABEL_INDEX = np.array([J[n] for n in LABEL_JOINTS])

# (name, joint a, joint b, radius across as a fraction of height, depth/width ratio)
SEGMENTS = (
    ("head", "neck", "head", 0.055, 1.1),
    ("torso", "pelvis", "neck", 0.095, 0.62),
    ("left_upper_arm", "left_shoulder", "left_elbow", 0.026, 1.0),
    ("left_forearm", "left_elbow", "left_wrist", 0.021, 1.0),
    ("left_hand", "left_wrist", "left_hand", 0.026, 0.45),
    ("right_upper_arm", "right_shoulder", "right_elbow", 0.026, 1.0),
    ("right_forearm", "right_elbow", "right_wrist", 0.021, 1.0),
    ("right_hand", "right_wrist", "right_hand", 0.026, 0.45),
    ("left_thigh", "left_hip", "left_knee", 0.04, 1.0),
    ("left_shank", "left_knee", "left_ankle", 0.029, 1.0),
    ("right_thigh", "right_hip", "right_knee", 0.04, 1.0),
    ("right_shank", "right_knee", "right_ankle", 0.029, 1.0),
)


@dataclass(frozen=True)
class BodyShape:
    """Anthropometry of one subject."""

    height_m: float = 1.72
    shoulder_width_frac: float = 0.259
    girth_scale: float = 1.0  # scales segment radii (body build)

    def lengths_m(self) -> dict[str, float]:
        h = self.height_m
        return {
            "upper_arm": 0.186 * h,
            "forearm": 0.146 * h,
            "hand": 0.108 * h * 0.6,  # wrist to palm centre region
            "thigh": 0.245 * h,
            "shank": 0.246 * h,
            "shoulder_half_width": self.shoulder_width_frac * h / 2,
            "hip_half_width": 0.191 * h / 2,
            "pelvis_height": 0.530 * h,
            "chest_above_pelvis": (0.72 - 0.53) * h,
            "neck_above_pelvis": (0.818 - 0.53) * h + 0.02 * h,
            "shoulder_above_pelvis": (0.818 - 0.53) * h,
            "head_above_pelvis": (0.93 - 0.53) * h,
        }


def ellipsoid_rcs_m2(
    a: np.ndarray, b: np.ndarray, c: np.ndarray, cos_t: np.ndarray, sin_t_cos_p: np.ndarray, sin_t_sin_p: np.ndarray
) -> np.ndarray:
    """RCS of ellipsoids with semi-axes a (x), b (y), c (z) seen from unit direction components."""
    denom = (a * sin_t_cos_p) ** 2 + (b * sin_t_sin_p) ** 2 + (c * cos_t) ** 2
    return np.pi * (a * b * c) ** 2 / np.maximum(denom, 1e-12) ** 2


def _unit_sphere(n: int, rng: np.random.Generator) -> np.ndarray:
    v = rng.standard_normal((n, 3))
    return v / np.linalg.norm(v, axis=1, keepdims=True)


@dataclass
class SurfaceModel:
    """Scatterer sample points on every segment's unit sphere (fixed per subject)."""

    sphere: list[np.ndarray]  # per segment [n_i, 3] on the unit sphere
    radii_m: np.ndarray  # [segments, 2] (across-x, across-y) semi-axes
    seg_joints: np.ndarray  # [segments, 2] joint indices

    @functools.cached_property
    def points(self) -> np.ndarray:
        """All sample points [N, 3], segment after segment."""
        return np.concatenate(self.sphere)

    @functools.cached_property
    def segment(self) -> np.ndarray:
        """The segment index of each point [N]."""
        return np.concatenate([np.full(len(p), s) for s, p in enumerate(self.sphere)])

    @classmethod
    def build(cls, shape: BodyShape, rng: np.random.Generator, scatterers_per_m2: float = 110.0) -> SurfaceModel:
        sphere, radii, joints = [], [], []
        lengths = {"head": 0.12 * shape.height_m, "torso": 0.30 * shape.height_m}
        for name, ja, jb, r_frac, depth_ratio in SEGMENTS:
            r = r_frac * shape.height_m * shape.girth_scale
            half_len = lengths.get(name, 0.15 * shape.height_m) / 2
            area = 4 * np.pi * ((r * r * depth_ratio + 2 * r * half_len) / 3)  # rough ellipsoid area
            n = max(3, int(round(area * scatterers_per_m2)))
            sphere.append(_unit_sphere(n, rng))
            radii.append((r, r * depth_ratio))
            joints.append((J[ja], J[jb]))
        return cls(sphere=sphere, radii_m=np.asarray(radii), seg_joints=np.asarray(joints))


def segment_frames(
    joints_m: np.ndarray, seg_joints: np.ndarray, forward: np.ndarray
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Centres [..., S, 3], half lengths [..., S] and rotation matrices [..., S, 3, 3] (columns x, y,
    z = axis) of a pose `joints_m` [..., J, 3] facing `forward` [..., 3] (any leading instants)."""
    a, b = joints_m[..., seg_joints[:, 0], :], joints_m[..., seg_joints[:, 1], :]
    centre = (a + b) / 2
    axis = b - a
    half = np.linalg.norm(axis, axis=-1) / 2
    z = axis / np.maximum(2 * half, 1e-9)[..., None]
    fwd = forward[..., None, :]
    y = fwd - (z * fwd).sum(-1, keepdims=True) * z  # segment depth axis close to the body's forward
    bad = np.linalg.norm(y, axis=-1) < 1e-6
    y[bad] = np.cross(z[bad], [1.0, 0.0, 0.0])
    y /= np.linalg.norm(y, axis=-1, keepdims=True)
    x = np.cross(y, z)
    return centre, half, np.stack([x, y, z], axis=-1)


@dataclass
class PosedSurface:
    """All surface sample points of a posed body (same order for every pose of one subject)."""

    positions_m: np.ndarray  # [N, 3]
    normals: np.ndarray  # [N, 3], outward (not normalised)
    segment: np.ndarray  # [N] segment index
    segment_rcs_m2: np.ndarray  # [segments], RCS of each whole segment toward the radar


def posed_points(
    model: SurfaceModel, joints_m: np.ndarray, forward: np.ndarray
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Every surface point of `model` on the body posed as `joints_m` [..., len(SKELETON), 3] facing
    `forward` [..., 3], all instants at once: (positions [..., N, 3], outward normals [..., N, 3] (not
    normalised), each segment's RCS toward the radar [..., segments])."""
    centre, half, rot = segment_frames(joints_m, model.seg_joints, forward)
    a, b = model.radii_m[:, 0], model.radii_m[:, 1]
    axes = np.stack([np.broadcast_to(a, half.shape), np.broadcast_to(b, half.shape), np.maximum(half, a)], -1)
    seg, pts = model.segment, model.points
    rot_n = rot[..., seg, :, :]  # [..., N, 3, 3]
    pos = centre[..., seg, :] + np.einsum("...ij,...j->...i", rot_n, pts * axes[..., seg, :])
    nrm = np.einsum("...ij,...j->...i", rot_n, pts / axes[..., seg, :])
    to_radar = -centre / np.linalg.norm(centre, axis=-1, keepdims=True)
    d = np.einsum("...ji,...j->...i", rot, to_radar)  # radar direction in each segment's frame
    rcs = ellipsoid_rcs_m2(axes[..., 0], axes[..., 1], axes[..., 2], d[..., 2], d[..., 0], d[..., 1])
    return pos, nrm, rcs


def pose_surface(model: SurfaceModel, joints_m: np.ndarray, forward: np.ndarray) -> PosedSurface:
    """Place every surface point of `model` on the body posed as `joints_m` ([len(SKELETON), 3])."""
    pos, nrm, rcs = posed_points(model, joints_m, forward)
    return PosedSurface(pos, nrm, model.segment, rcs)


def facing_rcs_m2(surface: PosedSurface) -> np.ndarray:
    """RCS per surface point [N]: each segment's RCS shared by its radar-facing points, 0 elsewhere."""
    to_radar = -surface.positions_m
    facing = np.einsum("ij,ij->i", surface.normals, to_radar) > 0
    counts = np.bincount(surface.segment[facing], minlength=surface.segment_rcs_m2.size)
    share = surface.segment_rcs_m2 / np.maximum(counts, 1)
    return np.where(facing, share[surface.segment], 0.0)
