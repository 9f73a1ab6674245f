"""The task base class: a seeded, procedurally generated scene around the walker robot.

A task builds its objects into the robot's `MjSpec` (via `locomotion.WalkerWorld`),
steps the frozen walker at 50 Hz with 12-d commands, renders the egocentric camera and
decides success or the failure reason. Privileged state (`privileged()`) is for the
scripted experts and the evaluator only; planners see `obs["image"]`, `obs["proprio"]`
and the instruction.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any, ClassVar

import mujoco
import numpy as np

from locomotion import WalkerPolicy, WalkerWorld, load_walker
from locomotion import commands as cmds
from locomotion import constants as LC
from tasks.scene import object_geom_ids, robot_geom_ids, touching
from tasks.vocab import check_split, sample_instruction

PROPRIO_DIM = 3 + 1 + 3 + 4 + cmds.COMMAND_DIM


class Observation(dict):
    """Planner observation; ``obs["image"]`` is rendered on first access only (rendering dominates cost)."""

    renderer = None

    def __missing__(self, key: str):
        if key == "image" and self.renderer is not None:
            self["image"] = image = self.renderer()
            return image
        raise KeyError(key)


@dataclass
class StepInfo:
    success: bool = False
    failure: str | None = None
    time: float = 0.0
    info: dict[str, Any] = field(default_factory=dict)

    @property
    def done(self) -> bool:
        return self.success or self.failure is not None


class Task:
    """Base class; subclasses set `name`, `time_limit_s` and implement the hooks."""

    name: ClassVar[str] = ""
    time_limit_s: ClassVar[float] = 20.0
    slot_name: ClassVar[str] = "object"

    def __init__(
        self,
        split: str = "seen",
        seed: int = 0,
        image_size: int = 64,
        walker: WalkerPolicy | str | None = None,
        instruction: str | None = None,
        render: bool = True,
    ) -> None:
        self.split = check_split(split)
        self.seed = seed
        self.image_size = image_size
        self.render_images = render
        self._walker = walker
        self.user_instruction = instruction
        self.world: WalkerWorld | None = None
        self.instruction = ""
        self.layout: dict[str, Any] = {}

    @property
    def policy(self) -> WalkerPolicy:
        """The frozen walker, loaded on first use (`generate` alone never needs it)."""
        if not isinstance(self._walker, WalkerPolicy):
            self._walker = load_walker(self._walker)
        return self._walker

    # ------------------------------------------------------------------ hooks
    def _generate(self, rng: np.random.Generator) -> dict[str, str]:
        """Fill `self.layout`; return the instruction slots (e.g. {"object": "red ball"})."""
        raise NotImplementedError

    def _add_objects(self, spec: mujoco.MjSpec) -> None:
        raise NotImplementedError

    def _evaluate(self) -> tuple[bool, str | None]:
        """(success, failure reason or None) for the current state."""
        raise NotImplementedError

    def _task_privileged(self) -> dict[str, Any]:
        return {}

    def _before_step(self) -> None:
        """Move kinematic (mocap) objects; called before every control step."""

    def _after_build(self) -> None:
        """Cache ids after the scene is compiled."""

    # ------------------------------------------------------------------ API
    def generate(self, seed: int | None = None) -> np.random.Generator:
        """Draw the layout and instruction of `seed` without building the scene (cheap).

        `reset` starts with it; on its own it lets datasets recover privileged facts of an
        episode (e.g. `referent_xy`) from its seed. Returns the generator, advanced past the layout.
        """
        if seed is not None:
            self.seed = seed
        rng = np.random.default_rng(self.seed)
        self.layout = {}
        slots = self._generate(rng)
        self.instruction = self.user_instruction or sample_instruction(self.name, self.split, rng, **slots)
        return rng

    def referent_xy(self) -> np.ndarray:
        """Ground (x, y) of what the instruction names, from the layout (privileged; after `generate`)."""
        raise NotImplementedError

    def variant(self) -> str | None:
        """Which kind of scene this episode drew where a task has several (after `generate`), else None.

        The evaluation splits success by it (e.g. go_avoid's static vs moving obstacles).
        """
        return None

    def reset(self, seed: int | None = None) -> dict[str, Any]:
        rng = self.generate(seed)
        if self.world is not None:
            self.world.close()
        self.world = WalkerWorld(add_objects=self._add_objects, walker=self.policy)
        self.robot_geoms = robot_geom_ids(self.world.model)
        self.object_geoms = object_geom_ids(self.world.model)
        self._after_build()
        self.world.reset(x=0.0, y=0.0, yaw=float(self.layout.get("start_yaw", 0.0)), gait_phase=float(rng.uniform()))
        self.steps = 0
        self.last = StepInfo()
        return self.observation()

    def step(self, command: np.ndarray) -> tuple[dict[str, Any], StepInfo]:
        if self.world is None:
            raise RuntimeError("call reset() before step()")
        if self.last.done:
            raise RuntimeError("episode is over; call reset()")
        self._before_step()
        state = self.world.step(command)
        self.steps += 1
        success, failure = False, None
        if not self.world.physics_ok:
            failure = "unstable_physics"
        else:
            # the task's own verdict first: hitting an obstacle with the trunk is a collision, not a fall
            success, failure = self._evaluate()
            if failure is None and state.fallen:
                # the fall test counts any trunk contact: upright against an object of the scene
                # (e.g. a distractor walked into in go_to) the robot collided, it did not fall
                hit = not state.tipped and touching(self.world.data, self.robot_geoms, self.object_geoms)
                success, failure = False, "collision" if hit else "fell"
            if not success and failure is None and self.world.time >= self.time_limit_s - 1e-9:
                failure = "timeout"
        self.last = StepInfo(success=success, failure=None if success else failure, time=self.world.time)
        return self.observation(), self.last

    def observation(self) -> dict[str, Any]:
        s = self.world.state()
        proprio = np.concatenate(
            [
                s.lin_vel,
                [s.yaw_rate],
                [s.roll, s.pitch, s.height],
                s.foot_contact.astype(np.float64),
                self.world.command,
            ]
        ).astype(np.float32)
        obs = Observation(proprio=proprio, instruction=self.instruction, time=self.world.time)
        if self.render_images:
            obs.renderer = lambda: self.world.render(LC.HEAD_CAMERA, self.image_size, self.image_size)
        return obs

    def privileged(self) -> dict[str, Any]:
        """Full state for experts and the evaluator (never for the planner)."""
        s = self.world.state()
        return {"robot": s, "time": self.world.time, "layout": self.layout, **self._task_privileged()}

    def render_third_person(self, width: int = 320, height: int = 240) -> np.ndarray:
        return self.world.render(LC.TRACKING_CAMERA, width, height)

    def body_pos(self, name: str) -> np.ndarray:
        return self.world.data.xpos[self.world.model.body(name).id].copy()

    def robot_xy_yaw(self) -> tuple[np.ndarray, float]:
        s = self.world.state()
        return s.position[:2].copy(), s.yaw

    def close(self) -> None:
        if self.world is not None:
            self.world.close()
