"""Diagnostic: can the planner's image encoder learn the first turn of an episode at all?

    python scripts/first_frame_probe.py --scenes 400 --steps 2000 [--film] [--size 64] [--json]
        [--text-encoder minilm+colour [--colour-synonyms 0.5] [--colour-match]]
        [--test-split unseen_visual --test-scenes 100]

Renders the first egocentric frame of `--scenes` fresh scenes per task (seeds 200000+,
seen split, both cores), labels each with the sign of the scripted expert's first yaw-rate
command, and trains `vla.model.ImageEncoder` (+ the frozen instruction embedding, a small
MLP head) on 85% of the scenes to predict it; it reports the turn-sign accuracy on the
other 15% per task (frames where the expert turns faster than 0.3 rad/s). With
`--test-split` it also scores `--test-scenes` first frames per task of that split (seeds
300000+; e.g. unseen_visual: held-out colours, shapes and letters, never trained on). It isolates the
grounding problem from everything else in a planner: no proprioception, no action tokens.
On 2026-12-15 (`--film`) this probe reached 0.92 on held-out scenes, while planners trained
on uniformly sampled episode frames scored a coin toss on the same question (BENCHMARKS.md).
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path

import numpy as np
import torch
from torch import nn

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

GROUNDED_TASKS = ("distinguish", "go_to", "go_through", "unload", "go_avoid")


def render_first_frames(job: tuple[str, list[int], int, str]) -> dict[str, list]:
    """First frame, instruction and the expert's first yaw rate for each seed of one task."""
    from locomotion import constants as LC
    from locomotion import load_walker
    from tasks import make_task
    from tasks.experts import make_expert

    torch.set_num_threads(1)
    name, seeds, size, split = job
    walker = load_walker(None)
    out: dict[str, list] = {"task": [], "instruction": [], "wz": [], "image": []}
    for seed in seeds:
        task = make_task(name, split, seed, walker=walker)
        task.reset(seed)
        out["task"].append(name)
        out["instruction"].append(task.instruction)
        out["wz"].append(float(make_expert(name).plan(task, task.privileged())[2]))
        out["image"].append(task.world.render(LC.HEAD_CAMERA, size, size))
        task.close()
    return out


class TurnProbe(nn.Module):
    def __init__(self, film: bool, text_dim: int, hidden: int = 256, colour_match: bool = False) -> None:
        super().__init__()
        from vla.model import ImageEncoder

        self.image = ImageEncoder(hidden, 4, film_dim=text_dim if film else 0, colour_match=colour_match)
        self.text = nn.Linear(text_dim, hidden)
        self.head = nn.Sequential(nn.Linear(hidden * 17, hidden), nn.GELU(), nn.Linear(hidden, 1))

    def forward(self, images: torch.Tensor, text: torch.Tensor) -> torch.Tensor:
        x = torch.cat([self.image(images, text).flatten(1), self.text(text)], dim=1)
        return self.head(x)[:, 0]


def main(argv: list[str] | None = None) -> dict:
    from tasks.vocab import UNSEEN_COLORS
    from vla.data import augment_images
    from vla.text import COLOUR_VARIANTS, draw_variants, make_text_encoder, with_variants

    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--scenes", type=int, default=400, help="scenes per task")
    ap.add_argument("--steps", type=int, default=2000)
    ap.add_argument("--size", type=int, default=64, help="image side in pixels")
    ap.add_argument("--film", action="store_true", help="FiLM-condition the image encoder on the instruction")
    ap.add_argument("--text-encoder", default="minilm", help="vla.text encoder name (e.g. minilm+colour)")
    ap.add_argument(
        "--colour-synonyms", type=float, default=0.0, help="share of training frames with a colour-name variant"
    )
    ap.add_argument(
        "--colour-match", action="store_true", help="add the named colour's match map (needs minilm+colour)"
    )
    ap.add_argument("--test-split", default=None, help="also score first frames of this split")
    ap.add_argument("--test-scenes", type=int, default=100, help="scenes per task of --test-split")
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--json", action="store_true")
    args = ap.parse_args(argv)
    if args.colour_match and args.text_encoder != "minilm+colour":
        ap.error("--colour-match needs --text-encoder minilm+colour")
    torch.manual_seed(0)
    t0 = time.time()
    text_encoder = make_text_encoder(args.text_encoder)

    def render(split: str, seed0: int, scenes: int, variants: int = 0):
        seeds = list(range(seed0, seed0 + scenes))
        jobs = [(n, seeds[k :: args.workers], args.size, split) for n in GROUNDED_TASKS for k in range(args.workers)]
        frames: dict[str, list] = {"task": [], "instruction": [], "wz": [], "image": []}
        if args.workers > 1:
            with ProcessPoolExecutor(args.workers) as pool:
                parts = list(pool.map(render_first_frames, jobs))
        else:
            threads = torch.get_num_threads()  # the renderer sets 1 for its worker processes
            parts = [render_first_frames(job) for job in jobs]
            torch.set_num_threads(threads)
        for part in parts:
            for k, v in part.items():
                frames[k] += v
        unique = sorted(set(frames["instruction"]))
        index = torch.tensor([unique.index(t) for t in frames["instruction"]])
        if variants:  # synonyms: per unique instruction, its variants' rows in the table
            table, synonyms = with_variants(text_encoder, unique, variants, exclude=UNSEEN_COLORS)
        else:
            table, synonyms = text_encoder.encode(unique), None
        wz = torch.tensor(frames["wz"])
        return torch.from_numpy(np.stack(frames["image"])), (table, index, synonyms), wz, np.array(frames["task"])

    variants = COLOUR_VARIANTS if args.colour_synonyms > 0 else 0
    images, (table, index, synonyms), wz, tasks = render("seen", 200000, args.scenes, variants)
    text = table[index]
    test = render(args.test_split, 300000, args.test_scenes) if args.test_split else None
    render_s = time.time() - t0
    turning, left = wz.abs() > 0.3, (wz > 0).float()
    perm = torch.from_numpy(np.random.default_rng(0).permutation(len(wz)))
    n_val = len(wz) * 15 // 100
    val, train = perm[:n_val], perm[n_val:]
    train = train[turning[train]]
    val = val[turning[val]]
    probe = TurnProbe(args.film, text_encoder.dim, colour_match=args.colour_match)
    opt = torch.optim.AdamW(probe.parameters(), 3e-4, weight_decay=0.05)
    gen = torch.Generator().manual_seed(0)
    for _ in range(args.steps):
        b = train[torch.randint(len(train), (64,), generator=gen)]
        rows = index[b] if synonyms is None else draw_variants(index[b], synonyms, args.colour_synonyms, gen)
        logits = probe(augment_images(images[b], gen, shift=max(1, args.size // 32)), table[rows])
        loss = nn.functional.binary_cross_entropy_with_logits(logits, left[b])
        opt.zero_grad()
        loss.backward()
        opt.step()
    with torch.no_grad():
        hit = ((probe(images[val], text[val]) > 0).float() == left[val]).numpy()
    vt = tasks[val.numpy()]
    result = {
        "val_turn_accuracy": float(hit.mean()),
        "val_turn_accuracy_per_task": {t: float(hit[vt == t].mean()) for t in GROUNDED_TASKS if (vt == t).any()},
        "val_frames": int(len(val)),
        "train_frames": int(len(train)),
        "film": args.film,
        "text_encoder": args.text_encoder,
        "colour_synonyms": args.colour_synonyms,
        "colour_match": args.colour_match,
        "size": args.size,
        "render_s": render_s,
        "wall_s": time.time() - t0,
    }
    if test is not None:
        t_images, (t_table, t_index, _), t_wz, t_tasks = test
        t_text = t_table[t_index]
        keep = t_wz.abs() > 0.3
        with torch.no_grad():
            t_hit = ((probe(t_images[keep], t_text[keep]) > 0).float() == (t_wz[keep] > 0).float()).numpy()
        kt = t_tasks[keep.numpy()]
        result["test_split"] = args.test_split
        result["test_turn_accuracy"] = float(t_hit.mean())
        result["test_turn_accuracy_per_task"] = {
            t: float(t_hit[kt == t].mean()) for t in GROUNDED_TASKS if (kt == t).any()
        }
        result["test_frames"] = int(keep.sum())
    print(json.dumps(result, indent=None if args.json else 2))
    return result


if __name__ == "__main__":
    main()
