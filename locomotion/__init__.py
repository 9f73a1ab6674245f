"""Stage 1: the blind, command-tracking Go1-class walker (MuJoCo + rsl-rl PPO).

Public API for the later stages::

    from locomotion import WalkerWorld, build_scene, load_walker, commands
    world = WalkerWorld(add_objects=my_task_objects)   # shipped walker by default
    world.reset(x=0, y=0, yaw=0)
    state = world.step(commands.make_command("trot", vx=0.5))
    rgb = world.render("head_camera", 64, 64)
"""

import ctypes.util
import os
import sys


def _pick_gl_backend() -> None:
    """Headless rendering: EGL by default, OSMesa if EGL is missing (said once), unless the user chose."""
    if "MUJOCO_GL" in os.environ:
        return
    if ctypes.util.find_library("EGL") is not None:
        os.environ["MUJOCO_GL"] = "egl"
    elif ctypes.util.find_library("OSMesa") is not None:
        os.environ["MUJOCO_GL"] = "osmesa"
        print("locomotion: libEGL not found, rendering offscreen with OSMesa (slower)", file=sys.stderr)
    else:
        os.environ["MUJOCO_GL"] = "egl"  # rendering will fail with a clear message (WalkerWorld.render)


_pick_gl_backend()
os.environ.setdefault("LP_NUM_THREADS", "0")  # llvmpipe: single-threaded is fastest for tiny images

from locomotion import commands, constants  # noqa: E402
from locomotion.policy import CheckpointError, WalkerPolicy, load_walker  # noqa: E402
from locomotion.robot import build_scene, compile_scene  # noqa: E402
from locomotion.world import RobotState, WalkerWorld  # noqa: E402

__all__ = [
    "commands",
    "constants",
    "CheckpointError",
    "WalkerPolicy",
    "load_walker",
    "build_scene",
    "compile_scene",
    "RobotState",
    "WalkerWorld",
]
