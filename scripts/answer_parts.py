"""Where a planner's answer spends its time: the parts of `Planner.act_raw`, timed in place.

    python scripts/answer_parts.py --variants quart,quart-online-10 --blocks 20 --json

The speed-up of #5 is 10 (P + 11 s) / (P + 3 s + d) for the prefill P, one backbone step s
and quart-online-10's ACD decode d (BENCHMARKS.md, "Where things stand"), so which part a
change cuts decides whether it moves the ratio. This times each part inside whole answers,
where the caches are as cold as a deployed planner's (a part timed alone in a loop runs
warm and quicker: BENCHMARKS.md, "Where an answer's time goes"): it wraps the planner's own
image encoder (`pooled`: convolutions and colour map), backbone (its first call per answer is
the prefill, the others the decode steps) and vocabulary decode, and leaves the code they run
as it is. `rest` is everything else of the answer (the prefix's small MLPs, the action head's
products and argmax, input checks). The planners' kernels are tuned first
(`Planner.tune_kernels`, as `vla.bench` does); their queries alternate in blocks
of 10, as in `vla.bench`. Prints medians in microseconds per answer (JSON with `--json`).

`--image-channels 16,32,64` also times a twin of each planner whose image encoder has those conv
widths (`model.image_channels`; the shipped files have 32,64,128), built from the planner's config
with random weights: an answer's time does not depend on the weights' values, so this measures,
without training, how much of the fixed part a narrower encoder would save and what that does to
the speed-up. The twins (named `<variant> image <widths>`) take their turns in the same blocks.

`--tokenizer FILE` (an ACD tokenizer file, e.g. a fresh `acd.train` run with another number of
tokens per chunk) likewise times a random-weight twin of each ACD planner of that chunk length
decoding with it: its tokens per chunk set the backbone steps of an answer, so this measures
what a tokenizer would do to the speed-up before a planner is trained on it. With both flags a
twin has both changes (named `<variant> image <widths> tokenizer <file stem>`); quart has no
tokenizer, so its twin then differs only in the widths, and with `--tokenizer` alone the speed-up
of the twins is taken against the planner quart itself.
"""

from __future__ import annotations

import argparse
import json
import time
from collections import defaultdict
from collections.abc import Callable
from dataclasses import replace
from pathlib import Path

import numpy as np
import torch

from acd import TokenizerError, load_tokenizer
from vla.model import VLAConfig
from vla.planner import Planner, build, load_planner

PARTS = ("image_encoder", "backbone_prefill", "backbone_step", "action_decode", "rest", "total")


def _timed(fn: Callable, record: Callable[[float], None]) -> Callable:
    def wrapper(*args, **kwargs):
        t0 = time.perf_counter()
        out = fn(*args, **kwargs)
        record(time.perf_counter() - t0)
        return out

    return wrapper


def instrument(planner: Planner) -> dict[str, list[float]]:
    """Wrap the planner's parts (instance attributes only) so each answer records their times
    into the returned lists; `record_answer` folds them into the totals after each answer."""
    model = planner.model
    current: dict[str, list[float]] = defaultdict(list)
    model.image.pooled = _timed(model.image.pooled, current["image_encoder"].append)
    model.backbone.forward = _timed(model.backbone.forward, current["backbone"].append)
    planner.vocab.decode = _timed(planner.vocab.decode, current["action_decode"].append)
    return current


def record_answer(current: dict[str, list[float]], total: float, out: dict[str, list[float]]) -> None:
    """Fold one answer's part times into `out` (seconds) and clear them for the next answer."""
    backbone = current["backbone"]
    parts = {
        "image_encoder": sum(current["image_encoder"]),
        "backbone_prefill": backbone[0],
        "action_decode": sum(current["action_decode"]),
    }
    steps = backbone[1:]
    out["backbone_step"].extend(steps)
    out["backbone_steps"].append(float(len(steps)))
    parts["rest"] = total - sum(parts.values()) - sum(steps)
    parts["total"] = total
    for key, value in parts.items():
        out[key].append(value)
    for values in current.values():
        values.clear()


def twin(
    planner: Planner,
    channels: tuple[int, int, int] | None = None,
    tokenizer: Path | None = None,
    seed: int = 0,
) -> Planner:
    """A planner of `planner`'s config with random weights and, where given, these image-encoder
    widths and this ACD tokenizer file (else the shipped tokenizer of its chunk length; quart
    takes none): for timing only."""
    cfg = planner.model.cfg if channels is None else replace(planner.model.cfg, image_channels=channels)
    torch.manual_seed(seed)
    model, vocab = build(cfg, tokenizer if cfg.variant != "quart" else None)
    return Planner(model, vocab, text_encoder=planner.text)


def twins(
    planners: dict[str, Planner], channels: tuple[int, int, int] | None, tokenizer: Path | None
) -> tuple[str | None, dict[str, Planner]]:
    """The twins `main` times beside `planners` and the suffix that names them (None: no twin
    asked for). With a tokenizer only the planners it can serve are twinned: the ACD ones of its
    chunk length, and quart too where the widths change."""
    if channels is None and tokenizer is None:
        return None, {}
    parts = [] if channels is None else ["image " + ",".join(map(str, channels))]
    chunk = None
    if tokenizer is not None:
        parts.append(f"tokenizer {tokenizer.stem}")
        chunk = load_tokenizer(tokenizer).chunk_len
    suffix = " ".join(parts)

    def served(p: Planner) -> bool:
        if p.name == "quart":
            return channels is not None
        return chunk is None or chunk == p.vocab.commands_per_query

    chosen = {v: p for v, p in planners.items() if served(p)}
    if tokenizer is not None and all(p.name == "quart" for p in chosen.values()):
        raise ValueError(f"--tokenizer {tokenizer}: no ACD planner here reads its chunks of {chunk} commands")
    return suffix, {f"{v} {suffix}": twin(p, channels, tokenizer) for v, p in chosen.items()}


def parse_channels(text: str) -> tuple[int, int, int]:
    """`16,32,64` -> (16, 32, 64), checked as `VLAConfig` checks `image_channels`."""
    try:
        return VLAConfig(image_channels=tuple(int(c) for c in text.split(","))).image_channels
    except ValueError as exc:
        raise argparse.ArgumentTypeError(f"{text!r}: {exc}") from exc


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--variants", default="quart,quart-online-10", help="variant names or planner .pt files")
    parser.add_argument("--blocks", type=int, default=20, help="blocks of 10 answers per planner")
    parser.add_argument("--threads", type=int, default=2)
    parser.add_argument("--no-tune-kernels", action="store_true")
    parser.add_argument("--image-channels", type=parse_channels, default=None, help="also time twins of these widths")
    parser.add_argument("--tokenizer", type=Path, default=None, help="also time twins decoding with this ACD tokenizer")
    parser.add_argument("--json", action="store_true")
    args = parser.parse_args(argv)
    if args.blocks < 1:
        parser.error("--blocks must be >= 1")

    torch.set_num_threads(args.threads)
    planners = {v: load_planner(v) for v in args.variants.split(",")}
    try:
        suffix, extra = twins(planners, args.image_channels, args.tokenizer)
    except (ValueError, TokenizerError) as exc:
        parser.error(str(exc))
    planners |= extra
    kernels = {v: None if args.no_tune_kernels else p.tune_kernels()["kernels"] for v, p in planners.items()}
    rng = np.random.default_rng(0)
    size = next(iter(planners.values())).model.cfg.image_size
    image = rng.integers(0, 255, (size, size, 3), dtype=np.uint8)
    proprio = rng.normal(size=23).astype(np.float32)
    instruction = "go to the red ball with a trotting gait"
    current = {v: instrument(p) for v, p in planners.items()}
    times: dict[str, dict[str, list[float]]] = {v: defaultdict(list) for v in planners}
    for block in range(args.blocks + 1):  # block 0 warms every planner up
        for v, planner in planners.items():
            for _ in range(10):
                t0 = time.perf_counter()
                planner.act_raw(image, instruction, proprio)
                total = time.perf_counter() - t0
                if block:
                    record_answer(current[v], total, times[v])
                else:
                    for values in current[v].values():
                        values.clear()
    out = {
        v: {
            **{f"{k}_us": float(np.median(t[k])) * 1e6 for k in PARTS},
            "backbone_steps": int(np.median(t["backbone_steps"])),
            "kernels": kernels[v],
        }
        for v, t in times.items()
    }
    for key in [""] if suffix is None else ["", f" {suffix}"]:
        q, o = out.get(f"quart{key}", out.get("quart")), out.get(f"quart-online-10{key}")
        if q is not None and o is not None:
            out[f"speedup_vs_quart_of_medians{key}"] = 10 * q["total_us"] / o["total_us"]
    if args.json:
        print(json.dumps(out))
        return
    for v, r in out.items():
        if isinstance(r, dict):
            print(v, " ".join(f"{k}={r[f'{k}_us']:.0f}" for k in PARTS), f"steps={r['backbone_steps']}")
    for key in (k for k in out if k.startswith("speedup_vs_quart_of_medians")):
        print(f"{key.replace('speedup_vs_quart_of_medians', 'speed-up of the median answers')}: {out[key]:.2f}")


if __name__ == "__main__":
    main()
