"""Benchmark the shipped ACD tokenizers on the held-out 15% of episodes.

    python -m acd.bench [--data data/quard] [--chunks 1,5,10] [--json] [--plot runs/acd_bench.png]

For each chunk length: reconstruction metrics (see `acd.metrics` for exact definitions;
normalised units), exact-match rate of the discrete dims (gait offsets, terminate),
`codebook_usage` (fraction of codes used per codebook on the held-out windows),
`tokens_per_chunk`, `tokens_per_command`, encode/decode throughput, and `per_task` (the
MAE, overall and per dimension, on each task's windows). The held-out
episodes are the ones the tokenizer's own training run set aside (same seeded split).
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

import numpy as np
import torch

from acd.data import dataset_episodes, split_episodes, synthetic_episodes, windows
from acd.metrics import reconstruction_metrics
from acd.tokenizer import load_tokenizer
from acd.train import code_stats
from locomotion import commands as cmds


def heldout_windows(
    data: str, chunk_len: int, seed: int = 0, val_fraction: float = 0.15, synthetic: int = 0, with_tasks: bool = False
):
    """The held-out episodes' windows (normalised); with `with_tasks`, also each window's task
    (from the episode's path `episodes/<task>/...`; "synthetic" for synthetic episodes)."""
    root = Path(data)
    if (root / "manifest.jsonl").exists() or (root / "episodes").exists():  # what ChunkDataset reads
        episodes, paths = dataset_episodes(root)
        tasks = [Path(p).parts[1] for p in paths]
    elif synthetic:
        episodes = synthetic_episodes(synthetic, seed=seed)
        tasks = ["synthetic"] * len(episodes)
    else:
        raise FileNotFoundError(f"no dataset at {root} (python -m tasks.collect)")
    _, va = split_episodes(len(episodes), val_fraction, seed)
    x = windows([episodes[i] for i in va], chunk_len)
    if not with_tasks:
        return x
    # windows() yields one window per command of each episode (stride 1), in episode order
    return x, np.concatenate([np.full(len(episodes[i]), tasks[i]) for i in va]) if len(va) else np.array([])


def bench_one(tok, x_norm: np.ndarray, repeats: int = 3, tasks: np.ndarray | None = None) -> dict:
    """Metrics of one tokenizer on windows `x_norm`; `tasks` (one per window) adds the MAE per task."""
    phys = torch.tensor(cmds.denormalize(x_norm), dtype=torch.float32)
    tokens = tok.encode(phys)
    rec = tok.decode(tokens)
    rec_norm = cmds.normalize(rec.numpy())
    m = reconstruction_metrics(x_norm, rec_norm)
    disc = list(cmds.DISCRETE_DIMS)
    exact = float(np.mean(np.isclose(rec.numpy()[..., disc], phys.numpy()[..., disc], atol=1e-6)))
    usage, perplexity = code_stats(tok.model.tokens_to_indices(tokens), tok.codebook_size)
    t0 = time.perf_counter()
    for _ in range(repeats):
        tok.encode(phys)
    enc = repeats * len(phys) / (time.perf_counter() - t0)
    t0 = time.perf_counter()
    for _ in range(repeats):
        tok.decode(tokens)
    dec = repeats * len(phys) / (time.perf_counter() - t0)
    err = np.abs(x_norm - rec_norm)
    per_dim_mae = err.mean(axis=(0, 1))
    by_task = {}
    if tasks is not None:
        for t in sorted(set(tasks.tolist())):
            e = err[tasks == t]
            by_task[t] = {
                "mae": float(e.mean()),
                "mae_per_dim": dict(zip(cmds.COMMAND_NAMES, e.mean(axis=(0, 1)).round(5).tolist(), strict=True)),
            }
    return {
        **({"per_task": by_task} if by_task else {}),
        **m,
        "discrete_exact": exact,
        "codebook_usage": float(usage.mean()),
        "codebook_usage_per_codebook": usage.tolist(),
        "perplexity_per_codebook": perplexity.tolist(),
        "tokens_per_chunk": tok.tokens_per_chunk,
        "tokens_per_command": tok.tokens_per_chunk / tok.chunk_len,
        "encode_chunks_per_s": enc,
        "decode_chunks_per_s": dec,
        "heldout_windows": len(phys),
        "mae_per_dim": dict(zip(cmds.COMMAND_NAMES, per_dim_mae.round(5).tolist(), strict=True)),
        "_rec": rec_norm,
    }


def plot(results: dict, x_by_chunk: dict, path: Path, examples: int = 3) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    dims = [d for d in range(cmds.COMMAND_DIM)]
    chunks = sorted(results)
    fig, axes = plt.subplots(len(dims), len(chunks), figsize=(4 * len(chunks), 1.3 * len(dims)), squeeze=False)
    for j, n in enumerate(chunks):
        x, rec = x_by_chunk[n], results[n]["_rec"]
        picks = np.linspace(0, len(x) - 1, examples).astype(int) if len(x) else []
        for d in dims:
            ax = axes[d, j]
            for k, i in enumerate(picks):
                t = np.arange(n) + k * (n + 1)
                ax.plot(t, x[i, :, d], "k-", lw=1, marker="o", ms=2)
                ax.plot(t, rec[i, :, d], "C1--", lw=1, marker="x", ms=3)
            ax.set_ylim(-1.1, 1.1)  # the whole normalised range, so errors show at their true size
            ax.set_yticks([])
            ax.set_xticks([])
            if j == 0:
                ax.set_ylabel(cmds.COMMAND_NAMES[d], rotation=0, ha="right", fontsize=7)
        axes[0, j].set_title(f"chunk {n} (black original, orange recon.)", fontsize=8)
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=100)
    plt.close(fig)


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--data", default="data/quard")
    parser.add_argument("--chunks", default="1,5,10")
    parser.add_argument("--tokenizer-dir", default=None, help="directory with acd_chunk<N>.pt (default: shipped)")
    parser.add_argument("--plot", type=Path, default=Path("runs/acd_bench.png"))
    parser.add_argument("--json", action="store_true")
    args = parser.parse_args(argv)
    torch.manual_seed(0)
    results, xs = {}, {}
    for n in [int(c) for c in args.chunks.split(",")]:
        source = Path(args.tokenizer_dir) / f"acd_chunk{n}.pt" if args.tokenizer_dir else n
        tok = load_tokenizer(source)
        xs[n], tasks = heldout_windows(args.data, n, with_tasks=True)
        results[n] = bench_one(tok, xs[n], tasks=tasks)
    plot(results, xs, args.plot)
    out = {f"chunk{n}": {k: v for k, v in r.items() if not k.startswith("_")} for n, r in results.items()}
    out["plot"] = str(args.plot)
    if args.json:
        print(json.dumps(out))
    else:
        for n, r in out.items():
            print(n, r)


if __name__ == "__main__":
    main()
