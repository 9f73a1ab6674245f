"""Single-env Gymnasium view of the walking env, for inspection and tests.

import gymnasium as gym, locomotion.gym_env  # registers the id
env = gym.make("QuartWalker-v0", seed=0)
"""

from __future__ import annotations

from typing import Any

import gymnasium as gym
import numpy as np
import torch

from locomotion import constants as C
from locomotion import kinematics as K
from locomotion.env import WalkerEnvCfg, WalkerVecEnv


class WalkerGymEnv(gym.Env):
    """One walker; observation = the actor's proprioceptive vector; action = 12 joint offsets."""

    metadata = {"render_modes": ["rgb_array"], "render_fps": C.CONTROL_HZ}

    def __init__(self, cfg: WalkerEnvCfg | None = None, render_mode: str | None = None, seed: int = 0) -> None:
        base = cfg or WalkerEnvCfg()
        self._base_cfg = base
        self.render_mode = render_mode
        self.observation_space = gym.spaces.Box(-np.inf, np.inf, (K.ACTOR_OBS_DIM,), np.float32)
        self.action_space = gym.spaces.Box(-base.action_clip, base.action_clip, (C.NUM_JOINTS,), np.float32)
        self._seed = seed
        self._env = self._make(seed)
        self._renderer = None

    def _make(self, seed: int) -> WalkerVecEnv:
        cfg = WalkerEnvCfg(**{**self._base_cfg.__dict__, "num_envs": 1, "num_threads": 1, "seed": seed})
        return WalkerVecEnv(cfg)

    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None):
        super().reset(seed=seed)
        if seed is not None:
            self._seed = seed
            self._env = self._make(seed)
        else:
            self._env._reset_envs(np.array([0]))
            self._env._refresh_after_reset(np.array([0]))
        obs = self._env._compute_observations()
        self._env._obs = obs
        return obs["policy"][0].numpy(), {"command": self._env.commands[0].copy()}

    def step(self, action):
        obs, rew, done, extras = self._env.step(torch.as_tensor(np.asarray(action, np.float32)[None]))
        truncated = bool(extras["time_outs"][0])
        terminated = bool(done[0]) and not truncated
        info = {"command": self._env.commands[0].copy(), "privileged": obs["critic"][0].numpy()}
        return obs["policy"][0].numpy(), float(rew[0]), terminated, truncated, info

    def render(self):
        import mujoco

        if self._renderer is None:
            self._renderer = mujoco.Renderer(self._env.models[0], 240, 320)
            self._render_data = mujoco.MjData(self._env.models[0])
        mujoco.mj_setState(self._env.models[0], self._render_data, self._env.state[0], self._env._state_spec)
        mujoco.mj_forward(self._env.models[0], self._render_data)
        self._renderer.update_scene(self._render_data, camera=C.TRACKING_CAMERA)
        return self._renderer.render()

    def close(self) -> None:
        if self._renderer is not None:
            self._renderer.close()
            self._renderer = None


gym.register(id="QuartWalker-v0", entry_point="locomotion.gym_env:WalkerGymEnv")
