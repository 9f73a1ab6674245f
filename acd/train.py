"""Train an ACD tokenizer on sliding windows of expert commands.

    python -m acd.train --config configs/acd_chunk10.yaml [key=value ...] [--resume]

Windows come from the successful episodes of `train.data` (a `tasks.collect` dataset),
split 85/15 by episode; with `train.synthetic_episodes > 0` and no dataset, synthetic
expert-like sequences are used instead (tests, quick preset). Loss = reconstruction MSE
(normalised units) + commitment; AdamW with cosine decay by epoch. TensorBoard: losses,
lr, validation MAE, codebook usage and perplexity per codebook. Checkpoints every epoch
(atomic), `--resume`; the best-validation model is exported to `train.export`.

With `train.decoder_from: <tokenizer file>` only that tokenizer's decoder is trained, with
a weighted L1 loss (the error the planners are scored by) on its fixed codes: every chunk
keeps its tokens, so planners trained on them stay valid with the result (it records the
file's fingerprint, `ACDTokenizer.same_tokens_as`), and decode them more exactly:

    python -m acd.train --config configs/acd_chunk10_decoder.yaml
"""

from __future__ import annotations

import json
import math
import time
from dataclasses import asdict, dataclass, field
from pathlib import Path

import numpy as np
import torch
from torch.utils.tensorboard import SummaryWriter
from tqdm import tqdm

from acd.data import dataset_episodes, split_episodes, synthetic_episodes, windows
from acd.metrics import reconstruction_metrics
from acd.model import ACDConfig, ACDModel
from acd.tokenizer import ACDTokenizer, load_tokenizer
from locomotion.config import RunCfg
from locomotion.io import adamw, load_resume_checkpoint, save_resume_checkpoint, training_cli


@dataclass
class ACDTrainCfg(RunCfg):
    experiment: str = "acd_chunk10"
    synthetic_episodes: int = 0
    epochs: int = 50
    batch_size: int = 1024
    lr: float = 3e-4
    weight_decay: float = 1e-4
    val_fraction: float = 0.15
    window_stride: int = 1
    min_lr_ratio: float = 0.05  # cosine decay over `epochs` to lr * min_lr_ratio
    decoder_from: str = ""  # a tokenizer file: fine-tune only its decoder (L1), its tokens unchanged


def lr_at_epoch(epoch: int, tc: ACDTrainCfg) -> float:
    """Cosine decay by epoch: a function of the epoch alone, so `--resume` keeps the schedule."""
    progress = min(1.0, epoch / max(1, tc.epochs - 1))
    return tc.lr * (tc.min_lr_ratio + (1 - tc.min_lr_ratio) * 0.5 * (1 + math.cos(math.pi * progress)))


@dataclass
class ACDRunConfig:
    model: ACDConfig = field(default_factory=ACDConfig)
    train: ACDTrainCfg = field(default_factory=ACDTrainCfg)


def load_episodes(cfg: ACDTrainCfg) -> tuple[list[np.ndarray], str]:
    root = Path(cfg.data)
    if (root / "manifest.jsonl").exists():
        eps, _ = dataset_episodes(root)
        if eps:
            return eps, f"dataset {root} ({len(eps)} episodes)"
    if cfg.synthetic_episodes > 0:
        return synthetic_episodes(cfg.synthetic_episodes, seed=cfg.seed), f"synthetic ({cfg.synthetic_episodes})"
    raise FileNotFoundError(
        f"no dataset at {root}; collect one (python -m tasks.collect) or set train.synthetic_episodes"
    )


def code_stats(indices: torch.Tensor, codebook_size: int) -> tuple[np.ndarray, np.ndarray]:
    """Per codebook: fraction of codes used, perplexity. `indices` [B, C, N_q]."""
    flat = indices.reshape(-1, indices.shape[-1])
    usage, perplexity = [], []
    for q in range(flat.shape[1]):
        counts = torch.bincount(flat[:, q], minlength=codebook_size).double()
        p = counts / counts.sum()
        usage.append(float((counts > 0).double().mean()))
        nz = p[p > 0]
        perplexity.append(float(torch.exp(-(nz * nz.log()).sum())))
    return np.array(usage), np.array(perplexity)


@torch.no_grad()
def code_indices(model: ACDModel, data: torch.Tensor, batch: int = 4096) -> torch.Tensor:
    """[B, C, N_q] codes of normalised chunks, computed in eval mode (no codebook update)."""
    model.eval()
    return torch.cat([model(data[i : i + batch])[1] for i in range(0, len(data), batch)])


def load_parent(cfg: ACDRunConfig) -> ACDTokenizer:
    """The tokenizer whose decoder `train.decoder_from` fine-tunes; its model must be `cfg.model`."""
    parent = load_tokenizer(cfg.train.decoder_from)
    if asdict(parent.cfg) != asdict(cfg.model):
        raise ValueError(
            f"train.decoder_from {cfg.train.decoder_from}: its model config {asdict(parent.cfg)} is not "
            f"the run's model config {asdict(cfg.model)}"
        )
    return parent


@torch.no_grad()
def evaluate(model: ACDModel, data: torch.Tensor, batch: int = 4096) -> tuple[dict, np.ndarray, np.ndarray]:
    model.eval()
    recs, idxs = [], []
    for i in range(0, len(data), batch):
        r, ind, _ = model(data[i : i + batch])
        recs.append(r.clamp(-1, 1))
        idxs.append(ind)
    model.train()
    rec = torch.cat(recs)
    metrics = reconstruction_metrics(data.cpu().numpy(), rec.cpu().numpy())
    usage, perplexity = code_stats(torch.cat(idxs), model.cfg.codebook_size)
    return metrics, usage, perplexity


def train(cfg: ACDRunConfig, resume: bool = False) -> Path:
    tc = cfg.train
    torch.manual_seed(tc.seed)
    torch.set_num_threads(tc.torch_threads)
    run = Path(tc.log_root) / tc.experiment
    run.mkdir(parents=True, exist_ok=True)
    episodes, source = load_episodes(tc)
    tr_idx, va_idx = split_episodes(len(episodes), tc.val_fraction, tc.seed)
    train_x = torch.tensor(windows([episodes[i] for i in tr_idx], cfg.model.chunk_len, tc.window_stride))
    val_x = torch.tensor(windows([episodes[i] for i in va_idx], cfg.model.chunk_len, 1))
    print(f"ACD chunk {cfg.model.chunk_len}: {source}; {len(train_x)} train / {len(val_x)} val windows")
    device = torch.device(tc.device)
    train_x, val_x = train_x.to(device), val_x.to(device)
    parent = load_parent(cfg) if tc.decoder_from else None
    model = (parent.model if parent is not None else ACDModel(cfg.model)).to(device)
    params = model.decoder_parameters() if parent is not None else list(model.parameters())
    model.requires_grad_(parent is None)
    for p in params:
        p.requires_grad_(True)
    opt = adamw(params, lr=tc.lr, weight_decay=tc.weight_decay)
    start_epoch, best, elapsed0 = 0, math.inf, 0.0
    ckpt = run / "checkpoint.pt"
    if resume:
        blob = load_resume_checkpoint(run, model, opt, device)
        start_epoch, best, elapsed0 = blob["epoch"] + 1, blob["best"], blob["elapsed"]
        print(f"resumed at epoch {start_epoch}")
    lineage: dict = {}
    if parent is not None:
        lineage = {"decoder_finetuned_from": {**parent.lineage(), "path": str(tc.decoder_from)}}
        train_codes = code_indices(model, train_x)
        print(f"fine-tuning the decoder of {tc.decoder_from} (its {len(params)} tensors; tokens fixed)")
    writer = SummaryWriter(str(run))
    gen = torch.Generator(device="cpu").manual_seed(tc.seed + start_epoch)
    t0 = time.time()
    steps_per_epoch = max(1, math.ceil(len(train_x) / tc.batch_size))
    for epoch in range(start_epoch, tc.epochs):
        if elapsed0 + time.time() - t0 > tc.max_minutes * 60:
            print("time budget reached")
            break
        for group in opt.param_groups:
            group["lr"] = lr_at_epoch(epoch, tc)
        writer.add_scalar("train/lr", opt.param_groups[0]["lr"], epoch)
        perm = torch.randperm(len(train_x), generator=gen).to(device)
        # every epoch (saving the best model puts it in eval mode, which would stop the
        # codebooks' EMA updates); a decoder fine-tune keeps the quantiser in eval mode
        model.train()
        if parent is not None:
            model.rvq.eval()
        bar = tqdm(range(steps_per_epoch), desc=f"epoch {epoch}", leave=False)
        for b in bar:
            rows = perm[b * tc.batch_size : (b + 1) * tc.batch_size]
            if parent is None:
                loss, parts = model.loss(train_x[rows])
                scalars = {"mse": parts["mse"], "commitment": parts["commitment"]}
            else:
                loss, parts = model.decoder_loss(train_codes[rows], train_x[rows])
                scalars = {"mae": parts["mae"]}
            opt.zero_grad(set_to_none=True)
            loss.backward()
            opt.step()
            step = epoch * steps_per_epoch + b
            if b % 10 == 0:
                writer.add_scalar("loss/total", loss.item(), step)
                for k, v in scalars.items():
                    writer.add_scalar(f"loss/{k}", v.item(), step)
                bar.set_postfix({k: f"{v.item():.2e}" for k, v in scalars.items()})
        metrics, usage, perplexity = evaluate(model, val_x)
        for k in ("mae", "psnr", "uqi", "aki"):
            writer.add_scalar(f"val/{k}", metrics[k], epoch)
        for q, (u, p) in enumerate(zip(usage, perplexity, strict=True)):
            writer.add_scalar(f"codebook/usage_{q}", u, epoch)
            writer.add_scalar(f"codebook/perplexity_{q}", p, epoch)
        writer.flush()
        print(f"epoch {epoch}: val mae {metrics['mae']:.4f} psnr {metrics['psnr']:.1f} usage {usage.round(2)}")
        if metrics["mae"] < best:
            best = metrics["mae"]
            info = {
                "epoch": epoch,
                "val": metrics,
                "usage": usage.tolist(),
                "source": source,
                "train_windows": len(train_x),
                "val_windows": len(val_x),
                "val_episodes": [int(i) for i in va_idx],
                **lineage,
            }
            tok = ACDTokenizer(model)
            if parent is not None and tok.token_fingerprint() != lineage["decoder_finetuned_from"]["token_fingerprint"]:
                raise RuntimeError("the decoder fine-tune changed the weights that decide the tokens")
            tok.save(run / "tokenizer.pt", info=info)
        elapsed = elapsed0 + time.time() - t0
        save_resume_checkpoint(ckpt, model, opt, best, elapsed, epoch=epoch, config=json.dumps(asdict(cfg)))
    writer.close()
    if tc.export and (run / "tokenizer.pt").exists():
        Path(tc.export).parent.mkdir(parents=True, exist_ok=True)
        Path(tc.export).write_bytes((run / "tokenizer.pt").read_bytes())
        print(f"exported {tc.export}")
    return run


def main(argv: list[str] | None = None) -> None:
    training_cli(__doc__, ACDRunConfig, "configs/acd_chunk10.yaml", train, argv)


if __name__ == "__main__":
    main()
