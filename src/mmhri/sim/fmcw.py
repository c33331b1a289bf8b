"""FMCW beat-signal synthesis: the radar data model of DESIGN.md, summed over point scatterers.

A scatterer at range R, direction (u = sinθ·cosφ = x/R, w = sinφ = z/R) contributes to sample n
of the chirp fired at time t on virtual channel (a_x, a_z):

    A · exp( j·[ 2π·(2·S·R(t)/c)·n/f_s + (4π/λ)·R(t) + π·(a_x·u − a_z·w) ] )

where t = m·T_loop + s·T_chirp for loop m and TX slot s, and R(t), u, w are evaluated at the
scatterer's true position for that chirp. The DSP in `mmhri.dsp` inverts exactly this.

The sum over scatterers is, per chirp, a product of a channel factor [scatterers, rx] and a
fast-time factor [scatterers, samples]: it is contracted with one batched matrix product per
chunk of scatterers, so memory stays bounded however many scatterers a scene has.
"""

from __future__ import annotations

import numpy as np

from mmhri.constants import SPEED_OF_LIGHT_MPS
from mmhri.radar.config import RadarConfig


def chirp_times_s(cfg: RadarConfig, frame_start_s: float = 0.0) -> np.ndarray:
    """Start time of every chirp of a frame, float64 [loops, tx]."""
    m = np.arange(cfg.n_loops)[:, None]
    s = np.arange(cfg.n_tx)[None, :]
    return frame_start_s + m * cfg.loop_period_s + s * cfg.chirp_period_s


def direction_to_xyz(range_m, azimuth_rad, elevation_rad) -> np.ndarray:
    """Spherical radar coordinates -> x, y, z [..., 3] (DESIGN.md convention)."""
    r, th, ph = np.broadcast_arrays(
        np.asarray(range_m, float), np.asarray(azimuth_rad, float), np.asarray(elevation_rad, float)
    )
    return np.stack([r * np.cos(ph) * np.sin(th), r * np.cos(ph) * np.cos(th), r * np.sin(ph)], axis=-1)


def synthesize_frame(
    cfg: RadarConfig,
    positions_m: np.ndarray,
    amplitudes: np.ndarray,
    chunk: int = 64,
) -> np.ndarray:
    """Noise-free beat signal of one frame.

    Args:
        positions_m: float [P, loops, tx, 3], each scatterer's position at each chirp (or [P, 3]
            for static scatterers).
        amplitudes: complex or float [P] (or [P, loops, tx] for per-chirp fluctuation), in ADC units.
        chunk: scatterers contracted at once.
    Returns:
        complex64 [loops, tx, rx, samples].
    """
    loops, n_tx, n_rx, n_samples = cfg.frame_shape
    pos = np.asarray(positions_m, dtype=np.float64)
    if pos.ndim == 2:
        pos = np.broadcast_to(pos[:, None, None, :], (pos.shape[0], loops, n_tx, 3))
    amp = np.asarray(amplitudes)
    if amp.ndim == 1:
        amp = np.broadcast_to(amp[:, None, None], (amp.size, loops, n_tx))
    va = cfg.virtual_array
    a_x = va.a_x.reshape(n_tx, n_rx).astype(np.float64)  # [tx, rx]
    a_z = va.a_z.reshape(n_tx, n_rx).astype(np.float64)
    beat_cycles_per_m = 2.0 * cfg.profile.slope_hz_per_s / SPEED_OF_LIGHT_MPS / cfg.profile.sample_rate_hz
    k_carrier = 4.0 * np.pi / cfg.wavelength_m
    n = np.arange(n_samples, dtype=np.float64)
    out = np.zeros((loops * n_tx, n_rx, n_samples), dtype=np.complex128)
    for lo in range(0, pos.shape[0], chunk):
        p = pos[lo : lo + chunk]  # [c, loops, tx, 3]
        r = np.linalg.norm(p, axis=-1)  # [c, loops, tx]
        u, w = p[..., 0] / r, p[..., 2] / r
        chan_phase = k_carrier * r[..., None] + np.pi * (a_x * u[..., None] - a_z * w[..., None])  # [c, loops, tx, rx]
        chan = amp[lo : lo + chunk, ..., None] * np.exp(1j * chan_phase)
        fast = np.exp(2j * np.pi * beat_cycles_per_m * r[..., None] * n)  # [c, loops, tx, samples]
        chan = chan.reshape(p.shape[0], loops * n_tx, n_rx).transpose(1, 2, 0)  # [chirp, rx, c]
        fast = fast.reshape(p.shape[0], loops * n_tx, n_samples).transpose(1, 0, 2)  # [chirp, c, samples]
        out += np.matmul(chan, fast)
    return out.reshape(loops, n_tx, n_rx, n_samples).astype(np.complex64)


def _normal_quantiles(bits: int = 16) -> np.ndarray:
    """The 2^bits mid-point quantiles of the standard normal, rescaled to unit variance."""
    from scipy.special import ndtri

    q = ndtri((np.arange(2**bits) + 0.5) / 2**bits)
    return (q / q.std()).astype(np.float32)


NORMAL_QUANTILES = _normal_quantiles()  # |x| ≤ 4.32: the tail beyond holds 1.5e-5 of the samples


def add_noise(frame: np.ndarray, noise_std: float, rng: np.random.Generator) -> np.ndarray:
    """Add circular complex Gaussian noise with `noise_std` per real component (a new array).

    Each real part is one of the 65,536 equiprobable quantiles of the normal (`NORMAL_QUANTILES`),
    picked by 16 raw bits of the generator: 3x faster here than numpy's ziggurat normals, the same as a normal
    to 1/65,536 in probability except the tail beyond 4.32σ (which the ADC's rounding and the
    FFTs' sums over thousands of samples make invisible in every map the DSP makes).
    """
    noise = np.take(NORMAL_QUANTILES * np.float32(noise_std), _noise_picks(frame.size, rng), mode="clip")
    noise = noise.view(np.complex64).reshape(frame.shape)
    noise += frame
    return noise


def _noise_picks(n_complex: int, rng: np.random.Generator) -> np.ndarray:
    """16 raw random bits per real component: uint16 [2·n_complex] (4 picks a 64-bit draw)."""
    return rng.bit_generator.random_raw(-(-n_complex // 2)).view(np.uint16)[: 2 * n_complex]


NOISE_BLOCK_VALUES = 1 << 16  # real values a block of `noisy_adc_frame` (256 KB: stays in cache)


def noisy_adc_frame(
    frame: np.ndarray, noise_std: float, rng: np.random.Generator, offset: np.ndarray | None = None
) -> np.ndarray:
    """`quantize_adc(add_noise(frame + offset, noise_std, rng))`, the same draws and values, done in
    place on `frame` (complex64, contiguous) a cache-sized block at a time: 1.2x faster here."""
    values = frame.reshape(-1).view(np.float32)
    base = None if offset is None else np.ascontiguousarray(offset, np.complex64).reshape(-1).view(np.float32)
    table = NORMAL_QUANTILES * np.float32(noise_std)
    picks = _noise_picks(frame.size, rng)
    noise = np.empty(min(NOISE_BLOCK_VALUES, values.size), np.float32)
    lo_hi = np.iinfo(np.int16).min, np.iinfo(np.int16).max
    for lo in range(0, values.size, NOISE_BLOCK_VALUES):
        block = values[lo : lo + NOISE_BLOCK_VALUES]
        if base is not None:
            block += base[lo : lo + NOISE_BLOCK_VALUES]
        drawn = noise[: len(block)]
        np.take(table, picks[lo : lo + NOISE_BLOCK_VALUES], mode="clip", out=drawn)
        block += drawn
        np.rint(block, out=block)
        np.clip(block, *lo_hi, out=block)
    return frame


def quantize_adc(frame: np.ndarray) -> np.ndarray:
    """Round to the int16 grid and saturate, as the ADC + DCA1000 path does (complex64, in place when possible)."""
    out = np.ascontiguousarray(frame, dtype=np.complex64)
    parts = out.view(np.float32)
    np.rint(parts, out=parts)
    np.clip(parts, np.iinfo(np.int16).min, np.iinfo(np.int16).max, out=parts)
    return out


def point_target_positions(
    cfg: RadarConfig, range_m, azimuth_rad, elevation_rad, velocity_mps, frame_start_s: float = 0.0
) -> np.ndarray:
    """Positions [P, loops, tx, 3] of targets moving radially at constant velocity."""
    t = chirp_times_s(cfg, frame_start_s)  # [loops, tx]
    r0 = np.atleast_1d(np.asarray(range_m, float))
    v = np.atleast_1d(np.asarray(velocity_mps, float))
    r = r0[:, None, None] + v[:, None, None] * t[None]
    th = np.atleast_1d(np.asarray(azimuth_rad, float))[:, None, None]
    ph = np.atleast_1d(np.asarray(elevation_rad, float))[:, None, None]
    return direction_to_xyz(r, th, ph)
