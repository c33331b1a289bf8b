"""Streaming perception: one frame in (RD map + point cloud), one `HumanState` out.

The perceiver keeps what the batched model sees as windows: the last `rdt_frames` (20) RD maps
with their noise floors (for the frame-wise RDT stream: the last 20 frames' encodings, each
computed once when its frame arrived), the last 4 point clouds (`dsp.pointcloud.stack_frames`),
the MSSM state and the served root's: the model's learned track (`root_track`) or, without one,
the root hold (`root_hold`), and a pose track's (`pose_track`). Fed an episode frame by frame it
gives the same outputs as the batched model on the whole sequence (tested). `reset()` between
people or sessions.

A step's tensor work, the network and its tracks, is one function (`served_frame`); a perceiver
made with `compiled=True` (the runtime's `compile_perception`) runs it compiled for this CPU by
torch.compile: the same outputs within float rounding, a whole step (DSP + perceiver) 1.5-1.6x
faster on one thread of a 2-core CPU (benchmarks/perception.py), after a warm-up when it is made.
"""

from __future__ import annotations

import weakref
from collections import deque
from collections.abc import Callable
from typing import NamedTuple

import numpy as np
import torch
from jaxtyping import Bool, Float

from mmhri.dsp.pointcloud import POINT_STACK_FRAMES, stack_frames
from mmhri.dsp.rdt import RdtBuffer
from mmhri.errors import MmhriError
from mmhri.perception.drp import DRPModel, class_probabilities, decision_logits
from mmhri.perception.inputs import doppler_pooled, frame_floor_db, frame_maps, point_inputs, rdt_views
from mmhri.perception.pose_track import points_seen
from mmhri.perception.root_hold import RootHold
from mmhri.perception.root_track import TrackState, frame_evidence
from mmhri.perception.state import HumanState

NAN = float("nan")
MIN_RECEIVED = 0.5  # below this share of a frame's bytes the state is invalid (degrade, don't drop, above it)


class Served(NamedTuple):
    """One frame through the network and its tracks: the served class probabilities, root and σ
    (the track's; the network's before the root hold), the root-relative pose, and the states."""

    p_active: torch.Tensor  # []
    p_action: torch.Tensor  # [n_actions]
    root_m: torch.Tensor  # [3]
    root_sigma_m: torch.Tensor  # [] (NaN: a model without a σ head)
    pose_m: torch.Tensor  # [n_joints, 3]
    h: torch.Tensor | None  # the MSSM's
    track: TrackState | None  # the root track's
    pose_h: torch.Tensor | None  # the pose track's


def served_frame(
    model: DRPModel,
    inputs: dict[str, torch.Tensor],
    h: torch.Tensor | None,
    track: TrackState | None,
    pose_h: torch.Tensor | None,
) -> Served:
    """The network and its tracks on one frame's inputs (tensors in, tensors out: what a compiled
    perceiver compiles)."""
    cfg = model.cfg
    out = model(inputs, h0=h)
    served = decision_logits(out, cfg)  # the class as served (the tracks read the network's own)
    p_active = torch.sigmoid(served["active_logit"][0, 0]) if "active_logit" in served else torch.ones(())
    root, sigma = out["root_m"][0, 0], out["root_sigma_m"][0, 0] if "root_sigma_m" in out else torch.tensor(NAN)
    pose = out.get("pose_m")
    if model.track is not None:  # the served root: the learned track (else the root hold, in `Perceiver.step`)
        track_root, track_sigma, track = model.track(out["root_m"], frame_evidence(out), track)
        root, sigma = track_root[0, 0], track_sigma[0, 0]
        if model.pose_track is not None and pose is not None:  # the served pose: the learned pose track's
            seen = points_seen(inputs["points"], inputs["points_mask"], track_root)
            pose, pose_h = model.pose_track.serve(pose, class_probabilities(out, cfg), seen, track_root, pose_h)
    return Served(
        p_active,
        torch.softmax(served["action_logits"][0, 0], -1),
        root,
        sigma,
        torch.zeros(cfg.n_joints, 3) if pose is None else pose[0, 0],
        out.get("h"),
        track,
        pose_h,
    )


# a model -> its streaming copy and `served_frame` compiled and warmed up for it: made once per process, shared
# by every compiled perceiver of the model (a server's robots), so none compiles again
_COMPILED: weakref.WeakKeyDictionary[DRPModel, tuple[DRPModel, Callable[..., Served]]] = weakref.WeakKeyDictionary()


class Perceiver:
    def __init__(
        self,
        model: DRPModel,
        range_bins: int | None = None,
        doppler_bins: int | None = None,
        frame_period_s: float = 0.1,
        compiled: bool = False,
    ):
        shared = _COMPILED.get(model) if compiled else None  # (a model compiled before: its copy and code)
        self.model = shared[0] if shared is not None else model.for_streaming()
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
        self._min_points = 1  # (compiled: `max_points`, one shape)
        self._served: Callable[..., Served] = served_frame
        self.compiled = False
        if shared is not None:
            self._served, self._min_points, self.compiled = shared[1], cfg.max_points, True
        elif compiled:
            self._compile(model)

    def _compile(self, model: DRPModel) -> None:
        """`served_frame` compiled for this CPU by torch.compile (inductor, C++ kernels) and warmed up
        here on made-up frames (once per model: `_COMPILED`). A step then never compiles again: an
        input the compiled code was not made for runs eagerly (`eager_on_recompile`), it does not
        stall. The point stack is padded to `max_points` (masked), so every frame has one shape.
        The same outputs as eager within float rounding (tested). The first compile on a machine
        takes minutes (cached on disk by PyTorch: seconds after); it needs a C++ compiler."""
        self._min_points = self.cfg.max_points
        self._served = torch.compile(served_frame, fullgraph=True, dynamic=False, options={"cpp_wrapper": True})
        rng = np.random.default_rng(0)
        k = self.cfg.max_points // POINT_STACK_FRAMES
        rd = None if self._rd_shape is None else np.zeros(self._rd_shape, np.float32)
        try:
            for t in range(3):  # the first frame (no states yet) and the frames after it: a graph each
                points = np.column_stack([rng.uniform(-1, 1, (k, 4)) + [0, 2, 0, 0], rng.uniform(10, 40, k)])
                self.step(rd, points.astype(np.float32), np.arange(k) < k // 2, 0.1 * t)
        except Exception as e:  # (a machine without a C++ compiler, say)
            self._served, self._min_points = served_frame, 1
            raise MmhriError(f"compiling the perception model failed: {str(e).strip().splitlines()[0]}") from None
        finally:
            self.reset()
        _COMPILED[model] = (self.model, self._served)
        self.compiled = True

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
        # valid points come first; masked ones never reach a neighbourhood or a pool (compiled: at least
        # `_min_points` of them, so the compiled network sees one range of shapes)
        n = min(max(int(mask.sum()), self._min_points), mask.shape[-1])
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
        if self.compiled:  # (the stance is the process's: every compiled perceiver sets the same one)
            with torch.compiler.set_stance("eager_on_recompile"):
                served = self._served(self.model, inputs, self._h, self._track, self._pose_h)
        else:  # eager, or compiling (the warm-up)
            served = self._served(self.model, inputs, self._h, self._track, self._pose_h)
        self._h, self._track, self._pose_h = served.h, served.track, served.pose_h
        n_points = int(sum(v.sum() for _, v in self._points))
        if not reason and n_points == 0:
            reason = "no radar points in the last 4 frames"
        if not reason and not received >= MIN_RECEIVED:
            reason = f"only {100 * received:.0f} % of the frame received (lost packets)"
        root, sigma = served.root_m.numpy(), float(served.root_sigma_m)
        if self.model.track is None and self.model.locating:  # the served root without a learned track: the hold
            root, sigma = self._hold.step(root, sigma, self.frame_period_s)
        pose = served.pose_m.numpy()
        return HumanState(
            timestamp_s=timestamp_s,
            p_active=float(served.p_active),
            p_action=served.p_action.numpy(),
            root_m=root,
            joints_m=pose + root,
            valid=not reason,
            n_points=n_points,
            reason=reason,
            root_sigma_m=sigma,
            quality=received,
        )
