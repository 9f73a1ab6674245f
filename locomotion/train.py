"""Train the walker with PPO (rsl-rl `OnPolicyRunner`).

    python -m locomotion.train --config configs/walker.yaml [key=value ...] [--resume]

Logs TensorBoard scalars and checkpoints to ``runs/<experiment>/``; ``--resume``
continues from the newest checkpoint there. ``train.max_minutes`` bounds wall-clock
time; at the end the deployable policy is exported to ``<run>/walker.pt`` (and to
``--export PATH`` if given, e.g. the shipped ``locomotion/assets/walker.pt``).
"""

from __future__ import annotations

import argparse
import re
import time
from dataclasses import dataclass, field
from pathlib import Path

import torch
import yaml
from rsl_rl.runners import OnPolicyRunner

from locomotion.config import load_config, to_dict
from locomotion.env import WalkerEnvCfg, WalkerVecEnv
from locomotion.policy import policy_from_rsl_actor, save_walker


@dataclass
class PPOCfg:
    learning_rate: float = 1e-3
    schedule: str = "adaptive"
    desired_kl: float = 0.01
    num_learning_epochs: int = 5
    num_mini_batches: int = 4
    clip_param: float = 0.2
    gamma: float = 0.99
    lam: float = 0.95
    entropy_coef: float = 0.01
    value_loss_coef: float = 1.0
    max_grad_norm: float = 1.0


@dataclass
class TrainCfg:
    experiment: str = "walker"
    log_root: str = "runs"
    max_iterations: int = 3000
    max_minutes: float = 80.0
    num_steps_per_env: int = 24
    save_interval: int = 50
    actor_hidden_dims: list[int] = field(default_factory=lambda: [256, 128, 64])
    critic_hidden_dims: list[int] = field(default_factory=lambda: [256, 128, 64])
    activation: str = "elu"
    init_noise_std: float = 1.0
    min_noise_std: float = 0.05
    device: str = "cpu"
    torch_threads: int = 2
    algorithm: PPOCfg = field(default_factory=PPOCfg)


@dataclass
class WalkerConfig:
    env: WalkerEnvCfg = field(default_factory=WalkerEnvCfg)
    train: TrainCfg = field(default_factory=TrainCfg)


def rsl_train_cfg(cfg: TrainCfg) -> dict:
    """The rsl-rl runner config dict for our train config."""
    dist = {
        "class_name": "GaussianDistribution",
        "init_std": cfg.init_noise_std,
        "std_range": (cfg.min_noise_std, 10.0),
    }
    return {
        "num_steps_per_env": cfg.num_steps_per_env,
        "save_interval": cfg.save_interval,
        "obs_groups": {"actor": ["policy"], "critic": ["critic"]},
        "actor": {
            "class_name": "MLPModel",
            "hidden_dims": list(cfg.actor_hidden_dims),
            "activation": cfg.activation,
            "obs_normalization": True,
            "distribution_cfg": dist,
        },
        "critic": {
            "class_name": "MLPModel",
            "hidden_dims": list(cfg.critic_hidden_dims),
            "activation": cfg.activation,
            "obs_normalization": True,
        },
        "algorithm": {"class_name": "PPO", **to_dict(cfg.algorithm)},
        "logger": "tensorboard",
    }


def latest_checkpoint(run_dir: Path) -> Path | None:
    ckpts = sorted(run_dir.glob("model_*.pt"), key=lambda p: int(re.findall(r"\d+", p.stem)[-1]))
    return ckpts[-1] if ckpts else None


def export_policy(runner: OnPolicyRunner, cfg: WalkerConfig, path: Path, info: dict) -> None:
    actor_state = runner.alg.get_policy().state_dict()
    policy = policy_from_rsl_actor(actor_state, tuple(cfg.train.actor_hidden_dims), cfg.train.activation)
    save_walker(path, policy, to_dict(cfg), info, half=True)


def export_checkpoint(checkpoint: Path, cfg: WalkerConfig, out: Path) -> None:
    """Write a deployable walker from an rsl-rl training checkpoint (e.g. an intermediate one)."""
    blob = torch.load(checkpoint, map_location="cpu", weights_only=False)
    policy = policy_from_rsl_actor(blob["actor_state_dict"], tuple(cfg.train.actor_hidden_dims), cfg.train.activation)
    info = dict(blob.get("infos") or {})
    info["checkpoint"] = checkpoint.name
    save_walker(out, policy, to_dict(cfg), info, half=True)


def train(cfg: WalkerConfig, resume: bool = False, export: Path | None = None) -> Path:
    torch.manual_seed(cfg.env.seed)
    torch.set_num_threads(cfg.train.torch_threads)
    run_dir = Path(cfg.train.log_root) / cfg.train.experiment
    run_dir.mkdir(parents=True, exist_ok=True)
    (run_dir / "config.yaml").write_text(yaml.safe_dump(to_dict(cfg), sort_keys=False))
    env = WalkerVecEnv(cfg.env, device=cfg.train.device)
    runner = OnPolicyRunner(env, rsl_train_cfg(cfg.train), log_dir=str(run_dir), device=cfg.train.device)
    prior_seconds, prior_samples = 0.0, 0
    if resume:
        ckpt = latest_checkpoint(run_dir)
        if ckpt is None:
            raise FileNotFoundError(f"--resume: no checkpoint in {run_dir}")
        infos = runner.load(str(ckpt)) or {}
        prior_seconds, prior_samples = infos.get("wall_seconds", 0.0), infos.get("samples", 0)
        runner.current_learning_iteration += 1
        print(f"resumed from {ckpt} at iteration {runner.current_learning_iteration}")
    samples_per_it = cfg.train.num_steps_per_env * cfg.env.num_envs
    start = time.time()
    chunk = max(1, cfg.train.save_interval)
    while runner.current_learning_iteration < cfg.train.max_iterations:
        elapsed_min = (prior_seconds + time.time() - start) / 60
        if elapsed_min >= cfg.train.max_minutes:
            print(f"time budget reached ({elapsed_min:.1f} min)")
            break
        n = min(chunk, cfg.train.max_iterations - runner.current_learning_iteration)
        it0 = runner.current_learning_iteration
        runner.learn(num_learning_iterations=n, init_at_random_ep_len=(it0 == 0))
        runner.current_learning_iteration += 1
        done_its = runner.current_learning_iteration
        info = {
            "wall_seconds": prior_seconds + time.time() - start,
            "samples": prior_samples + n * samples_per_it,
            "iterations": done_its,
            "instability_resets": env.instability_resets,
        }
        prior_samples += n * samples_per_it
        ckpt = run_dir / f"model_{done_its - 1}.pt"
        runner.save(str(ckpt), infos=info)
    info = {
        "wall_seconds": prior_seconds + time.time() - start,
        "samples": prior_samples,
        "iterations": runner.current_learning_iteration,
        "instability_resets": env.instability_resets,
    }
    export_policy(runner, cfg, run_dir / "walker.pt", info)
    if export is not None:
        export_policy(runner, cfg, export, info)
    print(f"exported walker ({info['samples']} samples, {info['wall_seconds'] / 60:.1f} min) to {run_dir}")
    return run_dir


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--config", default="configs/walker.yaml")
    parser.add_argument("--resume", action="store_true", help="continue from the newest checkpoint of the run")
    parser.add_argument("--export", type=Path, default=None, help="also write the deployable walker here")
    parser.add_argument(
        "--export-checkpoint",
        type=Path,
        default=None,
        help="do not train: convert this rsl-rl checkpoint into a walker file at --export",
    )
    parser.add_argument("overrides", nargs="*", help="key=value overrides, e.g. env.num_envs=64")
    args = parser.parse_args(argv)
    cfg = load_config(WalkerConfig, args.config, args.overrides)
    if args.export_checkpoint is not None:
        if args.export is None:
            parser.error("--export-checkpoint needs --export PATH")
        export_checkpoint(args.export_checkpoint, cfg, args.export)
        return
    train(cfg, resume=args.resume, export=args.export)


if __name__ == "__main__":
    main()
