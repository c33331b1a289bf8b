"""Spoken prompts for guided recording, where the machine has a text-to-speech command.

The person being recorded stands metres from the screen, facing the radar: a prompt they hear
is one they follow on time. This uses the speech command the system already has — speech-
dispatcher's `spd-say`, `espeak-ng` / `espeak` (Linux), `say` (macOS) — started without waiting,
so a slow voice never delays a radar frame; a prompt that starts while the previous one is still
being spoken cuts it off. No command: `Speaker.available` is False and `say` does nothing.
"""

from __future__ import annotations

import shutil
import subprocess

COMMANDS = ("spd-say", "espeak-ng", "espeak", "say")  # in order of preference


class Speaker:
    def __init__(self, command: str | None = None):
        """`command`: one of COMMANDS (or a path to one); None: the first of them on PATH."""
        found = [shutil.which(c) for c in ((command,) if command else COMMANDS)]
        self.command = next((c for c in found if c), None)
        self._proc: subprocess.Popen | None = None

    @property
    def available(self) -> bool:
        return self.command is not None

    def say(self, text: str) -> None:
        if self.command is None:
            return
        self.stop()
        try:
            self._proc = subprocess.Popen(
                [self.command, text], stdin=subprocess.DEVNULL, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL
            )
        except OSError:
            self.command = None  # it went away or cannot run: prompts stay on screen only

    def stop(self) -> None:
        if self._proc is not None and self._proc.poll() is None:
            self._proc.terminate()
        self._proc = None

    def close(self) -> None:
        """Let the last prompt finish (at most 5 s), then stop it."""
        if self._proc is not None:
            try:
                self._proc.wait(5)
            except subprocess.TimeoutExpired:
                self.stop()
