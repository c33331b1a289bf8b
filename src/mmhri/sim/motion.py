"""Human motion: subjects with habits, the four actions, and scripted episodes with labels.

Poses are built in the body frame (origin at the pelvis, x = the person's right, y = forward,
z = up) from hand targets solved by two-link inverse kinematics, then placed in the radar frame
by the root trajectory and heading. Actions blend smoothly (smoothstep over `BLEND_S`) and the
per-frame label is the scripted action at the frame's time.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from mmhri.labels import AZIMUTH_WAVE, BODY_MOVE, RADIAL_WAVE, STATIC
from mmhri.sim.body import SKELETON, BodyShape, J

BLEND_S = 0.6


@dataclass(frozen=True)
class Subject:
    """A person: body shape and habits."""

    name: str
    shape: BodyShape = BodyShape()
    hand: str = "right"  # hand used for waving
    wave_hz: float = 1.6  # azimuth / radial waving frequency
    wave_amplitude_m: float = 0.25  # half peak-to-peak hand excursion
    radial_amplitude_m: float = 0.15
    wave_height_m: float = 0.2  # hand above the shoulder while waving
    elbow_out_m: float = 0.15  # how far out the elbow points while waving
    walk_speed_mps: float = 0.6
    fidget_rate_hz: float = 0.08  # small hand movements while static
    sits: bool = False


def make_subject(name: str, rng: np.random.Generator) -> Subject:
    """A random subject with plausible habits (1–2.5 Hz waves of 15–35 cm, ...)."""
    return Subject(
        name=name,
        shape=BodyShape(
            height_m=float(rng.uniform(1.55, 1.92)),
            shoulder_width_frac=float(rng.uniform(0.24, 0.27)),
            girth_scale=float(rng.uniform(0.85, 1.2)),
        ),
        hand=str(rng.choice(["right", "right", "right", "left"])),
        wave_hz=float(rng.uniform(1.0, 2.5)),
        wave_amplitude_m=float(rng.uniform(0.15, 0.35)) / 2 + 0.05,
        radial_amplitude_m=float(rng.uniform(0.08, 0.2)),
        wave_height_m=float(rng.uniform(0.05, 0.3)),
        elbow_out_m=float(rng.uniform(0.05, 0.25)),
        walk_speed_mps=float(rng.uniform(0.35, 0.9)),
        fidget_rate_hz=float(rng.uniform(0.03, 0.15)),
        sits=bool(rng.random() < 0.3),
    )


@dataclass(frozen=True)
class Segment:
    """One scripted action: `action` for `duration_s`; body moves carry a kind and direction."""

    action: int
    duration_s: float
    move: str = "step"  # for BODY_MOVE: step | approach | leave | turn | sidestep
    direction: float = 1.0


def two_link_ik(
    shoulder: np.ndarray, target: np.ndarray, l1: float, l2: float, pole: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """Elbow and wrist reaching toward `target`, elbow bent toward `pole` (all [..., 3])."""
    d_vec = target - shoulder
    d = np.sqrt((d_vec * d_vec).sum(-1, keepdims=True))
    d_clip = np.minimum(np.maximum(d, abs(l1 - l2) + 1e-3), l1 + l2 - 1e-3)
    u = d_vec / np.maximum(d, 1e-9)
    wrist = shoulder + u * d_clip
    a = (l1**2 - l2**2 + d_clip**2) / (2 * d_clip)
    h = np.sqrt(np.maximum(l1**2 - a**2, 0))
    p = pole - (pole * u).sum(-1, keepdims=True) * u
    p = p / np.maximum(np.sqrt((p * p).sum(-1, keepdims=True)), 1e-9)
    return shoulder + u * a + p * h, wrist


@dataclass
class Episode:
    """A scripted episode of one subject at a place in the scene.

    Args:
        start_xy_m: root position on the floor plane (radar frame x, y) at t = 0.
        floor_z_m: floor height in the radar frame (negative: the radar is above the floor).
        heading_rad: extra rotation of the body about z (0 = facing the radar).
        walkable_xy_m: the floor the root may walk on, (x range, y range) in the radar frame
            (`Room.walkable_xy_m`: inside the walls); a walk that reaches its edge slides along
            it. None: no walls (only the radial limits below).
    """

    subject: Subject
    segments: list[Segment]
    start_xy_m: tuple[float, float]
    floor_z_m: float
    seed: int = 0
    heading_rad: float = 0.0
    walkable_xy_m: tuple[tuple[float, float], tuple[float, float]] | None = None
    _root_t: np.ndarray = field(init=False, repr=False)
    _root_xy: np.ndarray = field(init=False, repr=False)
    _yaw: np.ndarray = field(init=False, repr=False)

    def __post_init__(self) -> None:
        self._bounds = np.concatenate([[0.0], np.cumsum([s.duration_s for s in self.segments])])
        rng = np.random.default_rng(self.seed)
        self._fidgets = np.sort(
            rng.uniform(0, self.duration_s, size=rng.poisson(self.subject.fidget_rate_hz * self.duration_s + 1e-9))
        )
        self._fidget_dirs = rng.standard_normal((len(self._fidgets), 3)) * [0.05, 0.05, 0.04]
        self._sway_phase = rng.uniform(0, 2 * np.pi, 3)
        self._integrate_root()

    @property
    def duration_s(self) -> float:
        return float(self._bounds[-1])

    def label_at(self, t_s: np.ndarray) -> np.ndarray:
        """Action label of each time (the scripted segment containing it)."""
        i = np.clip(np.searchsorted(self._bounds, t_s, side="right") - 1, 0, len(self.segments) - 1)
        return np.array([self.segments[k].action for k in np.atleast_1d(i)])

    def weights(self, t: float) -> np.ndarray:
        """Blend weight of each segment at time t (smoothstep across boundaries), sums to 1."""
        w = np.zeros(len(self.segments))
        for k in range(len(self.segments)):
            lo, hi = self._bounds[k], self._bounds[k + 1]
            rise = 1.0 if k == 0 else _smoothstep((t - lo) / BLEND_S + 0.5)
            fall = 1.0 if k == len(self.segments) - 1 else 1.0 - _smoothstep((t - hi) / BLEND_S + 0.5)
            w[k] = rise * fall
        return w / max(w.sum(), 1e-9)

    # ---------------------------------------------------------------- root
    def _integrate_root(self) -> None:
        dt = 0.01
        t = np.arange(0.0, self.duration_s + 0.5, dt)
        xy = np.zeros((t.size, 2))
        yaw = np.zeros(t.size)
        pos = np.array(self.start_xy_m, dtype=float)
        ang = 0.0
        for i, ti in enumerate(t):
            w = self.weights(ti)
            to_radar = -pos / max(np.linalg.norm(pos), 1e-6)
            vel = np.zeros(2)
            rate = 0.0
            for k, seg in enumerate(self.segments):
                if seg.action != BODY_MOVE or w[k] == 0:
                    continue
                v = self.subject.walk_speed_mps
                if seg.move == "approach":
                    vel += w[k] * v * to_radar * seg.direction
                elif seg.move == "leave":
                    vel -= w[k] * v * to_radar * seg.direction
                elif seg.move == "sidestep":
                    vel += w[k] * 0.6 * v * np.array([-to_radar[1], to_radar[0]]) * seg.direction
                elif seg.move == "turn":
                    rate += (
                        w[k]
                        * seg.direction
                        * np.pi
                        / max(seg.duration_s, 0.5)
                        * np.cos(np.pi * (ti - self._bounds[k]) / max(seg.duration_s, 0.5))
                    )
            # stay between 0.8 m and 4.8 m from the radar, and inside the walls
            r = np.linalg.norm(pos)
            if (r < 0.8 and vel @ to_radar > 0) or (r > 4.8 and vel @ to_radar < 0):
                vel = vel - (vel @ to_radar) * to_radar
            for axis, (lo, hi) in enumerate(self.walkable_xy_m or ()):
                if (pos[axis] <= lo and vel[axis] < 0) or (pos[axis] >= hi and vel[axis] > 0):
                    vel[axis] = 0.0
            pos = pos + vel * dt
            ang += rate * dt
            xy[i], yaw[i] = pos, ang
        self._root_t, self._root_xy, self._yaw = t, xy, yaw

    def _root(self, t: float) -> tuple[np.ndarray, float]:
        x = np.interp(t, self._root_t, self._root_xy[:, 0])
        y = np.interp(t, self._root_t, self._root_xy[:, 1])
        return np.array([x, y]), float(np.interp(t, self._root_t, self._yaw))

    # ---------------------------------------------------------------- pose
    def pose(self, t: float) -> tuple[np.ndarray, np.ndarray]:
        """Skeleton joints [len(SKELETON), 3] in the radar frame and the forward direction at time t."""
        L = self.subject.shape.lengths_m()
        w = self.weights(t)
        body = np.zeros((len(SKELETON), 3))
        for k, seg in enumerate(self.segments):
            if w[k] > 1e-4:
                body += w[k] * self._action_pose(seg, t - self._bounds[k], t, L)
        xy, yaw = self._root(t)
        to_radar = -xy / max(np.linalg.norm(xy), 1e-6)
        heading = np.arctan2(to_radar[1], to_radar[0]) + self.heading_rad + yaw
        fwd = np.array([np.cos(heading), np.sin(heading), 0.0])
        right = np.array([fwd[1], -fwd[0], 0.0])  # fwd × z
        rot = np.stack([right, fwd, [0.0, 0.0, 1.0]], axis=1)  # body -> radar
        sway = 0.012 * np.sin(2 * np.pi * np.array([0.17, 0.23]) * t + self._sway_phase[:2])
        origin = np.array([xy[0] + sway[0], xy[1] + sway[1], self.floor_z_m + L["pelvis_height"]])
        return body @ rot.T + origin, fwd

    def _action_pose(self, seg: Segment, t_local: float, t: float, L: dict) -> np.ndarray:
        sub = self.subject
        p = np.zeros((len(SKELETON), 3))
        breath = 0.005 * np.sin(2 * np.pi * 0.25 * t + self._sway_phase[2])
        p[J["chest"]] = [0, breath, L["chest_above_pelvis"]]
        p[J["neck"]] = [0, breath * 0.6, L["neck_above_pelvis"]]
        p[J["head"]] = [0, 0.01 + breath * 0.4, L["head_above_pelvis"]]
        for side, sx in (("left", -1.0), ("right", 1.0)):
            p[J[f"{side}_shoulder"]] = [sx * L["shoulder_half_width"], breath * 0.6, L["shoulder_above_pelvis"]]
            p[J[f"{side}_hip"]] = [sx * L["hip_half_width"], 0, 0]
        gait = seg.action == BODY_MOVE
        step_hz = 1.6 * (0.7 + sub.walk_speed_mps / 2)
        for side, _sx, ph in (("left", -1.0, 0.0), ("right", 1.0, np.pi)):
            hip = p[J[f"{side}_hip"]]
            if sub.sits and seg.action != BODY_MOVE:
                knee = hip + [0, L["thigh"], 0]
                ankle = knee + [0, 0.05, -L["shank"]]
            else:
                swing = 0.35 * np.sin(2 * np.pi * step_hz * t_local + ph) if gait else 0.0
                lift = 0.25 * max(0.0, np.sin(2 * np.pi * step_hz * t_local + ph)) if gait else 0.0
                knee = hip + L["thigh"] * np.array([0, np.sin(swing), -np.cos(swing)])
                ankle = knee + L["shank"] * np.array([0, np.sin(swing - lift), -np.cos(swing - lift)])
            p[J[f"{side}_knee"]], p[J[f"{side}_ankle"]] = knee, ankle

        sides = (("left", -1.0, np.pi), ("right", 1.0, 0.0))
        targets, poles = [], []
        fidget = self._fidget(t)
        for side, sx, ph in sides:
            sh = p[J[f"{side}_shoulder"]]
            reach = L["upper_arm"] + L["forearm"]
            active = side == sub.hand
            pole = np.array([sx, -0.3, -1.0])
            if seg.action == AZIMUTH_WAVE and active:
                centre = sh + [sx * 0.18, 0.22, sub.wave_height_m]
                s = np.sin(2 * np.pi * sub.wave_hz * t_local)
                target = centre + [sub.wave_amplitude_m * s, 0.0, -0.04 * s * s]
                pole = np.array([sx * sub.elbow_out_m * 6, 0.2, -1.0])
            elif seg.action == RADIAL_WAVE and active:
                centre = sh + [sx * 0.1, 0.3, 0.0 + 0.5 * sub.wave_height_m]
                s = np.sin(2 * np.pi * sub.wave_hz * 0.8 * t_local)
                target = centre + [0.0, sub.radial_amplitude_m * s, 0.03 * s]
                pole = np.array([sx, -0.2, -1.0])
            elif seg.action == BODY_MOVE:
                sw = 0.25 * np.sin(2 * np.pi * step_hz * t_local + ph) if seg.move != "turn" else 0.05
                target = sh + reach * 0.95 * np.array([sx * 0.08, np.sin(sw), -np.cos(sw)])
            elif sub.sits:
                target = sh + [sx * 0.02, 0.35, -0.35]
            else:
                target = sh + [sx * 0.06, 0.06, -reach * 0.93]
            if seg.action == STATIC or not active:
                target = target + fidget
            targets.append(target)
            poles.append(pole)
        shoulders = [J[f"{side}_shoulder"] for side, _, _ in sides]
        elbow, wrist = two_link_ik(p[shoulders], np.array(targets), L["upper_arm"], L["forearm"], np.array(poles))
        hand_dir = wrist - elbow
        hand_dir /= np.maximum(np.sqrt((hand_dir * hand_dir).sum(-1, keepdims=True)), 1e-9)
        for i, (side, _, _) in enumerate(sides):
            p[J[f"{side}_elbow"]], p[J[f"{side}_wrist"]] = elbow[i], wrist[i]
            p[J[f"{side}_hand"]] = wrist[i] + hand_dir[i] * L["hand"]
        if sub.sits and seg.action != BODY_MOVE:  # on a chair: pelvis at seat height
            p[:, 2] -= L["pelvis_height"] - (L["shank"] + 0.08)
        return p

    def _fidget(self, t: float) -> np.ndarray:
        """Small hand movements while static (scratching, adjusting): 1 s bumps at random times."""
        if self._fidgets.size == 0:
            return np.zeros(3)
        dt = t - self._fidgets
        bump = np.where((dt > 0) & (dt < 1.0), np.sin(np.pi * np.clip(dt, 0, 1)) ** 2, 0.0)
        return bump @ self._fidget_dirs


def _smoothstep(x: float) -> float:
    x = min(max(x, 0.0), 1.0)
    return x * x * (3 - 2 * x)


def random_script(
    rng: np.random.Generator, duration_s: float, action_mix: tuple[float, float, float, float] = (0.3, 0.25, 0.25, 0.2)
) -> list[Segment]:
    """A random action sequence of about `duration_s`, static between gestures."""
    segs: list[Segment] = []
    total = 0.0
    mix = np.asarray(action_mix) / np.sum(action_mix)
    while total < duration_s:
        a = int(rng.choice(4, p=mix))
        if segs and segs[-1].action == a:
            a = STATIC if a != STATIC else int(rng.choice([1, 2, 3]))
        dur = float(rng.uniform(2.0, 5.0)) if a == STATIC else float(rng.uniform(2.0, 4.0))
        if a == BODY_MOVE:
            segs.append(
                Segment(
                    a,
                    dur,
                    move=str(rng.choice(["step", "approach", "leave", "turn", "sidestep"])),
                    direction=float(rng.choice([-1.0, 1.0])),
                )
            )
        else:
            segs.append(Segment(a, dur))
        total += dur
    return segs
