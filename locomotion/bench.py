"""Benchmark the shipped walker on flat ground: tracking, falls, gait contacts, throughput.

    python -m locomotion.bench [--walker PATH] [--envs 128] [--seconds 20] [--json]

Seeded. Every env runs one 20 s episode with commands resampled every 4 s from the
training distribution and random pushes; domain randomisation and sensor noise stay on.

- Tracking RMSEs are *steady state*: the first `--settle` seconds after each command
  switch are excluded (the transient is reported separately as `*_rmse_all`), as
  REFERENCE.md advises. `*_rmse` uses the instantaneous measured value every 50 Hz step;
  `*_rmse_cycle_avg` the value averaged over one gait cycle (0.34 s), which removes the
  within-stride sway of a trotting body.
- The headline tracking keys are for the trot, the gait the tasks use (trot is the
  required gait); `*_rmse_all_gaits` and `gait_tracking[gait]` give every gait.
- Contact match: the fraction of foot-steps where measured contact (force > 1 N) equals
  the gait clock's desired contact.
- `throughput_ratio` is the full env step rate (policy + physics + observations + rewards)
  over the raw `mujoco.rollout` rate with the same models, envs, threads and states,
  measured in the same run.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import time

import numpy as np
import torch
from tqdm import tqdm

from locomotion import commands as cmds
from locomotion import constants as C
from locomotion.config import from_dict
from locomotion.env import WalkerEnvCfg, WalkerVecEnv
from locomotion.policy import load_walker

TRACKED = {"vx": "vx", "vy": "vy", "yaw": "wz", "height": "body_height", "pitch": "pitch"}
CYCLE_STEPS = 17  # one gait cycle at the nominal 3 Hz, in 50 Hz steps


def rmse(err: np.ndarray, mask: np.ndarray) -> float | None:
    """Root mean square of `err` where `mask` (NaN entries ignored); None if nothing is selected."""
    sel = np.where(mask, err, np.nan)
    return float(np.sqrt(np.nanmean(sel**2))) if np.isfinite(sel).any() else None


def gait_ids(command: np.ndarray) -> np.ndarray:
    """Index into `cmds.GAITS` of each command's gait (-1 if none matches)."""
    out = np.full(command.shape[0], -1)
    for gi, offsets in enumerate(cmds.GAITS.values()):
        out[np.all(np.isclose(command[:, list(cmds.GAIT_DIMS)], offsets), axis=1)] = gi
    return out


def moving_average(x: np.ndarray, k: int) -> np.ndarray:
    """Trailing mean over `k` steps along axis 0 (NaN where the window is incomplete or has NaN)."""
    c = np.cumsum(np.concatenate([np.zeros((1,) + x.shape[1:]), x], axis=0), axis=0)
    out = np.full(x.shape, np.nan)
    out[k - 1 :] = (c[k:] - c[:-k]) / k
    return out


def run_bench(
    walker_path: str | None = None,
    num_envs: int = 128,
    seconds: float = 20.0,
    settle_s: float = 1.0,
    seed: int = 0,
    threads: int = 2,
    resample_s: float = 4.0,
    progress: bool = True,
) -> dict:
    torch.set_num_threads(1)  # a tiny MLP: extra threads only spin against the physics pool
    policy = load_walker(walker_path)
    trained = dict(getattr(policy, "env_cfg", {}).get("env", {}))
    trained.update(
        num_envs=num_envs,
        num_threads=threads,
        seed=seed,
        episode_length_s=seconds,
        command_resample_s=resample_s,
        push_interval_s=5.0,
        standing_prob=0.05,
    )
    cfg = from_dict(
        WalkerEnvCfg, {k: v for k, v in trained.items() if k in {f.name for f in dataclasses.fields(WalkerEnvCfg)}}
    )
    torch.manual_seed(seed)
    env = WalkerVecEnv(cfg)
    steps = int(round(seconds / C.CONTROL_DT))
    settle = int(round(settle_s / C.CONTROL_DT))
    errors: dict[str, list[np.ndarray]] = {k: [] for k in TRACKED}
    gait_log: list[np.ndarray] = []
    measured_log: dict[str, list[np.ndarray]] = {k: [] for k in TRACKED}
    commanded_log: dict[str, list[np.ndarray]] = {k: [] for k in TRACKED}
    steady_masks: list[np.ndarray] = []
    match_by_gait: dict[str, list[float]] = {g: [] for g in cmds.GAITS}
    fell = np.zeros(num_envs, dtype=bool)
    alive = np.ones(num_envs, dtype=bool)  # still in its first episode
    since_switch = np.zeros(num_envs, dtype=np.int64)
    prev_cmd = env.commands.copy()
    obs = env.get_observations()
    step_time = 0.0
    for _ in tqdm(range(steps), desc="bench", unit="step", disable=not progress):
        t0 = time.perf_counter()
        with torch.inference_mode():
            actions = policy(obs["policy"])
        obs, _, dones, extras = env.step(actions)
        step_time += time.perf_counter() - t0
        dones = dones.numpy()
        time_outs = extras["time_outs"].numpy()
        fell |= alive & dones & ~time_outs
        alive &= ~dones
        # measure on the post-step state of envs that did not just reset
        kin, cmd = env.kin, env.commands
        valid = alive.copy()
        changed = np.any(np.abs(cmd - prev_cmd) > 1e-9, axis=1)
        since_switch = np.where(changed, 0, since_switch + 1)
        prev_cmd = cmd.copy()
        measured = {
            "vx": kin.lin_vel_yaw[:, 0],
            "vy": kin.lin_vel_yaw[:, 1],
            "yaw": kin.yaw_rate,
            "height": kin.base_pos[:, 2],
            "pitch": kin.pitch,
        }
        for key, dim in TRACKED.items():
            errors[key].append(np.where(valid, measured[key] - cmd[:, cmds.IDX[dim]], np.nan))
            measured_log[key].append(np.where(valid, measured[key], np.nan))
            commanded_log[key].append(cmd[:, cmds.IDX[dim]].copy())
        steady = valid & (since_switch >= settle)
        steady_masks.append(steady)
        gait_log.append(gait_ids(cmd))
        contact_ok = ((kin.foot_force > 1.0) == (env.desired_contact > 0.5)).mean(axis=1)
        for g, offsets in cmds.GAITS.items():
            sel = steady & np.all(np.isclose(cmd[:, list(cmds.GAIT_DIMS)], offsets), axis=1)
            if sel.any():
                match_by_gait[g].extend(contact_ok[sel].tolist())
    env_steps_per_s = steps * num_envs / step_time

    # Raw physics limit: the same rollout call, models, states and controls, nothing else.
    control = np.repeat((C.DEFAULT_JOINT_POS + cfg.action_scale * env.actions)[:, None, :], C.DECIMATION, axis=1)
    state = env.state.copy()
    reps = 100
    t0 = time.perf_counter()
    for _ in range(reps):
        env._rollout.rollout(
            env.models,
            env._datas,
            state,
            control,
            nstep=C.DECIMATION,
            skip_checks=True,
            state=env._out_state,
            sensordata=env._out_sensor,
        )
    physics_limit = reps * num_envs / (time.perf_counter() - t0)

    steady_all = np.array(steady_masks)
    gaits = np.array(gait_log)
    trot = gaits == list(cmds.GAITS).index("trot")
    steady_window = moving_average(steady_all.astype(float), CYCLE_STEPS) > 1 - 1e-9
    result: dict = {"gait_tracking": {g: {} for g in cmds.GAITS}}
    for key in TRACKED:
        e = np.array(errors[key])
        # headline: the trot (the gait the tasks use); every gait is reported beside it
        result[f"{key}_rmse"] = rmse(e, steady_all & trot)
        result[f"{key}_rmse_all"] = rmse(e, trot)
        # on the measured value averaged over one gait cycle (at 3 Hz: 0.34 s), which removes the
        # within-stride sway a trotting body always has
        m = moving_average(np.array(measured_log[key]), CYCLE_STEPS)
        result[f"{key}_rmse_cycle_avg"] = rmse(m - np.array(commanded_log[key]), steady_window & trot)
        result[f"{key}_rmse_all_gaits"] = rmse(e, steady_all)
        for gi, g in enumerate(cmds.GAITS):
            result["gait_tracking"][g][f"{key}_rmse"] = rmse(e, steady_all & (gaits == gi))
    result["fall_rate"] = float(fell.mean())
    result["falls"] = int(fell.sum())
    result["episodes"] = num_envs
    result["gait_contact_match"] = {g: (float(np.mean(v)) if v else None) for g, v in match_by_gait.items()}
    result["trot_contact_match"] = result["gait_contact_match"]["trot"]
    result["env_steps_per_s"] = float(env_steps_per_s)
    result["physics_steps_per_s_limit"] = float(physics_limit)
    result["throughput_ratio"] = float(env_steps_per_s / physics_limit)
    result["instability_resets"] = int(env.instability_resets)
    result["settle_s"] = settle_s
    result["num_envs"], result["threads"], result["seed"] = num_envs, threads, seed
    result["train_info"] = getattr(policy, "train_info", {})
    return result


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--walker", default=None)
    parser.add_argument("--envs", type=int, default=128)
    parser.add_argument("--seconds", type=float, default=20.0)
    parser.add_argument("--settle", type=float, default=1.0)
    parser.add_argument("--threads", type=int, default=2)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--json", action="store_true", help="print one JSON object")
    args = parser.parse_args(argv)
    result = run_bench(
        args.walker, args.envs, args.seconds, args.settle, args.seed, args.threads, progress=not args.json
    )
    if args.json:
        print(json.dumps(result))
    else:
        for k, v in result.items():
            print(f"{k:>28}: {v}")


if __name__ == "__main__":
    main()
