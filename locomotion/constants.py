"""Go1-class robot figures and fixed simulation constants.

Figures are Unitree Go1's public specifications, as published in Unitree's
`go1_description` URDF (unitree_ros, BSD-3) and the Go1 spec sheet: link masses,
trunk inertia, hip offsets, thigh/calf lengths, joint ranges, torque and velocity
limits. Geometry is simplified to primitives (box trunk, capsule legs, sphere feet).
"""

from __future__ import annotations

import numpy as np

LEGS = ("FR", "FL", "RR", "RL")
"""Leg order everywhere (joints, feet, contacts): front-right, front-left, rear-right, rear-left."""
JOINTS_PER_LEG = ("hip", "thigh", "calf")
JOINT_NAMES = tuple(f"{leg}_{j}_joint" for leg in LEGS for j in JOINTS_PER_LEG)
NUM_JOINTS = len(JOINT_NAMES)

# --- masses [kg] and inertias [kg m^2] (go1_description URDF) ---
TRUNK_MASS = 5.204
TRUNK_COM = (0.0223, 0.002, -0.0005)
TRUNK_INERTIA = (0.0168128557, 0.063009565, 0.0716547275)
TRUNK_SIZE = (0.3762, 0.0935, 0.114)  # full extents x, y, z [m]
HIP_MASS = 0.680
HIP_INERTIA = (0.000469246, 0.00080749, 0.000552929)
THIGH_MASS = 1.009
THIGH_COM = (-0.005607, 0.003877, -0.048199)
THIGH_INERTIA = (0.005529065, 0.005139339, 0.001367788)
CALF_MASS = 0.196
CALF_COM = (0.002781, 0.000063, -0.142518)
CALF_INERTIA = (0.002997972, 0.003014022, 0.000032426)
FOOT_MASS = 0.06

# --- kinematics [m] ---
HIP_OFFSET = (0.1881, 0.04675)  # |x|, |y| of the hip (abduction) joint from the trunk origin
THIGH_OFFSET_Y = 0.08  # lateral offset of the thigh joint from the hip joint
THIGH_LENGTH = 0.213
CALF_LENGTH = 0.213
FOOT_RADIUS = 0.02

# --- joint limits (rad), torque (N m) and velocity (rad/s) limits ---
JOINT_RANGE = {"hip": (-0.863, 0.863), "thigh": (-0.686, 4.501), "calf": (-2.818, -0.888)}
TORQUE_LIMIT = {"hip": 23.7, "thigh": 23.7, "calf": 35.55}
VELOCITY_LIMIT = {"hip": 30.1, "thigh": 30.1, "calf": 20.06}

# Nominal standing pose (hip, thigh, calf) per leg; trunk about 0.31 m above ground.
DEFAULT_JOINT_POS = np.array([0.0, 0.8, -1.5] * 4, dtype=np.float64)
# Abduction sign per leg: right legs are at -y, left legs at +y.
LEG_SIDE = np.array([-1.0, 1.0, -1.0, 1.0])
LEG_FRONT = np.array([1.0, 1.0, -1.0, -1.0])
NOMINAL_HEIGHT = 0.30

# --- simulation ---
SIM_DT = 0.005
DECIMATION = 4
CONTROL_DT = SIM_DT * DECIMATION  # 50 Hz
CONTROL_HZ = round(1.0 / CONTROL_DT)

HEAD_CAMERA = "head_camera"
TRACKING_CAMERA = "track"
