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


def mirror(points: np.ndarray, k: Reflector) -> np.ndarray:
    out = points.copy()
    out[..., k.axis] = 2 * k.coord_m - points[..., k.axis]
    return out


def specular_ok(origin: np.ndarray, image: np.ndarray, k: Reflector) -> np.ndarray:
    """Whether the line origin -> image crosses reflector k inside its bounds, [M]."""
    d = image - origin
    with np.errstate(divide="ignore", invalid="ignore"):
        t = (k.coord_m - origin[k.axis]) / d[..., k.axis]
    ok = (t > 0) & (t < 1)
    if k.bounds is not None:
        s = origin + t[..., None] * d
        others = [a for a in range(3) if a != k.axis]
        for (lo, hi), a in zip(k.bounds, others, strict=False):
            ok &= (s[..., a] >= lo) & (s[..., a] <= hi)
    return ok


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
    """Direct paths of `points` [P, 3 times, 3] plus ghosts of those selected by `with_ghosts` [P]."""
    occ = occluders(scene)
    mid = points[:, 1]
    r_direct = np.linalg.norm(mid - origin, axis=-1)
    loss_direct = crossings_loss_db(origin, mid, occ)
    pos = [points]
    coef = [10 ** (-2 * loss_direct / 20)]
    r_out, r_back = [r_direct], [r_direct]
    source = [np.arange(len(points))]
    order = [np.zeros(len(points), dtype=np.int8)]
    sel = np.arange(len(points)) if with_ghosts is None else np.flatnonzero(with_ghosts)
    if sel.size:
        p = points[sel]
        for k in reflectors(scene):
            img = mirror(p, k)
            ok = specular_ok(origin, img[:, 1], k)
            if not ok.any():
                continue
            p_ok, img_ok, src = p[ok], img[ok], sel[ok]
            r1 = np.linalg.norm(p_ok[:, 1] - origin, axis=-1)
            r2 = np.linalg.norm(img_ok[:, 1] - origin, axis=-1)
            loss_img = crossings_loss_db(origin, img_ok[:, 1], occ)
            # second order: an echo from the image point
            pos.append(img_ok)
            coef.append(k.gamma**2 * 10 ** (-2 * loss_img / 20))
            r_out.append(r2)
            r_back.append(r2)
            source.append(src)
            order.append(np.full(len(src), 2, np.int8))
            # first order: along the bisector of the two directions, at the mean path length
            u1 = (p_ok - origin) / np.linalg.norm(p_ok - origin, axis=-1, keepdims=True)
            u2 = (img_ok - origin) / np.linalg.norm(img_ok - origin, axis=-1, keepdims=True)
            bis = (u1 + u2) / np.maximum(np.linalg.norm(u1 + u2, axis=-1, keepdims=True), 1e-9)
            r_eq = (np.linalg.norm(p_ok - origin, axis=-1) + np.linalg.norm(img_ok - origin, axis=-1)) / 2
            pos.append(origin + bis * r_eq[..., None])
            coef.append(2 * k.gamma * 10 ** (-(crossings_loss_db(origin, p_ok[:, 1], occ) + loss_img) / 20))
            r_out.append(r1)
            r_back.append(r2)
            source.append(src)
            order.append(np.full(len(src), 1, np.int8))
    return PathSet(
        positions_m=np.concatenate(pos),
        coefficient=np.concatenate(coef),
        r_out_m=np.concatenate(r_out),
        r_back_m=np.concatenate(r_back),
        source=np.concatenate(source),
        order=np.concatenate(order),
    )
