"""Behaviour of the shipped walker: it walks, turns, lowers its trunk and stays upright."""

import numpy as np
import pytest

from locomotion import commands as cmds
from locomotion import constants as C
from locomotion.policy import SHIPPED_WALKER
from locomotion.world import WalkerWorld

pytestmark = pytest.mark.skipif(not SHIPPED_WALKER.is_file(), reason="no shipped walker yet")


@pytest.fixture(scope="module")
def world():
    return WalkerWorld()


def run(world, seconds, **command):
    world.reset()
    cmd = cmds.make_command("trot", **command)
    states = [world.step(cmd) for _ in range(int(seconds * C.CONTROL_HZ))]
    assert not any(s.fallen for s in states), "the walker fell"
    return states


def test_walks_forward(world):
    states = run(world, 4.0, vx=0.6)
    assert states[-1].position[0] > 0.6 * 0.6 * 3.0  # at least 60% of the commanded distance after 1 s
    assert abs(states[-1].position[1]) < 0.5


def test_walks_backward_and_sideways(world):
    assert run(world, 3.0, vx=-0.5)[-1].position[0] < -0.6
    assert run(world, 3.0, vy=0.4)[-1].position[1] > 0.5


def test_turns(world):
    states = run(world, 3.0, wz=0.8)
    yaw_rates = [s.yaw_rate for s in states[50:]]
    assert np.mean(yaw_rates) > 0.5


def test_lowers_trunk_and_pitches(world):
    low = run(world, 3.0, body_height=0.20)
    assert np.mean([s.height for s in low[-50:]]) < 0.24
    pitched = run(world, 3.0, pitch=-0.3)
    assert np.mean([s.pitch for s in pitched[-50:]]) < -0.2


def test_stays_upright_standing(world):
    states = run(world, 4.0)
    assert all(abs(s.roll) < 0.2 for s in states)
    assert np.linalg.norm(states[-1].position[:2]) < 0.5


def test_head_camera_renders(world):
    world.reset()
    img = world.render(C.HEAD_CAMERA, 64, 48)
    assert img.shape == (48, 64, 3) and img.dtype == np.uint8
    assert img.std() > 1.0  # not a blank frame
