"""Batched MuJoCo walking environment implementing rsl-rl's `VecEnv`.

All envs are stepped together with one `mujoco.rollout` call per policy step (the
physics runs on a persistent thread pool, `num_threads` wide); observations, rewards and
resets are vectorised numpy. Each env owns an `MjModel` copy so friction, added mass and
motor strength can be randomised per env.

Observation groups (TensorDict): ``policy`` is the blind proprioceptive actor input
(see `kinematics.actor_observation`), ``critic`` adds privileged, noiseless state
(true height, foot contacts and heights, randomised physics parameters).

Rewards are small named `_reward_<name>` methods, each scaled by
``cfg.reward_scales[name] * control_dt``; an unknown name in the config is an error.
Unstable physics (non-finite state, exploding velocities) resets that env and is counted
in ``extras["log"]["/instability_resets"]``.
"""

from __future__ import annotations

import copy
from dataclasses import dataclass, field

import mujoco
import numpy as np
import torch
from mujoco import rollout
from rsl_rl.env import VecEnv
from tensordict import TensorDict

from locomotion import commands as cmds
from locomotion import constants as C
from locomotion import kinematics as K
from locomotion.config import ConfigError
from locomotion.robot import build_scene, compile_scene, default_qpos

DEFAULT_REWARD_SCALES: dict[str, float] = {
    "tracking_lin_vel": 1.0,
    "tracking_ang_vel": 0.5,
    "tracking_height": 0.6,
    "tracking_pitch": 0.6,
    "contact_force_schedule": -4.0,
    "contact_vel_schedule": -4.0,
    "feet_clearance": -30.0,
    "raibert_stance": -10.0,
    "lin_vel_z": -1.0,
    "ang_vel_xy": -0.02,
    "roll": -5.0,
    "action_rate": -0.01,
    "torques": -1e-5,
    "energy": -2e-4,
    "joint_acc": -2.5e-7,
    "joint_limits": -10.0,
    "collisions": -1.0,
    "feet_slip": -0.04,
    "termination": -2.0,
}


@dataclass
class WalkerEnvCfg:
    """Configuration of the walking env (physics, commands, randomisation, rewards)."""

    num_envs: int = 512
    num_threads: int = 2
    seed: int = 0
    episode_length_s: float = 20.0
    action_scale: float = 0.25
    action_clip: float = 8.0
    kp: float = 35.0
    kd: float = 0.8
    command_resample_s: float = 10.0
    standing_prob: float = 0.1
    nominal_posture_prob: float = 0.3
    gait_probs: dict[str, float] = field(default_factory=lambda: {"trot": 0.7, "pronk": 0.1, "bound": 0.1, "pace": 0.1})
    friction_range: tuple[float, float] = (0.5, 1.25)
    added_mass_range: tuple[float, float] = (-1.0, 2.0)
    motor_strength_range: tuple[float, float] = (0.9, 1.1)
    push_interval_s: float = 8.0
    push_velocity: float = 0.5
    obs_noise: float = 1.0
    kappa: float = 0.07
    tracking_sigma: float = 0.25
    height_sigma: float = 0.04
    pitch_sigma: float = 0.1
    reward_combination: str = "multiplicative"
    negative_reward_sigma: float = 0.02
    max_joint_velocity: float = 100.0
    reward_scales: dict[str, float] = field(default_factory=lambda: dict(DEFAULT_REWARD_SCALES))

    def __post_init__(self) -> None:
        if self.reward_combination not in ("multiplicative", "sum", "positive_sum"):
            raise ValueError("reward_combination must be 'multiplicative', 'sum' or 'positive_sum'")
        if self.num_envs < 1 or self.num_threads < 1:
            raise ValueError("num_envs and num_threads must be >= 1")
        unknown = set(self.gait_probs) - set(cmds.GAITS)
        if unknown:
            raise ValueError(f"gait_probs: unknown gait(s) {sorted(unknown)}; choose from {sorted(cmds.GAITS)}")
        if not self.gait_probs or sum(self.gait_probs.values()) <= 0:
            raise ValueError("gait_probs must have a positive total")


class WalkerVecEnv(VecEnv):
    """Flat-ground command-tracking env for the Go1-class walker (rsl-rl `VecEnv`)."""

    def __init__(self, cfg: WalkerEnvCfg, device: str = "cpu") -> None:
        unknown = sorted(set(cfg.reward_scales) - set(self.reward_names()))
        if unknown:
            raise ConfigError(f"reward_scales: unknown term(s) {unknown}; available: {self.reward_names()}")
        self.cfg = cfg
        self.device = device
        self.num_envs = cfg.num_envs
        self.num_actions = C.NUM_JOINTS
        self.dt = C.CONTROL_DT
        self.max_episode_length = int(round(cfg.episode_length_s / self.dt))
        self.rng = np.random.default_rng(cfg.seed)

        self.base_model = compile_scene(build_scene(kp=cfg.kp, kd=cfg.kd))
        self.models = [copy.copy(self.base_model) for _ in range(self.num_envs)]
        self._datas = [mujoco.MjData(self.base_model) for _ in range(cfg.num_threads)]
        self._rollout = rollout.Rollout(nthread=cfg.num_threads if cfg.num_threads > 1 else 0)
        self._state_spec = mujoco.mjtState.mjSTATE_FULLPHYSICS
        nstate = mujoco.mj_stateSize(self.base_model, self._state_spec)
        self._qpos_slice = slice(1, 1 + self.base_model.nq)
        self._qvel_slice = slice(1 + self.base_model.nq, 1 + self.base_model.nq + self.base_model.nv)
        data = mujoco.MjData(self.base_model)
        data.qpos[:] = default_qpos(self.base_model)
        self._home_state = np.zeros(nstate)
        mujoco.mj_getState(self.base_model, data, self._home_state, self._state_spec)
        self.state = np.tile(self._home_state, (self.num_envs, 1))
        self._out_state = np.zeros((self.num_envs, C.DECIMATION, nstate))
        self._out_sensor = np.zeros((self.num_envs, C.DECIMATION, self.base_model.nsensordata))
        self.sensordata = np.zeros((self.num_envs, self.base_model.nsensordata))

        self._floor_geom = self.base_model.geom("floor").id
        self._foot_geoms = [self.base_model.geom(f"{leg}_foot").id for leg in C.LEGS]
        self._trunk_body = self.base_model.body("trunk").id
        self._base_trunk_mass = float(self.base_model.body_mass[self._trunk_body])
        jnt_ids = [self.base_model.joint(n).id for n in C.JOINT_NAMES]
        rng_ = self.base_model.jnt_range[jnt_ids]
        mid, half = rng_.mean(1), (rng_[:, 1] - rng_[:, 0]) / 2
        self._soft_low, self._soft_high = mid - 0.95 * half, mid + 0.95 * half

        n = self.num_envs
        self.commands = np.tile(cmds.COMMAND_NOMINAL, (n, 1))
        self.gait_index = np.zeros(n)
        self.actions = np.zeros((n, self.num_actions))
        self.last_actions = np.zeros((n, self.num_actions))
        self.last_joint_vel = np.zeros((n, C.NUM_JOINTS))
        self.episode_length_buf = torch.zeros(n, dtype=torch.long, device=device)
        self._episode_steps = np.zeros(n, dtype=np.int64)
        self.friction = np.ones(n)
        self.added_mass = np.zeros(n)
        self.motor_strength = np.ones(n)
        self.instability_resets = 0
        self.episode_sums = {name: np.zeros(n) for name in self.cfg.reward_scales}
        self.kin: K.Kinematics
        self._reset_envs(np.arange(n))
        self._physics_step()  # settle one step so sensors are valid
        self._update_kinematics()
        self._obs = self._compute_observations()

    # ------------------------------------------------------------------ VecEnv API
    def get_observations(self) -> TensorDict:
        return self._obs

    def step(self, actions: torch.Tensor) -> tuple[TensorDict, torch.Tensor, torch.Tensor, dict]:
        a = actions.detach().to("cpu").numpy().astype(np.float64)
        if a.shape != (self.num_envs, self.num_actions):
            raise ValueError(f"actions must have shape {(self.num_envs, self.num_actions)}, got {a.shape}")
        a = np.nan_to_num(a, nan=0.0)
        # the runner may rewrite episode_length_buf (init_at_random_ep_len): honour it
        self._episode_steps = self.episode_length_buf.cpu().numpy().astype(np.int64).copy()
        self.last_actions = self.actions
        self.actions = np.clip(a, -self.cfg.action_clip, self.cfg.action_clip)
        self.last_joint_vel = self.kin.joint_vel.copy()
        unstable = self._physics_step()
        self.gait_index = (self.gait_index + self.dt * self.commands[:, cmds.IDX["step_frequency"]]) % 1.0
        self._episode_steps += 1
        self._update_kinematics()

        rewards = self._compute_rewards()
        terminated = self._check_termination() | unstable
        time_outs = self._episode_steps >= self.max_episode_length
        if self.cfg.reward_scales.get("termination"):
            term_rew = self.cfg.reward_scales["termination"] * (terminated & ~time_outs)
            rewards += term_rew
            self.episode_sums["termination"] += term_rew
        dones = terminated | time_outs
        rewards[unstable] = 0.0

        extras: dict = {"time_outs": torch.as_tensor(time_outs & ~terminated, device=self.device), "log": {}}
        done_ids = np.nonzero(dones)[0]
        if done_ids.size:
            for name, sums in self.episode_sums.items():
                extras["log"][f"/rew_{name}"] = float(np.mean(sums[done_ids]) / self.cfg.episode_length_s)
            extras["log"]["/terminations"] = float(np.mean(terminated[done_ids] & ~time_outs[done_ids]))
        extras["log"]["/instability_resets"] = float(self.instability_resets)

        resample = (self._episode_steps % int(round(self.cfg.command_resample_s / self.dt)) == 0) & ~dones
        if resample.any():
            self._resample_commands(np.nonzero(resample)[0])
        push_every = int(round(self.cfg.push_interval_s / self.dt))
        if self.cfg.push_velocity > 0 and push_every > 0:
            push = (self._episode_steps % push_every == 0) & ~dones
            if push.any():
                ids = np.nonzero(push)[0]
                dv = self.rng.uniform(-self.cfg.push_velocity, self.cfg.push_velocity, (ids.size, 2))
                self.state[ids, self._qvel_slice.start : self._qvel_slice.start + 2] += dv
        if done_ids.size:
            self._reset_envs(done_ids)
            self._refresh_after_reset(done_ids)
        self.episode_length_buf = torch.as_tensor(self._episode_steps, device=self.device)
        self._obs = self._compute_observations()
        rew_t = torch.as_tensor(rewards, dtype=torch.float32, device=self.device)
        return self._obs, rew_t, torch.as_tensor(dones, device=self.device), extras

    # ------------------------------------------------------------------ physics
    def _physics_step(self) -> np.ndarray:
        """Run DECIMATION physics steps for all envs; reset and count the unstable ones."""
        targets = C.DEFAULT_JOINT_POS + self.cfg.action_scale * self.actions
        control = np.repeat(targets[:, None, :], C.DECIMATION, axis=1)
        expected_time = self.state[:, 0] + C.DECIMATION * C.SIM_DT
        self._rollout.rollout(
            self.models,
            self._datas,
            self.state,
            control,
            nstep=C.DECIMATION,
            skip_checks=True,
            state=self._out_state,
            sensordata=self._out_sensor,
        )
        self.state = self._out_state[:, -1].copy()
        # MuJoCo resets a diverging simulation itself (time restarts): treat that as unstable too.
        mujoco_reset = np.abs(self.state[:, 0] - expected_time) > 0.5 * C.SIM_DT
        self.sensordata = self._out_sensor[:, -1].copy()
        # contact forces: mean over the substeps (less noisy than the last one)
        self.sensordata[:, 0:4] = self._out_sensor[:, :, 0:4].mean(axis=1)
        qvel = self.state[:, self._qvel_slice]
        unstable = mujoco_reset | ~np.isfinite(self.state).all(axis=1) | ~np.isfinite(self.sensordata).all(axis=1)
        unstable |= (np.abs(np.nan_to_num(qvel, nan=1e9)) > self.cfg.max_joint_velocity).any(axis=1)
        if unstable.any():
            ids = np.nonzero(unstable)[0]
            self.instability_resets += ids.size
            self._reset_envs(ids)
            self.sensordata[ids] = 0.0
            self._refresh_after_reset(ids)
        return unstable

    def _refresh_after_reset(self, ids: np.ndarray) -> None:
        """Recompute sensors for freshly reset envs with a forward pass (no time advance)."""
        data = self._datas[0]
        for i in ids:
            mujoco.mj_setState(self.models[i], data, self.state[i], self._state_spec)
            mujoco.mj_forward(self.models[i], data)
            self.sensordata[i] = data.sensordata
        self._update_kinematics()

    def _update_kinematics(self) -> None:
        self.kin = K.compute_kinematics(
            self.state[:, self._qpos_slice], self.state[:, self._qvel_slice], self.sensordata
        )
        self.phases = K.foot_phases(self.gait_index, self.commands)
        self.desired_contact = K.desired_contact(self.phases, self.cfg.kappa)

    # ------------------------------------------------------------------ resets / commands
    def _reset_envs(self, ids: np.ndarray) -> None:
        n = ids.size
        state = np.tile(self._home_state, (n, 1))
        qpos = state[:, self._qpos_slice]
        qvel = state[:, self._qvel_slice]
        qpos[:, 0:2] = self.rng.uniform(-1.0, 1.0, (n, 2))
        yaw = self.rng.uniform(-np.pi, np.pi, n)
        qpos[:, 3:7] = np.stack([np.cos(yaw / 2), np.zeros(n), np.zeros(n), np.sin(yaw / 2)], axis=1)
        qpos[:, 7:19] = C.DEFAULT_JOINT_POS + self.rng.uniform(-0.1, 0.1, (n, 12))
        qvel[:, 0:6] = self.rng.uniform(-0.2, 0.2, (n, 6))
        state[:, self._qpos_slice], state[:, self._qvel_slice] = qpos, qvel
        self.state[ids] = state
        self._episode_steps[ids] = 0
        self.actions[ids] = 0.0
        self.last_actions[ids] = 0.0
        self.last_joint_vel[ids] = 0.0
        self.gait_index[ids] = self.rng.uniform(0, 1, n)
        for sums in self.episode_sums.values():
            sums[ids] = 0.0
        self._randomize_physics(ids)
        self._resample_commands(ids)

    def _randomize_physics(self, ids: np.ndarray) -> None:
        cfg = self.cfg
        self.friction[ids] = self.rng.uniform(*cfg.friction_range, ids.size)
        self.added_mass[ids] = self.rng.uniform(*cfg.added_mass_range, ids.size)
        self.motor_strength[ids] = self.rng.uniform(*cfg.motor_strength_range, ids.size)
        for i in ids:
            m = self.models[i]
            m.geom_friction[self._foot_geoms, 0] = self.friction[i]
            m.geom_friction[self._floor_geom, 0] = self.friction[i]
            m.body_mass[self._trunk_body] = self._base_trunk_mass + self.added_mass[i]
            s = self.motor_strength[i]
            m.actuator_gainprm[:, 0] = cfg.kp * s
            m.actuator_biasprm[:, 1] = -cfg.kp * s
            m.actuator_biasprm[:, 2] = -cfg.kd * s

    def _resample_commands(self, ids: np.ndarray) -> None:
        self.commands[ids] = sample_commands(self.rng, ids.size, self.cfg)

    # ------------------------------------------------------------------ observations
    def _compute_observations(self) -> TensorDict:
        actor = K.actor_observation(self.kin, self.commands, self.actions, self.phases, self.rng, self.cfg.obs_noise)
        clean = K.actor_observation(self.kin, self.commands, self.actions, self.phases)
        foot_height = self.kin.foot_pos[:, :, 2] - C.FOOT_RADIUS
        privileged = np.concatenate(
            [
                (self.kin.base_pos[:, 2:3] - C.NOMINAL_HEIGHT) * 5.0,
                (self.kin.foot_force > 1.0).astype(np.float64),
                foot_height * 5.0,
                self.friction[:, None] - 1.0,
                self.added_mass[:, None] * 0.5,
                self.motor_strength[:, None] - 1.0,
            ],
            axis=1,
        ).astype(np.float32)
        critic = np.concatenate([clean, privileged], axis=1)
        return TensorDict(
            {"policy": torch.from_numpy(actor).to(self.device), "critic": torch.from_numpy(critic).to(self.device)},
            batch_size=[self.num_envs],
            device=self.device,
        )

    # ------------------------------------------------------------------ rewards
    @classmethod
    def reward_names(cls) -> list[str]:
        return sorted(n[len("_reward_") :] for n in dir(cls) if n.startswith("_reward_"))

    def _compute_rewards(self) -> np.ndarray:
        """Sum of scaled terms; by default positive terms times exp(negative terms / sigma).

        The multiplicative form (Ji et al. 2022, used by Walk These Ways) keeps the
        reward positive, so dying early never pays, while every penalty still shapes it.
        """
        positive = np.zeros(self.num_envs)
        negative = np.zeros(self.num_envs)
        for name, scale in self.cfg.reward_scales.items():
            if name == "termination" or scale == 0.0:
                continue
            term = getattr(self, f"_reward_{name}")() * scale * self.dt
            self.episode_sums[name] += term
            if scale > 0:
                positive += term
            else:
                negative += term
        if self.cfg.reward_combination == "multiplicative":
            return positive * np.exp(negative / self.cfg.negative_reward_sigma)
        total = positive + negative
        return np.maximum(total, 0.0) if self.cfg.reward_combination == "positive_sum" else total

    def reward_terms(self) -> dict[str, np.ndarray]:
        """Every reward term, unscaled, for the current state (for tests and inspection)."""
        return {name: getattr(self, f"_reward_{name}")() for name in self.reward_names()}

    def _reward_tracking_lin_vel(self) -> np.ndarray:
        err = np.sum((self.commands[:, 0:2] - self.kin.lin_vel_yaw[:, 0:2]) ** 2, axis=1)
        return np.exp(-err / self.cfg.tracking_sigma)

    def _reward_tracking_ang_vel(self) -> np.ndarray:
        err = (self.commands[:, cmds.IDX["wz"]] - self.kin.yaw_rate) ** 2
        return np.exp(-err / self.cfg.tracking_sigma)

    def _reward_tracking_height(self) -> np.ndarray:
        err = (self.commands[:, cmds.IDX["body_height"]] - self.kin.base_pos[:, 2]) ** 2
        return np.exp(-err / self.cfg.height_sigma**2)

    def _reward_tracking_pitch(self) -> np.ndarray:
        err = (self.commands[:, cmds.IDX["pitch"]] - self.kin.pitch) ** 2
        return np.exp(-err / self.cfg.pitch_sigma**2)

    def _reward_roll(self) -> np.ndarray:
        return self.kin.roll**2

    def _reward_contact_force_schedule(self) -> np.ndarray:
        """Penalise ground force on feet that should be in swing (WTW shaped force)."""
        swing = 1.0 - self.desired_contact
        return np.mean(swing * (1.0 - np.exp(-(self.kin.foot_force**2) / 100.0)), axis=1)

    def _reward_contact_vel_schedule(self) -> np.ndarray:
        """Penalise foot velocity on feet that should be in stance (WTW shaped velocity)."""
        speed2 = np.sum(self.kin.foot_vel**2, axis=2)
        return np.mean(self.desired_contact * (1.0 - np.exp(-speed2 / 10.0)), axis=1)

    def _reward_feet_clearance(self) -> np.ndarray:
        """Swing feet should follow the commanded swing height profile."""
        target = (
            self.commands[:, cmds.IDX["foot_swing_height"], None] * K.swing_height_profile(self.phases) + C.FOOT_RADIUS
        )
        err = (self.kin.foot_pos[:, :, 2] - target) ** 2
        return np.sum(err * (1.0 - self.desired_contact), axis=1)

    def _reward_raibert_stance(self) -> np.ndarray:
        """Foot placement: commanded stance width plus a Raibert velocity offset (WTW)."""
        freq = self.commands[:, cmds.IDX["step_frequency"], None]
        half_period = 0.5 / freq
        phases = np.abs(1.0 - self.phases * 2.0) - 0.5
        width = self.commands[:, cmds.IDX["stance_width"], None]
        ys_nom = width / 2 * C.LEG_SIDE[None, :]
        yaw_lat = self.commands[:, cmds.IDX["wz"], None] * K.STANCE_LENGTH / 2 * C.LEG_FRONT[None, :]
        ys = ys_nom + phases * (self.commands[:, 1:2] + yaw_lat) * half_period
        xs = K.FOOT_NOMINAL_X[None, :] + phases * self.commands[:, 0:1] * half_period
        err = (xs - self.kin.foot_pos_yaw[..., 0]) ** 2 + (ys - self.kin.foot_pos_yaw[..., 1]) ** 2
        return np.sum(err, axis=1)

    def _reward_lin_vel_z(self) -> np.ndarray:
        return self.kin.lin_vel_yaw[:, 2] ** 2

    def _reward_ang_vel_xy(self) -> np.ndarray:
        return np.sum(self.kin.ang_vel_body[:, 0:2] ** 2, axis=1)

    def _reward_action_rate(self) -> np.ndarray:
        return np.sum((self.actions - self.last_actions) ** 2, axis=1)

    def _reward_torques(self) -> np.ndarray:
        return np.sum(self.kin.torque**2, axis=1)

    def _reward_energy(self) -> np.ndarray:
        return np.sum(np.abs(self.kin.torque * self.kin.joint_vel), axis=1)

    def _reward_joint_acc(self) -> np.ndarray:
        return np.sum(((self.kin.joint_vel - self.last_joint_vel) / self.dt) ** 2, axis=1)

    def _reward_joint_limits(self) -> np.ndarray:
        q = self.kin.joint_pos
        return np.sum(np.clip(self._soft_low - q, 0, None) + np.clip(q - self._soft_high, 0, None), axis=1)

    def _reward_collisions(self) -> np.ndarray:
        return np.sum(self.kin.leg_touch > 1.0, axis=1) + (self.kin.trunk_touch > 1.0)

    def _reward_feet_slip(self) -> np.ndarray:
        contact = self.kin.foot_force > 1.0
        return np.sum(contact * np.sum(self.kin.foot_vel[:, :, 0:2] ** 2, axis=2), axis=1)

    def _reward_termination(self) -> np.ndarray:
        return self._check_termination().astype(np.float64)

    # ------------------------------------------------------------------ termination
    def _check_termination(self) -> np.ndarray:
        return fallen(self.kin)


def tipped(kin: K.Kinematics) -> np.ndarray:
    """The robot is tipped over or collapsed, whatever its trunk touches."""
    return (np.abs(kin.roll) > 0.8) | (np.abs(kin.pitch) > 1.0) | (kin.base_pos[:, 2] < 0.12)


def fallen(kin: K.Kinematics) -> np.ndarray:
    """The robot has fallen: trunk on the ground, tipped over, or collapsed. On the walker's
    flat training ground any trunk contact is the ground; in a task scene it may be an
    object the robot walked into upright (`RobotState.tipped` tells the two apart)."""
    return (kin.trunk_touch > 1.0) | tipped(kin)


def sample_commands(rng: np.random.Generator, n: int, cfg: WalkerEnvCfg) -> np.ndarray:
    """Random 12-d commands from the training distribution."""
    low, high = cmds.COMMAND_LOW, cmds.COMMAND_HIGH
    out = rng.uniform(low, high, (n, cmds.COMMAND_DIM))
    names = list(cfg.gait_probs)
    probs = np.array([cfg.gait_probs[g] for g in names], dtype=np.float64)
    gait_ids = rng.choice(len(names), size=n, p=probs / probs.sum())
    out[:, list(cmds.GAIT_DIMS)] = np.array([cmds.GAITS[names[g]] for g in gait_ids])
    nominal = rng.uniform(size=n) < cfg.nominal_posture_prob
    posture = [cmds.IDX[k] for k in ("step_frequency", "body_height", "pitch", "stance_width", "foot_swing_height")]
    out[np.ix_(nominal, posture)] = cmds.COMMAND_NOMINAL[posture]
    standing = rng.uniform(size=n) < cfg.standing_prob
    out[standing, 0:3] = 0.0
    out[:, cmds.IDX["terminate"]] = 0.0
    return out
