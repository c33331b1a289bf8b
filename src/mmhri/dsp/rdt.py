"""Range-Doppler-time (RDT) windows: the last 20 RD maps (2 s at 10 frames/s) and their views.

The RDT tensor is float32 [time, range, doppler], oldest frame first. The network reads two views:

- Range-Time, [doppler, range, time]: the range-time image with Doppler bins as channels;
- Doppler-Time, [range, doppler, time]: the Doppler-time image with range bins as channels.

`pooled_views` gives the single-channel variant (max over the channel axis, in dB), the image a
radar paper shows and what WaveMan-style networks read.
"""

from __future__ import annotations

import numpy as np
from jaxtyping import Float
from numpy.lib.stride_tricks import sliding_window_view

RDT_FRAMES = 20


def rdt_windows(
    rd_db: Float[np.ndarray, "frames range doppler"], n_frames: int = RDT_FRAMES
) -> Float[np.ndarray, "windows window range doppler"]:
    """All full windows of a capture, without copying.

    rd_db float32 [frames, range, doppler] -> view [frames - n_frames + 1, n_frames, range, doppler];
    window i ends at frame i + n_frames - 1.
    """
    if rd_db.shape[0] < n_frames:
        return np.empty((0, n_frames, *rd_db.shape[1:]), dtype=rd_db.dtype)
    return sliding_window_view(rd_db, n_frames, axis=0).transpose(0, 3, 1, 2)


# The views as orders of the last three axes [time, range, doppler] (one definition: numpy here,
# torch in `mmhri.perception.inputs.rdt_views`).
RANGE_TIME_AXES = (2, 1, 0)  # -> [doppler, range, time]
DOPPLER_TIME_AXES = (1, 2, 0)  # -> [range, doppler, time]


def view_axes(ndim: int, axes: tuple[int, int, int]) -> tuple[int, ...]:
    """The full permutation of an array with `ndim` dims that applies `axes` to its last three."""
    return tuple(range(ndim - 3)) + tuple(ndim - 3 + a for a in axes)


def range_time_view(
    rdt: Float[np.ndarray, "*batch time range doppler"],
) -> Float[np.ndarray, "*batch doppler range time"]:
    """[..., time, range, doppler] -> [..., doppler, range, time]."""
    return np.transpose(rdt, view_axes(rdt.ndim, RANGE_TIME_AXES))


def doppler_time_view(
    rdt: Float[np.ndarray, "*batch time range doppler"],
) -> Float[np.ndarray, "*batch range doppler time"]:
    """[..., time, range, doppler] -> [..., range, doppler, time]."""
    return np.transpose(rdt, view_axes(rdt.ndim, DOPPLER_TIME_AXES))


def pooled_views(
    rdt: Float[np.ndarray, "time range doppler"],
) -> tuple[Float[np.ndarray, "range time"], Float[np.ndarray, "doppler time"]]:
    """[time, range, doppler] -> (range-time [range, time], Doppler-time [doppler, time]), max in dB."""
    return rdt.max(axis=2).T, rdt.max(axis=1).T


class RdtBuffer:
    """Streaming RDT window: push one RD map per frame, read the latest `n_frames`.

    Until `n_frames` maps have arrived, the window is padded with the oldest map received and
    `frame_valid` marks which time steps are real.
    """

    def __init__(self, range_bins: int, doppler_bins: int, n_frames: int = RDT_FRAMES):
        self.n_frames = n_frames
        self._ring = np.zeros((n_frames, range_bins, doppler_bins), dtype=np.float32)
        self._count = 0

    @property
    def map_shape(self) -> tuple[int, int]:
        """(range_bins, doppler_bins) of the RD maps it holds."""
        return self._ring.shape[1:]

    def reset(self) -> None:
        self._count = 0

    def push(self, rd_db: np.ndarray) -> None:
        self._ring[self._count % self.n_frames] = rd_db
        self._count += 1

    @property
    def is_full(self) -> bool:
        return self._count >= self.n_frames

    @property
    def frame_valid(self) -> np.ndarray:
        """bool [n_frames], oldest first."""
        valid = np.zeros(self.n_frames, dtype=bool)
        valid[self.n_frames - min(self._count, self.n_frames) :] = True
        return valid

    def window(self) -> np.ndarray:
        """float32 [n_frames, range, doppler], oldest first (a copy)."""
        if self._count == 0:
            raise ValueError("no RD map pushed yet")
        n = self.n_frames
        if self._count >= n:
            start = self._count % n
            return np.concatenate([self._ring[start:], self._ring[:start]])
        have = self._ring[: self._count]
        pad = np.repeat(have[:1], n - self._count, axis=0)
        return np.concatenate([pad, have])
