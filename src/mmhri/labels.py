"""Human-state labels (DESIGN.md): one definition of the action classes and the joint order."""

from __future__ import annotations

ACTIONS: tuple[str, ...] = ("static", "azimuth_wave", "radial_wave", "body_move")
STATIC, AZIMUTH_WAVE, RADIAL_WAVE, BODY_MOVE = range(4)


def static_class(classes: list[str] | tuple[str, ...]) -> int | None:
    """Index of "static" in a dataset's classes; None for a dataset without it (e.g. RadHAR)."""
    return classes.index("static") if "static" in classes else None


# The 8 upper-body joints, the person's own left and right. Root (pelvis centre) is separate.
JOINTS: tuple[str, ...] = (
    "head",
    "neck",
    "left_shoulder",
    "left_elbow",
    "left_wrist",
    "right_shoulder",
    "right_elbow",
    "right_wrist",
)
N_JOINTS = len(JOINTS)
# Bones between those joints, for drawing: head-neck, then neck-shoulder-elbow-wrist each side.
BONES: tuple[tuple[int, int], ...] = ((0, 1), (1, 2), (2, 3), (3, 4), (1, 5), (5, 6), (6, 7))
