"""The fast FMCW synthesis engine (same radar data model as `mmhri.sim.fmcw`, factorised).

Within one frame each scatterer follows a quadratic trajectory p(τ) = q0 + q1·τ + q2·τ² over the
chirp times τ (fitted by the caller from three poses: start, middle, end of the active frame).
Its contribution to sample n of chirp c on receiver r is split into three factors:

    slow[p, c]     = exp(j·[(4π/λ)·R_pc + 2πβ·R_pc·n_c + π(a_x^tx·u_pc − a_z^tx·w_pc)])   (exact per chirp)
    rx[p, b, r]    = exp(j·π(a_x^rx·u_pb − a_z^rx·w_pb))                                  (per loop block b)
    fast[p, b, n]  = exp(j·2πβ·R_pb·(n − n_c))                                            (per loop block b)

with β = 2S/(c·f_s) beat cycles per metre per sample and n_c the centre sample. The carrier,
range-centre and TX phases are exact for every chirp; only the across-sample slope and the
receiver offsets use the block's mean position, an error of 2πβ·ΔR·(n − n_c) with ΔR the
distance moved within a block (at 8 blocks and 2 m/s: ≤ 0.11 rad at the first and last samples,
where the range window is ≈ 0).

The sum over scatterers of a block, Σ_p rx[p, b, r]·slow[p, c] · exp(j·θ_p·(n − n_c)), is a type-1
non-uniform DFT (each scatterer a tone of θ_p = 2πβR_pb radians per sample). It is evaluated by
gridding (`NonUniformDFT`, as NUFFT libraries do): every tone is spread onto a twice-oversampled
frequency grid by an "exponential of semicircle" kernel of width 7, one inverse FFT, and the
kernel's Fourier transform divided out — ~2·10⁻⁶ relative error (float32 level) at a tenth of the
operations of the direct product [chirps·rx, P] @ [P, samples], which is kept as `method="direct"`
(the reference the tests compare with).
"""

from __future__ import annotations

import numpy as np
import scipy.fft
import scipy.sparse

from mmhri.constants import SPEED_OF_LIGHT_MPS
from mmhri.radar.config import RadarConfig
from mmhri.sim.fmcw import chirp_times_s


def quadratic_fit(p_start: np.ndarray, p_mid: np.ndarray, p_end: np.ndarray, duration_s: float) -> np.ndarray:
    """Coefficients q [P, 3, 3] (q0, q1, q2 per xyz) of the parabola through three poses at 0, T/2, T."""
    T = duration_s
    q0 = p_start
    q2 = 2.0 * (p_start - 2.0 * p_mid + p_end) / T**2
    q1 = (p_end - p_start) / T - q2 * T
    return np.stack([q0, q1, q2], axis=1)


class SynthesisEngine:
    """Precomputed per-configuration tables for fast synthesis."""

    def __init__(self, cfg: RadarConfig, fast_time_blocks: int = 8, chunk: int = 4096, method: str = "nufft"):
        if cfg.n_loops % fast_time_blocks:
            fast_time_blocks = 1
        if method not in ("nufft", "direct"):
            raise ValueError(f"method must be 'nufft' or 'direct', got {method!r}")
        self.cfg, self.blocks, self.chunk, self.method = cfg, fast_time_blocks, chunk, method
        self.nudft = NonUniformDFT(cfg.n_samples)
        n_tx, n_rx, n = cfg.n_tx, cfg.n_rx, cfg.n_samples
        self.tau = chirp_times_s(cfg).ravel()  # [C], loop-major, from the frame start
        self.active_s = float(self.tau[-1] + cfg.chirp_period_s)
        va = cfg.virtual_array
        ax, az = va.a_x.reshape(n_tx, n_rx), va.a_z.reshape(n_tx, n_rx)
        # split virtual positions into a TX part (first RX as reference) and an RX offset
        self.tx_ax = np.tile(ax[:, 0], cfg.n_loops).astype(np.float32)  # [C]
        self.tx_az = np.tile(az[:, 0], cfg.n_loops).astype(np.float32)
        self.rx_dx = (ax - ax[:, :1]).astype(np.float32)  # [tx, rx]
        self.rx_dz = (az - az[:, :1]).astype(np.float32)
        if not (np.all(self.rx_dx == self.rx_dx[0]) and np.all(self.rx_dz == self.rx_dz[0])):
            raise ValueError("RX offsets differ between TX: not a MIMO product array")
        self.rx_dx, self.rx_dz = self.rx_dx[0], self.rx_dz[0]
        self.beta = 2.0 * cfg.profile.slope_hz_per_s / SPEED_OF_LIGHT_MPS / cfg.profile.sample_rate_hz
        self.k = 4.0 * np.pi / cfg.wavelength_m
        self.n_c = (n - 1) / 2.0
        self.n_lo = int(np.ceil(np.sqrt(n)))
        self._lo = np.arange(self.n_lo, dtype=np.float32)
        self._hi = (np.arange(self.n_lo) * self.n_lo).astype(np.float32)
        self._powers = np.stack([np.ones_like(self.tau), self.tau, self.tau**2]).astype(np.float32)  # [3, C]

    def chirp_positions(self, q: np.ndarray) -> np.ndarray:
        """[P, 3, 3] quadratic coefficients -> positions float32 [3, P, C] (x, y, z rows) at every chirp."""
        return q.astype(np.float32).transpose(2, 0, 1) @ self._powers  # q0·1 + q1·τ + q2·τ², one product

    def synthesize(self, q: np.ndarray, amplitudes: np.ndarray, channel_gain: np.ndarray | None = None) -> np.ndarray:
        """Noise-free frame complex64 [loops, tx, rx, samples] of scatterers with trajectories `q`,
        times `channel_gain` [tx, rx] (the receivers' mismatch) where given."""
        cfg = self.cfg
        n_chirps, n_rx, n = cfg.n_loops * cfg.n_tx, cfg.n_rx, cfg.n_samples
        per_block = n_chirps // self.blocks
        gain = np.ones((cfg.n_tx, n_rx), np.complex64) if channel_gain is None else channel_gain.astype(np.complex64)
        frame = np.empty((cfg.n_loops, cfg.n_tx, n_rx, n), np.complex64)
        if q.shape[0] <= self.chunk and self.method == "nufft":  # one pass: grid rows -> the frame
            theta, slow_b, rx_b = self._block_factors(q, amplitudes)
            tones = self.nudft.tones(theta, slow_b, self.n_c, outer=rx_b)  # [B, m, rx·C_b]
            for samples, rows in self.nudft.sample_rows:
                factor = gain[:, :, None] * self.nudft.deconvolve[samples]
                self._to_frame(tones[:, rows], factor, frame, samples)
            return frame
        # the sums, sample-major [B, n, rx·C_b] (each product and the NUDFT run along long rows)
        acc = np.zeros((self.blocks, n, n_rx * per_block), dtype=np.complex64)
        for lo in range(0, q.shape[0], self.chunk):
            theta, slow_b, rx_b = self._block_factors(q[lo : lo + self.chunk], amplitudes[lo : lo + self.chunk])
            if self.method == "nufft":
                self.nudft.accumulate(theta, slow_b, self.n_c, acc, outer=rx_b, add=lo > 0)
                continue
            n_p = slow_b.shape[1]
            fast = self._fast_time(theta.T / (2 * np.pi * self.beta))  # [P, B, n]
            lhs = (rx_b[..., None] * slow_b[:, :, None, :]).reshape(self.blocks, n_p, n_rx * per_block)
            for b in range(self.blocks):
                acc[b] += fast[:, b, :].T @ lhs[b]
        self._to_frame(acc, gain[:, :, None], frame, slice(0, n))
        return frame

    def _block_factors(self, q: np.ndarray, amplitudes: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Per loop block b: each scatterer's tone θ [B, P] (rad/sample, from its mean range), its
        per-chirp factor slow [B, P, C_b] and its receiver factor rx [B, P, R]."""
        per_block = self.cfg.n_loops * self.cfg.n_tx // self.blocks
        ac = np.asarray(amplitudes, dtype=np.complex64)
        x, y, z = self.chirp_positions(q)  # [P, C] each
        r = np.sqrt(x * x + y * y + z * z)
        u, w = x / r, z / r
        slow_phase = np.float32(self.k + 2 * np.pi * self.beta * self.n_c) * r + np.float32(np.pi) * (
            self.tx_ax * u - self.tx_az * w
        )
        slow = ac[:, None] * _cis(slow_phase)  # [P, C]
        rb = r.reshape(-1, self.blocks, per_block).mean(axis=2)  # [P, B]
        ub = u.reshape(-1, self.blocks, per_block).mean(axis=2)
        wb = w.reshape(-1, self.blocks, per_block).mean(axis=2)
        rx = _cis(np.float32(np.pi) * (ub[..., None] * self.rx_dx - wb[..., None] * self.rx_dz))  # [P, B, rx]
        theta = (2 * np.pi * self.beta) * rb.T.astype(np.float64)  # [B, P] radians per sample
        slow_b = np.ascontiguousarray(slow.reshape(len(q), self.blocks, per_block).transpose(1, 0, 2))
        return theta, slow_b, rx.transpose(1, 0, 2)

    def _to_frame(self, sums: np.ndarray, factor: np.ndarray, frame: np.ndarray, samples: slice) -> None:
        """frame[..., samples] = sums · factor: `sums` [B, samples, rx·C_b] in the NUDFT's order,
        `factor` [tx, rx, samples or 1]; one pass into the frame's [loop, tx, rx, sample] order."""
        cfg = self.cfg
        lpb = cfg.n_loops // self.blocks  # loops of a block (its chirps: loop-major, then TX)
        src = sums.reshape(self.blocks, sums.shape[1], cfg.n_rx, lpb, cfg.n_tx).transpose(0, 3, 4, 2, 1)
        out = frame.reshape(self.blocks, lpb, cfg.n_tx, cfg.n_rx, cfg.n_samples)[..., samples]
        np.multiply(src, factor, out=out)

    def _fast_time(self, r_m: np.ndarray) -> np.ndarray:
        """exp(j 2π β R (n − n_c)) for all samples, [P, B, n], from 2·sqrt(n) exponentials per scatterer."""
        theta = (2 * np.pi * self.beta * r_m).astype(np.float32)[..., None]  # [P, B, 1]
        lo = _cis(theta * self._lo)  # [P, B, n_lo]
        hi = _cis(theta * (self._hi - np.float32(self.n_c)))  # [P, B, n_lo]
        full = (hi[..., :, None] * lo[..., None, :]).reshape(*r_m.shape, -1)
        return full[..., : self.cfg.n_samples]


def _cis(phase: np.ndarray) -> np.ndarray:
    """exp(j·phase) as complex64 from float32 cos/sin (several times faster than complex exp)."""
    phase = phase.astype(np.float32, copy=False)
    out = np.empty(phase.shape, dtype=np.complex64)
    out.real = np.cos(phase)
    out.imag = np.sin(phase)
    return out


class NonUniformDFT:
    """Sums of tones on `n` samples, for several blocks at once (a type-1 NUFFT by gridding):

        out[b, k, i] = Σ_p values[p, b, k] · exp(j·θ[p, b]·(i − centre)),   i = 0 .. n−1

    Each tone is spread over `width` cells of a `2n`-point frequency grid by the ES kernel
    φ(z) = exp(β(√(1 − (2z/w)²) − 1)), β = 2.3·w; an inverse FFT of the grid and a division by φ's
    Fourier transform at each sample give the sum (Poisson summation: the aliases of φ̂ beyond a
    quarter of the grid are below the tolerance). Written here because no maintained NUFFT
    package installs beside this project's pins without a compiler; ~30 lines against scipy.
    """

    def __init__(self, n: int, width: int = 7, oversampling: int = 2):
        self.n, self.w, self.m = n, width, oversampling * n
        self.beta = 2.3 * width
        self.offsets = np.arange(width) - (width - 1) / 2  # kernel taps around the nearest cell
        # φ̂ at the output samples i − n/2 (grid frequency (i − n/2)/m), by Gauss–Legendre quadrature
        z, wq = np.polynomial.legendre.leggauss(64)
        z, wq = z * width / 2, wq * width / 2
        f = (np.arange(n) - n // 2) / self.m
        phi_hat = (wq * self._kernel(z) * np.cos(2 * np.pi * np.outer(f, z))).sum(1)
        self.deconvolve = (1.0 / phi_hat).astype(np.float32)

    def _kernel(self, z: np.ndarray) -> np.ndarray:
        u = np.clip(1.0 - (2.0 * z / self.w) ** 2, 0.0, None)
        return np.where(np.abs(z) <= self.w / 2, np.exp(self.beta * (np.sqrt(u) - 1.0)), 0.0)

    @property
    def sample_rows(self) -> tuple[tuple[slice, slice], ...]:
        """(output samples, the grid rows that hold them): sample i sits on row (i − n/2) mod m —
        the first n/2 samples on the last rows, the others on the first."""
        h = self.n // 2
        return (slice(0, h), slice(self.m - h, self.m)), (slice(h, self.n), slice(0, self.n - h))

    def tones(
        self, theta: np.ndarray, values: np.ndarray, centre: float, outer: np.ndarray | None = None
    ) -> np.ndarray:
        """The sums on the whole grid, [B, m, K] (K = R·C with `outer`): the samples are its
        `sample_rows`, still to be multiplied by `deconvolve` (as `accumulate` does).

        `outer` [B, P, R]: the values are the products outer[b, p, r]·values[b, p, c], in (r, c)
        order — never formed: the R factors go into the spreading weights instead."""
        b, p, k = values.shape
        r = 1 if outer is None else outer.shape[2]
        # exp(jθ(i − centre)) = exp(jθ(n/2 − centre)) · exp(jθ·(i − n/2)), the second 2π-periodic in θ
        shift = np.exp(1j * theta * (self.n // 2 - centre))  # [B, P]
        x = np.mod(theta, 2 * np.pi) * (self.m / (2 * np.pi))  # position on the grid, in cells
        base = np.rint(x) if self.w % 2 else np.floor(x) + 0.5
        taps = base[..., None] + self.offsets  # [B, P, w] grid cells
        weights = (self._kernel(x[..., None] - taps) * shift[..., None]).astype(np.complex64)
        cells = np.arange(b)[:, None, None] * self.m + np.mod(taps, self.m).astype(np.int32)  # [B, P, w]
        if outer is not None:  # grid row (cell, r) of each tap and factor: [B, P, w, R]
            weights = weights[..., None] * outer[:, :, None, :]
            cells = cells[..., None] * r + np.arange(r, dtype=np.int32)
        # one column per (block, scatterer) with its w·R taps: compressed-column form, no sorting
        spread = scipy.sparse.csc_matrix(
            (weights.ravel(), cells.ravel(), np.arange(0, b * p * self.w * r + 1, self.w * r, dtype=np.int32)),
            shape=(b * self.m * r, b * p),
        )
        grid = (spread @ values.reshape(b * p, k)).reshape(b, self.m, r * k)
        return np.asarray(scipy.fft.ifft(grid, axis=1, norm="forward", overwrite_x=True))  # unscaled sums

    def accumulate(
        self,
        theta: np.ndarray,
        values: np.ndarray,
        centre: float,
        out: np.ndarray,
        outer: np.ndarray | None = None,
        add: bool = True,
    ) -> None:
        """theta [B, P] (rad/sample), values complex64 [B, P, K]; adds the sums to `out` [B, n, K]
        (sample-major: the inverse FFT's own layout, no transpose), or writes them (`add=False`);
        `outer` as for `tones`."""
        tones = self.tones(theta, values, centre, outer)
        for samples, rows in self.sample_rows:
            scaled = np.multiply(tones[:, rows], self.deconvolve[samples, None], out=None if add else out[:, samples])
            if add:
                out[:, samples] += scaled

    def __call__(self, theta: np.ndarray, values: np.ndarray, centre: float) -> np.ndarray:
        """theta [B, P] (rad/sample), values complex64 [B, P, K] -> complex64 [B, K, n]."""
        out = np.zeros((values.shape[0], self.n, values.shape[2]), np.complex64)
        self.accumulate(theta, values, centre, out)
        return out.transpose(0, 2, 1)
