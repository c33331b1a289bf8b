"""Shipped chirp profiles (TI `.cfg` files inside the package)."""

from __future__ import annotations

from importlib import resources

from mmhri.radar.cfg import parse_cfg_text
from mmhri.radar.config import RadarConfig

REFERENCE_PROFILE = "hri_reference"


def profile_names() -> list[str]:
    return sorted(
        p.name.removesuffix(".cfg")
        for p in resources.files("mmhri.radar").joinpath("profiles").iterdir()
        if p.name.endswith(".cfg")
    )


def profile_text(name: str = REFERENCE_PROFILE) -> str:
    return resources.files("mmhri.radar").joinpath("profiles", f"{name}.cfg").read_text()


def load_profile(name: str = REFERENCE_PROFILE, board: str = "IWR1843BOOST") -> RadarConfig:
    """The shipped profile `name` (see `profile_names()`), e.g. the 128-loop reference profile."""
    return parse_cfg_text(profile_text(name), board=board, source=f"{name}.cfg")
