"""unload: carry a ball on the back to the named tray and tip it in by pitching nose down.

The robot wears a carrier (a plate with low walls, open at the front, extending past the
head) as part of this task's scene. Success: the ball rests within 0.10 m of the tray
centre. The ball on the floor elsewhere fails ("ball_dropped").
"""

from __future__ import annotations

import numpy as np

from locomotion import constants as LC
from locomotion.robot import ROBOT_CONAFFINITY, ROBOT_CONTYPE
from tasks.base import Task
from tasks.scene import GEOM, OBJ, add_box
from tasks.vocab import COLORS, colors_for

BALL_RADIUS = 0.03
CARRIER_Z = 0.085  # plate centre above the trunk origin
CARRIER_FRONT = 0.33  # plate front edge, ahead of the trunk origin
TRAY_INNER_HALF = 0.11
SUCCESS_RADIUS = 0.10


class Unload(Task):
    name = "unload"
    time_limit_s = 15.0
    slot_name = "tray"

    def _generate(self, rng):
        colors = rng.choice(colors_for(self.split), size=2, replace=False)
        x = float(rng.uniform(2.0, 3.5))
        offset = float(rng.uniform(0.7, 1.0))
        ys = rng.permutation([-offset, offset])
        self.layout["trays"] = [
            {"name": f"tray{i}", "color": str(c), "pos": (x, float(y))}
            for i, (c, y) in enumerate(zip(colors, ys, strict=True))
        ]
        self.layout["target"] = int(rng.integers(2))
        return {"tray": f"{self.layout['trays'][self.layout['target']]['color']} tray"}

    def _add_objects(self, spec):
        trunk = spec.body("trunk")
        robot = dict(contype=ROBOT_CONTYPE, conaffinity=ROBOT_CONAFFINITY, condim=3, mass=0)
        back = -0.12
        half_len = (CARRIER_FRONT - back) / 2
        cx = back + half_len
        grey = [0.6, 0.6, 0.65, 1]
        trunk.add_geom(
            name="carrier_plate",
            type=GEOM.mjGEOM_BOX,
            pos=[cx, 0, CARRIER_Z],
            size=[half_len, 0.06, 0.004],
            rgba=grey,
            **robot,
        )
        trunk.add_geom(
            name="carrier_back",
            type=GEOM.mjGEOM_BOX,
            pos=[back, 0, CARRIER_Z + 0.02],
            size=[0.004, 0.06, 0.02],
            rgba=grey,
            **robot,
        )
        for side in (-1, 1):
            trunk.add_geom(
                name=f"carrier_side{side + 1}",
                type=GEOM.mjGEOM_BOX,
                pos=[cx, side * 0.062, CARRIER_Z + 0.02],
                size=[half_len, 0.004, 0.02],
                rgba=grey,
                **robot,
            )
        trunk.add_geom(
            name="carrier_lip",
            type=GEOM.mjGEOM_BOX,
            pos=[CARRIER_FRONT, 0, CARRIER_Z + 0.008],
            size=[0.004, 0.06, 0.008],
            rgba=grey,
            **robot,
        )
        z0 = LC.NOMINAL_HEIGHT + 0.02 + CARRIER_Z + 0.004 + BALL_RADIUS + 0.002
        ball = spec.worldbody.add_body(name="ball", pos=[-0.04, 0, z0])
        ball.add_freejoint(name="ball_free")
        ball.add_geom(
            name="ball", type=GEOM.mjGEOM_SPHERE, size=[BALL_RADIUS, 0, 0], rgba=[0.95, 0.95, 0.95, 1], mass=0.05, **OBJ
        )
        for t in self.layout["trays"]:
            rgba = COLORS[t["color"]]
            body = spec.worldbody.add_body(name=t["name"], pos=[t["pos"][0], t["pos"][1], 0])
            add_box(
                body, f"{t['name']}_floor", (0, 0, 0.005), (TRAY_INNER_HALF + 0.02, TRAY_INNER_HALF + 0.02, 0.005), rgba
            )
            w = TRAY_INNER_HALF + 0.01
            for k, (px, py, sx, sy) in enumerate(
                [(w, 0, 0.01, w + 0.01), (-w, 0, 0.01, w + 0.01), (0, w, w + 0.01, 0.01), (0, -w, w + 0.01, 0.01)]
            ):
                add_box(body, f"{t['name']}_rim{k}", (px, py, 0.03), (sx, sy, 0.02), rgba)

    def _after_build(self):
        m = self.world.model
        self.ball_body = m.body("ball").id
        self._ball_qpos = m.jnt_qposadr[m.joint("ball_free").id]
        self._ball_dof = m.jnt_dofadr[m.joint("ball_free").id]

    def ball_state(self) -> tuple[np.ndarray, np.ndarray]:
        d = self.world.data
        return d.xpos[self.ball_body].copy(), d.qvel[self._ball_dof : self._ball_dof + 3].copy()

    def tray_xy(self, i: int | None = None) -> np.ndarray:
        return np.array(self.layout["trays"][self.layout["target"] if i is None else i]["pos"])

    def _evaluate(self):
        pos, vel = self.ball_state()
        if pos[2] < 0.06:  # ball down at tray-floor level
            if np.linalg.norm(pos[:2] - self.tray_xy()) < SUCCESS_RADIUS:
                if np.linalg.norm(vel) < 0.05:
                    return True, None
                return False, None
            if all(
                np.linalg.norm(pos[:2] - self.tray_xy(i)) > TRAY_INNER_HALF + 0.03
                for i in range(len(self.layout["trays"]))
            ):
                return False, "ball_dropped"
            if np.linalg.norm(vel) < 0.05:
                return False, "wrong_tray" if np.linalg.norm(pos[:2] - self.tray_xy()) > 0.3 else None
        return False, None

    def _task_privileged(self):
        pos, vel = self.ball_state()
        others = [self.tray_xy(i) for i in range(len(self.layout["trays"])) if i != self.layout["target"]]
        return {
            "target_xy": self.tray_xy(),
            "ball_pos": pos,
            "ball_vel": vel,
            "obstacles": others,
            "carrier_front": CARRIER_FRONT,
        }
