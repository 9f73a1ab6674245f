"""Training data for ACD: sliding windows of normalised commands, split 85/15 by episode.

Real data comes from the expert dataset (`tasks.collect`); `synthetic_episodes` makes
expert-like command sequences (piecewise targets reached through a first-order lag)
for tests and for a quick preset when no dataset exists.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from locomotion import commands as cmds


def synthetic_episodes(n: int, seed: int = 0, length: int = 600) -> list[np.ndarray]:
    rng = np.random.default_rng(seed)
    episodes = []
    idx = cmds.IDX
    for _ in range(n):
        cmd = cmds.make_command("trot")
        target = cmd.copy()
        out = np.zeros((length, cmds.COMMAND_DIM))
        for t in range(length):
            if t % int(rng.integers(25, 120)) == 0:
                target = cmd.copy()
                target[idx["vx"]] = rng.choice([0.0, rng.uniform(0.2, 0.8), rng.uniform(-0.3, 0.0)])
                target[idx["vy"]] = rng.choice([0.0, 0.0, rng.uniform(-0.3, 0.3)])
                target[idx["wz"]] = rng.uniform(-1, 1) * rng.choice([0.0, 1.0])
                target[idx["body_height"]] = rng.choice([0.30, 0.30, 0.20])
                target[idx["pitch"]] = rng.choice([0.0, 0.0, 0.0, 0.4])
            cmd = cmd + 0.15 * (target - cmd)
            for d in cmds.DISCRETE_DIMS:
                cmd[d] = target[d]
            out[t] = cmd
        out[-1, idx["terminate"]] = 1.0
        episodes.append(np.clip(out, cmds.COMMAND_LOW, cmds.COMMAND_HIGH))
    return episodes


def dataset_episodes(root: str | Path) -> tuple[list[np.ndarray], list[str]]:
    """Command arrays (and ids) of the successful episodes in a collected dataset."""
    from tasks.dataset import ChunkDataset

    ds = ChunkDataset(root, chunk_len=1, commands_only=True)
    return [ep.commands.astype(np.float64) for ep in ds.episodes], [e["path"] for e in ds.entries]


def split_episodes(n: int, val_fraction: float = 0.15, seed: int = 0) -> tuple[np.ndarray, np.ndarray]:
    """Deterministic episode-level split (indices for train, validation)."""
    perm = np.random.default_rng(seed).permutation(n)
    n_val = max(1, int(round(n * val_fraction))) if n > 1 else 0
    return np.sort(perm[n_val:]), np.sort(perm[:n_val])


def windows(episodes: list[np.ndarray], chunk_len: int, stride: int = 1) -> np.ndarray:
    """All length-`chunk_len` windows (padded at the end with the final command), normalised."""
    out = []
    for ep in episodes:
        padded = np.concatenate([ep, np.repeat(ep[-1:], chunk_len - 1, axis=0)], axis=0)
        view = np.lib.stride_tricks.sliding_window_view(padded, (chunk_len, cmds.COMMAND_DIM))[:, 0]
        out.append(view[::stride])
    if not out:
        return np.zeros((0, chunk_len, cmds.COMMAND_DIM), np.float32)
    return cmds.normalize(np.concatenate(out, axis=0)).astype(np.float32)
