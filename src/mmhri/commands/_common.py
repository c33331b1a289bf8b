"""Shared pieces of the CLI: consoles, progress bars, option types."""

from __future__ import annotations

import datetime
from collections.abc import Collection
from enum import Enum
from typing import Annotated

import typer
from rich.console import Console
from rich.progress import (
    BarColumn,
    MofNCompleteColumn,
    Progress,
    TaskID,
    TextColumn,
    TimeElapsedColumn,
    TimeRemainingColumn,
)

from mmhri.errors import MmhriError

out = Console()
err = Console(stderr=True)

# The DCA1000 link, for every command that reads a live board (`live`, `record`)
HostIp = Annotated[str, typer.Option(help="this host's address on the DCA1000 link")]
FpgaIp = Annotated[str, typer.Option(help="the DCA1000's address")]
DataPort = Annotated[int, typer.Option(help="data port on this host")]
ConfigPort = Annotated[int, typer.Option(help="config port on this host")]
FpgaConfigPort = Annotated[int, typer.Option(help="config port on the board")]
NoSetup = Annotated[
    bool, typer.Option("--no-setup", help="do not send config commands (the board is already streaming)")
]


# The robot's policy, for every command that drives one (`serve`, `trials`, `demo`)
VideoCodec = Annotated[
    str,
    typer.Option(
        help="camera video codec of the LeRobot dataset: h264 (fast to write) | av1 (LeRobot's default, smaller)"
    ),
]
PolicySpec = Annotated[
    str,
    typer.Option(
        "--policy",
        help="scripted (the simulated expert: reads the table oracle) | learned (the shipped learned policy: "
        "cameras, joints, prompt) | learned:DIR | openpi://HOST:PORT",
    ),
]


class Board(str, Enum):
    IWR1843BOOST = "IWR1843BOOST"
    IWR1843AOP = "IWR1843AOP"


class IqOrder(str, Enum):
    iq = "iq"
    qi = "qi"


class PacketRecords(str, Enum):
    auto = "auto"
    yes = "yes"
    no = "no"


def one_of(option: str, value: str, choices: Collection[str]) -> str:
    """`value` when it is one of `choices`, else one clear line naming them."""
    if value not in choices:
        raise MmhriError(f"{option} must be one of {', '.join(choices)}, got {value!r}")
    return value


def scene_list(text: str, option: str = "--scenes") -> list[str]:
    """Comma-separated scene presets or files, each loaded once so a bad one is one error before any work."""
    from mmhri.sim.scene import load_scene

    names = [s.strip() for s in text.split(",") if s.strip()]
    if not names:
        raise MmhriError(f"{option}: give at least one scene")
    for name in names:
        load_scene(name)
    return names


def parse_range_window(text: str) -> tuple[float, float]:
    try:
        lo, hi = (float(x) for x in text.split(":"))
    except ValueError:
        raise MmhriError(f"--range-window must be MIN:MAX in metres, e.g. 0.5:5, got {text!r}") from None
    return lo, hi


class LoggedProgress(Progress):
    """A progress bar for a stderr that is no terminal (a log file, `nohup`, CI), where rich draws
    the bars once, when they stop: there it also writes one plain line per task every `every_s`
    seconds of the task's own (`task: 120/800 (15 %), 0:03:10 elapsed, 0:17:40 left`), so a long
    run's log says how far it is. On a terminal the bars as usual, nothing else."""

    def __init__(self, *columns, every_s: float = 60.0, **kwargs):
        super().__init__(*columns, **kwargs)
        self.every_s = every_s
        self._logged_at: dict[TaskID, float] = {}

    def advance(self, task_id: TaskID, advance: float = 1) -> None:
        super().advance(task_id, advance)
        self._log(task_id)

    def update(self, task_id: TaskID, **kwargs) -> None:
        super().update(task_id, **kwargs)
        self._log(task_id)

    def _log(self, task_id: TaskID) -> None:
        if self.console.is_terminal:
            return
        task = self._tasks[task_id]
        now = self.get_time()
        start = task.start_time if task.start_time is not None else now
        if now - self._logged_at.get(task_id, start) < self.every_s:
            return
        self._logged_at[task_id] = now
        done = (
            f"{task.completed:.0f}/{task.total:.0f} ({task.percentage:.0f} %)"
            if task.total
            else f"{task.completed:.0f}"
        )
        left = "" if task.time_remaining is None else f", {_clock(task.time_remaining)} left"
        self.console.print(
            f"{task.description}: {done}, {_clock(now - start)} elapsed{left}", highlight=False, soft_wrap=True
        )


def _clock(seconds: float) -> str:
    return str(datetime.timedelta(seconds=round(seconds)))


def progress(transient: bool = False) -> Progress:
    """A progress bar on stderr (frames or episodes done, elapsed, remaining); `transient`: erased when
    done. Written to a file instead of a terminal, it also logs a line a minute (`LoggedProgress`)."""
    return LoggedProgress(
        TextColumn("{task.description}"),
        BarColumn(),
        MofNCompleteColumn(),
        TimeElapsedColumn(),
        TimeRemainingColumn(),
        console=err,
        transient=transient,
    )
