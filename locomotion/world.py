"""`WalkerWorld`: one robot in a scene, driven at 50 Hz by the frozen walker.

This is the API later stages use: build a scene (optionally with task objects), reset
the robot to a pose, `step(command)` with a 12-d command, read `state()` and
`render(camera)`. The walker's observation is computed by the same code as in training
(`kinematics.actor_observation`).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import mujoco
import numpy as np

from locomotion import commands as cmds
from locomotion import constants as C
from locomotion import kinematics as K
from locomotion.policy import WalkerPolicy, load_walker
from locomotion.robot import SensorLayout, build_scene, compile_scene, default_qpos


@dataclass
class RobotState:
    """What the rest of the stack may read about the robot (privileged, world frame)."""

    time: float
    position: np.ndarray  # (3,) trunk position
    yaw: float
    roll: float
    pitch: float  # positive nose down
    height: float  # trunk height above the (flat) ground
    lin_vel: np.ndarray  # (3,) in the heading frame: forward, left, up
    yaw_rate: float
    foot_contact: np.ndarray  # (4,) bool, legs FR, FL, RR, RL
    foot_position: np.ndarray  # (4, 3) world
    joint_pos: np.ndarray  # (12,)
    fallen: bool
    body_contact: bool  # trunk or legs (not feet) touching something
    tipped: bool = False  # tipped over or collapsed (a fall whatever the trunk touches)


class WalkerWorld:
    """Single-robot simulation with the walker in the loop (numpy in, numpy out)."""

    def __init__(
        self,
        add_objects: Callable[[mujoco.MjSpec], None] | None = None,
        walker: WalkerPolicy | str | None = None,
        kp: float | None = None,
        kd: float | None = None,
    ) -> None:
        self.policy = walker if isinstance(walker, WalkerPolicy) else load_walker(walker)
        env_cfg = getattr(self.policy, "env_cfg", {}).get("env", {})
        self.action_scale = float(env_cfg.get("action_scale", 0.25))
        self.action_clip = float(env_cfg.get("action_clip", 8.0))
        kp = kp if kp is not None else float(env_cfg.get("kp", 35.0))
        kd = kd if kd is not None else float(env_cfg.get("kd", 0.8))
        self.spec = build_scene(add_objects, kp=kp, kd=kd)
        self.model = compile_scene(self.spec)
        self.data = mujoco.MjData(self.model)
        self.clipper = cmds.CommandClipper()
        self._renderers: dict[tuple[int, int], mujoco.Renderer] = {}
        nq_robot = 7 + C.NUM_JOINTS
        self._robot_qpos = slice(0, nq_robot)
        self._robot_qvel = slice(0, 6 + C.NUM_JOINTS)
        self.reset()

    # ------------------------------------------------------------------ control
    def reset(self, x: float = 0.0, y: float = 0.0, yaw: float = 0.0, gait_phase: float = 0.0) -> RobotState:
        """Put the robot standing at (x, y, yaw); task objects return to their initial poses."""
        mujoco.mj_resetData(self.model, self.data)
        qpos = default_qpos(self.model)
        qpos[0:2] = [x, y]
        qpos[3:7] = [np.cos(yaw / 2), 0, 0, np.sin(yaw / 2)]
        self.data.qpos[:] = qpos
        self.data.ctrl[:] = C.DEFAULT_JOINT_POS
        mujoco.mj_forward(self.model, self.data)
        self.gait_index = np.array([gait_phase % 1.0])
        self.command = cmds.COMMAND_NOMINAL.copy()
        self.last_action = np.zeros((1, C.NUM_JOINTS))
        self._touch = self.data.sensordata[SensorLayout.foot_touch].copy()
        self._kin = self._kinematics()
        return self.state()

    def step(self, command: np.ndarray) -> RobotState:
        """Advance one 50 Hz control step with `command` (12-d, clipped into range and counted)."""
        self.command = self.clipper(np.asarray(command, dtype=np.float64).reshape(cmds.COMMAND_DIM))
        cmd = self.command[None, :]
        phases = K.foot_phases(self.gait_index, cmd)
        obs = K.actor_observation(self._kin, cmd, self.last_action, phases)
        action = np.clip(self.policy.act(obs), -self.action_clip, self.action_clip)
        self.data.ctrl[:] = C.DEFAULT_JOINT_POS + self.action_scale * action[0]
        touch = np.zeros(4)
        for _ in range(C.DECIMATION):
            mujoco.mj_step(self.model, self.data)
            touch += self.data.sensordata[SensorLayout.foot_touch]
        self._touch = touch / C.DECIMATION
        self.last_action = action
        self.gait_index = (self.gait_index + C.CONTROL_DT * self.command[cmds.IDX["step_frequency"]]) % 1.0
        self._kin = self._kinematics()
        return self.state()

    @property
    def time(self) -> float:
        return float(self.data.time)

    @property
    def physics_ok(self) -> bool:
        return bool(np.isfinite(self.data.qpos).all() and np.isfinite(self.data.qvel).all())

    # ------------------------------------------------------------------ reading
    def _kinematics(self) -> K.Kinematics:
        sensors = self.data.sensordata[None, :].copy()
        sensors[0, SensorLayout.foot_touch] = self._touch
        return K.compute_kinematics(
            self.data.qpos[None, self._robot_qpos], self.data.qvel[None, self._robot_qvel], sensors
        )

    def desired_contact(self) -> np.ndarray:
        """The gait clock's desired stance (4,) for the current command."""
        return K.desired_contact(K.foot_phases(self.gait_index, self.command[None, :]))[0]

    def state(self) -> RobotState:
        k = self._kin
        from locomotion.env import fallen, tipped  # local import: env pulls in rsl-rl

        return RobotState(
            time=self.time,
            position=k.base_pos[0].copy(),
            yaw=float(k.yaw[0]),
            roll=float(k.roll[0]),
            pitch=float(k.pitch[0]),
            height=float(k.base_pos[0, 2]),
            lin_vel=k.lin_vel_yaw[0].copy(),
            yaw_rate=float(k.yaw_rate[0]),
            foot_contact=k.foot_force[0] > 1.0,
            foot_position=k.foot_pos[0].copy(),
            joint_pos=k.joint_pos[0].copy(),
            fallen=bool(fallen(k)[0]) or not self.physics_ok,
            body_contact=bool(k.trunk_touch[0] > 1.0 or (k.leg_touch[0] > 1.0).any()),
            tipped=bool(tipped(k)[0]) or not self.physics_ok,
        )

    def render(self, camera: str = C.HEAD_CAMERA, width: int = 64, height: int = 64) -> np.ndarray:
        """RGB image (height, width, 3) uint8 from a named camera, rendered offscreen."""
        key = (width, height)
        if key not in self._renderers:
            try:
                self._renderers[key] = mujoco.Renderer(self.model, height=height, width=width)
            except Exception as exc:  # noqa: BLE001 - GL errors come in several types
                import os

                raise RuntimeError(
                    f"offscreen rendering failed with MUJOCO_GL={os.environ.get('MUJOCO_GL')!r}: {exc}. "
                    "Install EGL (apt install libegl1) or OSMesa (apt install libosmesa6) and set "
                    "MUJOCO_GL=egl or MUJOCO_GL=osmesa before starting Python."
                ) from exc
        renderer = self._renderers[key]
        renderer.update_scene(self.data, camera=camera)
        return renderer.render().copy()

    def close(self) -> None:
        for r in self._renderers.values():
            r.close()
        self._renderers.clear()
