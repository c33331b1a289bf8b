"""Propagation in a scene: multipath ghosts by the image method, and occlusion losses.

For a scatterer at p and a planar reflector k (walls, floor, ceiling, mirror-topped boxes such as
a table) with amplitude reflection Γ_k, the image method mirrors p to p_k across the plane:

- first-order ghost (one bounce: radar → p → k → radar and its reverse, equal lengths, so they
  add): path (|p| + |p_k|)/2 one way, coefficient 2·Γ_k, seen between the directions of p and p_k;
- second-order ghost (two bounces: radar → k → p → k → radar): an echo from p_k, coefficient Γ_k².

A ghost exists only if its specular point (where the line radar → p_k crosses the plane) lies on
the reflector. Occluders (curtains, boxes with a one-pass loss) attenuate each leg of a path that
crosses them by their one-pass loss.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from mmhri.sim.scene import Scene


@dataclass(frozen=True)
class Reflector:
    axis: int  # 0: x = c, 1: y = c, 2: z = c
    coord_m: float
    gamma: float
    bounds: tuple[tuple[float, float], tuple[float, float]] | None = None  # extent in the other two axes


@dataclass(frozen=True)
class Occluder:
    lo_m: np.ndarray  # box corner [3]
    hi_m: np.ndarray
    one_pass_loss_db: float


def reflectors(scene: Scene) -> list[Reflector]:
    """The planar reflectors of a scene (world frame). The wall behind the radar is left out: the
    antenna pattern has no gain toward it."""
    r, g = scene.room, scene.room.reflection
    out = [
        Reflector(0, r.x_m[0], g.side),
        Reflector(0, r.x_m[1], g.side),
        Reflector(1, r.y_m[1], g.back),
        Reflector(2, 0.0, g.floor),
        Reflector(2, r.height_m, g.ceiling),
    ]
    for b in scene.boxes:
        if b.reflection > 0:
            (cx, cy, cz), (sx, sy, sz) = b.centre_m, b.size_m
            out.append(
                Reflector(2, cz + sz / 2, b.reflection, ((cx - sx / 2, cx + sx / 2), (cy - sy / 2, cy + sy / 2)))
            )
    return [k for k in out if k.gamma > 0]


def occluders(scene: Scene) -> list[Occluder]:
    out = []
    for c in scene.curtains:
        out.append(
            Occluder(
                np.array([c.x_m[0], c.y_m - 0.005, c.bottom_m]),
                np.array([c.x_m[1], c.y_m + 0.005, c.top_m]),
                c.one_pass_loss_db,
            )
        )
    for b in scene.boxes:
        if b.one_pass_loss_db > 0:
            c, s = np.asarray(b.centre_m), np.asarray(b.size_m)
            out.append(Occluder(c - s / 2, c + s / 2, b.one_pass_loss_db))
    return out


def crossings_loss_db(origin: np.ndarray, points: np.ndarray, occ: list[Occluder]) -> np.ndarray:
    """One-way loss (dB) of the straight legs origin -> points [M, 3] through the occluders (slab test)."""
    loss = np.zeros(points.shape[:-1])
    d = points - origin
    for o in occ:
        with np.errstate(divide="ignore", invalid="ignore"):
            t1 = (o.lo_m - origin) / d
            t2 = (o.hi_m - origin) / d
        t_near = np.nanmax(np.minimum(t1, t2), axis=-1)
        t_far = np.nanmin(np.maximum(t1, t2), axis=-1)
        hit = (t_near <= t_far) & (t_far > 0) & (t_near < 1)
        loss += np.where(hit, o.one_pass_loss_db, 0.0)
    return loss


def _images(origin: np.ndarray, points: np.ndarray, refl: list[Reflector]) -> tuple[np.ndarray, np.ndarray]:
    """Mirror images of `points` [S, 3 times, 3] in every reflector, [K, S, 3, 3], and whether each
    has its specular point on the reflector, [K, S] (the line origin -> image at the middle time
    crosses the plane inside the reflector's bounds)."""
    axis = np.array([k.axis for k in refl])
    coord = np.array([k.coord_m for k in refl])
    onehot = np.eye(3, dtype=bool)[axis][:, None, None, :]  # [K, 1, 1, 3]
    img = np.where(onehot, 2 * coord[:, None, None, None] - points[None], points[None])
    d = img[:, :, 1] - origin  # [K, S, 3]
    with np.errstate(divide="ignore", invalid="ignore"):
        t = (coord - origin[axis])[:, None] / np.take_along_axis(d, axis[:, None, None], axis=2)[..., 0]
    ok = (t > 0) & (t < 1)
    # bounds [K, 3, 2]: unbounded reflectors and each reflector's own axis take any value
    lo_hi = np.tile([-np.inf, np.inf], (len(refl), 3, 1))
    for i, k in enumerate(refl):
        if k.bounds is not None:
            others = [a for a in range(3) if a != k.axis]
            lo_hi[i, others] = k.bounds
    s = origin + t[..., None] * d
    with np.errstate(invalid="ignore"):
        ok &= ((s >= lo_hi[:, None, :, 0]) & (s <= lo_hi[:, None, :, 1])).all(-1)
    return img, ok


@dataclass
class PathSet:
    """Equivalent monostatic scatterers of all paths (direct and ghosts), world frame.

    positions_m: [M, 3 times, 3]; coefficient: amplitude factor (reflections, occlusion) [M];
    r_out_m, r_back_m: one-way path lengths at the middle time [M]; source: index of the
    scatterer each path comes from [M]; order: 0 direct, 1 first-order ghost, 2 second-order.
    """

    positions_m: np.ndarray
    coefficient: np.ndarray
    r_out_m: np.ndarray
    r_back_m: np.ndarray
    source: np.ndarray
    order: np.ndarray


def trace_paths(scene: Scene, origin: np.ndarray, points: np.ndarray, with_ghosts: np.ndarray | None = None) -> PathSet:
    """Direct paths of `points` [P, 3 times, 3] plus ghosts of those selected by `with_ghosts` [P].

    Order: the direct paths, then for each reflector its second-order ghosts and its first-order
    ones (sources in index order). Every reflector and every occluder test runs on all points at
    once."""
    occ = occluders(scene)
    refl = reflectors(scene)
    n = len(points)
    mid = points[:, 1]
    sel = np.arange(n) if with_ghosts is None else np.flatnonzero(with_ghosts)
    if sel.size and refl:
        img, ok = _images(origin, points[sel], refl)
        kk, ss = np.nonzero(ok)  # reflector-major, then source
    else:
        img, kk, ss = np.zeros((0, 0, 3, 3)), np.zeros(0, int), np.zeros(0, int)
    p_ok, img_ok, src = points[sel[ss]], img[kk, ss], sel[ss]
    gamma = np.array([k.gamma for k in refl])[kk] if refl else np.zeros(0)
    # every leg's occlusion loss in one pass: direct, radar -> image, radar -> source (first order)
    m = len(ss)
    loss = crossings_loss_db(origin, np.concatenate([mid, img_ok[:, 1], p_ok[:, 1]]), occ)
    loss_direct, loss_img, loss_src = loss[:n], loss[n : n + m], loss[n + m :]
    r_direct = np.linalg.norm(mid - origin, axis=-1)
    r1 = np.linalg.norm(p_ok[:, 1] - origin, axis=-1)
    r2 = np.linalg.norm(img_ok[:, 1] - origin, axis=-1)
    # first order: along the bisector of the two directions, at the mean path length
    u1 = (p_ok - origin) / np.linalg.norm(p_ok - origin, axis=-1, keepdims=True)
    u2 = (img_ok - origin) / np.linalg.norm(img_ok - origin, axis=-1, keepdims=True)
    bis = (u1 + u2) / np.maximum(np.linalg.norm(u1 + u2, axis=-1, keepdims=True), 1e-9)
    r_eq = (np.linalg.norm(p_ok - origin, axis=-1) + np.linalg.norm(img_ok - origin, axis=-1)) / 2
    first = origin + bis * r_eq[..., None]
    # per reflector: its second-order ghosts (an echo from the image point), then its first-order ones
    order = np.argsort(np.concatenate([2 * kk, 2 * kk + 1]), kind="stable")
    ghost = {
        "pos": np.concatenate([img_ok, first])[order],
        "coef": np.concatenate(
            [gamma**2 * 10 ** (-2 * loss_img / 20), 2 * gamma * 10 ** (-(loss_src + loss_img) / 20)]
        )[order],
        "r_out": np.concatenate([r2, r1])[order],
        "r_back": np.concatenate([r2, r2])[order],
        "source": np.concatenate([src, src])[order],
        "order": np.concatenate([np.full(m, 2, np.int8), np.full(m, 1, np.int8)])[order],
    }
    return PathSet(
        positions_m=np.concatenate([points, ghost["pos"]]),
        coefficient=np.concatenate([10 ** (-2 * loss_direct / 20), ghost["coef"]]),
        r_out_m=np.concatenate([r_direct, ghost["r_out"]]),
        r_back_m=np.concatenate([r_direct, ghost["r_back"]]),
        source=np.concatenate([np.arange(n), ghost["source"]]),
        order=np.concatenate([np.zeros(n, np.int8), ghost["order"]]),
    )
