"""Batched numpy kinematics, gait clock and observations shared by training and deployment.

Everything here works on arrays with a leading batch dimension, so the training
`WalkerVecEnv` (hundreds of envs) and the single-robot `WalkerWorld` compute exactly the
same observation from the same state.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from locomotion import commands as cmds
from locomotion import constants as C
from locomotion.robot import SensorLayout

QPOS_JOINTS = slice(7, 19)
QVEL_JOINTS = slice(6, 18)
OBS_LIN_VEL_SCALE = 2.0
OBS_ANG_VEL_SCALE = 0.25
OBS_JOINT_VEL_SCALE = 0.05
FOOT_NOMINAL_X = np.array([0.172, 0.172, -0.204, -0.204])
STANCE_LENGTH = 0.376
ACTOR_OBS_DIM = 3 + 3 + 3 + (cmds.COMMAND_DIM - 1) + 12 + 12 + 12 + 8


def quat_to_rotmat(q: np.ndarray) -> np.ndarray:
    """(n, 4) wxyz unit quaternions -> (n, 3, 3) rotation matrices (body to world)."""
    w, x, y, z = q[:, 0], q[:, 1], q[:, 2], q[:, 3]
    return np.stack(
        [
            np.stack([1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)], -1),
            np.stack([2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)], -1),
            np.stack([2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)], -1),
        ],
        axis=1,
    )


def erf(x: np.ndarray) -> np.ndarray:
    """Abramowitz-Stegun 7.1.26 (|error| < 1.5e-7); avoids a SciPy dependency."""
    sign = np.sign(x)
    x = np.abs(x)
    t = 1.0 / (1.0 + 0.3275911 * x)
    poly = t * (0.254829592 + t * (-0.284496736 + t * (1.421413741 + t * (-1.453152027 + t * 1.061405429))))
    return sign * (1.0 - poly * np.exp(-x * x))


def foot_phases(gait_index: np.ndarray, command: np.ndarray) -> np.ndarray:
    """Per-foot phase in [0, 1) from the WTW clock; legs in `C.LEGS` order (FR, FL, RR, RL)."""
    phase = command[:, cmds.IDX["theta1"]]
    offset = command[:, cmds.IDX["theta2"]]
    bound = command[:, cmds.IDX["theta3"]]
    g = gait_index
    fr = g + offset
    fl = g + phase + offset + bound
    rr = g + phase
    rl = g + bound
    return np.stack([fr, fl, rr, rl], axis=1) % 1.0


def desired_contact(phases: np.ndarray, kappa: float = 0.07) -> np.ndarray:
    """Smoothed stance indicator: 1 in the first half of each foot's cycle, 0 in swing (WTW)."""

    def cdf(x: np.ndarray) -> np.ndarray:
        return 0.5 * (1.0 + erf(x / (kappa * np.sqrt(2.0))))

    return cdf(phases) * (1 - cdf(phases - 0.5)) + cdf(phases - 1) * (1 - cdf(phases - 1.5))


def swing_height_profile(phases: np.ndarray) -> np.ndarray:
    """Triangle 0 -> 1 -> 0 over the swing half of the cycle (0 in stance)."""
    x = np.clip(phases * 2.0 - 1.0, 0.0, 1.0)
    return 1.0 - np.abs(1.0 - x * 2.0)


@dataclass
class Kinematics:
    """Robot quantities derived from (qpos, qvel, sensordata), batched."""

    base_pos: np.ndarray  # (n, 3) world
    rot: np.ndarray  # (n, 3, 3) body -> world
    lin_vel_yaw: np.ndarray  # (n, 3) linear velocity in the heading (yaw-only) frame
    ang_vel_body: np.ndarray  # (n, 3)
    yaw_rate: np.ndarray  # (n,) world z angular rate
    gravity_body: np.ndarray  # (n, 3) projected gravity
    roll: np.ndarray
    pitch: np.ndarray  # positive nose down
    yaw: np.ndarray
    joint_pos: np.ndarray  # (n, 12)
    joint_vel: np.ndarray  # (n, 12)
    foot_force: np.ndarray  # (n, 4) normal force [N]
    foot_pos: np.ndarray  # (n, 4, 3) world
    foot_vel: np.ndarray  # (n, 4, 3) world
    foot_pos_yaw: np.ndarray  # (n, 4, 3) relative to trunk, heading frame
    torque: np.ndarray  # (n, 12)
    trunk_touch: np.ndarray  # (n,)
    leg_touch: np.ndarray  # (n, 8)


def compute_kinematics(qpos: np.ndarray, qvel: np.ndarray, sensordata: np.ndarray) -> Kinematics:
    quat = qpos[:, 3:7] / np.linalg.norm(qpos[:, 3:7], axis=1, keepdims=True)
    rot = quat_to_rotmat(quat)
    yaw = np.arctan2(rot[:, 1, 0], rot[:, 0, 0])
    cy, sy = np.cos(yaw), np.sin(yaw)
    v = qvel[:, 0:3]
    lin_vel_yaw = np.stack([cy * v[:, 0] + sy * v[:, 1], -sy * v[:, 0] + cy * v[:, 1], v[:, 2]], axis=1)
    ang_body = qvel[:, 3:6]
    ang_world = np.einsum("nij,nj->ni", rot, ang_body)
    gravity_body = -rot[:, 2, :]  # world -z expressed in body frame (row 2 of R = world z in body)
    roll = np.arctan2(rot[:, 2, 1], rot[:, 2, 2])
    pitch = np.arcsin(np.clip(-rot[:, 2, 0], -1.0, 1.0))
    n = qpos.shape[0]
    foot_pos = sensordata[:, SensorLayout.foot_pos].reshape(n, 4, 3)
    rel = foot_pos - qpos[:, None, 0:3]
    foot_pos_yaw = np.stack(
        [
            cy[:, None] * rel[..., 0] + sy[:, None] * rel[..., 1],
            -sy[:, None] * rel[..., 0] + cy[:, None] * rel[..., 1],
            rel[..., 2],
        ],
        axis=-1,
    )
    return Kinematics(
        base_pos=qpos[:, 0:3],
        rot=rot,
        lin_vel_yaw=lin_vel_yaw,
        ang_vel_body=ang_body,
        yaw_rate=ang_world[:, 2],
        gravity_body=gravity_body,
        roll=roll,
        pitch=pitch,
        yaw=yaw,
        joint_pos=qpos[:, QPOS_JOINTS],
        joint_vel=qvel[:, QVEL_JOINTS],
        foot_force=sensordata[:, SensorLayout.foot_touch],
        foot_pos=foot_pos,
        foot_vel=sensordata[:, SensorLayout.foot_vel].reshape(n, 4, 3),
        foot_pos_yaw=foot_pos_yaw,
        torque=sensordata[:, SensorLayout.torque],
        trunk_touch=sensordata[:, SensorLayout.trunk_touch][:, 0],
        leg_touch=sensordata[:, SensorLayout.leg_touch],
    )


def actor_observation(
    kin: Kinematics,
    command: np.ndarray,
    last_action: np.ndarray,
    phases: np.ndarray,
    rng: np.random.Generator | None = None,
    noise_scale: float = 0.0,
) -> np.ndarray:
    """Blind proprioceptive observation (ACTOR_OBS_DIM): no vision, no terrain, no privileged state.

    The base linear velocity stands for a state estimator's output (as in legged_gym);
    training adds noise to it like to every other proprioceptive signal.
    """
    parts = [
        (kin.lin_vel_yaw * OBS_LIN_VEL_SCALE, 0.1 * OBS_LIN_VEL_SCALE),
        (kin.ang_vel_body * OBS_ANG_VEL_SCALE, 0.2 * OBS_ANG_VEL_SCALE),
        (kin.gravity_body, 0.05),
        (cmds.normalize(command)[:, list(cmds.WALKER_DIMS)], 0.0),
        (kin.joint_pos - C.DEFAULT_JOINT_POS, 0.01),
        (kin.joint_vel * OBS_JOINT_VEL_SCALE, 1.5 * OBS_JOINT_VEL_SCALE),
        (last_action, 0.0),
        (np.sin(2 * np.pi * phases), 0.0),
        (np.cos(2 * np.pi * phases), 0.0),
    ]
    out = []
    for value, noise in parts:
        if rng is not None and noise_scale > 0 and noise > 0:
            value = value + rng.uniform(-1, 1, value.shape) * noise * noise_scale
        out.append(value)
    return np.concatenate(out, axis=1).astype(np.float32)
