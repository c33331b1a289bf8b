"""Frame -> RD map + point cloud, and a whole capture -> arrays (the `mmhri radar process` job)."""

from __future__ import annotations

from collections.abc import Callable, Iterable
from dataclasses import dataclass

import numpy as np
from jaxtyping import Complex

from mmhri.dsp.pointcloud import PointCloud, PointCloudExtractor, PointCloudParams
from mmhri.dsp.range_doppler import RangeDopplerParams, RangeDopplerProcessor
from mmhri.errors import ConfigError
from mmhri.radar.config import RadarConfig

# The DSP options a dataset's manifest records ("dsp") and a checkpoint inherits ("input" -> "dsp"):
# what a model was trained on, so what it must be served with (`FrameProcessor.from_options`).
DSP_OPTIONS = {"range_min_m": RangeDopplerParams, "range_max_m": RangeDopplerParams}
DSP_OPTIONS |= {"top_k": PointCloudParams, "threshold_db": PointCloudParams}


@dataclass(frozen=True)
class FrameResult:
    rd_db: np.ndarray  # float32 [range, doppler]
    cloud: PointCloud


def fill_lost_samples(frame: np.ndarray) -> np.ndarray:
    """Fill the samples of lost packets (exactly zero: a real ADC sample almost never is, in both
    I and Q) with the mean over the frame's other loops of the same TX, RX and sample.

    Zeros left in place are a step in fast time and a hole in slow time: after static clutter
    removal (minus the mean over loops) they become strong broadband returns across range and
    Doppler. Filled with the loop mean, clutter removal turns them into nothing.
    frame complex [loops, tx, rx, samples] -> the same shape (a new array when anything was lost).
    """
    lost = frame == 0
    if not lost.any():
        return frame
    good = ~lost
    n = good.sum(axis=0)
    mean = np.where(n > 0, np.where(good, frame, 0).sum(axis=0) / np.maximum(n, 1), 0)
    return np.where(lost, mean[None].astype(frame.dtype), frame)


class FrameProcessor:
    """The per-frame DSP chain for one configuration: ADC frame -> `FrameResult`."""

    def __init__(
        self, cfg: RadarConfig, rd_params: RangeDopplerParams | None = None, pc_params: PointCloudParams | None = None
    ):
        self.cfg = cfg
        self.rd = RangeDopplerProcessor(cfg, rd_params)
        self.pc = PointCloudExtractor(cfg, self.rd.range_m, self.rd.velocity_mps, pc_params)

    @classmethod
    def from_options(cls, cfg: RadarConfig, options: dict | None = None) -> FrameProcessor:
        """The chain with recorded DSP options (`DSP_OPTIONS`: a manifest's or a checkpoint's
        "dsp"); missing ones keep their defaults, an unknown one is a `ConfigError`."""
        options = options or {}
        unknown = sorted(set(options) - set(DSP_OPTIONS))
        if unknown:
            raise ConfigError(f"unknown DSP option(s) {', '.join(unknown)} (known: {', '.join(DSP_OPTIONS)})")
        of = {kind: {k: v for k, v in options.items() if DSP_OPTIONS[k] is kind} for kind in set(DSP_OPTIONS.values())}
        return cls(cfg, RangeDopplerParams(**of[RangeDopplerParams]), PointCloudParams(**of[PointCloudParams]))

    @property
    def range_m(self) -> np.ndarray:
        return self.rd.range_m

    @property
    def velocity_mps(self) -> np.ndarray:
        return self.rd.velocity_mps

    def __call__(self, frame: Complex[np.ndarray, "loops tx rx samples"], received: float = 1.0) -> FrameResult:
        """complex [loops, tx, rx, samples] -> `FrameResult`. `received` < 1: the frame lost
        packets (zero-filled); the lost samples are filled first (`fill_lost_samples`)."""
        if received < 1.0:
            frame = fill_lost_samples(frame)
        spectrum, rd_db = self.rd.process(frame)
        return FrameResult(rd_db=rd_db, cloud=self.pc.extract(spectrum, rd_db))


@dataclass
class ProcessedCapture:
    """Arrays of a processed capture (the fields of the `.npz` written by `mmhri radar process`)."""

    rd: np.ndarray  # float32 [frames, range, doppler]
    range_m: np.ndarray
    velocity_mps: np.ndarray
    points: np.ndarray  # float32 [frames, K, 5]
    points_valid: np.ndarray  # bool [frames, K]
    frame_complete: np.ndarray  # bool [frames]
    noise_floor_db: np.ndarray  # float32 [frames]
    timestamp_s: np.ndarray  # float64 [frames], frame index x frame period

    def as_arrays(self) -> dict[str, np.ndarray]:
        return dict(self.__dict__)


def process_frames(
    processor: FrameProcessor,
    frames: Iterable[np.ndarray],
    n_frames: int,
    frame_complete: np.ndarray | None = None,
    on_frame: Callable[[int], None] | None = None,
) -> ProcessedCapture:
    """Run the chain over `n_frames` frames, filling preallocated arrays."""
    r, d = processor.rd.shape
    k = processor.pc.params.top_k
    rd = np.empty((n_frames, r, d), dtype=np.float32)
    points = np.empty((n_frames, k, 5), dtype=np.float32)
    valid = np.empty((n_frames, k), dtype=bool)
    floor = np.empty(n_frames, dtype=np.float32)
    for i, frame in enumerate(frames):
        res = processor(frame)
        rd[i], points[i], valid[i], floor[i] = res.rd_db, res.cloud.points, res.cloud.valid, res.cloud.noise_floor_db
        if on_frame is not None:
            on_frame(i)
    complete = np.ones(n_frames, dtype=bool) if frame_complete is None else np.asarray(frame_complete, dtype=bool)
    return ProcessedCapture(
        rd=rd,
        range_m=processor.range_m.astype(np.float32),
        velocity_mps=processor.velocity_mps.astype(np.float32),
        points=points,
        points_valid=valid,
        frame_complete=complete,
        noise_floor_db=floor,
        timestamp_s=np.arange(n_frames) * processor.cfg.frame_period_s,
    )
