"""The radar layer: chirp configuration, antenna layouts, DCA1000 capture files."""

from mmhri.radar.cfg import load_cfg, parse_cfg_text, to_cfg_text
from mmhri.radar.config import Profile, RadarConfig
from mmhri.radar.dca1000 import Dca1000File, Dca1000Writer, open_capture

__all__ = [
    "Dca1000File",
    "Dca1000Writer",
    "Profile",
    "RadarConfig",
    "load_cfg",
    "open_capture",
    "parse_cfg_text",
    "to_cfg_text",
]
