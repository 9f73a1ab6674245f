"""Stage 2: the QUARD-like task suite, scripted experts, datasets and closed-loop evaluation.

from tasks import make_task, TASKS
task = make_task("go_to", split="seen", seed=0)
obs = task.reset()
"""

from __future__ import annotations

import locomotion  # noqa: F401  (first: sets MUJOCO_GL before mujoco is imported)
from tasks.base import PROPRIO_DIM, StepInfo, Task
from tasks.crawl import Crawl
from tasks.distinguish import Distinguish
from tasks.go_avoid import GoAvoid
from tasks.go_through import GoThrough
from tasks.go_to import GoTo
from tasks.unload import Unload
from tasks.vocab import SPLITS

TASKS: dict[str, type[Task]] = {cls.name: cls for cls in (Distinguish, GoTo, GoAvoid, GoThrough, Crawl, Unload)}


def make_task(name: str, split: str = "seen", seed: int = 0, **kwargs) -> Task:
    """Build a task by name; unknown names or splits are a clear error."""
    if name not in TASKS:
        raise ValueError(f"unknown task {name!r}; choose from {sorted(TASKS)}")
    if split not in SPLITS:
        raise ValueError(f"unknown split {split!r}; choose from {SPLITS}")
    return TASKS[name](split=split, seed=seed, **kwargs)


__all__ = ["TASKS", "SPLITS", "PROPRIO_DIM", "StepInfo", "Task", "make_task"]
