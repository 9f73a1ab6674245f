"""Helpers to add task objects to the robot's `MjSpec` and to query contacts."""

from __future__ import annotations

import mujoco
import numpy as np

from locomotion.robot import ROBOT_CONTYPE, WORLD_CONAFFINITY, WORLD_CONTYPE
from tasks.vocab import COLORS

OBJ = dict(contype=WORLD_CONTYPE, conaffinity=WORLD_CONAFFINITY, condim=3)
GEOM = mujoco.mjtGeom


def add_shape(
    spec: mujoco.MjSpec,
    name: str,
    shape: str,
    color: str,
    pos: tuple[float, float],
    size: float = 0.2,
    free: bool = False,
) -> None:
    """A coloured primitive object standing on the floor ('ball', 'cube', 'cylinder', 'capsule', 'egg')."""
    rgba = COLORS[color]
    geoms = {
        "ball": (GEOM.mjGEOM_SPHERE, [size, 0, 0], size),
        "cube": (GEOM.mjGEOM_BOX, [size, size, size], size),
        "cylinder": (GEOM.mjGEOM_CYLINDER, [size, size * 1.2, 0], size * 1.2),
        "capsule": (GEOM.mjGEOM_CAPSULE, [size * 0.8, size, 0], size * 1.8),
        "egg": (GEOM.mjGEOM_ELLIPSOID, [size * 0.8, size * 0.8, size * 1.3], size * 1.3),
    }
    if shape not in geoms:
        raise ValueError(f"unknown shape {shape!r}")
    gtype, gsize, z = geoms[shape]
    body = spec.worldbody.add_body(name=name, pos=[pos[0], pos[1], z])
    if free:
        body.add_freejoint(name=f"{name}_free")
    body.add_geom(name=name, type=gtype, size=gsize, rgba=rgba, mass=1.0, **OBJ)


def add_box(body: mujoco.MjsBody, name: str, center, half_size, rgba, euler=None, **collision) -> None:
    """A box geom on `body` (world collision group unless `collision` overrides it)."""
    kwargs = dict(
        name=name, type=GEOM.mjGEOM_BOX, pos=list(center), size=list(half_size), rgba=list(rgba), **{**OBJ, **collision}
    )
    if euler is not None:
        q = np.zeros(4)
        mujoco.mju_euler2Quat(q, np.asarray(euler, dtype=np.float64), "xyz")
        kwargs["quat"] = list(q)
    body.add_geom(**kwargs)


def geom_ids(model: mujoco.MjModel, prefix: str) -> np.ndarray:
    """Ids of every geom whose name starts with `prefix`."""
    ids = [i for i in range(model.ngeom) if (model.geom(i).name or "").startswith(prefix)]
    return np.array(ids, dtype=np.int64)


def robot_geom_ids(model: mujoco.MjModel) -> np.ndarray:
    return np.nonzero(model.geom_contype == ROBOT_CONTYPE)[0]


def object_geom_ids(model: mujoco.MjModel) -> np.ndarray:
    """Ids of the scene's objects: every world geom but the floor."""
    world = (model.geom_contype == WORLD_CONTYPE) & (model.geom_conaffinity == WORLD_CONAFFINITY)
    return np.array([i for i in np.nonzero(world)[0] if model.geom(i).name != "floor"], dtype=np.int64)


def touching(data: mujoco.MjData, group_a: np.ndarray, group_b: np.ndarray) -> bool:
    """Any active contact between a geom in `group_a` and one in `group_b`."""
    if data.ncon == 0 or group_a.size == 0 or group_b.size == 0:
        return False
    g1 = data.contact.geom1[: data.ncon]
    g2 = data.contact.geom2[: data.ncon]
    a1, a2 = np.isin(g1, group_a), np.isin(g2, group_a)
    b1, b2 = np.isin(g1, group_b), np.isin(g2, group_b)
    return bool(np.any((a1 & b2) | (a2 & b1)))
