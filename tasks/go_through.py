"""go_through: pass through the named gate (rectangle or triangle, coloured) without touching it."""

from __future__ import annotations

import numpy as np

from tasks.base import Task
from tasks.scene import add_box, geom_ids, touching
from tasks.vocab import COLORS, GATE_SHAPES, colors_for

OPENING_HALF = 0.4  # rectangle: half the clear width between the posts
TRI_BASE_HALF, TRI_APEX = 0.62, 1.1
PASS_HALF = 0.3  # the robot must cross the gate plane within this of the gate centre


class GoThrough(Task):
    name = "go_through"
    time_limit_s = 15.0
    slot_name = "gate"

    def _generate(self, rng):
        colors = colors_for(self.split)
        combos = [(c, s) for c in colors for s in GATE_SHAPES]
        picks = rng.choice(len(combos), size=2, replace=False)
        x = float(rng.uniform(2.5, 3.5))
        offset = float(rng.uniform(0.9, 1.2))
        ys = rng.permutation([-offset, offset])
        self.layout["gates"] = [
            {
                "name": f"gate{i}",
                "color": combos[k][0],
                "shape": combos[k][1],
                "pos": (x + float(rng.uniform(-0.2, 0.2)), float(y)),
            }
            for i, (k, y) in enumerate(zip(picks, ys, strict=True))
        ]
        self.layout["target"] = int(rng.integers(2))
        t = self.layout["gates"][self.layout["target"]]
        noun = "rectangular gate" if t["shape"] == "rectangle" else "triangular gate"
        return {"gate": f"{t['color']} {noun}"}

    def _add_objects(self, spec):
        for g in self.layout["gates"]:
            rgba = COLORS[g["color"]]
            body = spec.worldbody.add_body(name=g["name"], pos=[g["pos"][0], g["pos"][1], 0])
            if g["shape"] == "rectangle":
                for side in (-1, 1):
                    add_box(
                        body,
                        f"{g['name']}_post{side + 1}",
                        (0, side * (OPENING_HALF + 0.04), 0.4),
                        (0.04, 0.04, 0.4),
                        rgba,
                    )
                add_box(body, f"{g['name']}_top", (0, 0, 0.84), (0.04, OPENING_HALF + 0.08, 0.04), rgba)
            else:
                length = np.hypot(TRI_BASE_HALF, TRI_APEX)
                angle = np.arctan2(TRI_BASE_HALF, TRI_APEX)
                for side in (-1, 1):
                    add_box(
                        body,
                        f"{g['name']}_leg{side + 1}",
                        (0, side * TRI_BASE_HALF / 2, TRI_APEX / 2),
                        (0.04, 0.04, length / 2),
                        rgba,
                        euler=(side * angle, 0, 0),
                    )

    def _after_build(self):
        self.gate_geoms = geom_ids(self.world.model, "gate")
        self._prev_x = 0.0

    def target(self) -> dict:
        return self.layout["gates"][self.layout["target"]]

    def referent_xy(self) -> np.ndarray:
        return np.array(self.target()["pos"], dtype=float)

    def _evaluate(self):
        if touching(self.world.data, self.robot_geoms, self.gate_geoms):
            return False, "collision"
        xy, _ = self.robot_xy_yaw()
        gx, gy = self.target()["pos"]
        crossed = self._prev_x < gx <= xy[0]
        self._prev_x = xy[0]
        if crossed and abs(xy[1] - gy) > PASS_HALF:
            return False, "missed_gate"
        if xy[0] > gx + 1.0 and abs(xy[1] - gy) < 1.0:
            return True, None
        return False, None

    def _task_privileged(self):
        gx, gy = self.target()["pos"]
        others = [np.array(g["pos"]) for i, g in enumerate(self.layout["gates"]) if i != self.layout["target"]]
        return {"gate_xy": np.array([gx, gy]), "target_xy": np.array([gx + 1.5, gy]), "obstacles": others}
