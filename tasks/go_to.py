"""go_to: reach the named object (colour x shape) among distractors, within 1.0 m."""

from __future__ import annotations

import numpy as np

from tasks.base import Task
from tasks.scene import add_shape
from tasks.vocab import colors_for, shapes_for

SUCCESS_RADIUS = 1.0


def sample_objects(
    rng: np.random.Generator, split: str, n: int, x_range=(2.5, 5.0), y_range=(-2.5, 2.5), min_sep: float = 1.4
) -> list[dict]:
    """`n` distinct (colour, shape) objects at well-separated positions."""
    colors, shapes = colors_for(split), shapes_for(split)
    combos = [(c, s) for c in colors for s in shapes]
    picks = rng.choice(len(combos), size=n, replace=False)
    objects: list[dict] = []
    for k in picks:
        for _ in range(200):
            pos = (float(rng.uniform(*x_range)), float(rng.uniform(*y_range)))
            if all(np.hypot(pos[0] - o["pos"][0], pos[1] - o["pos"][1]) > min_sep for o in objects):
                break
        color, shape = combos[k]
        objects.append({"name": f"obj{len(objects)}", "color": color, "shape": shape, "pos": pos})
    return objects


class GoTo(Task):
    name = "go_to"
    time_limit_s = 20.0

    def _generate(self, rng):
        objects = sample_objects(rng, self.split, 3)
        self.layout["objects"] = objects
        self.layout["target"] = int(rng.integers(len(objects)))
        t = objects[self.layout["target"]]
        return {"object": f"{t['color']} {t['shape']}"}

    def _add_objects(self, spec):
        for o in self.layout["objects"]:
            add_shape(spec, o["name"], o["shape"], o["color"], o["pos"])

    def target_xy(self) -> np.ndarray:
        return np.array(self.layout["objects"][self.layout["target"]]["pos"])

    def referent_xy(self) -> np.ndarray:
        return self.target_xy()

    def _evaluate(self):
        xy, _ = self.robot_xy_yaw()
        return bool(np.linalg.norm(xy - self.target_xy()) < SUCCESS_RADIUS), None

    def _task_privileged(self):
        return {
            "target_xy": self.target_xy(),
            "obstacles": [
                np.array(o["pos"]) for i, o in enumerate(self.layout["objects"]) if i != self.layout["target"]
            ],
        }
