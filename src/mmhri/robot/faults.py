"""Faults the trials inject between the simulated radar and the robot session.

A fault acts where a real one would: on the DCA1000 byte stream (lost packets are zero-filled and
the frame carries the share of its bytes that arrived), on the link (a radar that stops sending
for a while), or on the host (an overloaded CPU perceives only the newest of every n frames, as
the live loop's newest-first rule does). The scoring then asks whether the robot paused when it
could not trust the radar (`trials.score`: "Pause When Blind").
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from mmhri.radar.dca1000 import frame_to_words, words_to_frame
from mmhri.radar.dca1000_protocol import MAX_PAYLOAD_BYTES


@dataclass(frozen=True)
class Fault:
    name: str = "none"
    packet_loss: float = 0.0  # probability that a 1456-byte packet is lost
    stall_s: float = 0.0  # the radar stops sending for this long ...
    stall_after_greet_s: float = 1.5  # ... starting this long after the greeting ends (mid-delivery)
    perceive_every: int = 1  # CPU overload: only every n-th frame is perceived (the newest)

    def stalled(self, t_s: float, greet_end_s: float) -> bool:
        t0 = greet_end_s + self.stall_after_greet_s
        return self.stall_s > 0 and t0 <= t_s < t0 + self.stall_s

    def stall_window(self, greet_end_s: float) -> tuple[float, float] | None:
        t0 = greet_end_s + self.stall_after_greet_s
        return (t0, t0 + self.stall_s) if self.stall_s > 0 else None


NO_FAULT = Fault()

FAULTS = {
    "none": NO_FAULT,
    "loss-1": Fault("loss-1", packet_loss=0.01),
    "loss-5": Fault("loss-5", packet_loss=0.05),
    "stall": Fault("stall", stall_s=3.0),
    "overload": Fault("overload", perceive_every=3),
}


def lose_packets(frame: np.ndarray, cfg, loss: float, rng: np.random.Generator) -> tuple[np.ndarray, float]:
    """The frame as the host rebuilds it after a lossy link: (frame, share of its bytes received).

    The frame is written as the DCA1000 sends it (int16 words, 1456-byte packets), each packet
    lost with probability `loss` and zero-filled, and read back."""
    words = frame_to_words(np.rint(frame)).copy()
    per_packet = MAX_PAYLOAD_BYTES // 2
    n_packets = -(-words.size // per_packet)
    lost = np.flatnonzero(rng.random(n_packets) < loss)
    for k in lost:
        words[k * per_packet : (k + 1) * per_packet] = 0
    missing = sum(min(per_packet, words.size - k * per_packet) for k in lost)
    return words_to_frame(words, cfg), 1.0 - missing / words.size
