"""Human-aware text reasoning: a task ("Bring me water") + the HumanState stream -> RobotInstruction."""

from __future__ import annotations

from dataclasses import dataclass, field

from mmhri.perception.state import HumanState
from mmhri.reasoning.instruction import TEMPLATES, RobotInstruction, build_instruction, receiving_side
from mmhri.reasoning.stage import StageTracker
from mmhri.reasoning.vocabulary import OBJECTS, find_object


@dataclass
class HumanAwareReasoner:
    """Per robot: the current task, the stage tracker and the locked receiving side."""

    tracker: StageTracker = field(default_factory=StageTracker)
    templates: dict = field(default_factory=lambda: dict(TEMPLATES))
    objects: dict = field(default_factory=lambda: dict(OBJECTS))
    object: str | None = None
    side: str = "right"
    _task: str = ""
    _last_state: HumanState | None = None

    @property
    def task(self) -> str:
        return self._task

    def set_task(self, text: str) -> str:
        """Parse the task text (raises `UnknownObject` with a clear message); a new task restarts."""
        if text != self._task or self.object is None:
            self.object = find_object(text, self.objects)
            self._task = text
            self.tracker.reset()
        return self.object

    def step(self, state: HumanState | None, now_s: float, robot_event: str | None = None) -> RobotInstruction:
        """One decision. `state` None: no new radar frame (the tracker pauses once they are stale);
        the instruction then describes the last state seen."""
        if robot_event:
            self.tracker.robot_event(robot_event)
        before = self.tracker.stage
        stage = self.tracker.update(state, now_s)
        if state is not None:
            self._last_state = state
        state = self._last_state
        if before == "idle" and self.tracker.stage == "deliver" and state is not None and state.valid:
            self.side = receiving_side(state)  # locked for the whole delivery
        if self.object is None:  # no task: nothing to deliver, whatever the person does
            self.tracker.stage = "idle"
            stage = self.tracker.current
        return build_instruction(
            self.object or "requested object",
            stage,
            self.side,
            state,
            self.tracker.cfg.safety_distance_m,
            self.tracker.pause_reason,
            self.templates,
        )
