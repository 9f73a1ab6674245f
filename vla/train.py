"""Train a planner variant: cross-entropy on action tokens with teacher forcing.

    python -m vla.train --config configs/vla_quart-online-10.yaml [key=value ...] [--resume]
    torchrun --nproc_per_node 2 -m vla.train --config ...        # DDP (gloo on CPU, NCCL on GPU)

Data: the successful `seen` episodes of `train.data` and of each root in `train.extra_data`
(e.g. DART-style noisy-expert episodes from `tasks.collect --noise`), each split 85/15 by
episode (the same seeded split for every variant, so `train.data`'s held-out episodes
stay held out whatever is added). AdamW with warm-up + cosine decay, image augmentation.
TensorBoard: loss, token accuracy, validation decoded-command MAE (normalised units).
Checkpoints (atomic) every `eval_every` steps and where `train.max_minutes` stops the run
(whose last step is validated too, in time kept back for it), `--resume`; the best validation
MAE is exported to `train.export` (of the weight average, with `train.ema_decay` > 0).
"""

from __future__ import annotations

import gc
import math
import os
import time
from contextlib import nullcontext
from dataclasses import dataclass, field, replace
from functools import partial
from pathlib import Path

import numpy as np
import torch
import torch.distributed as dist
from torch.nn.attention import SDPBackend, sdpa_kernel
from torch.optim.swa_utils import AveragedModel, get_ema_multi_avg_fn
from torch.utils.tensorboard import SummaryWriter
from tqdm import tqdm

from acd.data import split_episodes
from locomotion import commands as cmds
from locomotion.config import RunCfg
from locomotion.io import CheckpointError, adamw, load_resume_checkpoint, save_resume_checkpoint, training_cli
from tasks.dataset import load_manifest
from vla.data import PlannerData
from vla.model import VLAConfig, stop_classes
from vla.planner import answer, build, save_planner
from vla.text import COLOUR_VARIANTS, make_text_encoder

PRECISIONS = ("fp32", "bf16", "auto")


def autocast(device: torch.device | str, precision: str):
    """The training forward pass's precision context (`train.precision`); a no-op for fp32."""
    return torch.autocast(torch.device(device).type, dtype=torch.bfloat16, enabled=precision == "bf16")


def training_attention(device: torch.device | str, precision: str):
    """The attention kernels of a training forward pass: in float32 on a CPU, SDPA's math
    backend (plain products and a softmax); elsewhere SDPA's own choice. Why: on the planners'
    7-15-row sequences the CPU's flash-attention kernel costs more than the products it
    replaces (a quart-online-10 training step 2-5% quicker without it on an AMD EPYC, the same
    loss to float rounding; BENCHMARKS.md, "The ACD decode's products as rows, and attention
    for CPU training"). Not measured under bf16, so left to SDPA there."""
    if torch.device(device).type == "cpu" and precision == "fp32":
        return sdpa_kernel(SDPBackend.MATH)
    return nullcontext()


def has_fast_bf16(device: torch.device) -> bool:
    """Does `device` compute bfloat16 quicker than float32? A GPU that supports it; a CPU with
    bf16 units (AMX or AVX512-BF16). On a CPU without them a planner's bf16 training step
    took twice as long as in float32 (BENCHMARKS.md, "The ACD decoder's first stage
    as a table": 1.3 against 2.7 steps/s)."""
    if device.type == "cuda":
        return torch.cuda.is_bf16_supported()
    if device.type == "cpu":
        probes = ("_is_amx_tile_supported", "_is_avx512_bf16_supported")  # torch.cpu, torch >= 2.1
        return any(getattr(torch.cpu, name, lambda: False)() for name in probes)
    return False


def resolve_precision(precision: str, device: torch.device) -> str:
    """`train.precision` as run: "auto" is "bf16" where the device has fast bf16, else "fp32"."""
    if precision != "auto":
        return precision
    return "bf16" if has_fast_bf16(device) else "fp32"


@dataclass
class VLATrainCfg(RunCfg):
    experiment: str = "vla_quart-online-10"
    extra_data: list[str] = field(default_factory=list)
    tasks: list[str] = field(default_factory=list)  # train on these tasks only (empty = all)
    # the whole run's wall-clock budget, data loading and turn pre-training included: the main
    # loop stops when it is spent (checkpoint kept, best step exported)
    max_minutes: float = 45.0
    steps: int = 3000
    # true: at every validation the cosine schedule's length is refitted to the steps that the
    # budget left holds at the main loop's pace so far (validations included), at most `steps`.
    # Why: where a CPU is too slow for `steps` (no bf16 units), the budget cuts the cosine midway;
    # fitted, the run ends its schedule on any machine. Where `steps` fit, nothing changes. Off in
    # the shipped configs: on quart-online-10's recipe (with a weight average) the fitted run was
    # 3.4% worse than the cut one on the same CPU (BENCHMARKS.md, "A schedule fitted to the
    # budget"). The fitted length is kept in the checkpoint (--resume) and the export's info.
    fit_to_budget: bool = False
    batch_size: int = 64
    lr: float = 5e-4
    weight_decay: float = 0.01
    warmup_steps: int = 100
    val_fraction: float = 0.15
    eval_every: int = 250
    augment: bool = True
    # Share of every batch drawn from episode starts (frames in an episode's first
    # `start_seconds`). There the planner must find the object the instruction names in
    # the image: the robot stands still, so no proprioceptive cue tells it which way to
    # turn. Uniform sampling leaves such frames a few % of the data, and planners trained so
    # turned the same way in every episode of a task (BENCHMARKS.md). 0 = uniform.
    start_share: float = 0.0
    start_seconds: float = 1.0
    # weight of the auxiliary turn loss (model.image_summary): binary cross-entropy on which
    # way the expert turns, on the frames where it turns faster than turn_min_rate
    turn_weight: float = 0.0
    turn_min_rate: float = 0.3
    # before the main loop, train only the image encoder, summary token and turn head on the
    # turning episode-start frames for this many steps: grounding the instruction first, on
    # its own, is what a probe learns quickly (scripts/first_frame_probe.py)
    turn_pretrain_steps: int = 0
    # Label the frame at step s with the expert's commands from s + target_shift_steps on.
    # Under a latency of L control steps a query's answer is executed L steps after its
    # image was taken; trained on unshifted chunks the planner then acts on a world that
    # has moved on (it over-turns). 9 = the fuyu-8b profile's 0.1625 s for quart-online-10's 3 tokens.
    target_shift_steps: int = 0
    # Share of the main loop's frames labelled a random 0..model.latency_input_steps steps on
    # instead of target_shift_steps, the planner told that shift as its latency (needs
    # model.latency_input_steps > 0). Why: a fixed shift makes the planner act 0.2 s early
    # wherever it is faster than the latency it was trained for (with `--latency none`
    # go_avoid's static blocks fell from 22 to 12 of 27, BENCHMARKS.md). 0 = off.
    random_shift_share: float = 0.0
    # Share of the main loop's training frames whose instruction is replaced by one of
    # another task (labels unchanged; `PlannerData.swap_instructions`): the planner learns
    # to take the task from the scene where the scene decides it, so that a paraphrase the
    # sentence encoder places near another task's templates does not override it. 0 = off.
    instruction_swap: float = 0.0
    # the tasks whose frames may be swapped (None = all): those where the scene alone decides
    # what to do; where the text picks one of look-alike objects a swap is label noise
    instruction_swap_tasks: list[str] | None = None
    # > 0: keep an exponential moving average of the weights (this decay per step) and
    # validate, checkpoint-select and export it instead of the raw weights. Why: the raw
    # weights' closed-loop behaviour moves a lot between nearby steps (one run's crawl went
    # 0.88 -> 0.58 between two of its checkpoints) and the validation MAE once picked an
    # outlier step; the average's validation MAE falls steadily (BENCHMARKS.md, "A weight
    # average"). 0 = off.
    ema_decay: float = 0.0
    # Share of the training frames (pre-training and main loop) whose instruction names its
    # colour with another name of nearly the same colour ("scarlet" for red; never a held-out
    # colour), labels unchanged. Needs model.text_encoder "minilm+colour": the planner then
    # has to read the colour from the appended RGB, not from the word; the RGB is what can carry
    # over to unseen_visual's colour names (it did for the first turn, not for whole episodes:
    # BENCHMARKS.md, "A colour prior"). 0 = off.
    colour_synonyms: float = 0.0
    # Share of the main loop's frames of `hue_tasks` whose image has every colour turned by a
    # random hue (`vla.data.rotate_hue`; labels unchanged). Only for tasks whose instruction names
    # no colour (crawl): there the bar's colour is a nuisance, and a planner trained on four
    # colours touched unseen_visual's bars of held-out colours (BENCHMARKS.md, "Mixed precision
    # and a hue turn"). 0 = off.
    hue_share: float = 0.0
    hue_tasks: list[str] = field(default_factory=list)
    # weight of the stop head's cross-entropy (model.stop_head): at which step of the label
    # chunk the episode ends, or that it does not
    stop_weight: float = 1.0
    # "bf16": the training forward passes run under bfloat16 autocast (weights, optimiser,
    # weight average and validation stay float32). Why: on a CPU with AMX / AVX512-BF16 (this
    # project's 2-core machine) a step takes 0.8-0.9 of the float32 time, and on a GPU it is
    # the usual mixed precision; on an older CPU without bf16 units it is slower: keep "fp32".
    # "auto": bf16 where the device has fast bf16 (`has_fast_bf16`), else fp32; the planner's
    # record (`info["precision"]`) holds the one it ran in.
    precision: str = "fp32"
    # An ACD tokenizer file to train on instead of the shipped one (e.g. a fresh `acd.train`
    # run): a new tokenizer is tried without overwriting `acd/assets`. The planner records the
    # file, and `vla.planner.load_planner` loads it from there wherever the shipped tokenizer's
    # tokens are not the ones it was trained on. "" = the shipped tokenizer.
    tokenizer: str = ""
    # > 0: the token targets keep 1 - code_smoothing on the expert's token and spread
    # code_smoothing over the code_neighbours tokens of its codebook (ACD) or dimension (bins)
    # that lie nearest it (`vla.actions` neighbour_targets). Why: with three tokens per chunk a
    # token stands for a whole chunk and is hit a fifth of the time; one-hot cross-entropy
    # counts a near miss as wrong as any, the decoded-command error does not. 0 = one-hot.
    code_smoothing: float = 0.0
    code_neighbours: int = 8
    # true: the main loop's forward and backward passes run through `torch.compile` (inductor;
    # the turn pre-training, validation and export stay eager). Why: on a 2-core CPU without bf16
    # units a step is 7-9% quicker (the FiLM, GELU and loss elementwise passes fused), which
    # the 45-minute budget turns into more steps (BENCHMARKS.md, "A compiled step"; not timed on a
    # GPU or a bf16 CPU: `scripts/train_step_time.py --compile off,on` does). The first step pays
    # the compilation (about a minute on a cold cache, inside the budget). Where compiling fails
    # (no C++ compiler) the run says so and goes on eagerly.
    compile: bool = False

    def __post_init__(self) -> None:
        from tasks import TASKS

        if not 0.0 <= self.start_share < 1.0:
            raise ValueError(f"train.start_share must be in [0, 1), got {self.start_share}")
        if self.turn_weight < 0 or self.turn_pretrain_steps < 0:
            raise ValueError(
                f"train.turn_weight and train.turn_pretrain_steps must be >= 0, got "
                f"{self.turn_weight} and {self.turn_pretrain_steps}"
            )
        if self.target_shift_steps < 0:
            raise ValueError(f"train.target_shift_steps must be >= 0, got {self.target_shift_steps}")
        if not 0.0 <= self.random_shift_share <= 1.0:
            raise ValueError(f"train.random_shift_share must be in [0, 1], got {self.random_shift_share}")
        if not 0.0 <= self.instruction_swap < 1.0:
            raise ValueError(f"train.instruction_swap must be in [0, 1), got {self.instruction_swap}")
        if not 0.0 <= self.colour_synonyms < 1.0:
            raise ValueError(f"train.colour_synonyms must be in [0, 1), got {self.colour_synonyms}")
        if not 0.0 <= self.hue_share <= 1.0:
            raise ValueError(f"train.hue_share must be in [0, 1], got {self.hue_share}")
        if self.hue_share > 0 and not self.hue_tasks:
            raise ValueError("train.hue_share > 0 needs train.hue_tasks (tasks whose instruction names no colour)")
        if self.stop_weight < 0:
            raise ValueError(f"train.stop_weight must be >= 0, got {self.stop_weight}")
        if self.precision not in PRECISIONS:
            raise ValueError(f"train.precision must be one of {PRECISIONS}, got {self.precision!r}")
        if not 0.0 <= self.ema_decay < 1.0:
            raise ValueError(f"train.ema_decay must be in [0, 1), got {self.ema_decay}")
        if not 0.0 <= self.code_smoothing < 1.0:
            raise ValueError(f"train.code_smoothing must be in [0, 1), got {self.code_smoothing}")
        if self.code_neighbours < 1:
            raise ValueError(f"train.code_neighbours must be >= 1, got {self.code_neighbours}")
        if self.start_seconds <= 0:
            raise ValueError(f"train.start_seconds must be > 0, got {self.start_seconds}")
        if self.tokenizer and not Path(self.tokenizer).is_file():
            raise ValueError(f"train.tokenizer {self.tokenizer!r} is not a file (train one: python -m acd.train)")
        unknown = [t for t in [*self.tasks, *(self.instruction_swap_tasks or []), *self.hue_tasks] if t not in TASKS]
        if unknown:
            raise ValueError(
                f"unknown task(s) {unknown} in train.tasks / train.instruction_swap_tasks / train.hue_tasks; "
                f"choose from {sorted(TASKS)}"
            )


@dataclass
class VLARunConfig:
    model: VLAConfig = field(default_factory=VLAConfig)
    train: VLATrainCfg = field(default_factory=VLATrainCfg)

    def __post_init__(self) -> None:
        if (self.train.turn_weight > 0 or self.train.turn_pretrain_steps > 0) and not self.model.image_summary:
            raise ValueError(
                "train.turn_weight / turn_pretrain_steps > 0 need model.image_summary: true (the turn head reads it)"
            )
        if self.train.colour_synonyms > 0 and self.model.text_encoder != "minilm+colour":
            raise ValueError("train.colour_synonyms > 0 needs model.text_encoder: minilm+colour (it reads the RGB)")
        if self.train.tokenizer and not self.model.variant.startswith("quart-online-"):
            raise ValueError(f"train.tokenizer is for the ACD variants; {self.model.variant!r} has no tokenizer")
        if self.model.stop_head and self.train.stop_weight == 0:
            raise ValueError("model.stop_head: true needs train.stop_weight > 0 (the head is trained by it alone)")
        told = self.model.latency_input_steps
        if self.train.random_shift_share > 0 and not told:
            raise ValueError("train.random_shift_share > 0 needs model.latency_input_steps > 0 (to tell the shift)")
        if told and self.train.target_shift_steps > told:
            shift = self.train.target_shift_steps
            raise ValueError(f"train.target_shift_steps ({shift}) must be <= model.latency_input_steps ({told})")


def episode_split(root: str, val_fraction: float, seed: int) -> tuple[list[str], list[str]]:
    entries = [e for e in load_manifest(Path(root)) if e.get("success") and e["split"] == "seen"]
    paths = [e["path"] for e in entries]
    tr, va = split_episodes(len(paths), val_fraction, seed)
    return [paths[i] for i in tr], [paths[i] for i in va]


@torch.no_grad()
def evaluate(model, data: PlannerData, vocab, device, max_samples: int = 1024) -> dict[str, float]:
    model.eval()
    idx = np.unique(np.linspace(0, len(data) - 1, min(len(data), max_samples)).astype(int))  # all tasks
    losses, correct, total, maes, first, errs = [], 0, 0, [], [], []
    allowed = [vocab.allowed_range(p) for p in range(vocab.tokens_per_query)]
    turns = start_turn_agreement(model, data, vocab, device, allowed)
    for s in range(0, len(idx), 128):
        b = data.batch(idx[s : s + 128], device)
        prefix = model.prefix(b["images"], b["text"], b["proprio"], b["latency"])  # one image encoding, two uses
        logits = model(b["images"], b["text"], b["proprio"], b["targets"], latency=b["latency"], prefix=prefix)
        losses.append(torch.nn.functional.cross_entropy(logits.flatten(0, 1), b["targets"].flatten()).item())
        correct += int((logits.argmax(-1) == b["targets"]).sum())
        total += b["targets"].numel()
        _, decoded = answer(model, vocab, b["images"], b["text"], b["proprio"], allowed, b["latency"], prefix=prefix)
        err = np.abs(cmds.normalize(decoded.numpy()) - cmds.normalize(b["chunks"].numpy()))
        maes.append(err.mean())
        first.append(err[:, 0].mean())
        errs.append(err.mean(1))
    model.train()
    per_frame = np.concatenate(errs)  # [frames, 12]: each frame's chunk-mean error per dimension
    tasks = np.array([data.ds.episodes[int(data.ds.index[i, 0])].meta["task"] for i in idx])
    return {
        "loss": float(np.mean(losses)),
        "token_accuracy": correct / max(total, 1),
        "command_mae": float(np.mean(maes)),
        "first_command_mae": float(np.mean(first)),  # the same horizon for every variant
        # where the error lies (not logged to TensorBoard): per command dimension and per task
        "command_mae_per_dim": dict(zip(cmds.COMMAND_NAMES, per_frame.mean(0).round(5).tolist(), strict=True)),
        "command_mae_per_task": {str(t): round(float(per_frame[tasks == t].mean()), 5) for t in sorted(set(tasks))},
        **turns,
    }


def mean_yaw_rate(chunks: torch.Tensor) -> torch.Tensor:
    """[B, T, 12] command chunks -> [B] mean yaw rate: the turn a chunk makes (+ = left)."""
    return chunks[:, :, cmds.IDX["wz"]].mean(1)


def start_turn_agreement(model, data: PlannerData, vocab, device, allowed, min_rate: float = 0.3) -> dict:
    """On the first frame of each episode where the expert turns (|yaw rate| > min_rate): does
    the decoded answer turn the same way? 0.5 = a coin toss: the instruction is not grounded."""
    idx = data.start_indices(seconds=1e-9)
    idx = idx[mean_yaw_rate(data.chunks[idx]).abs().numpy() > min_rate]
    if len(idx) == 0:
        return {}
    hits = []
    for s in range(0, len(idx), 128):
        b = data.batch(idx[s : s + 128], device)
        _, decoded = answer(model, vocab, b["images"], b["text"], b["proprio"], allowed, b["latency"])
        hits.append((mean_yaw_rate(decoded).sign() == mean_yaw_rate(b["chunks"]).sign()).numpy())
    return {"start_turn_agreement": float(np.concatenate(hits).mean()), "start_turn_frames": float(len(idx))}


def sample_batch(rng: np.random.Generator, n: int, size: int, starts: np.ndarray, start_share: float) -> np.ndarray:
    """Uniform sample indices, of which a `start_share` part comes from the episode-start frames."""
    k = int(round(size * start_share)) if len(starts) else 0
    return np.concatenate([rng.choice(starts, k), rng.integers(0, n, size - k)])


def turn_loss(
    logits: torch.Tensor, chunks: torch.Tensor, min_rate: float, keep: torch.Tensor | None = None
) -> torch.Tensor:
    """BCE of left-turn logits against the sign of each chunk's mean yaw rate, on turning frames
    only (and only where `keep`: a swapped instruction names no object to turn to)."""
    wz = mean_yaw_rate(chunks)
    mask = (wz.abs() > min_rate).float()
    if keep is not None:
        mask = mask * keep.float()
    bce = torch.nn.functional.binary_cross_entropy_with_logits(logits, (wz > 0).float(), reduction="none")
    return (bce * mask).sum() / mask.sum().clamp(min=1.0)


def pretrain_turn(
    model, data: PlannerData, starts: np.ndarray, tc: VLATrainCfg, device, rank: int = 0, writer=None
) -> None:
    """Warm-start the image encoder + summary token on the first-turn question alone.

    Only the turning episode-start frames, only the turn loss, only those modules. Under
    DDP every rank runs it and the wrapper then broadcasts rank 0's weights.
    """
    pool = starts[mean_yaw_rate(data.chunks[starts]).abs().numpy() > tc.turn_min_rate]
    if len(pool) == 0:
        raise ValueError("train.turn_pretrain_steps: no turning episode-start frames in the training data")
    params = [*model.image.parameters(), *model.summary.parameters(), *model.turn_head.parameters()]
    opt = adamw(params, lr=3e-4, weight_decay=0.05)
    gen = torch.Generator().manual_seed(tc.seed * 1000 + rank + 7)
    rng = np.random.default_rng(tc.seed * 1000 + rank + 7)
    for k in tqdm(range(tc.turn_pretrain_steps), desc="turn pre-training", disable=rank != 0):
        b = data.batch(
            rng.choice(pool, tc.batch_size), device, augment=tc.augment, gen=gen, synonym_share=tc.colour_synonyms
        )
        with autocast(device, tc.precision):
            logits = model.turn_logits(model.prefix(b["images"], b["text"], b["proprio"], b["latency"]))
        loss = turn_loss(logits.float(), b["chunks"].to(device), tc.turn_min_rate)
        opt.zero_grad(set_to_none=True)
        loss.backward()
        opt.step()
        if writer is not None and (k + 1) % 10 == 0:
            writer.add_scalar("pretrain/turn_loss", loss.item(), k + 1)


def batch_loss(
    net, b: dict, tc: VLATrainCfg, model_cfg: VLAConfig, device, soft_targets: torch.Tensor | None = None
) -> tuple[torch.Tensor, torch.Tensor, dict]:
    """One batch's training loss: cross-entropy on the action tokens (teacher forcing), plus
    the weighted turn and stop heads' losses where the config has them. `tc.precision` as
    run ("auto" resolved). `soft_targets` [V, V]: row t is the target distribution for token t
    (`train.code_smoothing`); None = one-hot. Returns the loss, the token logits and the named
    extra losses (logged as train/<name>)."""
    with autocast(device, tc.precision), training_attention(device, tc.precision):
        logits, heads = net(b["images"], b["text"], b["proprio"], b["targets"], aux=True, latency=b["latency"])
    logits, heads = logits.float(), {k: v.float() for k, v in heads.items()}
    # one id per token, or (train.code_smoothing) its row of target probabilities
    target = b["targets"].flatten() if soft_targets is None else soft_targets[b["targets"].flatten()]
    loss = torch.nn.functional.cross_entropy(logits.flatten(0, 1), target)
    parts = {}
    if tc.turn_weight > 0:
        keep = ~b["swapped"].to(device)
        parts["turn_loss"] = turn_loss(heads["turn"], b["chunks"].to(device), tc.turn_min_rate, keep)
        loss = loss + tc.turn_weight * parts["turn_loss"]
    if model_cfg.stop_head:
        parts["stop_loss"] = torch.nn.functional.cross_entropy(heads["stop"], stop_classes(b["chunks"]).to(device))
        loss = loss + tc.stop_weight * parts["stop_loss"]
    return loss, logits, parts


def lr_at(step: int, cfg: VLATrainCfg, schedule_steps: int | None = None) -> float:
    """Warm-up, then cosine decay to 0 at `schedule_steps` (the recipe's `cfg.steps` unless fitted)."""
    total = cfg.steps if schedule_steps is None else schedule_steps
    if step < cfg.warmup_steps:
        return cfg.lr * (step + 1) / cfg.warmup_steps
    progress = (step - cfg.warmup_steps) / max(1, total - cfg.warmup_steps)
    return cfg.lr * 0.5 * (1 + math.cos(math.pi * min(1.0, progress)))


# the share of the budget a fitted schedule leaves unplanned: the pace's noise, the last validation
BUDGET_MARGIN = 0.03


def fitted_schedule_steps(
    step: int, loop_steps: int, loop_seconds: float, spent_seconds: float, budget_seconds: float, recipe_steps: int
) -> int:
    """The steps a cosine schedule fitted to the budget runs over (`train.fit_to_budget`).

    `loop_steps` took `loop_seconds` in this process's main loop (their validations included),
    `spent_seconds` of `budget_seconds` are gone (data loading and pre-training included). The
    steps the rest of the budget holds at that pace, less `BUDGET_MARGIN` of it, are added to
    `step`; never beyond `recipe_steps` nor below `step`."""
    if loop_steps <= 0 or loop_seconds <= 0:
        return recipe_steps
    left = budget_seconds * (1.0 - BUDGET_MARGIN) - spent_seconds
    more = max(0, int(left / (loop_seconds / loop_steps)))
    return max(step, min(recipe_steps, step + more))


def agree_on(value: int, device: torch.device, world: int) -> int:
    """Rank 0's `value` on every rank (the schedule's length, the budget's end: every rank must
    step the same)."""
    if world == 1:
        return value
    flag = torch.tensor([float(value)], device=device)
    dist.broadcast(flag, src=0)
    return int(flag.item())


def out_of_time(
    started: float, budget_minutes: float, device: torch.device, world: int, reserve_seconds: float = 0.0
) -> bool:
    """Whether the run's wall-clock budget is spent, `reserve_seconds` of it kept back (for the
    last validation). Under DDP every rank takes rank 0's answer: a rank that stopped alone
    would leave the others waiting in the gradient all-reduce."""
    return bool(agree_on(int(time.time() - started > budget_minutes * 60 - reserve_seconds), device, world))


# the budget kept back for the cut step's validation: this many times the longest validation so far
VALIDATION_RESERVE = 1.5


def compiled_loss(net, tc: VLATrainCfg, model_cfg: VLAConfig, device, soft_targets: torch.Tensor | None):
    """`batch_loss` on `net`, run through `torch.compile` where `train.compile` asks. If the
    first compiled forward pass fails (e.g. no C++ compiler for inductor), the run warns and goes
    on with the eager `net`: a genuine error then surfaces from the eager step."""
    eager = partial(batch_loss, tc=tc, model_cfg=model_cfg, device=device, soft_targets=soft_targets)
    if not tc.compile:
        return partial(eager, net)
    fast = torch.compile(net)
    chosen = None  # fast once its first step ran, net if compiling failed

    def loss_fn(b: dict):
        nonlocal chosen
        if chosen is not None:
            return eager(chosen, b)
        try:
            out = eager(fast, b)
        except Exception as exc:  # noqa: BLE001 - any compiler failure; the eager retry re-raises real errors
            print(f"train.compile: compiling failed ({type(exc).__name__}: {str(exc).splitlines()[0][:200]}); eager")
            chosen = net
            return eager(net, b)
        chosen = fast
        return out

    return loss_fn


def train(cfg: VLARunConfig, resume: bool = False) -> Path:
    tc = cfg.train
    t0 = time.time()  # max_minutes counts from here
    world = int(os.environ.get("WORLD_SIZE", "1"))
    rank = int(os.environ.get("RANK", "0"))
    device = torch.device(f"cuda:{int(os.environ.get('LOCAL_RANK', 0))}" if tc.device == "cuda" else tc.device)
    if device.type == "cuda":
        torch.cuda.set_device(device)  # NCCL's collectives, the barriers too, then run on this rank's GPU
    if world > 1 and not dist.is_initialized():
        dist.init_process_group(backend="nccl" if device.type == "cuda" else "gloo")
    tc = replace(tc, precision=resolve_precision(tc.precision, device))
    torch.manual_seed(tc.seed)
    torch.set_num_threads(max(1, tc.torch_threads // world))
    run = Path(tc.log_root) / tc.experiment
    run.mkdir(parents=True, exist_ok=True)
    text = make_text_encoder(cfg.model.text_encoder)
    model, vocab = build(cfg.model, tc.tokenizer or None)
    train_eps, val_eps = episode_split(tc.data, tc.val_fraction, tc.seed)
    extra = [(root, *episode_split(root, tc.val_fraction, tc.seed)) for root in tc.extra_data]
    only = tc.tasks or None
    # the same roots, tasks and label shift for both; `extra` holds (root, train, val) episodes
    load = partial(
        PlannerData,
        tc.data,
        vocab,
        text,
        tasks=only,
        target_shift=tc.target_shift_steps,
        previous_frame_steps=cfg.model.previous_frame_steps,
    )
    variants = COLOUR_VARIANTS if tc.colour_synonyms > 0 else 0
    train_data = load(episodes=train_eps, extra=tuple((r, t) for r, t, _ in extra), colour_variants=variants)
    val_data = load(episodes=val_eps, extra=tuple((r, v) for r, _, v in extra if v)) if val_eps else train_data
    # a planner told its latency is also scored told "none" (labels unshifted): logged, not selected on
    val_now = None
    if cfg.model.latency_input_steps and tc.target_shift_steps and val_eps and rank == 0:
        val_now = load(episodes=val_eps, extra=tuple((r, v) for r, _, v in extra if v), target_shift=0)
    starts = train_data.start_indices(tc.start_seconds)
    model.to(device)
    params = sum(p.numel() for p in model.parameters())
    if rank == 0:
        print(
            f"{cfg.model.variant}: {params / 1e6:.2f}M parameters, {len(train_data)} train / "
            f"{len(val_data)} val samples, {world} process(es), {tc.precision} "
            f"(train.precision: {cfg.train.precision})"
        )
    soft_targets = None  # train.code_smoothing's target rows, from the vocabulary's geometry
    if tc.code_smoothing > 0:
        soft_targets = vocab.neighbour_targets(tc.code_smoothing, tc.code_neighbours).to(device)
    opt = adamw(model.parameters(), lr=tc.lr, weight_decay=tc.weight_decay)
    step, best, elapsed0 = 0, math.inf, 0.0
    schedule_steps = tc.steps  # the cosine's length: refitted at each validation with train.fit_to_budget
    ckpt = run / "checkpoint.pt"
    if resume:
        blob = load_resume_checkpoint(run, model, opt, device)
        step, best, elapsed0 = blob["step"], blob["best"], blob["elapsed"]
        if tc.fit_to_budget:
            schedule_steps = min(tc.steps, int(blob.get("schedule_steps", tc.steps)))
        if blob.get("vocab_fingerprint", vocab.fingerprint()) != vocab.fingerprint():
            # other tokens under the same shapes (another train.tokenizer, a swapped asset)
            raise CheckpointError(
                f"--resume: {ckpt} was trained on action tokens {blob['vocab_fingerprint']!r}, this run's "
                f"tokenizer gives {vocab.fingerprint()!r} (train.tokenizer as in the first run?)"
            )
    writer = SummaryWriter(str(run)) if rank == 0 else None
    if step == 0 and tc.turn_pretrain_steps > 0:
        pretrain_turn(model, train_data, starts, tc, device, rank, writer)
    # the weight average starts after the pre-training; every rank keeps the same one
    ema = AveragedModel(model, multi_avg_fn=get_ema_multi_avg_fn(tc.ema_decay)) if tc.ema_decay > 0 else None
    if ema is not None and resume:
        if "ema" not in blob:
            raise ValueError(f"--resume with train.ema_decay > 0: {ckpt} holds no weight average (trained without it)")
        ema.load_state_dict(blob["ema"])
    scored = ema.module if ema is not None else model  # what is validated and exported
    unused = cfg.model.image_summary and tc.turn_weight == 0  # the turn head then gets no gradient
    net = torch.nn.parallel.DistributedDataParallel(model, find_unused_parameters=unused) if world > 1 else model
    gen = torch.Generator().manual_seed(tc.seed * 1000 + rank + step)
    rng = np.random.default_rng(tc.seed * 1000 + rank + step)
    bar = tqdm(total=schedule_steps, initial=step, desc=cfg.model.variant, disable=rank != 0)
    swap = {"swap_share": tc.instruction_swap, "swap_tasks": tc.instruction_swap_tasks}  # instruction swapping
    swap.update(shift_share=tc.random_shift_share, shift_max=cfg.model.latency_input_steps)  # random label shifts
    swap.update(synonym_share=tc.colour_synonyms)  # colour names varied
    swap.update(hue_share=tc.hue_share, hue_tasks=tc.hue_tasks)  # colours turned where none is named

    def save_checkpoint() -> None:
        extra = {"ema": ema.state_dict()} if ema is not None else {}
        extra["vocab_fingerprint"] = vocab.fingerprint()  # --resume refuses other tokens
        extra["schedule_steps"] = schedule_steps
        save_resume_checkpoint(ckpt, model, opt, best, elapsed0 + time.time() - t0, step=step, **extra)

    if resume and step >= schedule_steps and rank == 0:
        print(f"--resume: nothing to do, the run ended its schedule at step {step} (train.steps: {tc.steps})")
    longest_validation = 0.0  # seconds: the budget keeps VALIDATION_RESERVE times it for the cut step's

    def validate() -> None:
        """Score the weight average on the held-out frames, log it, export it if it is the best."""
        nonlocal best, longest_validation
        started = time.time()
        metrics = evaluate(scored, val_data, vocab, device)
        for k, v in metrics.items():
            if not isinstance(v, dict):
                writer.add_scalar(f"val/{k}", v, step)
        if val_now is not None:
            metrics_now = evaluate(scored, val_now, vocab, device)
            for k in ("command_mae", "first_command_mae"):
                writer.add_scalar(f"val_latency0/{k}", metrics_now[k], step)
                metrics[f"latency0_{k}"] = metrics_now[k]
        writer.flush()
        info = {
            "step": step,
            "steps": tc.steps,  # the recipe's: a run cut by max_minutes exports a step below it
            "schedule_steps": schedule_steps,  # the cosine's length as planned at this step
            "fit_to_budget": tc.fit_to_budget,
            "val": metrics,
            "params": params,
            "train_samples": len(train_data),
            "wall_minutes": (elapsed0 + time.time() - t0) / 60,
            "world_size": world,
            "target_shift_steps": tc.target_shift_steps,
            "random_shift_share": tc.random_shift_share,
            "ema_decay": tc.ema_decay,
            "code_smoothing": tc.code_smoothing,
            "code_neighbours": tc.code_neighbours,
            "precision": tc.precision,
            "compile": tc.compile,
            # which episodes were held out: vla.bench scores the same ones
            "seed": tc.seed,
            "val_fraction": tc.val_fraction,
        }
        if tc.tokenizer:  # as given, and absolute: found again from another directory
            info["tokenizer_file"] = tc.tokenizer
            info["tokenizer_file_resolved"] = str(Path(tc.tokenizer).resolve())
        if metrics["command_mae"] < best:
            best = metrics["command_mae"]
            save_planner(run / "planner.pt", scored, info, vocab=vocab)
        longest_validation = max(longest_validation, time.time() - started)

    step_loss = compiled_loss(net, tc, cfg.model, device, soft_targets)
    loop_start, loop_step0 = time.time(), step  # the main loop's pace, for train.fit_to_budget
    while step < schedule_steps:
        if out_of_time(t0 - elapsed0, tc.max_minutes, device, world, VALIDATION_RESERVE * longest_validation):
            if rank == 0:
                if step > 0:
                    if step % tc.eval_every:  # the steps since the last validation are scored too
                        validate()
                    save_checkpoint()  # and kept for --resume
                print(
                    f"time budget reached ({tc.max_minutes} min) at step {step} of {schedule_steps}: that step "
                    f"was validated and the export is the best validated step; to finish, run the same command "
                    f"with --resume and a larger train.max_minutes"
                )
            break
        for g in opt.param_groups:
            g["lr"] = lr_at(step, tc, schedule_steps)
        idx = sample_batch(rng, len(train_data), tc.batch_size, starts, tc.start_share)
        b = train_data.batch(idx, device, augment=tc.augment, gen=gen, **swap)
        loss, logits, parts = step_loss(b)
        opt.zero_grad(set_to_none=True)
        loss.backward()
        torch.nn.utils.clip_grad_norm_(model.parameters(), 1.0)
        opt.step()
        if ema is not None:
            ema.update_parameters(model)
        step += 1
        bar.update(1)
        if writer is not None and step % 10 == 0:
            acc = float((logits.argmax(-1) == b["targets"]).float().mean())
            writer.add_scalar("train/loss", loss.item(), step)
            writer.add_scalar("train/token_accuracy", acc, step)
            writer.add_scalar("train/lr", opt.param_groups[0]["lr"], step)
            for name, part in parts.items():
                writer.add_scalar(f"train/{name}", part.item(), step)
            bar.set_postfix(loss=f"{loss.item():.3f}", acc=f"{acc:.2f}")
        if step % tc.eval_every == 0 or step == schedule_steps:
            if rank == 0:
                validate()
            if tc.fit_to_budget and step < schedule_steps:  # the pace so far includes this validation
                fitted = fitted_schedule_steps(
                    step,
                    step - loop_step0,
                    time.time() - loop_start,
                    elapsed0 + time.time() - t0,
                    tc.max_minutes * 60,
                    tc.steps,
                )
                schedule_steps = agree_on(fitted, device, world)
                bar.total = schedule_steps
                if writer is not None:
                    writer.add_scalar("train/schedule_steps", schedule_steps, step)
            if rank == 0:
                save_checkpoint()
            if world > 1:
                dist.barrier()
    bar.close()
    if rank == 0:
        if writer is not None:
            writer.close()
        if schedule_steps < tc.steps:
            print(f"train.fit_to_budget: the cosine schedule ran over {schedule_steps} of train.steps {tc.steps}")
        if tc.export and (run / "planner.pt").exists():
            Path(tc.export).parent.mkdir(parents=True, exist_ok=True)
            Path(tc.export).write_bytes((run / "planner.pt").read_bytes())
            print(f"exported {tc.export}")
    if world > 1:
        # End DDP without the gloo teardown deadlock. The DDP reducer holds the process group: freed
        # last, at this function's return, it destroys the gloo group holding the GIL, and the
        # group's destructor joins its worker thread, which may still be freeing the last
        # barrier's work and needs the GIL for that; both then wait for good (3 of 40 loaded
        # 2-process runs hung so, BENCHMARKS.md; pytorch/pytorch#56297). So: every rank waits for the others
        # (rank 0's export), the wrapper and what holds it go while the group registry still
        # holds the group, and `destroy_process_group` then frees the group without the GIL.
        dist.barrier()
        net = step_loss = None
        if tc.compile:
            torch._dynamo.reset()  # its caches may hold the compiled wrapper
        gc.collect()  # the wrapper's reference cycles go now, not at some later collection
        dist.destroy_process_group()
    return run


def main(argv: list[str] | None = None) -> None:
    training_cli(__doc__, VLARunConfig, "configs/vla_quart-online-10.yaml", train, argv)


if __name__ == "__main__":
    main()
