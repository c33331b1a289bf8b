"""Streaming perception: one frame in (RD map + point cloud), one `HumanState` out.

The perceiver keeps what the batched model sees as windows: the last `rdt_frames` (20) RD maps
with their noise floors (for the frame-wise RDT stream: the last 20 frames' encodings, each
computed once when its frame arrived), the last 4 point clouds (`dsp.pointcloud.stack_frames`),
the MSSM state and the served root's: the model's learned track (`root_track`) or, without one,
the root hold (`root_hold`), and a pose track's (`pose_track`). Fed an episode frame by frame it
gives the same outputs as the batched model on the whole sequence (tested). `reset()` between
people or sessions.
"""

from __future__ import annotations

from collections import deque

import numpy as np
import torch
from jaxtyping import Bool, Float

from mmhri.dsp.pointcloud import POINT_STACK_FRAMES, stack_frames
from mmhri.dsp.rdt import RdtBuffer
from mmhri.perception.drp import DRPModel, class_probabilities, decision_logits
from mmhri.perception.inputs import doppler_pooled, frame_floor_db, frame_maps, point_inputs, rdt_views
from mmhri.perception.pose_track import points_seen
from mmhri.perception.root_hold import RootHold
from mmhri.perception.root_track import TrackState, frame_evidence
from mmhri.perception.state import HumanState

MIN_RECEIVED = 0.5  # below this share of a frame's bytes the state is invalid (degrade, don't drop, above it)


class Perceiver:
    def __init__(
        self,
        model: DRPModel,
        range_bins: int | None = None,
        doppler_bins: int | None = None,
        frame_period_s: float = 0.1,
    ):
        self.model = model.for_streaming()
        cfg = model.cfg
        self.cfg = cfg
        self._rd_shape = (
            (range_bins or cfg.range_bins, doppler_bins or cfg.doppler_bins * cfg.doppler_pool) if cfg.use_rdt else None
        )
        # the window stream reads the last 20 maps; a frame-wise one keeps each frame's encoding instead
        # (its maps Doppler-pooled as they arrive: `inputs.doppler_pooled`)
        self._rd = (
            RdtBuffer(self._rd_shape[0], self._rd_shape[1] // cfg.doppler_pool, cfg.rdt_frames)
            if self._rd_shape is not None and not self.model.framewise
            else None
        )
        self._floors: deque[float] = deque(maxlen=cfg.rdt_frames)  # the window stream's
        self._rd_feats: deque[torch.Tensor] = deque(maxlen=cfg.rdt_frames)  # a frame-wise stream's
        self._last_rd: np.ndarray | None = None  # the last RD map: what a corrupt or missing one is replaced by
        self._points: deque[tuple[np.ndarray, np.ndarray]] = deque(maxlen=POINT_STACK_FRAMES)
        self._h: torch.Tensor | None = None
        self._hold = RootHold()
        self._track: TrackState | None = None
        self._pose_h: torch.Tensor | None = None  # the pose track's state
        self.frame_period_s = frame_period_s

    @property
    def rd_shape(self) -> tuple[int, int] | None:
        """The RD map shape [range, doppler] this perceiver takes (None: a point-cloud-only model)."""
        return self._rd_shape

    def reset(self) -> None:
        if self._rd is not None:
            self._rd.reset()
        self._last_rd = None
        self._floors.clear()
        self._rd_feats.clear()
        self._points.clear()
        self._h = None
        self._hold.reset()
        self._track = None
        self._pose_h = None

    def _inputs(self) -> dict[str, torch.Tensor]:
        inputs = {}
        if self._rd_feats:
            feats = list(self._rd_feats)
            feats = [feats[0]] * (self.cfg.rdt_frames - len(feats)) + feats  # padded with the first frame
            inputs["rd_frame_features"] = torch.stack(feats, dim=1)  # [1, W, 2F]
        elif self._rd is not None:
            rdt = torch.from_numpy(self._rd.window())[None, None]  # [1, 1, T, R, D'], already pooled
            floors = list(self._floors)
            floors = [floors[0]] * (self.cfg.rdt_frames - len(floors)) + floors
            inputs["rt"], inputs["dt"] = rdt_views(
                rdt, torch.tensor(floors)[None, None], doppler_pool=1, channels_last=True
            )
        stack, valid = stack_frames(np.stack([p for p, _ in self._points]), np.stack([v for _, v in self._points]))
        pts, mask = point_inputs(
            torch.from_numpy(stack)[None, None],
            torch.from_numpy(valid)[None, None],
            self.cfg.max_points,
            POINT_STACK_FRAMES,
            self.cfg.point_rank_db_per_decade,
        )
        n = max(int(mask.sum()), 1)  # valid points come first; masked ones never reach a neighbourhood or a pool
        inputs["points"], inputs["points_mask"] = pts[:, :, :n], mask[:, :, :n]
        return inputs

    @torch.no_grad()
    def step(
        self,
        rd_db: Float[np.ndarray, "range doppler"] | None,
        points: Float[np.ndarray, "k 5"],
        valid: Bool[np.ndarray, " k"],
        timestamp_s: float = 0.0,
        received: float = 1.0,
    ) -> HumanState:
        """rd_db [range, doppler] (dB), points [K, 5], valid [K] -> HumanState.

        `received`: the share of the frame's bytes that arrived (True/False for complete or not);
        a partial frame is perceived as it is and the state carries it as its quality.
        """
        received = float(received)
        reason = ""
        finite = np.isfinite(points[valid]).all() and (rd_db is None or np.isfinite(rd_db).all())
        if not finite:
            points, valid = np.zeros_like(points), np.zeros_like(valid)
            reason = "non-finite radar input (frame ignored)"
        if self._rd_shape is not None:
            if rd_db is None or not finite:
                rd_db = self._last_rd if self._last_rd is not None else np.zeros(self._rd_shape, np.float32)
            rd16 = torch.from_numpy(np.array(rd_db, np.float32)).half()  # the datasets store RD maps as float16
            self._last_rd = rd16.float().numpy()
            floor = frame_floor_db(rd16)
            if self._rd is not None:
                self._rd.push(doppler_pooled(rd16, self.cfg.doppler_pool).numpy())
                self._floors.append(float(floor))
            else:
                maps = frame_maps(rd16[None, None], floor[None, None], self.cfg.doppler_pool)
                self._rd_feats.append(self.model.encode_rd_frames(maps)[:, 0])
        self._points.append((np.asarray(points, np.float32), np.asarray(valid, bool)))
        inputs = self._inputs()
        out = self.model(inputs, h0=self._h)
        self._h = out.get("h")
        n_points = int(sum(v.sum() for _, v in self._points))
        if not reason and n_points == 0:
            reason = "no radar points in the last 4 frames"
        if not reason and not received >= MIN_RECEIVED:
            reason = f"only {100 * received:.0f} % of the frame received (lost packets)"
        served = decision_logits(out, self.cfg)  # the class as served (the tracks read the network's own)
        p_active = float(torch.sigmoid(served["active_logit"][0, 0])) if "active_logit" in served else 1.0
        root = out["root_m"][0, 0].numpy()
        sigma = float(out["root_sigma_m"][0, 0]) if "root_sigma_m" in out else float("nan")
        if self.model.track is not None:  # the served root: the learned track, else the root hold
            track_root, track_sigma, self._track = self.model.track(out["root_m"], frame_evidence(out), self._track)
            root, sigma = track_root[0, 0].numpy(), float(track_sigma[0, 0])
            if self.model.pose_track is not None:  # the served pose: the learned pose track's
                seen = points_seen(inputs["points"], inputs["points_mask"], track_root)
                p_class = class_probabilities(out, self.cfg)
                out["pose_m"], self._pose_h = self.model.pose_track.serve(
                    out["pose_m"], p_class, seen, track_root, self._pose_h
                )
        elif "root_sigma_m" in out:
            root, sigma = self._hold.step(root, sigma, self.frame_period_s)
        pose = out["pose_m"][0, 0].numpy() if "pose_m" in out else np.zeros((self.cfg.n_joints, 3), np.float32)
        return HumanState(
            timestamp_s=timestamp_s,
            p_active=p_active,
            p_action=torch.softmax(served["action_logits"][0, 0], -1).numpy(),
            root_m=root,
            joints_m=pose + root,
            valid=not reason,
            n_points=n_points,
            reason=reason,
            root_sigma_m=sigma,
            quality=received,
        )
