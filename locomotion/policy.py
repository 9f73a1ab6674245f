"""The frozen walker policy: a small MLP with its observation normaliser.

The shipped file (`locomotion/assets/walker.pt`) is a plain dict of tensors and
primitive values, loaded with `torch.load(weights_only=True)`:
``{"format": WALKER_FORMAT, "obs_dim", "hidden_dims", "activation", "state_dict",
"env_cfg", "train_info"}``.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np
import torch
from torch import nn

from locomotion import constants as C
from locomotion.io import CheckpointError, load_checked
from locomotion.kinematics import ACTOR_OBS_DIM

WALKER_FORMAT = "quart-walker-v1"
SHIPPED_WALKER = Path(__file__).parent / "assets" / "walker.pt"


class WalkerPolicy(nn.Module):
    """obs (ACTOR_OBS_DIM) -> joint-target offsets (12), deterministic."""

    def __init__(
        self, obs_dim: int = ACTOR_OBS_DIM, hidden_dims: tuple[int, ...] = (256, 128, 64), activation: str = "elu"
    ) -> None:
        super().__init__()
        acts = {"elu": nn.ELU, "relu": nn.ReLU, "tanh": nn.Tanh}
        if activation not in acts:
            raise ValueError(f"unknown activation {activation!r}")
        layers: list[nn.Module] = []
        dims = [obs_dim, *hidden_dims]
        for a, b in zip(dims[:-1], dims[1:], strict=True):
            layers += [nn.Linear(a, b), acts[activation]()]
        layers.append(nn.Linear(dims[-1], C.NUM_JOINTS))
        self.mlp = nn.Sequential(*layers)
        self.register_buffer("obs_mean", torch.zeros(obs_dim))
        self.register_buffer("obs_std", torch.ones(obs_dim))
        self.obs_dim, self.hidden_dims, self.activation = obs_dim, tuple(hidden_dims), activation

    def forward(self, obs: torch.Tensor) -> torch.Tensor:
        return self.mlp((obs - self.obs_mean) / (self.obs_std + 1e-2))

    @torch.no_grad()
    def act(self, obs: np.ndarray) -> np.ndarray:
        """numpy (n, obs_dim) -> numpy (n, 12) actions."""
        x = torch.as_tensor(obs, dtype=torch.float32, device=self.obs_mean.device)
        return self(x).cpu().numpy().astype(np.float64)


def policy_from_rsl_actor(
    actor_state: dict[str, torch.Tensor], hidden_dims: tuple[int, ...], activation: str
) -> WalkerPolicy:
    """Convert an rsl-rl `MLPModel` actor state dict into a `WalkerPolicy`."""
    obs_dim = actor_state["mlp.0.weight"].shape[1]
    policy = WalkerPolicy(obs_dim, hidden_dims, activation)
    mlp_state = {k[len("mlp.") :]: v for k, v in actor_state.items() if k.startswith("mlp.")}
    policy.mlp.load_state_dict(mlp_state)
    if "obs_normalizer._mean" in actor_state:
        policy.obs_mean.copy_(actor_state["obs_normalizer._mean"].reshape(-1))
        policy.obs_std.copy_(actor_state["obs_normalizer._std"].reshape(-1))
    return policy


def save_walker(
    path: str | Path, policy: WalkerPolicy, env_cfg: dict[str, Any], train_info: dict[str, Any], half: bool = False
) -> None:
    """Atomically write the shipped-walker file (optionally in float16)."""
    state = {
        k: (v.half() if half and k.startswith("mlp.") else v).cpu().clone() for k, v in policy.state_dict().items()
    }
    blob = {
        "format": WALKER_FORMAT,
        "obs_dim": policy.obs_dim,
        "hidden_dims": list(policy.hidden_dims),
        "activation": policy.activation,
        "state_dict": state,
        "env_cfg": env_cfg,
        "train_info": train_info,
    }
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_suffix(path.suffix + ".tmp")
    torch.save(blob, tmp)
    tmp.replace(path)


def load_walker(path: str | Path | None = None, device: str = "cpu") -> WalkerPolicy:
    """Load the frozen walker; a missing, corrupt or foreign file is a `CheckpointError` naming it."""
    path = Path(path) if path is not None else SHIPPED_WALKER
    blob = load_checked(path, WALKER_FORMAT, CheckpointError, "walker checkpoint")
    if blob["obs_dim"] != ACTOR_OBS_DIM:
        raise CheckpointError(f"{path}: observation size {blob['obs_dim']} does not match this code's {ACTOR_OBS_DIM}")
    policy = WalkerPolicy(blob["obs_dim"], tuple(blob["hidden_dims"]), blob["activation"])
    try:
        policy.load_state_dict({k: v.float() for k, v in blob["state_dict"].items()})
    except RuntimeError as exc:
        raise CheckpointError(f"{path}: weights do not match the walker network: {exc}") from exc
    policy.env_cfg = blob.get("env_cfg", {})  # type: ignore[attr-defined]
    policy.train_info = blob.get("train_info", {})  # type: ignore[attr-defined]
    return policy.to(device).eval()
