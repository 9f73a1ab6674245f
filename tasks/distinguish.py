"""distinguish: three letter boards; approach and face the one the instruction names.

Success (the paper's protocol): within 1.5 m of the named board with it within +-5 degrees
of the heading or |lateral offset| < 0.2 m. Coming within 1.0 m of another board fails.
"""

from __future__ import annotations

import numpy as np

from tasks.base import Task
from tasks.scene import add_box
from tasks.vocab import LETTER_STROKES, letters_for

BOARD_HALF = 0.28
BOARD_CENTER_Z = 0.42
APPROACH_RADIUS = 1.5


class Distinguish(Task):
    name = "distinguish"
    time_limit_s = 20.0

    def _generate(self, rng):
        letters = rng.choice(letters_for(self.split), size=3, replace=False)
        x = float(rng.uniform(3.0, 4.0))
        ys = rng.permutation([-1.3, 0.0, 1.3]) + rng.uniform(-0.15, 0.15, 3)
        self.layout["boards"] = [
            {"name": f"board{i}", "letter": str(letter), "pos": (x, float(y))}
            for i, (letter, y) in enumerate(zip(letters, ys, strict=True))
        ]
        self.layout["target"] = int(rng.integers(3))
        return {"letter": self.layout["boards"][self.layout["target"]]["letter"]}

    def _add_objects(self, spec):
        for b in self.layout["boards"]:
            body = spec.worldbody.add_body(name=b["name"], pos=[b["pos"][0], b["pos"][1], 0])
            add_box(
                body,
                f"{b['name']}_panel",
                (0, 0, BOARD_CENTER_Z),
                (0.02, BOARD_HALF, BOARD_HALF),
                (0.95, 0.95, 0.95, 1),
            )
            add_box(
                body,
                f"{b['name']}_post",
                (0.03, 0, (BOARD_CENTER_Z - BOARD_HALF) / 2),
                (0.015, 0.015, (BOARD_CENTER_Z - BOARD_HALF) / 2),
                (0.3, 0.3, 0.3, 1),
            )
            scale = 2 * BOARD_HALF * 0.8
            for k, (x0, y0, x1, y1) in enumerate(LETTER_STROKES[b["letter"]]):
                # letter drawn on the face towards -x (the robot); image left = +y
                cy = (0.5 - (x0 + x1) / 2) * scale
                cz = BOARD_CENTER_Z + ((y0 + y1) / 2 - 0.5) * scale
                add_box(
                    body,
                    f"{b['name']}_stroke{k}",
                    (-0.025, cy, cz),
                    (0.006, (x1 - x0) / 2 * scale, (y1 - y0) / 2 * scale),
                    (0.05, 0.05, 0.05, 1),
                )

    def target_xy(self) -> np.ndarray:
        return np.array(self.layout["boards"][self.layout["target"]]["pos"])

    def referent_xy(self) -> np.ndarray:
        return self.target_xy()

    def _evaluate(self):
        xy, yaw = self.robot_xy_yaw()
        for i, b in enumerate(self.layout["boards"]):
            if i != self.layout["target"] and np.linalg.norm(xy - np.array(b["pos"])) < 1.0:
                return False, "wrong_target"
        rel = self.target_xy() - xy
        dist = np.linalg.norm(rel)
        if dist > APPROACH_RADIUS:
            return False, None
        bearing = np.arctan2(rel[1], rel[0]) - yaw
        bearing = (bearing + np.pi) % (2 * np.pi) - np.pi
        lateral = -np.sin(yaw) * rel[0] + np.cos(yaw) * rel[1]
        return bool(abs(bearing) < np.deg2rad(5.0) or abs(lateral) < 0.2), None

    def _task_privileged(self):
        return {
            "target_xy": self.target_xy(),
            "stop_distance": 1.1,
            "obstacles": [
                np.array(b["pos"]) for i, b in enumerate(self.layout["boards"]) if i != self.layout["target"]
            ],
        }
