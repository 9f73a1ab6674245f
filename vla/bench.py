"""Planner latency benchmark: every variant, same backbone, same machine, one run.

    python -m vla.bench [--queries 50] [--threads 2] [--untrained] [--no-tune-kernels] [--json]
    python -m vla.bench --variants quart,runs/vla_quart-online-10_dart/export.pt --json   # a trained file

Per variant: `params`, `tokens_per_query`, `commands_per_query`, `latency_ms` (median
wall-clock of `Planner.act_raw` over `--queries` queries after warm-up, batch 1; the
variants' queries run in blocks of 10, round-robin, so that they share the machine's
conditions) with
`prefill_ms` and `per_token_ms`, `queries_per_s`, `commands_per_s`, `speedup_vs_quart`
(commands/s over quart's; `speedup_vs_quart_per_block`: its quartiles over the blocks of
10 queries, each block's two medians measured back to back, the spread that the machine's
drift puts on the one figure) and the checkpoint's validation decoded-command MAE. With the
dataset present (`--data`, default data/quard) the shipped planners are also scored on
the held-out episodes of training (all their frames; `--val-samples N`: N spread evenly over
them): `val_command_mae` (over each variant's whole chunk)
and `val_first_command_mae` (the first command only: the same horizon for every variant),
both against the labels the planner was trained on (`target_shift_steps` after the frame),
and the same against the unshifted commands (`val_command_mae_unshifted`, ...);
`val_command_mae_per_dim` and `val_command_mae_per_task` (and `_unshifted`) split the
first by command dimension and by task.
`machine` (top level, next to `threads`): how fast this machine was at the start of the run,
in three probes (a pure-Python `s += i` loop in ns per iteration, a tiny torch op in
microseconds, a 512x512 float32 matrix product in GFLOPS), the CPU's model name and whether it
has fast bf16. The speed-up depends on the
per-call overhead of the planners' many small ops against the fixed costs of an answer, and so
on the machine's state (BENCHMARKS.md): the probes say which state a result was measured in.
Each planner first picks its CPU kernels by timing whole answers (`Planner.tune_kernels`; the
choice and its medians are `kernels` and `kernel_tuning_ms`); `--no-tune-kernels` keeps the
defaults (`vla.model.InferenceKernels`).
`--untrained` times freshly initialised models of the shipped configs (latency does not
depend on the weights) when no trained planners exist yet.

`first_turn_agreement` (with `--turn-seeds N` > 0, default 20): at the first frame of N
evaluation episodes per task (seeds from 100000, the seen split), does the planner's first
answer turn the same way as the scripted expert (sign of the mean yaw rate; only where the
expert turns faster than 0.3 rad/s)? 0.5 is a coin toss. It isolates the planner's
grounding (which object does the instruction name, where is it in the image) from the
closed loop; `first_turn_agreement_per_task` splits it by task, and
`first_turn_left_share_per_task` is the share of those first answers that turn left (0 or
1 means the planner turns the same way whatever the scene).
"""

from __future__ import annotations

import argparse
import json
import platform
import time
from dataclasses import asdict
from pathlib import Path

import numpy as np
import torch

from locomotion.config import load_config
from vla.model import VARIANTS
from vla.planner import Planner, build, load_planner, shipped_path


def make(variant: str, untrained: bool) -> Planner:
    # a planner checkpoint file (e.g. runs/<experiment>/planner.pt) or a shipped variant
    if variant not in VARIANTS or not untrained or shipped_path(variant).exists():
        return load_planner(variant)
    from vla.train import VLARunConfig

    cfg = load_config(VLARunConfig, f"configs/vla_{variant}.yaml")
    model, vocab = build(cfg.model)
    p = Planner(model, vocab)
    p.info = {"untrained": True}
    return p


def time_queries(
    planners: dict[str, Planner], queries: int, rng: np.random.Generator, block: int = 10
) -> dict[str, list[dict]]:
    """Per-query timings in blocks of `block` queries, round-robin over the variants: a
    change in the machine's load during the run hits every variant alike (the speed-up is
    a ratio), while each block runs with warm caches, as a deployed planner would."""
    size = next(iter(planners.values())).model.cfg.image_size
    image, earlier = rng.integers(0, 255, (2, size, size, 3), dtype=np.uint8)  # earlier: for frame readers
    proprio = rng.normal(size=23).astype(np.float32)
    instruction = "go to the red ball with a trotting gait"
    for planner in planners.values():
        for _ in range(5):
            planner.act_raw(image, instruction, proprio, earlier)
    runs: dict[str, list[dict]] = {v: [] for v in planners}
    for start in range(0, queries, block):
        for v, planner in planners.items():
            planner.act_raw(image, instruction, proprio, earlier)  # re-warm after the other variants
            for _ in range(min(block, queries - start)):
                commands, info = planner.act_raw(image, instruction, proprio, earlier)
                runs[v].append({**info, "commands": commands.shape[0], "block": start // block})
    return runs


def machine_state() -> dict:
    """The machine's speed now, in three probes (see the module doc): medians of short loops;
    and which CPU it is, with or without fast bf16 (what `train.precision: auto` asks)."""
    from vla.train import has_fast_bf16

    def median_time(fn, repeats: int) -> float:
        times = []
        for _ in range(repeats):
            t0 = time.perf_counter()
            fn()
            times.append(time.perf_counter() - t0)
        return float(np.median(times))

    def python_loop() -> None:
        s = 0
        for i in range(100_000):
            s += i

    tiny = torch.zeros(4)
    a, b = torch.randn(512, 512), torch.randn(512, 512)
    torch.mm(a, b)  # warm-up
    return {
        "python_loop_ns": median_time(python_loop, 5) / 100_000 * 1e9,
        "torch_small_op_us": median_time(lambda: tiny.add(1.0), 2000) * 1e6,
        "matmul_512_gflops": 2 * 512**3 / median_time(lambda: torch.mm(a, b), 20) / 1e9,
        "processor": cpu_model(),
        "cpu_fast_bf16": has_fast_bf16(torch.device("cpu")),
    }


def cpu_model() -> str:
    """The CPU's model name (Linux: /proc/cpuinfo), else what `platform` knows."""
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return platform.processor() or platform.machine()


def speedup_per_block(runs: dict[str, list[dict]], variant: str, baseline: str = "quart") -> dict:
    """The speed-up within each block of queries (the variant's commands/s over the
    baseline's, both medians of that block, run back to back): how much of the run's one
    figure is the machine's drift. Quartiles over the blocks."""

    def per_block(v: str) -> dict[int, float]:
        blocks: dict[int, list[dict]] = {}
        for t in runs[v]:
            blocks.setdefault(t["block"], []).append(t)
        return {b: ts[0]["commands"] / float(np.median([t["wall_time_s"] for t in ts])) for b, ts in blocks.items()}

    ours, theirs = per_block(variant), per_block(baseline)
    ratios = [ours[b] / theirs[b] for b in sorted(ours) if b in theirs]
    p25, median, p75 = np.percentile(ratios, [25, 50, 75])
    return {"blocks": len(ratios), "p25": float(p25), "median": float(median), "p75": float(p75)}


def bench_variant(planner: Planner, timings: list[dict]) -> dict:
    lat = [t["wall_time_s"] for t in timings]
    pre = [t["prefill_s"] for t in timings]
    dec = [t["decode_s"] / max(1, t["tokens"] - 1) for t in timings]
    n_cmd = timings[0]["commands"]
    latency = float(np.median(lat))
    val = planner.info.get("val", {})
    return {
        "params": sum(p.numel() for p in planner.model.parameters()),
        "tokens_per_query": planner.vocab.tokens_per_query,
        "commands_per_query": n_cmd,
        "latency_ms": latency * 1e3,
        "prefill_ms": float(np.median(pre)) * 1e3,
        "per_token_ms": float(np.median(dec)) * 1e3,
        "queries_per_s": 1.0 / latency,
        "commands_per_s": n_cmd / latency,
        "val_command_mae": val.get("command_mae"),
        "val_command_mae_at_training": val.get("command_mae"),
        "trained": not planner.info.get("untrained", False),
    }


def first_turn_agreement(planner: Planner, seeds: int, seed0: int = 100000, min_rate: float = 0.3) -> dict:
    """Share of episodes whose first planner answer turns like the expert (see module doc)."""
    from tasks import TASKS, make_task
    from tasks.experts import make_expert

    per_task: dict[str, float] = {}
    left_share: dict[str, float] = {}
    hits = []
    for name in TASKS:
        agree, left = [], []
        for seed in range(seed0, seed0 + seeds):
            task = make_task(name, "seen", seed)
            obs = task.reset(seed)
            expert_wz = make_expert(name).plan(task, task.privileged())[2]
            if abs(expert_wz) > min_rate:
                commands, _ = planner.act_raw(obs["image"], obs["instruction"], obs["proprio"])
                agree.append(bool(np.sign(commands[:, 2].mean()) == np.sign(expert_wz)))
                left.append(bool(commands[:, 2].mean() > 0))
            task.close()
        if agree:
            per_task[name] = float(np.mean(agree))
            left_share[name] = float(np.mean(left))
            hits += agree
    return {
        "first_turn_agreement": float(np.mean(hits)) if hits else None,
        "first_turn_agreement_per_task": per_task,
        "first_turn_episodes": len(hits),
        # 0 or 1: the first turn ignores where the target is (always the same way for a task)
        "first_turn_left_share_per_task": left_share,
    }


def validation_scores(planner: Planner, data_root: str, max_samples: int = 0) -> dict:
    """Decoded-command MAE of a trained planner on the training run's held-out episodes:
    `max_samples` frames spread evenly over them (0: every one; a 2,048-frame sample put
    quart-online-10 0.6% behind quart where all 24,003 frames put it 2.2% behind, BENCHMARKS.md
    "Every chunk length on one recipe").

    `val_command_mae` scores the labels the planner was trained on (its checkpoint's
    `target_shift_steps`: the commands from that many steps after the frame);
    `val_command_mae_unshifted` scores the commands from the frame's own step on.
    """
    from vla.data import PlannerData
    from vla.train import VLATrainCfg, episode_split, evaluate

    # the run's own held-out episodes (files written before the seed was recorded: the defaults)
    tc = VLATrainCfg()
    seed, fraction = planner.info.get("seed", tc.seed), planner.info.get("val_fraction", tc.val_fraction)
    _, val_eps = episode_split(data_root, fraction, seed)
    shift = int(planner.info.get("target_shift_steps", 0))
    scores = {}
    for s in {shift, 0}:  # one pass for an unshifted planner
        data = PlannerData(
            data_root,
            planner.vocab,
            planner.text,
            episodes=val_eps,
            target_shift=s,
            previous_frame_steps=planner.model.cfg.previous_frame_steps,
        )
        frames = max_samples if max_samples > 0 else len(data)
        scores[s] = evaluate(planner.model, data, planner.vocab, planner.device, max_samples=frames)
    out: dict = {"target_shift_steps": shift}
    for key, s in (("", shift), ("_unshifted", 0)):
        for name in ("command_mae", "first_command_mae", "command_mae_per_dim", "command_mae_per_task"):
            out[f"val_{name}{key}"] = scores[s][name]
    return out


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--queries", type=int, default=50)
    parser.add_argument("--threads", type=int, default=2)
    parser.add_argument("--untrained", action="store_true")
    parser.add_argument(
        "--no-tune-kernels", action="store_true", help="keep the default CPU kernels (no Planner.tune_kernels)"
    )
    parser.add_argument("--variants", default=",".join(VARIANTS), help="variant names or planner .pt files")
    parser.add_argument("--data", default="data/quard", help="dataset for the validation MAE (skipped if absent)")
    parser.add_argument(
        "--val-samples", type=int, default=0, help="held-out frames for the validation MAE (default 0: all of them)"
    )
    parser.add_argument("--turn-seeds", type=int, default=20, help="episodes per task for first_turn_agreement")
    parser.add_argument("--json", action="store_true")
    args = parser.parse_args(argv)

    torch.set_num_threads(args.threads)
    rng = np.random.default_rng(0)
    machine = machine_state()
    out = {}
    planners = {v: make(v, args.untrained) for v in args.variants.split(",")}
    tuning = {v: None if args.no_tune_kernels else planner.tune_kernels() for v, planner in planners.items()}
    timings = time_queries(planners, args.queries, rng)
    for v, planner in planners.items():
        out[v] = bench_variant(planner, timings[v])
        out[v]["kernels"] = asdict(planner.model.kernels)
        out[v]["kernel_tuning_ms"] = tuning[v]["median_ms"] if tuning[v] else None
        if out[v]["trained"] and (Path(args.data) / "manifest.jsonl").exists():
            out[v].update(validation_scores(planner, args.data, args.val_samples))
        if out[v]["trained"] and args.turn_seeds > 0:
            out[v].update(first_turn_agreement(planner, args.turn_seeds))
    if "quart" in out:
        for v in out:
            out[v]["speedup_vs_quart"] = out[v]["commands_per_s"] / out["quart"]["commands_per_s"]
            out[v]["speedup_vs_quart_per_block"] = speedup_per_block(timings, v)
    out["threads"] = args.threads
    out["machine"] = machine
    print(json.dumps(out) if args.json else json.dumps(out, indent=1))


if __name__ == "__main__":
    main()
