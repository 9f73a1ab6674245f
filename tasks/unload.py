"""unload: carry a ball on the back to the named tray and tip it in by pitching nose down.

The robot wears a carrier (a plate with side and back walls, open at the front, extending
past the head, tilted 8 degrees front-up so the ball rests at the back while walking) as
part of this task's scene. Success: the ball rests within 0.10 m of the tray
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
CARRIER_Z = 0.11  # plate centre above the trunk origin (clear of the trunk's fall-detection volume)
CARRIER_FRONT = 0.33  # plate front edge, ahead of the trunk origin
CARRIER_TILT = 0.14  # rad, front up: pitching 0.4 rad nose-down makes an open 15-degree slope
TRAY_RADIUS = 0.11  # inner radius of the round tray: a ball resting inside is within 0.08 m of the centre
RIM_HEIGHT = 0.07
SUCCESS_RADIUS = 0.10
RESTING_SPEED = 0.08  # m/s: below this the ball counts as resting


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
        tilt = (0.0, -CARRIER_TILT, 0.0)  # front edge up: the ball rests against the back wall
        add_box(trunk, "carrier_plate", (cx, 0, CARRIER_Z), (half_len, 0.06, 0.004), grey, euler=tilt, **robot)
        add_box(trunk, "carrier_back", (back, 0, CARRIER_Z + 0.02), (0.004, 0.06, 0.03), grey, **robot)
        for side in (-1, 1):
            add_box(
                trunk,
                f"carrier_side{side + 1}",
                (cx, side * 0.062, CARRIER_Z + 0.02),
                (half_len, 0.004, 0.02),
                grey,
                euler=tilt,
                **robot,
            )
        back_surface = CARRIER_Z + 0.004 + (back + 0.04 - cx) * np.tan(CARRIER_TILT)
        z0 = LC.NOMINAL_HEIGHT + 0.02 + back_surface + BALL_RADIUS + 0.003
        ball = spec.worldbody.add_body(name="ball", pos=[back + 0.04, 0, z0])
        ball.add_freejoint(name="ball_free")
        # condim 6: rolling friction, so the ball comes to rest in the tray instead of circling its rim
        ball.add_geom(
            name="ball",
            type=GEOM.mjGEOM_SPHERE,
            size=[BALL_RADIUS, 0, 0],
            rgba=[0.95, 0.95, 0.95, 1],
            mass=0.05,
            **{**OBJ, "condim": 6},
            friction=[1.0, 0.002, 0.002],
        )
        for t in self.layout["trays"]:
            rgba = COLORS[t["color"]]
            body = spec.worldbody.add_body(name=t["name"], pos=[t["pos"][0], t["pos"][1], 0])
            body.add_geom(
                name=f"{t['name']}_floor",
                type=GEOM.mjGEOM_CYLINDER,
                size=[TRAY_RADIUS + 0.02, 0.005, 0],
                pos=[0, 0, 0.005],
                rgba=rgba,
                **OBJ,
            )
            n = 16
            seg = 2 * np.pi * (TRAY_RADIUS + 0.01) / n
            for k in range(n):  # a ring of short wall segments
                a = 2 * np.pi * k / n
                add_box(
                    body,
                    f"{t['name']}_rim{k}",
                    ((TRAY_RADIUS + 0.01) * np.cos(a), (TRAY_RADIUS + 0.01) * np.sin(a), RIM_HEIGHT / 2),
                    (0.01, seg / 2 + 0.004, RIM_HEIGHT / 2),
                    rgba,
                    euler=(0, 0, a),
                )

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

    def referent_xy(self) -> np.ndarray:
        return self.tray_xy()

    def _evaluate(self):
        pos, vel = self.ball_state()
        if pos[2] < 0.06:  # ball down at tray-floor level
            if np.linalg.norm(pos[:2] - self.tray_xy()) < SUCCESS_RADIUS:
                if np.linalg.norm(vel) < RESTING_SPEED:
                    return True, None
                return False, None
            if all(
                np.linalg.norm(pos[:2] - self.tray_xy(i)) > TRAY_RADIUS + 0.03 for i in range(len(self.layout["trays"]))
            ):
                return False, "ball_dropped"
            if np.linalg.norm(vel) < RESTING_SPEED:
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
