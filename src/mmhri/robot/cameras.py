"""Camera images of the table for the policy observation (ALOHA names, uint8 [3, 224, 224]).

A simple orthographic rasteriser: `cam_high` looks down on the table (workspace 1.6 m x 0.9 m),
each wrist camera looks down from its gripper (a 0.4 m square around the tool). Table, delivery
zones, box, object and grippers are filled discs and rectangles in fixed colours — enough for a
policy to see where things are, and for a recording to show what happened.
"""

from __future__ import annotations

import numpy as np

from mmhri.robot.task import BOX_SIZE_M, ZONE_RADIUS_M, TaskState

SIZE = 224
COLOURS = {
    "floor": (40, 40, 40),
    "table": (150, 120, 90),
    "zone": (90, 160, 90),
    "box": (200, 170, 60),
    "object": (40, 110, 220),
    "left": (220, 60, 60),
    "right": (60, 200, 220),
}


_FLOOR = np.broadcast_to(np.array(COLOURS["floor"], np.uint8), (SIZE, SIZE, 3)).copy()


def _span(mask: np.ndarray) -> slice:
    """The pixels where a 1-D mask holds (one run: shapes are convex) as a slice."""
    idx = np.flatnonzero(mask)
    return slice(int(idx[0]), int(idx[-1]) + 1) if idx.size else slice(0, 0)


class _Canvas:
    """Pixel centres: x (m) per column, y (m) per row; shapes are filled on their bounding boxes."""

    def __init__(self, centre_xy: np.ndarray, span_m: tuple[float, float]):
        self.img = _FLOOR.copy()
        self.c, self.span = np.asarray(centre_xy, float), span_m
        i = np.arange(SIZE)
        # image up = away from the robot (+y), image right = the robot's right (+x)
        self.x = self.c[0] + (i + 0.5 - SIZE / 2) / SIZE * span_m[0]  # [columns]
        self.y = self.c[1] - (i + 0.5 - SIZE / 2) / SIZE * span_m[1]  # [rows]

    def rect(self, centre: np.ndarray, size: tuple[float, float], colour: str) -> None:
        rows = _span(np.abs(self.y - centre[1]) <= size[1] / 2)
        cols = _span(np.abs(self.x - centre[0]) <= size[0] / 2)
        self.img[rows, cols] = COLOURS[colour]

    def disc(self, centre: np.ndarray, radius: float, colour: str) -> None:
        rows = _span(np.abs(self.y - centre[1]) <= radius)
        cols = _span(np.abs(self.x - centre[0]) <= radius)
        inside = (self.x[cols][None, :] - centre[0]) ** 2 + (self.y[rows][:, None] - centre[1]) ** 2 <= radius**2
        self.img[rows, cols][inside] = COLOURS[colour]

    def chw(self) -> np.ndarray:
        return np.ascontiguousarray(self.img.transpose(2, 0, 1))


def _draw(cv: _Canvas, task: TaskState, tools: dict, table_xy: np.ndarray, table_size: tuple[float, float]) -> None:
    cv.rect(table_xy, table_size, "table")
    for side in ("left", "right"):
        cv.disc(task.layout.zone_xy_m(side), ZONE_RADIUS_M + BOX_SIZE_M[0] / 2, "zone")
    cv.rect(task.box_xy_m, BOX_SIZE_M, "box")
    cv.disc(task.object_m[:2], 0.03, "object")
    for arm, p in tools.items():
        cv.disc(p[:2], 0.025, arm)


def render_cameras(
    task: TaskState, tools: dict, table_xy: np.ndarray, table_size: tuple[float, float], hwc: bool = False
) -> dict[str, np.ndarray]:
    """The three cameras, uint8 [3, H, W] as the policy protocol sends them (`hwc`: [H, W, 3], as video)."""
    images = {}
    high = _Canvas(np.array([0.0, table_xy[1]]), (1.6, 0.9))
    _draw(high, task, tools, table_xy, table_size)
    images["cam_high"] = high.img if hwc else high.chw()
    for arm in ("left", "right"):
        wrist = _Canvas(tools[arm][:2], (0.4, 0.4))
        _draw(wrist, task, tools, table_xy, table_size)
        images[f"cam_{arm}_wrist"] = wrist.img if hwc else wrist.chw()
    return images
