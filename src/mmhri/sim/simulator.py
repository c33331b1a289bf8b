"""The scene simulator: a person, a scene, the robot's arms -> raw ADC frames and labels.

Per frame (the active chirp time T of the frame, 0 .. T):

1. pose the person at 0, T/2 and T; sample the radar-facing surface scatterers with their
   ellipsoid RCS; the robot's arm links and the fluttering curtain likewise;
2. trace direct paths and multipath ghosts (image method) and occlusion losses;
3. amplitudes from the radar equation (`FrontEnd`), with per-frame RCS fluctuation (an AR(1)
   complex gain per body scatterer, so parts fade for a frame or two); prune ghosts weaker than
   the scene's dynamic range;
4. quadratic trajectories through the three poses -> `SynthesisEngine` (per-chirp positions);
5. add the static scene (walls, furniture; synthesised once), the channel mismatch, thermal
   noise, and quantise to int16.

Labels (radar frame, at T/2): action, root (pelvis), the 8 upper-body joints.
"""

from __future__ import annotations

from collections.abc import Iterator
from dataclasses import dataclass

import numpy as np

from mmhri.cluster import keep_freed_memory
from mmhri.radar.config import RadarConfig
from mmhri.sim.arm import ArmJoints, link_axes, link_points, link_rcs_m2, reach_motion, still_motion
from mmhri.sim.body import LABEL_INDEX, PosedSurface, SurfaceModel, facing_rcs_m2, posed_points
from mmhri.sim.engine import SynthesisEngine, quadratic_fit
from mmhri.sim.fmcw import noisy_adc_frame
from mmhri.sim.frontend import FrontEnd
from mmhri.sim.motion import Episode
from mmhri.sim.propagation import trace_paths
from mmhri.sim.scene import Scene

BODY_FLUCTUATION_CORR = 0.6  # frame-to-frame correlation of a body scatterer's complex gain
CURTAIN_FLUCTUATION_CORR = 0.9


@dataclass(frozen=True)
class FrameLabels:
    t_s: float
    action: int
    root_m: np.ndarray  # [3], radar frame
    joints_m: np.ndarray  # [8, 3], radar frame


def tilt_matrix(tilt_deg: float) -> np.ndarray:
    """World (z up) -> radar frame rotation for a boresight tilted down by `tilt_deg`."""
    a = np.radians(tilt_deg)
    return np.array([[1, 0, 0], [0, np.cos(a), -np.sin(a)], [0, np.sin(a), np.cos(a)]])


class SceneSimulator:
    """Raw ADC frames of a scene, reproducible from `seed`."""

    def __init__(
        self,
        cfg: RadarConfig,
        scene: Scene,
        frontend: FrontEnd | None = None,
        seed: int = 0,
        fast_time_blocks: int = 8,
        arm_joints: ArmJoints | None = None,
    ):
        keep_freed_memory()  # a frame's ~25 MB of temporaries reuse the heap instead of faulting pages in
        rx = scene.receiver  # the scene's receiver unless a front end is given explicitly
        self.frontend = frontend or FrontEnd(
            noise_figure_db=rx.noise_figure_db,
            channel_gain_std_db=rx.channel_gain_std_db,
            channel_phase_std_deg=rx.channel_phase_std_deg,
        )
        self.cfg, self.scene = cfg, scene
        self.engine = SynthesisEngine(cfg, fast_time_blocks)
        self.rng = np.random.default_rng(seed)
        self.origin = np.array([0.0, 0.0, scene.radar.height_m])
        self.rot = tilt_matrix(scene.radar.tilt_deg)
        self.mismatch = self.frontend.channel_mismatch(cfg, self.rng).reshape(1, cfg.n_tx, cfg.n_rx, 1)
        self.noise_std = self.frontend.noise_std_counts(cfg)
        if arm_joints is not None:
            self.arm_joints = arm_joints
        elif scene.arms.motion == "reach":
            self.arm_joints = reach_motion(scene.arms, phase=float(self.rng.uniform(0, 2 * np.pi)))
        else:
            self.arm_joints = still_motion()
        self._curtain = self._curtain_grid()
        self._curtain_gain = self._complex_gauss(len(self._curtain[0]))
        self._body_gain: np.ndarray | None = None
        self.static_cube = self._static_cube() * self.mismatch  # what the receivers get of it

    # ---------------------------------------------------------------- frames
    def to_radar(self, p_world: np.ndarray) -> np.ndarray:
        return (p_world - self.origin) @ self.rot.T

    def frame_times(self, frame_index: int) -> np.ndarray:
        t0 = frame_index * self.cfg.frame_period_s
        return t0 + np.array([0.0, 0.5, 1.0]) * self.engine.active_s

    def run(
        self, episode: Episode | None, surface: SurfaceModel | None, n_frames: int
    ) -> Iterator[tuple[np.ndarray, FrameLabels | None]]:
        """Yield (ADC frame complex64 [loops, tx, rx, samples], labels or None) for each frame."""
        self._body_gain = None
        for f in range(n_frames):
            yield self.frame(episode, surface, f)

    def frame(
        self, episode: Episode | None, surface: SurfaceModel | None, frame_index: int
    ) -> tuple[np.ndarray, FrameLabels | None]:
        times = self.frame_times(frame_index)
        pts, rcs, ghost, fluct, labels = [], [], [], [], None

        def add(points: np.ndarray, rcs_m2: np.ndarray, ghosts: np.ndarray, gain: np.ndarray) -> None:
            """One group of scatterers: positions [N, 3 instants, 3], RCS, whether they cast ghosts, gain."""
            pts.append(points)
            rcs.append(rcs_m2)
            ghost.append(ghosts)
            fluct.append(gain)

        if episode is not None and surface is not None:
            poses = [episode.pose(t) for t in times]
            pos, nrm, seg_rcs = posed_points(surface, np.stack([j for j, _ in poses]), np.stack([f for _, f in poses]))
            body_pts = pos.transpose(1, 0, 2)  # [N, 3 instants, 3] world
            body_rcs = facing_rcs_m2(PosedSurface(pos[1], nrm[1], surface.segment, seg_rcs[1]))
            if self._body_gain is None:
                self._body_gain = self._complex_gauss(len(body_rcs))
            else:
                self._body_gain = self._ar1(self._body_gain, BODY_FLUCTUATION_CORR)
            vis = body_rcs > 0
            add(body_pts[vis], body_rcs[vis], np.ones(vis.sum(), bool), self._body_gain[vis])
            joints_mid = self.to_radar(poses[1][0])
            labels = FrameLabels(
                t_s=float(times[1]),
                action=int(episode.label_at(times[1])[0]),
                root_m=joints_mid[0],
                joints_m=joints_mid[LABEL_INDEX],
            )
        if self.scene.arms.enabled:
            joints = np.stack([self.arm_joints(t) for t in times])  # [3 instants, 2 arms, 3]
            arm = link_points(self.scene.arms, self.origin, joints)[0].transpose(1, 0, 2)  # [points, 3 instants, 3]
            arm_rcs = link_rcs_m2(self.scene.arms, arm[:, 1], self.origin, link_axes(arm[:, 1]), self.cfg.wavelength_m)
            add(arm, arm_rcs, np.ones(len(arm), bool), np.ones(len(arm), np.complex64))
        if len(self._curtain[0]):
            self._curtain_gain = self._ar1(self._curtain_gain, CURTAIN_FLUCTUATION_CORR)
            cur = np.stack([self._curtain_at(t) for t in times], axis=1)
            add(cur, self._curtain[1], np.zeros(len(cur), bool), self._curtain_gain)
        if not pts:
            return noisy_adc_frame(self.static_cube.copy(), self.noise_std, self.rng), labels
        frame = self._synthesize(  # a new array (the engine's, through the receivers' mismatch)
            np.concatenate(pts), np.concatenate(rcs), np.concatenate(ghost), np.concatenate(fluct)
        )
        return noisy_adc_frame(frame, self.noise_std, self.rng, offset=self.static_cube), labels

    def _synthesize(
        self, pts_world: np.ndarray, rcs: np.ndarray, ghost_src: np.ndarray, fluct: np.ndarray
    ) -> np.ndarray:
        paths = trace_paths(self.scene, self.origin, pts_world, with_ghosts=ghost_src)
        pos_r = self.to_radar(paths.positions_m)  # [M, 3, 3]
        direction = pos_r[:, 1] / np.linalg.norm(pos_r[:, 1], axis=-1, keepdims=True)
        amp = (
            self.frontend.amplitude_counts(self.cfg, rcs[paths.source], paths.r_out_m, paths.r_back_m, direction)
            * paths.coefficient
        )
        keep = paths.order == 0
        ghosts = np.flatnonzero(~keep)
        if ghosts.size:
            strongest = amp[keep].max() if keep.any() else amp.max()
            ghosts = ghosts[amp[ghosts] >= strongest * 10 ** (-self.scene.ghost_dynamic_range_db / 20)]
            ghosts = ghosts[np.argsort(amp[ghosts])[::-1][: self.scene.max_ghosts]]
            keep[ghosts] = True
        keep &= amp > 0
        # a scatterer's ghosts share its fluctuation; each path gets its own carrier phase offset
        a = amp[keep] * fluct[paths.source[keep]]
        q = quadratic_fit(pos_r[keep, 0], pos_r[keep, 1], pos_r[keep, 2], self.engine.active_s)
        return self.engine.synthesize(q, a, channel_gain=self.mismatch[0, :, :, 0])

    # ---------------------------------------------------------------- scene parts
    def _complex_gauss(self, n: int) -> np.ndarray:
        return ((self.rng.standard_normal(n) + 1j * self.rng.standard_normal(n)) / np.sqrt(2)).astype(np.complex64)

    def _ar1(self, g: np.ndarray, rho: float) -> np.ndarray:
        return (rho * g + np.sqrt(1 - rho**2) * self._complex_gauss(len(g))).astype(np.complex64)

    def _curtain_grid(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        pts, rcs, phase = [], [], []
        for c in self.scene.curtains:
            w, h = c.x_m[1] - c.x_m[0], c.top_m - c.bottom_m
            nx = max(2, int(round(w * np.sqrt(c.points_per_m2))))
            nz = max(2, int(round(h * np.sqrt(c.points_per_m2))))
            xs = np.linspace(c.x_m[0], c.x_m[1], nx)
            zs = np.linspace(c.bottom_m, c.top_m, nz)
            gx, gz = np.meshgrid(xs, zs)
            n = gx.size
            jitter = self.rng.uniform(-0.5, 0.5, (n, 2)) * [w / nx, h / nz]
            p = np.stack([gx.ravel() + jitter[:, 0], np.full(n, c.y_m), gz.ravel() + jitter[:, 1]], axis=1)
            pts.append(p)
            rcs.append(np.full(n, c.reflectivity_rcs_m2_per_m2 * w * h / n))
            # flutter: a slow travelling wave across the sheet plus per-point irregularity
            phase.append(
                np.stack(
                    [
                        2 * np.pi * p[:, 0] / 1.2 + self.rng.uniform(0, 0.8, n),
                        np.full(n, c.flutter_amplitude_m),
                        np.full(n, c.flutter_hz),
                    ],
                    axis=1,
                )
            )
        if not pts:
            return np.zeros((0, 3)), np.zeros(0), np.zeros((0, 3))
        return np.concatenate(pts), np.concatenate(rcs), np.concatenate(phase)

    def _curtain_at(self, t: float) -> np.ndarray:
        base, _, ph = self._curtain
        out = base.copy()
        out[:, 1] += ph[:, 1] * (
            0.7 * np.sin(2 * np.pi * ph[:, 2] * t + ph[:, 0])
            + 0.3 * np.sin(2 * np.pi * 2.7 * ph[:, 2] * t + 1.3 * ph[:, 0])
        )
        return out

    def _static_cube(self) -> np.ndarray:
        """Walls and furniture: static, synthesised once per simulator."""
        s, o = self.scene, self.origin
        r = s.room
        pts = [[r.x_m[0], 0.5, o[2]], [r.x_m[1], 0.5, o[2]], [0.0, r.y_m[1], o[2]]]
        rcs = [r.wall_rcs_m2] * 3
        for b in s.boxes:
            (cx, cy, cz), (sx, sy, sz) = b.centre_m, b.size_m
            corners = [[cx + dx * sx / 2, cy - sy / 2, cz + sz / 2] for dx in (-1, 0, 1)]
            pts += corners
            rcs += [b.rcs_m2 / len(corners)] * len(corners)
        p = self.to_radar(np.asarray(pts, dtype=float))
        direction = p / np.linalg.norm(p, axis=-1, keepdims=True)
        rng_m = np.linalg.norm(p, axis=-1)
        amp = self.frontend.amplitude_counts(self.cfg, np.asarray(rcs), rng_m, rng_m, direction)
        phase = np.exp(1j * self.rng.uniform(0, 2 * np.pi, len(amp)))
        q = quadratic_fit(p, p, p, self.engine.active_s)
        return self.engine.synthesize(q, amp * phase)
