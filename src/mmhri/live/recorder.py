"""Recording a live session: the raw frames in DCA1000 format plus metadata.

`DIR/adc_data.cfg` (the radar config), `DIR/adc_data.bin` (for a UDP source: every packet as it
arrived, TI's packet-record layout; otherwise the plain frame stream), `DIR/frames.jsonl` (one
line per frame — index, arrival time, completeness, missing bytes — written and flushed as the
frame is recorded, so a killed recording loses at most the frame in flight), and
`DIR/capture.json` (source, the frames, capture counters), rewritten atomically every second
and at the end. `mmhri radar process DIR/adc_data.cfg DIR/adc_data.bin`
reads the recording back (gaps zero-filled and flagged, as live).
"""

from __future__ import annotations

import json
import os
import time
from pathlib import Path

from mmhri.radar.cfg import to_cfg_text
from mmhri.radar.config import RadarConfig
from mmhri.radar.dca1000 import Dca1000Writer
from mmhri.radar.udp_capture import ReceivedFrame


class Recorder:
    def __init__(self, out_dir: Path, cfg: RadarConfig, source: str, packets_recorded_by_receiver: bool, stats=None):
        self.dir = Path(out_dir)
        self.dir.mkdir(parents=True, exist_ok=True)
        (self.dir / "adc_data.cfg").write_text(to_cfg_text(cfg))
        self.bin_path = self.dir / "adc_data.bin"
        self._writer = None if packets_recorded_by_receiver else Dca1000Writer(self.bin_path)
        self.meta = {
            "source": source,
            "started_unix_s": time.time(),
            "layout": "packet records" if packets_recorded_by_receiver else "plain",
            "frame_period_s": cfg.frame_period_s,
            "frames": [],
            "stats": {},
        }
        self._mono0 = time.monotonic()
        self._last_flush = 0.0
        self._stats = stats  # callable -> the source's counters, written with every capture.json
        self._lines = open(self.dir / "frames.jsonl", "a", buffering=1)

    def frame(self, f: ReceivedFrame) -> None:
        if self._writer is not None:
            self._writer.write_words(f.words)
        rec = {
            "index": f.index,
            "t_s": round(f.t_last_packet_s - self._mono0, 6),
            "complete": f.complete,
            "missing_bytes": f.missing_bytes,
        }
        self.meta["frames"].append(rec)
        if self._writer is not None:
            self._writer.flush()  # the frame's bytes are on disk before its line
        self._lines.write(json.dumps(rec) + "\n")
        if time.monotonic() - self._last_flush > 1.0:
            self.flush()

    def flush(self, stats: dict | None = None) -> None:
        if stats is None and self._stats is not None:
            stats = self._stats()
        if stats is not None:
            self.meta["stats"] = stats
        if self._writer is not None:
            self._writer.flush()
        tmp = self.dir / "capture.json.tmp"
        tmp.write_text(json.dumps(self.meta))
        os.replace(tmp, self.dir / "capture.json")
        self._last_flush = time.monotonic()

    def close(self, stats: dict | None = None) -> None:
        self.flush(stats)
        if self._writer is not None:
            self._writer.close()
            self._writer = None
        self._lines.close()
