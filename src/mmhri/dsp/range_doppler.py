"""Range-Doppler processing of one frame.

For a frame ``x`` complex [loops, tx, rx, samples]:

1. range FFT over samples, with a window; bins kept only inside the range window
   (``range_min_m`` .. ``range_max_m``);
2. static clutter removal (mmMesh): for each tx/rx/range bin subtract the complex mean over the
   frame's loops, which removes everything that did not move during the frame;
3. Doppler FFT over loops, with a window, shifted so zero velocity is bin ``loops // 2``;
4. the RD map: ``rd_db[r, d] = 20 log10( mean_v |X[d, v, r]| + 1e-6 )`` — the mean over virtual
   channels of the spectrum magnitude (an amplitude in dB of ADC units, not a power).

The fftshift is folded into the Doppler window as a (-1)^m modulation (exact for an even number of
loops), so it costs nothing; windows and the modulation are precomputed once per configuration.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import scipy.fft
import scipy.signal
from jaxtyping import Complex, Float

from mmhri.errors import ConfigError
from mmhri.radar.config import RadarConfig

RD_FLOOR = 1e-6  # added to magnitudes before the log, so a cancelled cell is finite


@dataclass(frozen=True)
class RangeDopplerParams:
    """Processing options (windows are scipy.signal window names)."""

    range_window: str = "hann"
    doppler_window: str = "hann"
    range_min_m: float = 0.5
    range_max_m: float = 5.0
    clutter_removal: bool = True

    def __post_init__(self) -> None:
        if not 0 <= self.range_min_m < self.range_max_m:
            raise ConfigError(f"range window: need 0 <= min < max, got {self.range_min_m}..{self.range_max_m} m")
        for name in (self.range_window, self.doppler_window):
            try:
                scipy.signal.get_window(name, 8)
            except ValueError:
                raise ConfigError(f"unknown window {name!r}") from None


class RangeDopplerProcessor:
    """Per-frame range-Doppler processing for one radar configuration.

    Attributes:
        range_m: float64 [range_bins], range of each kept bin.
        velocity_mps: float64 [doppler_bins], velocity of each Doppler bin (0 at the centre).
        range_slice: the kept range bins of the full range FFT.
    """

    def __init__(self, cfg: RadarConfig, params: RangeDopplerParams | None = None):
        self.cfg = cfg
        self.params = params = params or RangeDopplerParams()
        full_range_m = cfg.range_axis_m()
        keep = np.flatnonzero((full_range_m >= params.range_min_m) & (full_range_m <= params.range_max_m))
        if keep.size == 0:
            raise ConfigError(
                f"range window {params.range_min_m}-{params.range_max_m} m holds no range bin "
                f"(resolution {cfg.range_resolution_m:.3f} m, max {cfg.max_range_m:.2f} m)"
            )
        self.range_slice = slice(int(keep[0]), int(keep[-1]) + 1)
        self.range_m = full_range_m[self.range_slice]
        self.velocity_mps = cfg.velocity_axis_mps()
        self._range_window = np.asarray(scipy.signal.get_window(params.range_window, cfg.n_samples), np.float32)
        doppler_window = np.asarray(scipy.signal.get_window(params.doppler_window, cfg.n_loops))
        self._shift_in_window = cfg.n_loops % 2 == 0
        if self._shift_in_window:
            doppler_window = doppler_window * (-1.0) ** np.arange(cfg.n_loops)
        self._doppler_window = doppler_window.astype(np.float32)[:, None, None]
        self._buffers: dict[str, np.ndarray] = {}

    @property
    def shape(self) -> tuple[int, int]:
        """RD map shape: (range_bins, doppler_bins)."""
        return (self.range_m.size, self.velocity_mps.size)

    def range_profile(
        self, frame: Complex[np.ndarray, "loops tx rx samples"]
    ) -> Complex[np.ndarray, "loops virtual range"]:
        """complex [loops, tx, rx, samples] -> complex64 [loops, virtual, range_bins] (cropped view).

        The result lives in a buffer reused by the next call.
        """
        x = frame.reshape(frame.shape[0], self.cfg.n_virtual, self.cfg.n_samples)
        buf = self._buffer("range", x.shape)
        np.multiply(x, self._range_window, out=buf)
        # overwrite_x on a contiguous complex64 buffer makes pocketfft transform in place
        spec = np.asarray(scipy.fft.fft(buf, axis=-1, overwrite_x=True, workers=1))
        return spec[..., self.range_slice]

    def doppler_spectrum(
        self, profile: Complex[np.ndarray, "loops virtual range"]
    ) -> Complex[np.ndarray, "doppler virtual range"]:
        """complex64 [loops, virtual, range] -> complex64 [doppler, virtual, range], zero velocity centred.

        The result lives in a buffer reused by the next call.
        """
        buf = self._buffer("doppler", profile.shape)
        if self.params.clutter_removal:
            np.subtract(profile, profile.mean(axis=0, keepdims=True), out=buf)
            np.multiply(buf, self._doppler_window, out=buf)
        else:
            np.multiply(profile, self._doppler_window, out=buf)
        spec = np.asarray(scipy.fft.fft(buf, axis=0, overwrite_x=True, workers=1))
        return spec if self._shift_in_window else np.fft.fftshift(spec, axes=0)

    def _buffer(self, name: str, shape: tuple[int, ...]) -> np.ndarray:
        """A preallocated complex64 work array (fresh large allocations cost page faults every frame)."""
        buf = self._buffers.get(name)
        if buf is None or buf.shape != shape:
            buf = self._buffers[name] = np.empty(shape, dtype=np.complex64)
        return buf

    def rd_map_db(self, spectrum: Complex[np.ndarray, "doppler virtual range"]) -> Float[np.ndarray, "range doppler"]:
        """complex [doppler, virtual, range] -> float32 [range, doppler], mean |X| over channels in dB."""
        mag = np.abs(spectrum).mean(axis=1)
        return (20.0 * np.log10(mag + RD_FLOOR)).T.astype(np.float32, copy=False)

    def process(
        self, frame: Complex[np.ndarray, "loops tx rx samples"]
    ) -> tuple[Complex[np.ndarray, "doppler virtual range"], Float[np.ndarray, "range doppler"]]:
        """One frame -> (spectrum complex64 [doppler, virtual, range], rd_db float32 [range, doppler]).

        The spectrum is a work buffer, valid until the next call; rd_db is a new array.
        """
        spectrum = self.doppler_spectrum(self.range_profile(frame))
        return spectrum, self.rd_map_db(spectrum)
