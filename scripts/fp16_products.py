"""What a quicker backbone step does to the speed-up: the planners with their backbone's products
on the planner files' fp16 weights, against the products as shipped (fp32).

    python scripts/fp16_products.py --blocks 30 --json

The #5 speed-up is 10 (F + 12 b) / (F + 4 b + d) for the part of an answer both planners pay once
(F), one backbone call (b) and quart-online-10's ACD decode (d), so it falls when b shrinks and F
stays (BENCHMARKS.md, "The fixed part of an answer"). This measures that on the machine at hand
with a quicker b of the same numbers: the planner files store their weights in half precision,
so fbgemm's fp16-weight product with fp32 accumulation (`torch.fbgemm_linear_fp16_weight_fp32_activation`)
computes with exactly the weights the fp32 products use. It swaps the backbone's linear layers
(`vla.model.FewRowLinear`) onto that product in each mode and times whole answers, the modes and
then the two planners taking turns block by block in one process (blocks of 10 answers, the
first `--warmup` blocks not counted):

- `fp32`: the products as shipped (the planners' kernels tuned first, as `vla.bench` does);
- `fp16_prefill`: the few-row prefill's products on fp16 weights, the one-row steps as shipped;
- `fp16`: every product on fp16 weights, the one-row decode steps too.

First it checks that every mode answers as fp32 does: `--check-queries` seeded queries to each
planner, the token ids counted as equal or not and the largest command difference where they are.
Not part of the planners: the fbgemm functions are deprecated in torch 2.13 (this script silences
that warning), and on a torch without them it stops with a clear error.
"""

from __future__ import annotations

import argparse
import json
import time
import warnings
from collections import defaultdict

import numpy as np
import torch

from vla.model import FewRowLinear
from vla.planner import Planner, load_planner

MODES = ("fp32", "fp16_prefill", "fp16")
INSTRUCTIONS = ("go to the red ball", "go through the gap", "crawl under the bar", "unload the box on the blue mat")


class _Fp16Products:
    """The fbgemm fp16-weight product of one `FewRowLinear`, for the rows a mode gives it."""

    def __init__(self, layer: FewRowLinear) -> None:
        if not torch.equal(layer.weight.half().float(), layer.weight):
            raise ValueError("the layer's weights are not fp16 values: the fp16 product would change them")
        self.layer, self.fp32 = layer, layer.forward
        self.packed = torch.fbgemm_pack_gemm_matrix_fp16(layer.weight)
        self.bias = torch.zeros(layer.out_features) if layer.bias is None else layer.bias.detach()
        self.mode = "fp32"
        # torch warns once per process, on the first product: let it be this one (see fp16_products)
        torch.fbgemm_linear_fp16_weight_fp32_activation(torch.zeros(1, layer.in_features), self.packed, self.bias)

    def __call__(self, x: torch.Tensor) -> torch.Tensor:
        one_row = x.numel() == self.layer.in_features
        if self.mode == "fp16" or (self.mode == "fp16_prefill" and not one_row):
            rows = x.reshape(-1, self.layer.in_features)
            out = torch.fbgemm_linear_fp16_weight_fp32_activation(rows, self.packed, self.bias)
            return out.view(*x.shape[:-1], self.layer.out_features)
        return self.fp32(x)


def fp16_products(planner: Planner) -> list[_Fp16Products]:
    """Put every backbone linear layer of `planner` behind a switchable fp16 product (mode "fp32" until set)."""
    if not hasattr(torch, "fbgemm_linear_fp16_weight_fp32_activation"):
        raise SystemExit("this torch has no fbgemm fp16 product (torch.fbgemm_linear_fp16_weight_fp32_activation)")
    swaps = []
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # the fbgemm functions' deprecation warnings (torch gives each once)
        for layer in planner.model.backbone.modules():
            if isinstance(layer, FewRowLinear):
                swap = _Fp16Products(layer)
                layer.forward = swap
                swaps.append(swap)
    return swaps


def set_mode(swaps: list[_Fp16Products], mode: str) -> None:
    for swap in swaps:
        swap.mode = mode


def check_answers(planner: Planner, swaps: list[_Fp16Products], queries: int, seed: int = 1) -> dict:
    """Per mode: how many of `queries` seeded answers have the fp32 mode's token ids, and the
    largest command difference among those."""
    rng = np.random.default_rng(seed)
    size = planner.model.cfg.image_size
    asked = [
        (rng.integers(0, 256, (size, size, 3), dtype=np.uint8), rng.normal(size=23).astype(np.float32), i)
        for i in range(queries)
    ]
    answers = {}
    for mode in MODES:
        set_mode(swaps, mode)
        answers[mode] = [
            planner.act_raw(image, INSTRUCTIONS[i % len(INSTRUCTIONS)], proprio) for image, proprio, i in asked
        ]
    set_mode(swaps, "fp32")
    out = {}
    for mode in MODES[1:]:
        pairs = zip(answers["fp32"], answers[mode], strict=True)
        same = [(a, b) for a, b in pairs if a[1]["token_ids"] == b[1]["token_ids"]]
        out[mode] = {
            "same_token_ids": len(same),
            "queries": queries,
            "max_command_difference": max((float(np.abs(a[0] - b[0]).max()) for a, b in same), default=None),
        }
    return out


def time_modes(planners: dict[str, Planner], swaps: dict[str, list], blocks: int, warmup: int, seed: int = 0) -> dict:
    """Median answer (ms) per planner and mode: the modes rotate block by block (each block: 10
    answers of each planner in turn), so a drift of the machine hits every mode alike."""
    rng = np.random.default_rng(seed)
    size = next(iter(planners.values())).model.cfg.image_size
    images = [rng.integers(0, 256, (size, size, 3), dtype=np.uint8) for _ in range(10)]
    proprio = rng.normal(size=23).astype(np.float32)
    times: dict[tuple[str, str], list[float]] = defaultdict(list)
    for block in range(blocks + warmup):
        for mode in MODES[block % len(MODES) :] + MODES[: block % len(MODES)]:
            for variant, planner in planners.items():
                set_mode(swaps[variant], mode)
                for image in images:
                    t0 = time.perf_counter()
                    planner.act_raw(image, "go to the red ball with a trotting gait", proprio)
                    if block >= warmup:
                        times[(variant, mode)].append(time.perf_counter() - t0)
    for variant in planners:
        set_mode(swaps[variant], "fp32")
    return {variant: {mode: float(np.median(times[(variant, mode)])) * 1e3 for mode in MODES} for variant in planners}


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--blocks", type=int, default=30, help="timed blocks of 10 answers per planner and mode")
    parser.add_argument("--warmup", type=int, default=3, help="blocks first run and not counted")
    parser.add_argument("--check-queries", type=int, default=40, help="seeded queries compared per planner and mode")
    parser.add_argument("--threads", type=int, default=2)
    parser.add_argument("--no-tune-kernels", action="store_true")
    parser.add_argument("--json", action="store_true")
    args = parser.parse_args(argv)
    if args.blocks < 1 or args.warmup < 0 or args.check_queries < 0:
        parser.error("--blocks must be >= 1, --warmup and --check-queries >= 0")

    torch.set_num_threads(args.threads)
    planners = {v: load_planner(v) for v in ("quart", "quart-online-10")}
    kernels = {v: None if args.no_tune_kernels else p.tune_kernels()["kernels"] for v, p in planners.items()}
    swaps = {v: fp16_products(p) for v, p in planners.items()}
    checks = {v: check_answers(p, swaps[v], args.check_queries) for v, p in planners.items()}
    answer_ms = time_modes(planners, swaps, args.blocks, args.warmup)
    out = {"kernels": kernels, "same_answers": checks, "answer_ms": answer_ms, "speedup_vs_quart": {}}
    for mode in MODES:
        quart, ours = answer_ms["quart"][mode], answer_ms["quart-online-10"][mode]
        out["speedup_vs_quart"][mode] = 10 * quart / ours
    out["quart-online-10_commands_per_s"] = {m: 10 / answer_ms["quart-online-10"][m] * 1e3 for m in MODES}
    if args.json:
        print(json.dumps(out))
        return
    for mode in MODES:
        quart, ours = answer_ms["quart"][mode], answer_ms["quart-online-10"][mode]
        rate = out["quart-online-10_commands_per_s"][mode]
        print(
            f"{mode:13s} quart {quart:.2f} ms  quart-online-10 {ours:.2f} ms"
            f"  speed-up {out['speedup_vs_quart'][mode]:.2f}  {rate:.0f} commands/s"
        )
    for variant, check in checks.items():
        for mode, c in check.items():
            print(f"{variant} {mode}: the same token ids on {c['same_token_ids']} of {c['queries']} queries")


if __name__ == "__main__":
    main()
