"""crawl: pass under a bar of varying height by lowering the body; touching the bar fails.

The bar (coloured from the split's palette) has its underside 0.29-0.34 m above the
ground: below the standing robot's top (about 0.36 m) and above its top when walking at
0.20 m body height. Success: 1.0 m past
the bar (the paper's 1.0 m radius around the goal point beyond it).
"""

from __future__ import annotations

import numpy as np

from tasks.base import Task
from tasks.scene import add_box, geom_ids
from tasks.vocab import COLORS, colors_for

BAR_THICKNESS = 0.04


class Crawl(Task):
    name = "crawl"
    time_limit_s = 20.0

    def _generate(self, rng):
        self.layout["bar_x"] = float(rng.uniform(2.0, 3.0))
        self.layout["bar_y"] = float(rng.uniform(-0.3, 0.3))
        self.layout["bar_height"] = float(rng.uniform(0.29, 0.34))  # underside
        self.layout["goal_xy"] = (self.layout["bar_x"] + 1.5, self.layout["bar_y"])
        self.layout["bar_color"] = str(rng.choice(colors_for(self.split)))
        return {}

    def _add_objects(self, spec):
        x, y, h = self.layout["bar_x"], self.layout["bar_y"], self.layout["bar_height"]
        body = spec.worldbody.add_body(name="bar", pos=[x, y, 0])
        add_box(
            body,
            "bar_beam",
            (0, 0, h + BAR_THICKNESS / 2),
            (BAR_THICKNESS / 2, 1.2, BAR_THICKNESS / 2),
            COLORS[self.layout["bar_color"]],
        )
        for side in (-1, 1):
            add_box(
                body,
                f"bar_post{side + 1}",
                (0, side * 1.2, (h + BAR_THICKNESS) / 2),
                (0.03, 0.03, (h + BAR_THICKNESS) / 2),
                (0.3, 0.3, 0.3, 1),
            )

    def _after_build(self):
        self.bar_geoms = geom_ids(self.world.model, "bar_")

    def referent_xy(self) -> np.ndarray:
        return np.array([self.layout["bar_x"], self.layout["bar_y"]])

    def _evaluate(self):
        from tasks.scene import touching

        if touching(self.world.data, self.robot_geoms, self.bar_geoms):
            return False, "touched_bar"
        xy, _ = self.robot_xy_yaw()
        return bool(xy[0] > self.layout["bar_x"] + 1.0), None

    def _task_privileged(self):
        return {
            "target_xy": np.array(self.layout["goal_xy"]),
            "bar_x": self.layout["bar_x"],
            "bar_height": self.layout["bar_height"],
            "obstacles": [],
        }
