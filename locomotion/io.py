"""Small shared helpers for files every stage writes: atomic torch saves, checked loads, a train CLI."""

from __future__ import annotations

import argparse
from collections.abc import Callable
from pathlib import Path
from typing import Any

import torch


def atomic_torch_save(obj: Any, path: str | Path) -> Path:
    """`torch.save` to a temporary name, then rename: a crash never leaves a half-written file."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(path.name + ".tmp")
    torch.save(obj, tmp)
    tmp.replace(path)
    return path


def save_resume_checkpoint(
    path: str | Path, model: torch.nn.Module, optimizer: torch.optim.Optimizer, best: float, elapsed: float, **extra
) -> Path:
    """The state a `--resume` continues from (model, optimiser, best score, seconds spent,
    plus the stage's own keys: its step or epoch), written atomically."""
    blob = {"model": model.state_dict(), "optimizer": optimizer.state_dict(), "best": best, "elapsed": elapsed}
    return atomic_torch_save({**blob, **extra}, path)


def adamw(params, lr: float, weight_decay: float = 0.01) -> torch.optim.AdamW:
    """AdamW with PyTorch's fused kernel where the parameters' device has one (CPU, CUDA).

    Why: the default on a CPU steps each parameter tensor with a handful of small ops; in
    quart-online-10's training step (fp32, a CPU without bf16 units) the optimiser took 47-49
    of 368-379 ms, fused 17-18 (`scripts/train_step_time.py`; BENCHMARKS.md, "Anticipated
    balls", its "Fused AdamW" part). The update is the same up to float rounding; a `--resume`
    checkpoint of either kind loads into the other."""
    params = list(params)
    fused = bool(params) and all(p.device.type in ("cpu", "cuda") and p.dtype.is_floating_point for p in params)
    return torch.optim.AdamW(params, lr=lr, weight_decay=weight_decay, fused=fused or None)


class CheckpointError(RuntimeError):
    """A checkpoint file is missing, corrupt, of the wrong kind, or does not fit the model it is
    loaded into (the walker's file, a `--resume` checkpoint)."""


def load_resume_checkpoint(
    run: str | Path, model: torch.nn.Module, optimizer: torch.optim.Optimizer, device: str | torch.device = "cpu"
) -> dict:
    """The counterpart of `save_resume_checkpoint` for `--resume`: loads `run`/checkpoint.pt into
    `model` and `optimizer` and returns it (the stage reads its step or epoch, best and elapsed).
    A missing file is `FileNotFoundError`; a corrupt one, or one written for another config (other
    shapes), is `CheckpointError` naming the file; the file itself is left as it is."""
    ckpt = Path(run) / "checkpoint.pt"
    if not ckpt.exists():
        raise FileNotFoundError(f"--resume: no checkpoint at {ckpt}")
    try:
        blob = torch.load(ckpt, map_location=device, weights_only=True)
    except Exception as exc:  # noqa: BLE001 - any unpickling failure means a bad file
        raise CheckpointError(f"--resume: {ckpt} is corrupt or not a torch file: {exc}") from exc
    try:
        model.load_state_dict(blob["model"])
        optimizer.load_state_dict(blob["optimizer"])
    except (KeyError, RuntimeError, ValueError, TypeError) as exc:
        raise CheckpointError(
            f"--resume: {ckpt} does not fit this run's model or optimiser (written with another config? "
            f"start a new train.experiment instead): {exc}"
        ) from exc
    return blob


def load_checked(path: str | Path, fmt: str, error: type[Exception], what: str, hint: str = "") -> dict:
    """`torch.load(weights_only=True)` a dict tagged ``format=fmt``; any problem is `error` naming the file."""
    path = Path(path)
    if not path.is_file():
        raise error(f"{what} not found: {path}" + (f" ({hint})" if hint else ""))
    try:
        blob = torch.load(path, map_location="cpu", weights_only=True)
    except Exception as exc:  # noqa: BLE001 - any unpickling failure means a bad file
        raise error(f"{what} {path} is corrupt or not a torch file: {exc}") from exc
    if not isinstance(blob, dict) or blob.get("format") != fmt:
        raise error(f"{path} is not a valid {what} file (expected format {fmt!r})")
    return blob


def halve(state: dict[str, torch.Tensor], keep: Callable[[str], bool] = lambda k: False) -> dict[str, torch.Tensor]:
    """Float tensors to float16 for shipping (except keys where `keep(key)`), detached CPU copies."""
    return {
        k: (v.half() if v.is_floating_point() and not keep(k) else v).detach().cpu().clone() for k, v in state.items()
    }


def training_cli(
    doc: str | None, cfg_cls: type, default_config: str, train: Callable[..., Any], argv: list[str] | None = None
) -> None:
    """The shared `python -m <stage>.train --config FILE [key=value ...] [--resume]` entry point."""
    from locomotion.config import load_config

    parser = argparse.ArgumentParser(description=doc, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--config", default=default_config)
    parser.add_argument("--resume", action="store_true", help="continue from the run's checkpoint")
    parser.add_argument("overrides", nargs="*", help="key=value overrides, e.g. train.epochs=5")
    args = parser.parse_args(argv)
    train(load_config(cfg_cls, args.config, args.overrides), resume=args.resume)
