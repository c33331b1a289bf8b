"""The CLI's progress bars: on a terminal rich's bars; into a file, also a plain line a minute."""

import io

from rich.console import Console

from mmhri.commands._common import LoggedProgress


def run(console: Console) -> list[str]:
    clock = [0.0]
    with LoggedProgress(console=console, get_time=lambda: clock[0], every_s=60.0, transient=True) as bar:
        task = bar.add_task("training", total=800)
        for _ in range(800):  # 0.2 s a step: 160 s in all
            clock[0] += 0.2
            bar.advance(task)
    return [line for line in console.file.getvalue().splitlines() if line.strip()]  # pyright: ignore


def test_a_log_file_gets_a_line_a_minute():
    lines = run(Console(file=io.StringIO(), width=40))  # one line each, however narrow the log's console
    assert len(lines) == 2, lines  # at 60 s and at 120 s of the task
    # (rich's estimate of what is left rounds up: 100 or 101 s)
    assert lines[0].startswith("training: 300/800 (38 %), 0:01:00 elapsed, 0:01:4"), lines
    assert lines[1].startswith("training: 600/800 (75 %), 0:02:00 elapsed, 0:00:4"), lines


def test_a_terminal_gets_the_bars_alone():
    lines = run(Console(file=io.StringIO(), width=100, force_terminal=True))
    assert not any("elapsed" in line for line in lines), lines
