"""Where does a planner training step's time go? Times each part of `vla.train`'s main loop.

    python scripts/train_step_time.py --config configs/vla_quart-online-10.yaml --optimizer default,fused --json
    python scripts/train_step_time.py --optimizer fused --attention sdpa,training --repeats 6 --json
    python scripts/train_step_time.py --optimizer fused --compile off,on --repeats 6 --steps 40 --json

For each optimiser and attention kernel (comma-separated; every pair run alternately `--repeats`
times), `--steps` steps of
the config's main loop on a subset of its training episodes (`--episodes` per data root:
the parts' times hardly depend on the data's size, and loading all of it takes a minute),
after `--warmup` untimed ones: the mean milliseconds of drawing the batch (with
augmentation), the forward pass and loss, the backward pass, the optimiser step with
gradient clipping, the weight-average update, and steps per second. `--attention`: "training"
is the trainer's own choice (`vla.train.training_attention`: SDPA's math backend in float32 on a
CPU), "sdpa" SDPA's default kernel (on a CPU its flash kernel). `--compile`: "on" runs the
step's passes through `torch.compile` as `train.compile` does (compiled once, before the first
run; the forward and backward parts are then the compiled graphs'). Precision as
`train.precision` resolves on this machine. Throw-away timing loops gave these figures
first (BENCHMARKS.md, "Planner training on a CPU without bf16 units").
"""

from __future__ import annotations

import argparse
import json
import time
from contextlib import nullcontext
from dataclasses import replace

import numpy as np
import torch
from torch.optim.swa_utils import AveragedModel, get_ema_multi_avg_fn

import vla.train
from locomotion.config import load_config
from locomotion.io import adamw
from vla.bench import cpu_model
from vla.data import PlannerData
from vla.planner import build
from vla.text import COLOUR_VARIANTS, make_text_encoder
from vla.train import VLARunConfig, compiled_loss, episode_split, resolve_precision, sample_batch

PARTS = ("batch_ms", "forward_ms", "backward_ms", "optimizer_ms", "average_ms")


def make_optimizer(kind: str, model: torch.nn.Module, lr: float, weight_decay: float) -> torch.optim.Optimizer:
    if kind == "fused":
        return adamw(model.parameters(), lr=lr, weight_decay=weight_decay)
    if kind == "default":  # PyTorch's choice on this device (per-tensor steps on a CPU)
        return torch.optim.AdamW(model.parameters(), lr=lr, weight_decay=weight_decay)
    raise ValueError(f"--optimizer: unknown kind {kind!r} (default, fused)")


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--config", default="configs/vla_quart-online-10.yaml")
    parser.add_argument("--optimizer", default="default,fused")
    parser.add_argument("--attention", default="training", help="training (vla.train's choice), sdpa, or both")
    parser.add_argument("--compile", default="off", help="off (eager), on (train.compile), or off,on")
    parser.add_argument("--steps", type=int, default=30)
    parser.add_argument("--warmup", type=int, default=5)
    parser.add_argument("--repeats", type=int, default=2)
    parser.add_argument("--episodes", type=int, default=60, help="training episodes per data root")
    parser.add_argument("--threads", type=int, default=2)
    parser.add_argument("--json", action="store_true")
    args = parser.parse_args(argv)
    for kind in args.optimizer.split(","):
        if kind not in ("default", "fused"):
            raise SystemExit(f"--optimizer: unknown kind {kind!r} (default, fused)")
    attentions = {"training": vla.train.training_attention, "sdpa": lambda device, precision: nullcontext()}
    for kind in args.attention.split(","):
        if kind not in attentions:
            raise SystemExit(f"--attention: unknown kind {kind!r} (training, sdpa)")
    compiles = args.compile.split(",")
    if any(c not in ("off", "on") for c in compiles):
        raise SystemExit(f"--compile: off, on or off,on; got {args.compile!r}")
    # one label per (optimiser, attention, compile); the attention and compile named only where more than one is timed
    kinds = [
        (
            opt,
            att,
            comp,
            opt
            + (f"+{att}_attention" if args.attention != "training" else "")
            + f"+compile_{comp}" * (len(compiles) > 1),
        )
        for opt in args.optimizer.split(",")
        for att in args.attention.split(",")
        for comp in compiles
    ]
    cfg = load_config(VLARunConfig, args.config, [])
    tc = cfg.train
    device = torch.device(tc.device)
    tc = replace(tc, precision=resolve_precision(tc.precision, device))
    torch.set_num_threads(args.threads)
    torch.manual_seed(tc.seed)
    text = make_text_encoder(cfg.model.text_encoder)
    model, vocab = build(cfg.model, tc.tokenizer or None)
    model.to(device)
    extra = tuple((root, episode_split(root, tc.val_fraction, tc.seed)[0][: args.episodes]) for root in tc.extra_data)
    data = PlannerData(
        tc.data,
        vocab,
        text,
        episodes=episode_split(tc.data, tc.val_fraction, tc.seed)[0][: args.episodes],
        extra=extra,
        target_shift=tc.target_shift_steps,
        colour_variants=COLOUR_VARIANTS if tc.colour_synonyms > 0 else 0,
        previous_frame_steps=cfg.model.previous_frame_steps,
    )
    starts = data.start_indices(tc.start_seconds)
    swap = {
        "swap_share": tc.instruction_swap,
        "swap_tasks": tc.instruction_swap_tasks,
        "shift_share": tc.random_shift_share,
        "shift_max": cfg.model.latency_input_steps,
        "synonym_share": tc.colour_synonyms,
        "hue_share": tc.hue_share,
        "hue_tasks": tc.hue_tasks,
    }
    gen = torch.Generator().manual_seed(tc.seed)
    rng = np.random.default_rng(tc.seed)
    runs: dict[str, list[dict]] = {label: [] for *_, label in kinds}
    # one loss function per compile setting, so that the compiled graph is built once
    soft = vocab.neighbour_targets(tc.code_smoothing, tc.code_neighbours) if tc.code_smoothing > 0 else None
    losses = {c: compiled_loss(model, replace(tc, compile=c == "on"), cfg.model, device, soft) for c in compiles}
    for _ in range(args.repeats):
        for kind, attention, comp, label in kinds:
            vla.train.training_attention = attentions[attention]  # what batch_loss runs under
            opt = make_optimizer(kind, model, tc.lr, tc.weight_decay)
            ema = AveragedModel(model, multi_avg_fn=get_ema_multi_avg_fn(tc.ema_decay)) if tc.ema_decay > 0 else None
            sums = dict.fromkeys(PARTS, 0.0)
            for i in range(args.warmup + args.steps):
                t0 = time.perf_counter()
                b = data.batch(
                    sample_batch(rng, len(data), tc.batch_size, starts, tc.start_share),
                    device,
                    augment=tc.augment,
                    gen=gen,
                    **swap,
                )
                t1 = time.perf_counter()
                loss, _, _ = losses[comp](b)
                t2 = time.perf_counter()
                opt.zero_grad(set_to_none=True)
                loss.backward()
                t3 = time.perf_counter()
                torch.nn.utils.clip_grad_norm_(model.parameters(), 1.0)
                opt.step()
                t4 = time.perf_counter()
                if ema is not None:
                    ema.update_parameters(model)
                t5 = time.perf_counter()
                if i >= args.warmup:
                    for part, dt in zip(PARTS, (t1 - t0, t2 - t1, t3 - t2, t4 - t3, t5 - t4), strict=True):
                        sums[part] += 1000 * dt / args.steps
            total = sum(sums.values())
            runs[label].append({**sums, "step_ms": total, "steps_per_s": 1000 / total})
    vla.train.training_attention = attentions["training"]
    out = {
        "config": args.config,
        "precision": tc.precision,
        "threads": args.threads,
        "steps": args.steps,
        "compile": args.compile,
        "runs": runs,
        "median": {kind: {key: float(np.median([r[key] for r in rs])) for key in rs[0]} for kind, rs in runs.items()},
        "processor": cpu_model(),
    }
    if args.json:
        print(json.dumps(out, indent=2))
        return
    print(f"{args.config}: {tc.precision}, {args.threads} thread(s), {args.steps} steps per run, {args.repeats} runs")
    for kind, med in out["median"].items():
        print(f"  {kind:8s} " + "  ".join(f"{k} {v:.1f}" for k, v in med.items()))


if __name__ == "__main__":
    main()
