"""The stage-wise tasks. A new task is one new file declaring a `TASK` and a line here."""

from __future__ import annotations

from importlib import import_module

from .base import Task

_MODULES = {
    "go1-backflip": "go1_backflip",
    "go1-sideflip": "go1_sideflip",
    "go1-sideroll": "go1_sideroll",
    "go1-twohand": "go1_twohand",
    "h1-backflip": "h1_backflip",
    "h1-twohand": "h1_twohand",
}
TASK_NAMES = tuple(_MODULES)


def get_task(name: str) -> Task:
    """The declared task by name (see TASK_NAMES)."""
    if name not in _MODULES:
        raise ValueError(f"unknown task {name!r}; known: {', '.join(TASK_NAMES)}")
    return import_module(f"{__name__}.{_MODULES[name]}").TASK
