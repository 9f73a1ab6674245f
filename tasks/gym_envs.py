"""Gymnasium registration of every task: ``gymnasium.make("quart/GoTo-v0", split="seen", seed=0)``.

Action: the 12-d command (physical units, clipped by the walker). Observation: a dict
with the egocentric ``image`` (uint8) and ``proprio``; the instruction, success and
failure reason are in ``info`` (privileged state too, under ``info["privileged"]``,
for experts and evaluators only).
"""

from __future__ import annotations

import copy
from typing import Any

import gymnasium as gym
import numpy as np

from locomotion import commands as cmds
from tasks import PROPRIO_DIM, TASKS, make_task

GYM_IDS = {name: "quart/" + "".join(p.capitalize() for p in name.split("_")) + "-v0" for name in TASKS}


class TaskGymEnv(gym.Env):
    metadata = {"render_modes": ["rgb_array"], "render_fps": 50}

    def __init__(
        self,
        task: str,
        split: str = "seen",
        seed: int = 0,
        image_size: int = 64,
        walker=None,
        render_mode: str | None = None,
        instruction: str | None = None,
    ) -> None:
        self.task = make_task(task, split, seed, image_size=image_size, walker=walker, instruction=instruction)
        self.render_mode = render_mode
        self._seed = seed
        self.action_space = gym.spaces.Box(cmds.COMMAND_LOW.astype(np.float32), cmds.COMMAND_HIGH.astype(np.float32))
        self.observation_space = gym.spaces.Dict(
            {
                "image": gym.spaces.Box(0, 255, (image_size, image_size, 3), np.uint8),
                "proprio": gym.spaces.Box(-np.inf, np.inf, (PROPRIO_DIM,), np.float32),
            }
        )

    def _obs(self, obs: dict) -> dict[str, np.ndarray]:
        return {"image": obs["image"], "proprio": obs["proprio"]}

    def _info(self, step=None) -> dict[str, Any]:
        # a fresh copy every call: callers keep infos, and the layout must not change under them
        info: dict[str, Any] = {
            "instruction": self.task.instruction,
            "privileged": copy.deepcopy(self.task.privileged()),
        }
        if step is not None:
            info.update(success=step.success, failure=step.failure)
        return info

    def reset(self, *, seed: int | None = None, options: dict | None = None):
        super().reset(seed=seed)
        if seed is not None:
            self._seed = seed
        obs = self.task.reset(self._seed)
        self._seed += 1  # the next reset without a seed gives a new layout
        return self._obs(obs), self._info()

    def step(self, action):
        obs, step = self.task.step(np.asarray(action, dtype=np.float64))
        truncated = step.failure == "timeout"
        terminated = step.done and not truncated
        return self._obs(obs), float(step.success), terminated, truncated, self._info(step)

    def render(self):
        return self.task.render_third_person()

    def close(self) -> None:
        self.task.close()


for _name, _id in GYM_IDS.items():
    if _id not in gym.registry:
        gym.register(id=_id, entry_point="tasks.gym_envs:TaskGymEnv", kwargs={"task": _name})
