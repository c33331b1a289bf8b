"""The objects a user can ask for, with synonyms; one clear message for anything else."""

from __future__ import annotations

import re

from mmhri.errors import MmhriError

OBJECTS: dict[str, tuple[str, ...]] = {
    "water bottle": ("water bottle", "bottle of water", "water", "bottle", "drink"),
    "cup": ("cup", "mug", "glass"),
    "snack": ("snack", "biscuits", "cookies", "chips", "crackers"),
    "medicine": ("medicine", "pills", "tablets", "medication"),
    "phone": ("phone", "mobile", "smartphone"),
    "book": ("book", "novel"),
    "remote": ("remote control", "tv remote", "remote"),
}


class UnknownObject(MmhriError):
    pass


def find_object(task: str, objects: dict[str, tuple[str, ...]] = OBJECTS) -> str:
    """The object a task asks for ('Can I have the cup?' -> 'cup'); unknown or ambiguous -> `UnknownObject`."""
    text = task.lower()
    found: dict[str, int] = {}
    for name, synonyms in objects.items():
        for syn in synonyms:
            if re.search(rf"\b{re.escape(syn)}s?\b", text):
                found[name] = max(found.get(name, 0), len(syn))
    if not found:
        raise UnknownObject(f"I don't know which object {task!r} asks for; I can bring: {', '.join(objects)}")
    if len(found) > 1:
        raise UnknownObject(f"{task!r} names several objects ({', '.join(sorted(found))}); ask for one at a time")
    return next(iter(found))
