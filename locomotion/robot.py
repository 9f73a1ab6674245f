"""The Go1-class robot and its scenes, composed programmatically with MjSpec.

`build_scene()` returns an `MjSpec` holding the floor, lights and the robot; `tasks/`
adds its objects to the same spec (see `add_object_hook`) before compiling, so every
stage simulates the very same robot without copying XML.

Collision groups: the world (floor, task objects) uses contype 1 / conaffinity 3, the
robot contype 2 / conaffinity 1, so the robot touches the world but never itself
(no leg self-collision, as measured fast and stable in REFERENCE.md).
"""

from __future__ import annotations

from collections.abc import Callable

import mujoco
import numpy as np

from locomotion import constants as C

WORLD_CONTYPE, WORLD_CONAFFINITY = 1, 3
ROBOT_CONTYPE, ROBOT_CONAFFINITY = 2, 1
KP_DEFAULT, KD_DEFAULT = 35.0, 0.8


def _leg_sign(leg: str) -> tuple[float, float]:
    return (1.0 if leg[0] == "F" else -1.0), (1.0 if leg[1] == "L" else -1.0)


def add_robot(spec: mujoco.MjSpec, kp: float = KP_DEFAULT, kd: float = KD_DEFAULT) -> None:
    """Add the robot (trunk + 4 legs, actuators, sensors, head camera) to `spec`."""
    world = spec.worldbody
    trunk = world.add_body(name="trunk", pos=[0, 0, C.NOMINAL_HEIGHT + 0.02])
    trunk.add_freejoint(name="root")
    trunk.mass = C.TRUNK_MASS
    trunk.ipos = list(C.TRUNK_COM)
    trunk.inertia = list(C.TRUNK_INERTIA)
    trunk.explicitinertial = True
    half = [s / 2 for s in C.TRUNK_SIZE]
    robot_geom = dict(contype=ROBOT_CONTYPE, conaffinity=ROBOT_CONAFFINITY, condim=3)
    trunk.add_geom(name="trunk", type=mujoco.mjtGeom.mjGEOM_BOX, size=half, rgba=[0.15, 0.15, 0.17, 1], **robot_geom)
    trunk.add_geom(
        name="head",
        type=mujoco.mjtGeom.mjGEOM_BOX,
        size=[0.03, 0.04, 0.035],
        pos=[half[0] + 0.02, 0, 0.01],
        rgba=[0.25, 0.25, 0.3, 1],
        **robot_geom,
    )
    trunk.add_site(
        name="trunk_site",
        type=mujoco.mjtGeom.mjGEOM_BOX,
        size=[half[0] + 0.06, half[1] + 0.01, half[2] + 0.01],
        rgba=[0, 0, 0, 0],
    )
    trunk.add_site(name="imu", pos=[0, 0, 0])
    # Egocentric head camera: looks along +x, tilted 15 degrees down.
    tilt = np.deg2rad(15.0)
    trunk.add_camera(
        name=C.HEAD_CAMERA, pos=[half[0] + 0.055, 0, 0.03], fovy=75.0, xyaxes=[0, -1, 0, np.sin(tilt), 0, np.cos(tilt)]
    )
    world.add_camera(
        name=C.TRACKING_CAMERA,
        pos=[-1.2, -1.6, 0.9],
        mode=mujoco.mjtCamLight.mjCAMLIGHT_TRACKCOM,
        xyaxes=[0.8, -0.6, 0, 0.25, 0.33, 0.91],
        fovy=55.0,
    )
    # Remaining body as a proper tracking target for mjCAMLIGHT_TRACKCOM: camera is on world but tracks the trunk.

    for leg in C.LEGS:
        fx, sy = _leg_sign(leg)
        hip = trunk.add_body(name=f"{leg}_hip", pos=[fx * C.HIP_OFFSET[0], sy * C.HIP_OFFSET[1], 0])
        hip.mass, hip.inertia, hip.explicitinertial = C.HIP_MASS, list(C.HIP_INERTIA), True
        hip.add_joint(
            name=f"{leg}_hip_joint", axis=[1, 0, 0], range=list(C.JOINT_RANGE["hip"]), armature=0.01, damping=0.05
        )
        hip.add_geom(
            type=mujoco.mjtGeom.mjGEOM_CYLINDER,
            size=[0.046, 0.02],
            quat=[0.7071068, 0.7071068, 0, 0],
            rgba=[0.2, 0.2, 0.22, 1],
            contype=0,
            conaffinity=0,
            mass=0,
        )
        thigh = hip.add_body(name=f"{leg}_thigh", pos=[0, sy * C.THIGH_OFFSET_Y, 0])
        thigh.mass, thigh.explicitinertial = C.THIGH_MASS, True
        thigh.ipos = [C.THIGH_COM[0], sy * C.THIGH_COM[1], C.THIGH_COM[2]]
        thigh.inertia = list(C.THIGH_INERTIA)
        thigh.add_joint(
            name=f"{leg}_thigh_joint", axis=[0, 1, 0], range=list(C.JOINT_RANGE["thigh"]), armature=0.01, damping=0.05
        )
        thigh.add_geom(
            name=f"{leg}_thigh",
            type=mujoco.mjtGeom.mjGEOM_CAPSULE,
            size=[0.02, 0, 0],
            fromto=[0, 0, 0, 0, 0, -C.THIGH_LENGTH + 0.02],
            rgba=[0.8, 0.55, 0.1, 1],
            mass=0,
            **robot_geom,
        )
        thigh.add_site(
            name=f"{leg}_thigh_site",
            type=mujoco.mjtGeom.mjGEOM_CAPSULE,
            size=[0.026, 0, 0],
            fromto=[0, 0, 0, 0, 0, -C.THIGH_LENGTH + 0.02],
            rgba=[0, 0, 0, 0],
        )
        calf = thigh.add_body(name=f"{leg}_calf", pos=[0, 0, -C.THIGH_LENGTH])
        calf.mass, calf.explicitinertial = C.CALF_MASS + C.FOOT_MASS, True
        calf.ipos, calf.inertia = list(C.CALF_COM), list(C.CALF_INERTIA)
        calf.add_joint(
            name=f"{leg}_calf_joint", axis=[0, 1, 0], range=list(C.JOINT_RANGE["calf"]), armature=0.01, damping=0.05
        )
        calf.add_geom(
            name=f"{leg}_calf",
            type=mujoco.mjtGeom.mjGEOM_CAPSULE,
            size=[0.013, 0, 0],
            fromto=[0, 0, -0.02, 0, 0, -C.CALF_LENGTH + 0.03],
            rgba=[0.12, 0.12, 0.12, 1],
            mass=0,
            **robot_geom,
        )
        calf.add_site(
            name=f"{leg}_calf_site",
            type=mujoco.mjtGeom.mjGEOM_CAPSULE,
            size=[0.02, 0, 0],
            fromto=[0, 0, -0.02, 0, 0, -C.CALF_LENGTH + 0.03],
            rgba=[0, 0, 0, 0],
        )
        calf.add_geom(
            name=f"{leg}_foot",
            type=mujoco.mjtGeom.mjGEOM_SPHERE,
            size=[C.FOOT_RADIUS, 0, 0],
            pos=[0, 0, -C.CALF_LENGTH],
            rgba=[0.05, 0.05, 0.05, 1],
            friction=[1.0, 0.02, 0.01],
            mass=0,
            **robot_geom,
        )
        calf.add_site(
            name=f"{leg}_foot_site",
            type=mujoco.mjtGeom.mjGEOM_SPHERE,
            size=[C.FOOT_RADIUS + 0.005, 0, 0],
            pos=[0, 0, -C.CALF_LENGTH],
            rgba=[0, 0, 0, 0],
        )

    for name in C.JOINT_NAMES:
        part = name.split("_")[1]
        act = spec.add_actuator(name=name.replace("_joint", ""), target=name, trntype=mujoco.mjtTrn.mjTRN_JOINT)
        act.gaintype = mujoco.mjtGain.mjGAIN_FIXED
        act.biastype = mujoco.mjtBias.mjBIAS_AFFINE
        act.gainprm[0] = kp
        act.biasprm[0:3] = [0.0, -kp, -kd]
        lim = C.TORQUE_LIMIT[part]
        act.forcelimited = mujoco.mjtLimited.mjLIMITED_TRUE
        act.forcerange = [-lim, lim]

    # Sensors, in the order `SensorLayout` expects.
    for leg in C.LEGS:
        spec.add_sensor(
            name=f"{leg}_touch",
            type=mujoco.mjtSensor.mjSENS_TOUCH,
            objtype=mujoco.mjtObj.mjOBJ_SITE,
            objname=f"{leg}_foot_site",
        )
    for leg in C.LEGS:
        spec.add_sensor(
            name=f"{leg}_foot_pos",
            type=mujoco.mjtSensor.mjSENS_FRAMEPOS,
            objtype=mujoco.mjtObj.mjOBJ_SITE,
            objname=f"{leg}_foot_site",
        )
    for leg in C.LEGS:
        spec.add_sensor(
            name=f"{leg}_foot_vel",
            type=mujoco.mjtSensor.mjSENS_FRAMELINVEL,
            objtype=mujoco.mjtObj.mjOBJ_SITE,
            objname=f"{leg}_foot_site",
        )
    for name in C.JOINT_NAMES:
        spec.add_sensor(
            name=f"{name}_torque",
            type=mujoco.mjtSensor.mjSENS_ACTUATORFRC,
            objtype=mujoco.mjtObj.mjOBJ_ACTUATOR,
            objname=name.replace("_joint", ""),
        )
    spec.add_sensor(
        name="trunk_touch", type=mujoco.mjtSensor.mjSENS_TOUCH, objtype=mujoco.mjtObj.mjOBJ_SITE, objname="trunk_site"
    )
    for part in ("thigh", "calf"):
        for leg in C.LEGS:
            spec.add_sensor(
                name=f"{leg}_{part}_touch",
                type=mujoco.mjtSensor.mjSENS_TOUCH,
                objtype=mujoco.mjtObj.mjOBJ_SITE,
                objname=f"{leg}_{part}_site",
            )


class SensorLayout:
    """Slices into `sensordata` for the robot's sensors (added first, so offsets are stable)."""

    foot_touch = slice(0, 4)
    foot_pos = slice(4, 16)
    foot_vel = slice(16, 28)
    torque = slice(28, 40)
    trunk_touch = slice(40, 41)
    leg_touch = slice(41, 49)
    size = 49


def build_scene(
    add_objects: Callable[[mujoco.MjSpec], None] | None = None,
    floor_size: float = 25.0,
    kp: float = KP_DEFAULT,
    kd: float = KD_DEFAULT,
) -> mujoco.MjSpec:
    """Scene spec: options, floor, light and robot; `add_objects(spec)` may add task objects.

    Physics options are the fast, stable settings measured in REFERENCE.md: pyramidal
    friction cones, impratio 1, 4 solver and 8 line-search iterations, condim-3 feet.
    """
    spec = mujoco.MjSpec()
    spec.modelname = "go1_scene"
    spec.compiler.degree = False  # all angles in this project are radians
    opt = spec.option
    opt.timestep = C.SIM_DT
    opt.integrator = mujoco.mjtIntegrator.mjINT_IMPLICITFAST
    opt.cone = mujoco.mjtCone.mjCONE_PYRAMIDAL
    opt.impratio = 1.0
    opt.iterations = 4
    opt.ls_iterations = 8
    spec.visual.quality.shadowsize = 0
    spec.visual.quality.offsamples = 0
    spec.visual.global_.offwidth = 640
    spec.visual.global_.offheight = 480
    world = spec.worldbody
    spec.add_texture(
        name="sky",
        type=mujoco.mjtTexture.mjTEXTURE_SKYBOX,
        builtin=mujoco.mjtBuiltin.mjBUILTIN_GRADIENT,
        width=64,
        height=64,
        rgb1=[0.55, 0.7, 0.9],
        rgb2=[0.95, 0.97, 1.0],
    )
    tex = spec.add_texture(
        name="grid",
        type=mujoco.mjtTexture.mjTEXTURE_2D,
        builtin=mujoco.mjtBuiltin.mjBUILTIN_CHECKER,
        width=64,
        height=64,
        rgb1=[0.42, 0.45, 0.48],
        rgb2=[0.35, 0.38, 0.41],
    )
    mat = spec.add_material(name="floor")
    mat.textures[mujoco.mjtTextureRole.mjTEXROLE_RGB] = tex.name
    mat.texrepeat = [floor_size, floor_size]
    world.add_geom(
        name="floor",
        type=mujoco.mjtGeom.mjGEOM_PLANE,
        size=[floor_size, floor_size, 0.05],
        material="floor",
        contype=WORLD_CONTYPE,
        conaffinity=WORLD_CONAFFINITY,
        condim=3,
        friction=[1.0, 0.005, 0.0001],
    )
    world.add_light(
        name="sun",
        pos=[0, 0, 6],
        dir=[0.2, 0.3, -1],
        type=mujoco.mjtLightType.mjLIGHT_DIRECTIONAL,
        diffuse=[0.8, 0.8, 0.8],
        castshadow=0,
    )
    add_robot(spec, kp=kp, kd=kd)
    if add_objects is not None:
        add_objects(spec)
    return spec


def compile_scene(spec: mujoco.MjSpec) -> mujoco.MjModel:
    """Compile a scene spec. (Never edit `model.qpos0`: for hinges it is the joint reference.)"""
    return spec.compile()


def default_qpos(model: mujoco.MjModel) -> np.ndarray:
    """Standing pose: trunk at nominal height, legs at DEFAULT_JOINT_POS."""
    qpos = model.qpos0.copy()  # task objects keep their own initial poses
    adr = model.jnt_qposadr[model.joint("root").id]
    qpos[adr : adr + 7] = [0, 0, standing_height(), 1, 0, 0, 0]
    for i, name in enumerate(C.JOINT_NAMES):
        qpos[model.jnt_qposadr[model.joint(name).id]] = C.DEFAULT_JOINT_POS[i]
    return qpos


def standing_height() -> float:
    """Trunk height when the legs are at the default pose and the feet touch the ground."""
    thigh, calf = C.DEFAULT_JOINT_POS[1], C.DEFAULT_JOINT_POS[2]
    return float(C.THIGH_LENGTH * np.cos(thigh) + C.CALF_LENGTH * np.cos(thigh + calf) + C.FOOT_RADIUS)
