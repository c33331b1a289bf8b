"""The delivery task on the table: objects, the delivery box, its zones, grasping.

World frame of the scene (z up, radar at (0, 0, height), +x the robot's right). The table top
is the scene's table box (or a default); the box starts at the centre of the near edge, the
delivery zones are left and right of it. An object is grasped when a gripper closes within
`GRASP_RADIUS_M` of it, released where the gripper opens: inside the box footprint it is in the
box. The box is grasped at its near rim and slides on the table with the gripper.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from mmhri.sim.scene import Scene

GRASP_RADIUS_M = 0.05
CLOSE_BELOW, OPEN_ABOVE = 0.3, 0.6  # gripper opening thresholds for grasp / release
BOX_SIZE_M = (0.18, 0.14)
ZONE_OFFSET_X_M = 0.42  # delivery zone centres at ±this from the box start
ZONE_RADIUS_M = 0.08
OBJECT_HEIGHT_M = 0.1


@dataclass
class TableLayout:
    top_z_m: float
    box_start_xy_m: np.ndarray
    object_start_m: np.ndarray

    def zone_xy_m(self, side: str) -> np.ndarray:
        return self.box_start_xy_m + np.array([ZONE_OFFSET_X_M if side == "right" else -ZONE_OFFSET_X_M, 0.0])

    def box_grasp_m(self, box_xy: np.ndarray) -> np.ndarray:
        """The near rim of the box, where a gripper takes it."""
        return np.array([box_xy[0], box_xy[1] - BOX_SIZE_M[1] / 2, self.top_z_m + 0.05])


def table_layout(scene: Scene, rng: np.random.Generator) -> TableLayout:
    tables = [b for b in scene.boxes if b.kind == "table"]
    top = tables[0].centre_m[2] + tables[0].size_m[2] / 2 if tables else 0.75
    near_y = tables[0].centre_m[1] - tables[0].size_m[1] / 2 if tables else 0.4
    box = np.array([0.0, near_y + 0.24])
    obj = np.array([rng.uniform(-0.12, 0.12), near_y + 0.06, top + OBJECT_HEIGHT_M / 2])
    return TableLayout(top_z_m=float(top), box_start_xy_m=box, object_start_m=obj)


@dataclass
class TaskState:
    """What the table looks like now, and what happened so far."""

    layout: TableLayout
    object_m: np.ndarray
    box_xy_m: np.ndarray
    holding: dict = field(default_factory=lambda: {"left": None, "right": None})  # arm -> "object" | "box" | None
    in_box: bool = False
    grasped_once: bool = False
    delivered_side: str | None = None
    retrieved: bool = False
    _gripper_prev: dict = field(default_factory=lambda: {"left": 1.0, "right": 1.0})

    @classmethod
    def start(cls, layout: TableLayout) -> TaskState:
        return cls(layout, layout.object_start_m.copy(), layout.box_start_xy_m.copy())

    def box_in_zone(self) -> str | None:
        for side in ("left", "right"):
            if np.linalg.norm(self.box_xy_m - self.layout.zone_xy_m(side)) < ZONE_RADIUS_M:
                return side
        return None

    def box_at_start(self) -> bool:
        return bool(np.linalg.norm(self.box_xy_m - self.layout.box_start_xy_m) < ZONE_RADIUS_M)

    def inside_box(self, xy: np.ndarray) -> bool:
        d = np.abs(np.asarray(xy) - self.box_xy_m)
        return bool(d[0] < BOX_SIZE_M[0] / 2 and d[1] < BOX_SIZE_M[1] / 2)

    def update(self, tools_m: dict, grippers: dict) -> list[str]:
        """Advance grasp/release/carry for the tool positions and gripper openings; returns events."""
        events = []
        for arm in ("left", "right"):
            tool, g, prev = tools_m[arm], grippers[arm], self._gripper_prev[arm]
            held = self.holding[arm]
            if held is None and g < CLOSE_BELOW <= prev:
                other = self.holding["left" if arm == "right" else "right"]
                if other != "object" and not self.in_box and np.linalg.norm(tool - self.object_m) < GRASP_RADIUS_M:
                    self.holding[arm], self.grasped_once = "object", True
                    events.append("grasped")
                elif other != "box" and np.linalg.norm(tool - self.layout.box_grasp_m(self.box_xy_m)) < GRASP_RADIUS_M:
                    self.holding[arm] = "box"
            elif held is not None and g > OPEN_ABOVE >= prev:
                self.holding[arm] = None
                if held == "object":
                    self.in_box = self.inside_box(tool[:2])
                    self.object_m = np.array([tool[0], tool[1], self.layout.top_z_m + OBJECT_HEIGHT_M / 2])
                    if self.in_box:
                        events.append("in_box")
                else:
                    side = self.box_in_zone()
                    if side and self.in_box and self.delivered_side is None:
                        self.delivered_side = side
                        events.append("delivered")
                    elif self.box_at_start() and self.delivered_side is not None and not self.retrieved:
                        self.retrieved = True
                        events.append("retrieved")
            held = self.holding[arm]
            if held == "object":
                self.object_m = tool.copy()
            elif held == "box":
                grasp = self.layout.box_grasp_m(self.box_xy_m)
                self.box_xy_m = self.box_xy_m + (tool[:2] - grasp[:2])
            self._gripper_prev[arm] = g
        if self.in_box:
            self.object_m = np.array([self.box_xy_m[0], self.box_xy_m[1], self.layout.top_z_m + OBJECT_HEIGHT_M / 2])
        return events

    def oracle(self) -> TableOracle:
        """What the simulator knows of the table now (privileged: only the scripted expert reads it)."""
        return TableOracle(
            self.object_m.copy(), self.box_xy_m.copy(), self.in_box, self.holding["left"], self.holding["right"]
        )

    def as_vector(self) -> np.ndarray:
        """The oracle as observation["task"] (`TableOracle.to_vector`)."""
        return self.oracle().to_vector()


HOLDS = (None, "object", "box")  # what a gripper holds, coded 0, 1, 2 in the task vector


@dataclass(frozen=True)
class TableOracle:
    """The privileged table state of the simulated task — the one way simulator knowledge reaches a
    policy. It travels as observation["task"], float [8]: [object xyz, box xy, object in box,
    left holds, right holds] (`HOLDS` codes); a learned or remote policy never receives it."""

    object_m: np.ndarray  # [3] world frame
    box_xy_m: np.ndarray  # [2]
    in_box: bool
    left_holds: str | None
    right_holds: str | None

    def holds(self, arm: str) -> str | None:
        return self.left_holds if arm == "left" else self.right_holds

    def to_vector(self) -> np.ndarray:
        return np.array(
            [
                *self.object_m,
                *self.box_xy_m,
                float(self.in_box),
                HOLDS.index(self.left_holds),
                HOLDS.index(self.right_holds),
            ],
            np.float32,
        )

    @classmethod
    def from_vector(cls, v: np.ndarray) -> TableOracle:
        v = np.asarray(v, np.float64)
        if v.shape != (8,) or v[6] not in (0, 1, 2) or v[7] not in (0, 1, 2):
            raise ValueError(f"a table-oracle vector is [8] with holds codes 0, 1, 2 at 6 and 7, got {v.tolist()}")
        return cls(v[:3].copy(), v[3:5].copy(), bool(v[5]), HOLDS[int(v[6])], HOLDS[int(v[7])])
