"""The radar configuration: what the chirps, frames and channels are, in SI units.

`RadarConfig` is validated on construction (`ConfigError` names the field) and derives every
physical quantity as a property, never as a stored copy. It is parsed from / written to TI's
mmWave SDK CLI text by `mmhri.radar.cfg`.

Conventions (DESIGN.md): TX "slots" are the chirps of one loop in chirpCfg order; the ADC cube of
a frame is complex64 [loops, tx, rx, samples] with tx in slot order.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field
from functools import cached_property

import numpy as np

from mmhri.constants import SPEED_OF_LIGHT_MPS
from mmhri.errors import ConfigError
from mmhri.radar.array import BOARDS, VirtualArray, virtual_array

# Hardware limits of the IWR1843 (datasheet / mmWave SDK user guide).
RF_BAND_HZ = (76e9, 81e9)
MAX_TX = 3
MAX_RX = 4
MAX_LOOPS = 255
MAX_COMPLEX_SAMPLE_RATE_HZ = 12.5e6
MAX_REAL_SAMPLE_RATE_HZ = 25e6


@dataclass(frozen=True)
class Profile:
    """One chirp profile (TI `profileCfg`), SI units."""

    start_freq_hz: float
    idle_time_s: float
    adc_start_time_s: float
    ramp_end_time_s: float
    slope_hz_per_s: float
    n_samples: int
    sample_rate_hz: float
    tx_start_time_s: float = 1e-6
    tx_out_power_backoff: int = 0
    tx_phase_shifter: int = 0
    hpf1_corner: int = 0
    hpf2_corner: int = 0
    rx_gain_db: int = 30
    profile_id: int = 0


@dataclass(frozen=True)
class RadarConfig:
    """A validated frame-based TDM-MIMO configuration.

    Attributes:
        profile: the chirp profile used by every chirp of the frame.
        tx_per_slot: physical TX index transmitting in each chirp of a loop (chirpCfg order).
        rx_enabled: physical RX indices enabled (channelCfg mask), ascending.
        tx_enabled: physical TX indices enabled (channelCfg mask), ascending.
        n_loops: chirp loops per frame.
        n_frames: frames to capture (0 = infinite, as in TI's frameCfg).
        frame_period_s: frame periodicity.
        adc_bits: ADC resolution (the DCA1000 path carries 16-bit words).
        adc_complex: complex (I/Q) sampling; False = real sampling.
        adcbuf_sample_swap: adcbufCfg SampleSwap (Q in the LSB half of the on-chip ADC buffer).
            Kept for round trips; it does not decide how a DCA1000 file is read: the I/Q order of
            a capture is an explicit reader option (`iq_order`), since mmWave Studio captures are
            I-first whatever this says.
        rx_phase_calibration: complex128 [n_virtual], per virtual channel multiplier
            (compRangeBiasAndRxChanPhase), in virtual-channel order ``slot * n_rx + rx``.
        range_bias_m: subtracted from every estimated range.
        board: key of `mmhri.radar.array.BOARDS`.
        trigger_select, frame_trigger_delay_s: frameCfg fields kept for round trips.
    """

    profile: Profile
    tx_per_slot: tuple[int, ...]
    rx_enabled: tuple[int, ...] = (0, 1, 2, 3)
    tx_enabled: tuple[int, ...] = ()  # () : the TX the chirps use
    n_loops: int = 128
    n_frames: int = 0
    frame_period_s: float = 0.1
    adc_bits: int = 16
    adc_complex: bool = True
    adcbuf_sample_swap: bool = False
    rx_phase_calibration: tuple[complex, ...] = ()  # () : no correction (all 1)
    range_bias_m: float = 0.0
    board: str = "IWR1843BOOST"
    trigger_select: int = 1
    frame_trigger_delay_s: float = 0.0
    extras: dict = field(default_factory=dict, compare=False, repr=False)

    def __post_init__(self) -> None:
        if not self.tx_enabled:
            object.__setattr__(self, "tx_enabled", tuple(sorted(set(self.tx_per_slot))))
        if not self.rx_phase_calibration:
            object.__setattr__(self, "rx_phase_calibration", (1 + 0j,) * self.n_virtual)
        object.__setattr__(self, "rx_phase_calibration", tuple(complex(c) for c in self.rx_phase_calibration))
        self._validate()

    # ----------------------------------------------------------------- validation
    def _validate(self) -> None:
        p = self.profile

        def fail(name: str, why: str) -> None:
            raise ConfigError(f"{name}: {why}")

        if self.board not in BOARDS:
            fail("board", f"unknown board {self.board!r} (known: {', '.join(BOARDS)})")
        if not self.tx_per_slot:
            fail("tx_per_slot", "the frame has no chirps")
        if len(self.tx_per_slot) > MAX_TX:
            fail("tx_per_slot", f"{len(self.tx_per_slot)} TX slots per loop; the IWR1843 has {MAX_TX} TX")
        if len(set(self.tx_per_slot)) != len(self.tx_per_slot):
            fail("tx_per_slot", f"a TX transmits twice in one loop {self.tx_per_slot}")
        if any(t < 0 or t >= MAX_TX for t in self.tx_per_slot):
            fail("tx_per_slot", f"TX index out of 0..{MAX_TX - 1}: {self.tx_per_slot}")
        if not set(self.tx_per_slot) <= set(self.tx_enabled):
            fail(
                "tx_per_slot",
                f"chirps use TX {sorted(set(self.tx_per_slot))} but channelCfg enables only {list(self.tx_enabled)}",
            )
        if not self.rx_enabled or any(r < 0 or r >= MAX_RX for r in self.rx_enabled):
            fail("rx_enabled", f"receivers must be a non-empty subset of 0..{MAX_RX - 1}, got {self.rx_enabled}")
        if not 1 <= self.n_loops <= MAX_LOOPS:
            fail("n_loops", f"{self.n_loops} loops; must be 1..{MAX_LOOPS}")
        if self.n_frames < 0:
            fail("n_frames", "must be >= 0 (0 = infinite)")
        if self.adc_bits != 16:
            fail("adc_bits", f"{self.adc_bits}-bit ADC; the DCA1000 raw path carries 16-bit samples")
        if p.n_samples < 2:
            fail("profile.n_samples", f"{p.n_samples} ADC samples; need at least 2")
        max_fs = MAX_COMPLEX_SAMPLE_RATE_HZ if self.adc_complex else MAX_REAL_SAMPLE_RATE_HZ
        if not 0 < p.sample_rate_hz <= max_fs:
            fail("profile.sample_rate_hz", f"{p.sample_rate_hz / 1e3:g} ksps; must be in (0, {max_fs / 1e3:g}] ksps")
        if p.slope_hz_per_s <= 0:
            fail("profile.slope_hz_per_s", "the frequency slope must be positive")
        if not RF_BAND_HZ[0] <= p.start_freq_hz < RF_BAND_HZ[1]:
            fail("profile.start_freq_hz", f"{p.start_freq_hz / 1e9:g} GHz is outside the 76-81 GHz band")
        if p.ramp_end_time_s <= 0 or p.idle_time_s < 0 or p.adc_start_time_s < 0:
            fail("profile", "ramp end time must be > 0, idle and ADC start times >= 0")
        sampling_end_s = p.adc_start_time_s + p.n_samples / p.sample_rate_hz
        if sampling_end_s > p.ramp_end_time_s + 1e-12:
            fail(
                "profile.n_samples",
                f"ADC sampling ends at {sampling_end_s * 1e6:.2f} us (start {p.adc_start_time_s * 1e6:g} us + "
                f"{p.n_samples} samples at {p.sample_rate_hz / 1e3:g} ksps), after the ramp ends at "
                f"{p.ramp_end_time_s * 1e6:g} us",
            )
        stop_hz = p.start_freq_hz + p.slope_hz_per_s * p.ramp_end_time_s
        if stop_hz > RF_BAND_HZ[1] + 1e3:
            fail("profile.slope_hz_per_s", f"the ramp ends at {stop_hz / 1e9:.3f} GHz, above 81 GHz")
        if self.frame_period_s <= 0:
            fail("frame_period_s", "must be positive")
        if self.active_frame_time_s > self.frame_period_s + 1e-12:
            fail(
                "frame_period_s",
                f"{self.frame_period_s * 1e3:g} ms is shorter than the chirps of one frame "
                f"({self.active_frame_time_s * 1e3:.3f} ms)",
            )
        if len(self.rx_phase_calibration) != self.n_virtual:
            fail(
                "rx_phase_calibration",
                f"{len(self.rx_phase_calibration)} coefficients for {self.n_virtual} virtual channels",
            )

    def replace(self, **changes) -> RadarConfig:
        """A copy with some fields changed, validated again."""
        if "tx_per_slot" in changes and "tx_enabled" not in changes:
            changes["tx_enabled"] = None
        if ("tx_per_slot" in changes or "rx_enabled" in changes) and "rx_phase_calibration" not in changes:
            changes["rx_phase_calibration"] = None
        return dataclasses.replace(self, **changes)

    # ----------------------------------------------------------------- shape
    @property
    def n_tx(self) -> int:
        """TX slots (chirps) per loop."""
        return len(self.tx_per_slot)

    @property
    def n_rx(self) -> int:
        return len(self.rx_enabled)

    @property
    def n_virtual(self) -> int:
        return self.n_tx * self.n_rx

    @property
    def n_samples(self) -> int:
        return self.profile.n_samples

    @property
    def frame_shape(self) -> tuple[int, int, int, int]:
        """Shape of one frame of the ADC cube: [loops, tx, rx, samples]."""
        return (self.n_loops, self.n_tx, self.n_rx, self.n_samples)

    @cached_property
    def virtual_array(self) -> VirtualArray:
        return virtual_array(BOARDS[self.board], self.tx_per_slot, self.rx_enabled)

    # ----------------------------------------------------------------- timing
    @property
    def chirp_period_s(self) -> float:
        """T_chirp = idle time + ramp end time."""
        return self.profile.idle_time_s + self.profile.ramp_end_time_s

    @property
    def loop_period_s(self) -> float:
        """T_loop = n_tx * T_chirp: time between chirps of the same TX."""
        return self.n_tx * self.chirp_period_s

    @property
    def active_frame_time_s(self) -> float:
        return self.n_loops * self.loop_period_s

    @property
    def sampling_time_s(self) -> float:
        return self.profile.n_samples / self.profile.sample_rate_hz

    # ----------------------------------------------------------------- physics
    @property
    def sampled_bandwidth_hz(self) -> float:
        """Bandwidth swept while the ADC samples: slope * n_samples / f_s (sets range resolution)."""
        return self.profile.slope_hz_per_s * self.sampling_time_s

    @property
    def ramp_bandwidth_hz(self) -> float:
        """Bandwidth of the whole ramp: slope * ramp end time."""
        return self.profile.slope_hz_per_s * self.profile.ramp_end_time_s

    @property
    def centre_frequency_hz(self) -> float:
        """RF frequency at the centre of the ADC sampling window."""
        p = self.profile
        return p.start_freq_hz + p.slope_hz_per_s * (p.adc_start_time_s + 0.5 * self.sampling_time_s)

    @property
    def wavelength_m(self) -> float:
        """Wavelength at the chirp centre (`centre_frequency_hz`)."""
        return SPEED_OF_LIGHT_MPS / self.centre_frequency_hz

    @property
    def range_resolution_m(self) -> float:
        return SPEED_OF_LIGHT_MPS / (2.0 * self.sampled_bandwidth_hz)

    @property
    def max_range_m(self) -> float:
        """Range at the highest beat frequency: f_s (complex) or f_s / 2 (real sampling)."""
        if_bandwidth_hz = self.profile.sample_rate_hz if self.adc_complex else self.profile.sample_rate_hz / 2
        return if_bandwidth_hz * SPEED_OF_LIGHT_MPS / (2.0 * self.profile.slope_hz_per_s)

    @property
    def velocity_resolution_mps(self) -> float:
        return self.wavelength_m / (2.0 * self.n_loops * self.loop_period_s)

    @property
    def max_velocity_mps(self) -> float:
        """Unambiguous radial speed: lambda / (4 T_loop)."""
        return self.wavelength_m / (4.0 * self.loop_period_s)

    # ----------------------------------------------------------------- data
    @property
    def bytes_per_sample(self) -> int:
        return 4 if self.adc_complex else 2

    @property
    def bytes_per_chirp(self) -> int:
        return self.n_rx * self.profile.n_samples * self.bytes_per_sample

    @property
    def bytes_per_frame(self) -> int:
        return self.n_loops * self.n_tx * self.bytes_per_chirp

    @property
    def data_rate_bps(self) -> float:
        """Raw ADC payload rate in bit/s at the frame period."""
        return 8.0 * self.bytes_per_frame / self.frame_period_s

    # ----------------------------------------------------------------- axes
    def range_axis_m(self, n_bins: int | None = None) -> np.ndarray:
        """Range of each range-FFT bin, float64 [n_bins] (default n_samples bins)."""
        n = self.profile.n_samples if n_bins is None else n_bins
        return np.arange(n) * self.range_resolution_m * self.profile.n_samples / n

    def velocity_axis_mps(self) -> np.ndarray:
        """Radial velocity of each fftshifted Doppler bin, float64 [n_loops] (0 at index n_loops // 2)."""
        return (np.arange(self.n_loops) - self.n_loops // 2) * self.velocity_resolution_mps

    def summary(self) -> dict:
        """Every field and derived quantity, JSON-ready."""
        p = self.profile
        return {
            "board": self.board,
            "tx_per_slot": list(self.tx_per_slot),
            "rx_enabled": list(self.rx_enabled),
            "n_tx": self.n_tx,
            "n_rx": self.n_rx,
            "n_virtual": self.n_virtual,
            "n_loops": self.n_loops,
            "n_samples": p.n_samples,
            "n_frames": self.n_frames,
            "frame_period_s": self.frame_period_s,
            "start_freq_hz": p.start_freq_hz,
            "slope_hz_per_s": p.slope_hz_per_s,
            "sample_rate_hz": p.sample_rate_hz,
            "idle_time_s": p.idle_time_s,
            "adc_start_time_s": p.adc_start_time_s,
            "ramp_end_time_s": p.ramp_end_time_s,
            "adc_complex": self.adc_complex,
            "adcbuf_sample_swap": self.adcbuf_sample_swap,
            "chirp_period_s": self.chirp_period_s,
            "loop_period_s": self.loop_period_s,
            "active_frame_time_s": self.active_frame_time_s,
            "sampled_bandwidth_hz": self.sampled_bandwidth_hz,
            "ramp_bandwidth_hz": self.ramp_bandwidth_hz,
            "centre_frequency_hz": self.centre_frequency_hz,
            "wavelength_m": self.wavelength_m,
            "range_resolution_m": self.range_resolution_m,
            "max_range_m": self.max_range_m,
            "velocity_resolution_mps": self.velocity_resolution_mps,
            "max_velocity_mps": self.max_velocity_mps,
            "bytes_per_frame": self.bytes_per_frame,
            "data_rate_bps": self.data_rate_bps,
            "range_bias_m": self.range_bias_m,
            "virtual_array": self.virtual_array.as_dict(),
        }
