"""The live view in rerun (the robotics community's viewer): a live viewer or an .rrd file.

Per frame, on the "frame" timeline: the RD map, the Range-Time and Doppler-Time views (images),
the 4-frame point cloud (coloured by energy), the estimated skeleton and root (3D, radar frame),
the action probabilities and the person's distance (scalars), and each new instruction (text).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from mmhri.dsp.rdt import pooled_views
from mmhri.labels import ACTIONS, BONES
from mmhri.perception.state import HumanState
from mmhri.reasoning.instruction import RobotInstruction


def _to_u8(img: np.ndarray) -> np.ndarray:
    lo, hi = np.percentile(img, [2, 99.5])
    return (np.clip((img - lo) / max(hi - lo, 1e-6), 0, 1) * 255).astype(np.uint8)


class RerunView:
    def __init__(self, rrd_path: Path | None = None, spawn: bool = False, application_id: str = "mmhri_live"):
        try:
            import rerun as rr
        except ImportError:
            from mmhri.errors import MmhriError

            raise MmhriError("the live view needs rerun: pip install 'mmhri[viz]' (or rerun-sdk)") from None

        self.rr = rr
        self.rec = rr.RecordingStream(application_id)
        if rrd_path is not None:
            self.rec.save(str(rrd_path))
        elif spawn:
            self.rec.spawn()
        self._last_text = ""

    def frame(
        self,
        index: int,
        rdt: np.ndarray,
        points: np.ndarray,
        valid: np.ndarray,
        state: HumanState,
        instruction: RobotInstruction,
        latency_ms: float,
    ) -> None:
        rr, rec = self.rr, self.rec
        rec.set_time("frame", sequence=index)
        rec.log("radar/rd_map", rr.Image(_to_u8(rdt[-1])[::-1]))  # range up
        rt, dt = pooled_views(rdt)
        rec.log("radar/range_time", rr.Image(_to_u8(rt.T)[::-1]))
        rec.log("radar/doppler_time", rr.Image(_to_u8(dt.T)[::-1]))
        p = points[valid]
        if len(p):
            e = (p[:, 4] - p[:, 4].min()) / max(np.ptp(p[:, 4]), 1e-6)
            colours = np.stack([255 * e, 80 + 100 * (1 - e), 255 * (1 - e)], axis=1).astype(np.uint8)
            rec.log("scene/points", rr.Points3D(p[:, :3], colors=colours, radii=0.02))
        else:
            rec.log("scene/points", rr.Points3D(np.zeros((0, 3))))
        strips = [state.joints_m[[a, b]] for a, b in BONES]
        rec.log(
            "scene/skeleton",
            rr.LineStrips3D(strips, colors=(255, 60, 60) if state.valid else (120, 120, 120), radii=0.015),
        )
        rec.log("scene/root", rr.Points3D(state.root_m[None], colors=(255, 200, 0), radii=0.06))
        probs = np.concatenate([[1 - state.p_active], state.p_active * np.asarray(state.p_action)])
        for name, v in zip(ACTIONS, probs, strict=False):
            rec.log(f"state/p/{name}", rr.Scalars(float(v)))
        rec.log("state/distance_m", rr.Scalars(float(np.hypot(*state.root_m[:2]))))
        rec.log("timing/latency_ms", rr.Scalars(float(latency_ms)))
        if instruction.text != self._last_text:
            rec.log(
                "instruction",
                rr.TextLog(
                    f"[{instruction.stage}] {instruction.text}", level="INFO" if instruction.may_act else "WARN"
                ),
            )
            self._last_text = instruction.text

    def close(self) -> None:
        self.rec.flush()
        self.rec.disconnect()
