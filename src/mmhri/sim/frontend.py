"""The radar front end: radar equation, antenna pattern, IF high-pass, receiver noise, ADC.

Received amplitude of a scatterer of RCS σ over a path with one-way lengths R1 (out) and R2
(back) — R1 = R2 = R for a direct echo:

    P_r = P_t · G_t · G_r · λ² · σ / ((4π)³ · R1² · R2² · L_sys)
    A   = adc_scale · g_rx · sqrt(P_r) · pattern(direction) · |H_hpf(f_beat)|

with g_rx the profile's RX gain as a voltage ratio. Receiver noise is thermal, k·T·B·NF with the
complex sample rate as bandwidth, through the same gain and scale, so SNR is physical. The ADC
rounds to int16 and saturates. Every knob is a field of `FrontEnd` (docs/simulator.md lists the
ones that set how hard the data are).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from mmhri.constants import BOLTZMANN_J_PER_K, SPEED_OF_LIGHT_MPS
from mmhri.radar.config import RadarConfig


@dataclass(frozen=True)
class FrontEnd:
    tx_power_dbm: float = 12.0
    tx_antenna_gain_dbi: float = 10.0
    rx_antenna_gain_dbi: float = 10.0
    noise_figure_db: float = 15.0
    system_loss_db: float = 20.0  # implementation, radome, processing and beam-shape losses
    temperature_k: float = 290.0
    adc_scale_counts_per_sqrt_w: float = 1.6e5  # counts per sqrt(watt) at 0 dB RX gain: noise ≈ 2.8 counts
    hpf1_corner_hz: float = 175e3
    hpf2_corner_hz: float = 350e3
    pattern_azimuth_exponent: float = 1.2  # one-way amplitude pattern cos(θ)^n (±60° field of view)
    pattern_elevation_exponent: float = 3.0  # narrower in elevation
    channel_gain_std_db: float = 0.0  # per-virtual-channel mismatch (0: ideal)
    channel_phase_std_deg: float = 0.0

    def rx_voltage_gain(self, cfg: RadarConfig) -> float:
        return 10 ** (cfg.profile.rx_gain_db / 20)

    def noise_std_counts(self, cfg: RadarConfig) -> float:
        """Receiver noise per real component of a complex ADC sample, in counts."""
        nf = 10 ** (self.noise_figure_db / 10)
        power_w = BOLTZMANN_J_PER_K * self.temperature_k * cfg.profile.sample_rate_hz * nf
        return float(self.adc_scale_counts_per_sqrt_w * self.rx_voltage_gain(cfg) * np.sqrt(power_w / 2))

    def amplitude_counts(
        self, cfg: RadarConfig, rcs_m2: np.ndarray, r_out_m: np.ndarray, r_back_m: np.ndarray, direction: np.ndarray
    ) -> np.ndarray:
        """Echo amplitude in ADC counts [P] (real, >= 0) for scatterers seen along unit `direction` [P, 3]."""
        pt_w = 10 ** (self.tx_power_dbm / 10) * 1e-3
        g = 10 ** ((self.tx_antenna_gain_dbi + self.rx_antenna_gain_dbi - self.system_loss_db) / 10)
        lam = cfg.wavelength_m
        pr_w = pt_w * g * lam**2 * np.maximum(rcs_m2, 0) / ((4 * np.pi) ** 3 * (r_out_m * r_back_m) ** 2)
        beat_hz = 2 * cfg.profile.slope_hz_per_s * (r_out_m + r_back_m) / 2 / SPEED_OF_LIGHT_MPS
        return (
            self.adc_scale_counts_per_sqrt_w
            * self.rx_voltage_gain(cfg)
            * np.sqrt(pr_w)
            * self.pattern(direction)
            * self.hpf_gain(beat_hz)
        )

    def pattern(self, direction: np.ndarray) -> np.ndarray:
        """Two-way amplitude antenna pattern for unit directions [P, 3] (radar frame)."""
        d = direction / np.linalg.norm(direction, axis=-1, keepdims=True)
        cos_az = np.clip(d[:, 1] / np.maximum(np.hypot(d[:, 0], d[:, 1]), 1e-9), 0, 1)
        cos_el = np.clip(np.hypot(d[:, 0], d[:, 1]), 0, 1)
        one_way = cos_az**self.pattern_azimuth_exponent * cos_el**self.pattern_elevation_exponent
        return np.where(d[:, 1] > 0, one_way**2, 0.0)

    def hpf_gain(self, beat_hz: np.ndarray) -> np.ndarray:
        """|H| of the two first-order IF high-pass filters at the beat frequency."""
        g = np.ones_like(np.asarray(beat_hz, dtype=float))
        for fc in (self.hpf1_corner_hz, self.hpf2_corner_hz):
            if fc > 0:
                x = np.asarray(beat_hz) / fc
                g = g * x / np.sqrt(1 + x * x)
        return g

    def channel_mismatch(self, cfg: RadarConfig, rng: np.random.Generator) -> np.ndarray:
        """Per-virtual-channel complex gain [n_virtual] (ones when the std fields are 0)."""
        gain_db = (
            rng.normal(0, self.channel_gain_std_db, cfg.n_virtual)
            if self.channel_gain_std_db
            else np.zeros(cfg.n_virtual)
        )
        phase = (
            np.radians(rng.normal(0, self.channel_phase_std_deg, cfg.n_virtual))
            if self.channel_phase_std_deg
            else np.zeros(cfg.n_virtual)
        )
        return (10 ** (gain_db / 20) * np.exp(1j * phase)).astype(np.complex64)
