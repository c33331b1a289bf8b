"""Synthetic captures: scatterer trajectories -> DCA1000 `.bin` + `.cfg`, as a recording would leave.

`wave_scene` is a minimal person made of point scatterers (torso, head, a waving hand, breathing)
in front of a static reflector; the full scene simulator (bodies, rooms, curtains) builds on the
same `synthesize_frame`.
"""

from __future__ import annotations

from collections.abc import Callable, Iterator
from pathlib import Path

import numpy as np

from mmhri.radar.cfg import to_cfg_text
from mmhri.radar.config import RadarConfig
from mmhri.radar.dca1000 import Dca1000Writer
from mmhri.sim.fmcw import add_noise, chirp_times_s, quantize_adc, synthesize_frame

# positions_fn(t_s [loops, tx]) -> (positions [P, loops, tx, 3], amplitudes [P])
Scene = Callable[[np.ndarray], tuple[np.ndarray, np.ndarray]]


def wave_scene(distance_m: float = 2.0, wave_hz: float = 1.5, wave_amplitude_m: float = 0.25) -> Scene:
    """A standing person at `distance_m` waving the right hand sideways, and a static wall."""
    body = np.array(
        [
            [0.0, 0.0, 0.0], [0.12, 0.02, 0.1], [-0.12, 0.02, 0.1], [0.0, 0.0, 0.3],  # torso
            [0.0, 0.03, 0.55],  # head
            [0.18, 0.0, 0.3], [-0.18, 0.0, 0.3],  # shoulders
        ]
    )
    body_amp = np.array([60.0, 40, 40, 50, 25, 30, 30])
    wall = np.array([[-1.0, 4.5, 0.3], [1.2, 4.5, -0.2]])

    def positions(t: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        breath = 0.006 * np.sin(2 * np.pi * 0.25 * t)  # chest moves ~6 mm
        p_body = np.broadcast_to(body[:, None, None, :] + [0.0, distance_m, 0.0], (len(body), *t.shape, 3)).copy()
        p_body[:4, ..., 1] += breath
        phase = 2 * np.pi * wave_hz * t
        hand = np.stack([0.3 + wave_amplitude_m * np.sin(phase), distance_m - 0.15 + 0.03 * np.cos(phase), 0.45 + 0.05 * np.cos(2 * phase)], axis=-1)
        elbow = np.stack([0.28 + 0.4 * wave_amplitude_m * np.sin(phase), np.full_like(t, distance_m - 0.08), np.full_like(t, 0.2)], axis=-1)
        p_wall = np.broadcast_to(wall[:, None, None, :], (len(wall), *t.shape, 3))
        pos = np.concatenate([p_body, hand[None], elbow[None], p_wall])
        amp = np.concatenate([body_amp, [30.0, 20.0], [80.0, 80.0]])
        return pos, amp

    return positions


def simulate_frames(cfg: RadarConfig, scene: Scene, n_frames: int, noise_std: float = 4.0, seed: int = 0) -> Iterator[np.ndarray]:
    """Quantised ADC frames complex64 [loops, tx, rx, samples] of a scene, reproducible by seed."""
    rng = np.random.default_rng(seed)
    for f in range(n_frames):
        t = chirp_times_s(cfg, f * cfg.frame_period_s)
        pos, amp = scene(t)
        yield quantize_adc(add_noise(synthesize_frame(cfg, pos, amp), noise_std, rng))


def write_capture(cfg: RadarConfig, frames: Iterator[np.ndarray], out_dir: Path, name: str = "adc_data") -> tuple[Path, Path]:
    """Write `name.cfg` and `name.bin` (plain 2-lane DCA1000 layout) into `out_dir`."""
    cfg_path, bin_path = out_dir / f"{name}.cfg", out_dir / f"{name}.bin"
    cfg_path.write_text(to_cfg_text(cfg))
    with Dca1000Writer(bin_path) as w:
        for frame in frames:
            w.write(frame)
    return cfg_path, bin_path
