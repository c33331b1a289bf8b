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


def _packed(rgb: tuple[int, int, int]) -> np.uint32:
    """A colour as one 32-bit pixel whose bytes in memory are R, G, B, 0 (filling [H, W] with a
    scalar is ~30x faster than filling [H, W, 3] with a colour triple)."""
    return np.array([*rgb, 0], np.uint8).view(np.uint32)[0]


PACKED = {name: _packed(rgb) for name, rgb in COLOURS.items()}


def _span(mask: np.ndarray) -> slice:
    """The pixels where a 1-D mask holds (one run: shapes are convex) as a slice."""
    idx = np.flatnonzero(mask)
    return slice(int(idx[0]), int(idx[-1]) + 1) if idx.size else slice(0, 0)


class _Canvas:
    """Pixel centres: x (m) per column, y (m) per row; shapes are filled on their bounding boxes.
    `img` holds packed pixels (uint32 [H, W]); `hwc()` / `chw()` unpack them to uint8."""

    def __init__(self, centre_xy: np.ndarray, span_m: tuple[float, float]):
        self.img = np.full((SIZE, SIZE), PACKED["floor"], np.uint32)
        self.c, self.span = np.asarray(centre_xy, float), span_m
        i = np.arange(SIZE)
        # image up = away from the robot (+y), image right = the robot's right (+x)
        self.x = self.c[0] + (i + 0.5 - SIZE / 2) / SIZE * span_m[0]  # [columns]
        self.y = self.c[1] - (i + 0.5 - SIZE / 2) / SIZE * span_m[1]  # [rows]

    def rect(self, centre: np.ndarray, size: tuple[float, float], colour: str) -> None:
        rows = _span(np.abs(self.y - centre[1]) <= size[1] / 2)
        cols = _span(np.abs(self.x - centre[0]) <= size[0] / 2)
        self.img[rows, cols] = PACKED[colour]

    def disc(self, centre: np.ndarray, radius: float, colour: str) -> None:
        rows = _span(np.abs(self.y - centre[1]) <= radius)
        cols = _span(np.abs(self.x - centre[0]) <= radius)
        inside = (self.x[cols][None, :] - centre[0]) ** 2 + (self.y[rows][:, None] - centre[1]) ** 2 <= radius**2
        self.img[rows, cols][inside] = PACKED[colour]

    def chw(self) -> np.ndarray:
        """uint8 [3, H, W]."""
        return np.ascontiguousarray(self.img.view(np.uint8).reshape(SIZE, SIZE, 4).transpose(2, 0, 1)[:3])

    def rgbx(self) -> np.ndarray:
        """uint8 [H, W, 4]: R, G, B and an unused byte, as the video writer takes frames (no copy:
        unpacking to [H, W, 3] would cost more than drawing)."""
        return self.img.view(np.uint8).reshape(SIZE, SIZE, 4)


def _draw_static(cv: _Canvas, task: TaskState, table_xy: np.ndarray, table_size: tuple[float, float]) -> None:
    """What does not move within an episode: the table and its two delivery zones."""
    cv.rect(table_xy, table_size, "table")
    for side in ("left", "right"):
        cv.disc(task.layout.zone_xy_m(side), ZONE_RADIUS_M + BOX_SIZE_M[0] / 2, "zone")


def _draw_moving(cv: _Canvas, task: TaskState, tools: dict) -> None:
    cv.rect(task.box_xy_m, BOX_SIZE_M, "box")
    cv.disc(task.object_m[:2], 0.03, "object")
    for arm, p in tools.items():
        cv.disc(p[:2], 0.025, arm)


_high_background: dict[tuple, np.ndarray] = {}  # the fixed camera's static picture, per table and zones


def _high_canvas(task: TaskState, table_xy: np.ndarray, table_size: tuple[float, float]) -> _Canvas:
    """`cam_high` with its static picture drawn once per table layout (it looks at a fixed place)."""
    cv = _Canvas(np.array([0.0, table_xy[1]]), (1.6, 0.9))
    key = (*np.asarray(table_xy, float).tolist(), *table_size, *task.layout.box_start_xy_m.tolist())
    if key not in _high_background:
        if len(_high_background) > 16:
            _high_background.clear()
        _draw_static(cv, task, table_xy, table_size)
        _high_background[key] = cv.img.copy()
    cv.img = _high_background[key].copy()
    return cv


def render_cameras(
    task: TaskState, tools: dict, table_xy: np.ndarray, table_size: tuple[float, float], video: bool = False
) -> dict[str, np.ndarray]:
    """The three cameras, uint8 [3, H, W] as the policy protocol sends them (`video`: [H, W, 4],
    RGB and an unused byte, as `LeRobotWriter` takes video frames)."""
    images = {}
    high = _high_canvas(task, table_xy, table_size)
    _draw_moving(high, task, tools)
    images["cam_high"] = high.rgbx() if video else high.chw()
    for arm in ("left", "right"):
        wrist = _Canvas(tools[arm][:2], (0.4, 0.4))
        _draw_static(wrist, task, table_xy, table_size)
        _draw_moving(wrist, task, tools)
        images[f"cam_{arm}_wrist"] = wrist.rgbx() if video else wrist.chw()
    return images
