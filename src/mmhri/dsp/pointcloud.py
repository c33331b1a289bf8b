"""3D radar point clouds from the range-Doppler spectrum.

Per frame:

1. the top-K cells of the RD map (K = 128 by default);
2. for each cell, the snapshot of the virtual channels, multiplied by the config's per-channel
   phase calibration and compensated for TDM-MIMO motion: TX slot s fires s·T_chirp after slot 0,
   so a target of radial velocity v picks up (4π/λ)·v·s·T_chirp, removed using the cell's Doppler;
3. azimuth: zero-padded FFT over the azimuth row (the row of the virtual array with the most
   channels), peak refined by parabolic interpolation -> u = sinθ·cosφ;
4. elevation: phase difference between the azimuth row and the adjacent elevated row, both
   beamformed at u (TI SDK style) -> w = sinφ;
5. x = R·u, z = R·w, y = R·sqrt(1 − u² − w²); a cell with u² + w² > 1 has no real direction and
   is dropped (never NaN);
6. an energy threshold: keep cells at least ``threshold_db`` above the frame's noise floor (median
   of the RD map over all range bins and the non-zero Doppler bins).

Output is fixed-size: points float32 [K, 5] (x, y, z m; velocity m/s; energy dB) and a validity
mask bool [K]; invalid rows are zero.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import scipy.fft
from jaxtyping import Bool, Complex, Float, Int

from mmhri.errors import ConfigError
from mmhri.radar.config import RadarConfig

POINT_COLUMNS = ("x_m", "y_m", "z_m", "velocity_mps", "energy_db")


DEFAULT_THRESHOLD_DB = 12.0  # a cell becomes a point this far above the frame's noise floor
DEFAULT_TOP_K = 128  # the cells a frame's cloud is made of, strongest first


@dataclass(frozen=True)
class PointCloudParams:
    top_k: int = DEFAULT_TOP_K
    threshold_db: float = DEFAULT_THRESHOLD_DB
    azimuth_fft_size: int = 64
    doppler_compensation: bool = True

    def __post_init__(self) -> None:
        if self.top_k < 1:
            raise ConfigError(f"top_k must be >= 1, got {self.top_k}")
        if self.azimuth_fft_size < 8 or self.azimuth_fft_size & (self.azimuth_fft_size - 1):
            raise ConfigError(f"azimuth_fft_size must be a power of two >= 8, got {self.azimuth_fft_size}")


def noise_floor_db(rd_db: Float[np.ndarray, "range doppler"]) -> float:
    """A frame's noise floor: the median of its RD map (dB) over all range bins and the non-zero
    Doppler bins (zero Doppler, the middle bin, holds what clutter removal left of static returns)."""
    return float(np.median(np.delete(rd_db, rd_db.shape[1] // 2, axis=1)))


@dataclass(frozen=True)
class PointCloud:
    points: np.ndarray  # float32 [K, 5]
    valid: np.ndarray  # bool [K]
    noise_floor_db: float


class PointCloudExtractor:
    """Top-K detection and angle estimation for one radar configuration."""

    def __init__(
        self, cfg: RadarConfig, range_m: np.ndarray, velocity_mps: np.ndarray, params: PointCloudParams | None = None
    ):
        self.cfg, self.params = cfg, params or PointCloudParams()
        self.range_m = (np.asarray(range_m) - cfg.range_bias_m).astype(np.float32)
        self.velocity_mps = np.asarray(velocity_mps, dtype=np.float32)
        va = cfg.virtual_array
        rows = va.rows()
        az_z = max(rows, key=lambda z: (rows[z].size, -abs(z)))
        self._az_ch = rows[az_z]
        a_x0 = int(va.a_x.min())
        self._az_pos = (va.a_x[self._az_ch] - a_x0).astype(np.int64)
        span = int(self._az_pos.max()) + 1
        if span > self.params.azimuth_fft_size:
            raise ConfigError(f"azimuth_fft_size {self.params.azimuth_fft_size} is smaller than the array ({span})")
        neighbours = [z for z in rows if abs(z - az_z) == 1]
        if neighbours:
            el_z = max(neighbours, key=lambda z: rows[z].size)
            self._el_ch = rows[el_z]
            self._el_pos = (va.a_x[self._el_ch] - a_x0).astype(np.float32)
            self._el_dz = el_z - az_z
        else:
            self._el_ch = None
        self._calibration = np.asarray(cfg.rx_phase_calibration, dtype=np.complex64)
        # TDM phase per unit velocity for each virtual channel: (4π/λ)·s·T_chirp
        slot = va.slot_of_channel()
        self._tdm_rad_per_mps = (4 * np.pi / cfg.wavelength_m * slot * cfg.chirp_period_s).astype(np.float32)

    def noise_floor_db(self, rd_db: Float[np.ndarray, "range doppler"]) -> float:
        """Median of the RD map over all range bins and the non-zero Doppler bins (`noise_floor_db`)."""
        return noise_floor_db(rd_db)

    def snapshots(
        self,
        spectrum: Complex[np.ndarray, "doppler virtual range"],
        r_idx: Int[np.ndarray, " k"],
        d_idx: Int[np.ndarray, " k"],
    ) -> Complex[np.ndarray, "k virtual"]:
        """Calibrated, motion-compensated channel snapshots complex64 [K, virtual]."""
        snap = spectrum[d_idx, :, r_idx] * self._calibration
        if self.params.doppler_compensation:
            phase = self.velocity_mps[d_idx, None] * self._tdm_rad_per_mps[None, :]
            snap = snap * np.exp(-1j * phase).astype(np.complex64)
        return snap

    def directions(
        self, snap: Complex[np.ndarray, "k virtual"]
    ) -> tuple[Float[np.ndarray, " k"], Float[np.ndarray, " k"]]:
        """Snapshots [K, virtual] -> (u = sinθ·cosφ, w = sinφ), float32 [K] each."""
        n_fft = self.params.azimuth_fft_size
        k_pts = snap.shape[0]
        padded = np.zeros((k_pts, n_fft), dtype=np.complex64)
        padded[:, self._az_pos] = snap[:, self._az_ch]
        mag = np.abs(np.asarray(scipy.fft.fft(padded, axis=1, workers=1)))
        k = mag.argmax(axis=1)
        rows = np.arange(k_pts)
        left, mid, right = mag[rows, (k - 1) % n_fft], mag[rows, k], mag[rows, (k + 1) % n_fft]
        denom = left - 2 * mid + right
        delta = np.where(denom < 0, 0.5 * (left - right) / np.where(denom < 0, denom, -1), 0.0)
        freq = (k + delta) / n_fft  # cycles per half-wavelength element
        freq = np.where(freq >= 0.5, freq - 1.0, freq)
        u = (2.0 * freq).astype(np.float32)
        if self._el_ch is None:
            return u, np.zeros_like(u)
        # Beamform both rows at u, then the elevated row's phase lag is π·dz·w.
        steer_az = np.exp(-1j * np.pi * u[:, None] * self._az_pos[None, :].astype(np.float32))
        steer_el = np.exp(-1j * np.pi * u[:, None] * self._el_pos[None, :])
        beam_az = (snap[:, self._az_ch] * steer_az).sum(axis=1)
        beam_el = (snap[:, self._el_ch] * steer_el).sum(axis=1)
        w = np.angle(beam_az * np.conj(beam_el)) / (np.pi * self._el_dz)
        return u, w.astype(np.float32)

    def extract(
        self, spectrum: Complex[np.ndarray, "doppler virtual range"], rd_db: Float[np.ndarray, "range doppler"]
    ) -> PointCloud:
        """spectrum complex [doppler, virtual, range], rd_db [range, doppler] -> `PointCloud`."""
        n_doppler = rd_db.shape[1]
        flat = rd_db.ravel()
        k = min(self.params.top_k, flat.size)
        top = np.argpartition(flat, flat.size - k)[flat.size - k :]
        top = top[np.argsort(flat[top])[::-1]]
        r_idx, d_idx = np.divmod(top, n_doppler)
        energy = flat[top]
        floor = self.noise_floor_db(rd_db)
        u, w = self.directions(self.snapshots(spectrum, r_idx, d_idx))
        cos2 = 1.0 - u * u - w * w
        rng = self.range_m[r_idx]
        valid = (energy >= floor + self.params.threshold_db) & (cos2 >= 0) & (rng > 0)
        pts = np.zeros((self.params.top_k, 5), dtype=np.float32)
        pts[:k, 0] = rng * u
        pts[:k, 1] = rng * np.sqrt(np.maximum(cos2, 0))
        pts[:k, 2] = rng * w
        pts[:k, 3] = self.velocity_mps[d_idx]
        pts[:k, 4] = energy
        mask = np.zeros(self.params.top_k, dtype=bool)
        mask[:k] = valid
        pts[~mask] = 0
        return PointCloud(points=pts, valid=mask, noise_floor_db=floor)


POINT_STACK_FRAMES = 4  # the model's point cloud: the last 4 frames' clouds stacked, with an age column


def stack_ages(n_frames: int = POINT_STACK_FRAMES) -> np.ndarray:
    """Age in frames of each stacked cloud, oldest first: [n_frames - 1, ..., 1, 0] (0 = newest)."""
    return (n_frames - 1 - np.arange(n_frames)).astype(np.float32)


def stack_frames(
    points: Float[np.ndarray, "frames k 5"], valid: Bool[np.ndarray, "frames k"], n_frames: int = POINT_STACK_FRAMES
) -> tuple[Float[np.ndarray, "n 6"], Bool[np.ndarray, " n"]]:
    """Stack the last `n_frames` clouds into one with an age column.

    Args:
        points: float32 [frames, K, 5], oldest first; valid: bool [frames, K].
    Returns:
        stacked float32 [n_frames * K, 6] (the 5 columns + age in frames, 0 = newest) and its
        mask bool [n_frames * K]. With fewer frames than `n_frames`, the missing ones are invalid.
    """
    f, k, c = points.shape
    take = min(f, n_frames)
    out = np.zeros((n_frames, k, c + 1), dtype=np.float32)
    mask = np.zeros((n_frames, k), dtype=bool)
    out[n_frames - take :, :, :c] = points[f - take :]
    mask[n_frames - take :] = valid[f - take :]
    out[:, :, c] = stack_ages(n_frames)[:, None]
    out[~mask] = 0
    return out.reshape(n_frames * k, c + 1), mask.reshape(-1)
