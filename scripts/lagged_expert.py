"""How much does a task punish latency alone? The scripted expert behind each planner's latency.

    python scripts/lagged_expert.py --tasks go_avoid --split seen --episodes 50 --latency fuyu-8b --json
    python scripts/lagged_expert.py --tasks go_avoid --episodes 48 --release-time 0.8 --json  # one release time
    python scripts/lagged_expert.py --tasks go_avoid --episodes 48 --bar-amplitude 1.5 --bar-period 7 9 --json
    python scripts/lagged_expert.py --tasks go_avoid --episodes 99 --shape two-tokens=2x10 --json  # one more shape
    python scripts/lagged_expert.py --tasks go_avoid --episodes 99 --ball-count 3 --json  # a row of balls, one rolls
    python scripts/lagged_expert.py --tasks go_avoid --episodes 99 --bar released --json  # the released bar

For each planner shape (quart: 12 tokens, one command per answer; quart-online-10: the
shipped chunk-10 tokenizer's tokens, 10 commands per answer; and no latency) the expert answers with perfect
perception and no foresight (`tasks.loop.ExpertPlanner` with that answer shape), so the success gap between the
shapes is the task's, not a learned planner's. Success per task and per scene kind.
`--shape NAME=TxN` (repeatable) adds an answer shape: T tokens per answer (its latency under
the profile; 0: no latency at all), N commands per answer.
"""

from __future__ import annotations

import argparse
import json
import time
from collections import Counter

import numpy as np

from acd import load_tokenizer
from tasks import SPLITS, TASKS, make_task
from tasks.go_avoid import BAR_MOTIONS, set_ball_release, set_bar
from tasks.latency import make_latency
from tasks.loop import ExpertPlanner, run_episode
from tasks.parallel import run_jobs

SHAPES = {"quart": (12, 1), "quart-online-10": (load_tokenizer(10).tokens_per_chunk, 10), "none": (0, 1)}
_W: dict = {}


def _init(
    walker: str | None,
    release_time: float | None = None,
    bar_amplitude: float | None = None,
    bar_period: tuple[float, float] | None = None,
    ball_count: int | None = None,
    bar_motion: str | None = None,
) -> None:
    import torch

    from locomotion import load_walker

    torch.set_num_threads(1)
    _W["walker"] = load_walker(walker)
    # every ball of go_avoid released this long before it would meet the robot; that many balls
    set_ball_release(None if release_time is None else (release_time, release_time), ball_count)
    set_bar(bar_amplitude, bar_period, bar_motion)  # another sliding bar (a design sweep) or the released one


def parse_shape(text: str) -> tuple[str, tuple[int, int]]:
    """'NAME=TxN' -> (NAME, (T tokens per answer, N commands per answer))."""
    try:
        name, dims = text.split("=")
        tokens, chunk = (int(v) for v in dims.lower().split("x"))
    except ValueError:
        raise ValueError(f"--shape wants NAME=TxN (e.g. two-tokens=2x10), got {text!r}") from None
    if not name or tokens < 0 or chunk < 1:
        raise ValueError(f"--shape {text!r}: needs a name, T >= 0 tokens and N >= 1 commands")
    return name, (tokens, chunk)


def _episode(job: tuple) -> dict:
    shape, (tokens, chunk), task_name, split, seed, latency = job
    task = make_task(task_name, split, seed, walker=_W["walker"], render=False)
    planner = ExpertPlanner(tokens_per_query=tokens, chunk=chunk)
    res = run_episode(task, planner, seed, latency=make_latency("none" if tokens == 0 else latency))
    out = {"shape": shape, "task": task_name, "variant": task.variant(), "success": res.success, "failure": res.failure}
    task.close()
    return out


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--tasks", default="go_avoid", help="comma list or 'all'")
    parser.add_argument("--split", default="seen", choices=SPLITS)
    parser.add_argument("--episodes", type=int, default=50)
    parser.add_argument("--latency", default="fuyu-8b")
    parser.add_argument("--seed", type=int, default=100000)
    parser.add_argument("--workers", type=int, default=2)
    parser.add_argument("--walker", default=None)
    parser.add_argument("--release-time", type=float, default=None, help="go_avoid: fix the ball's release time (s)")
    parser.add_argument("--ball-count", type=int, default=None, help="go_avoid: balls beside the path, one rolls")
    parser.add_argument("--bar-amplitude", type=float, default=None, help="go_avoid: bar sweep (m)")
    parser.add_argument(
        "--bar-period", type=float, nargs=2, default=None, metavar=("LO", "HI"), help="go_avoid: bar period (s)"
    )
    parser.add_argument("--bar", choices=BAR_MOTIONS, default=None, help="go_avoid: the bar's motion")
    parser.add_argument("--shape", action="append", default=[], metavar="NAME=TxN", help="one more answer shape")
    parser.add_argument("--json", action="store_true")
    args = parser.parse_args(argv)
    try:
        shapes = dict(SHAPES, **dict(parse_shape(text) for text in args.shape))
    except ValueError as exc:
        raise SystemExit(str(exc)) from None
    names = list(TASKS) if args.tasks == "all" else args.tasks.split(",")
    unknown = [n for n in names if n not in TASKS]
    if unknown:
        raise SystemExit(f"unknown task(s) {unknown}; choose from {sorted(TASKS)}")
    make_latency(args.latency)  # an unknown profile is an error before any simulation
    try:  # a bad bar or ball is an error here, before the workers start
        set_bar(args.bar_amplitude, args.bar_period, args.bar)
        release = None if args.release_time is None else (args.release_time, args.release_time)
        set_ball_release(release, args.ball_count)
    except ValueError as exc:
        raise SystemExit(str(exc)) from None
    jobs = [
        (shape, dims, name, args.split, seed, args.latency)
        for shape, dims in shapes.items()
        for name in names
        for seed in range(args.seed, args.seed + args.episodes)
    ]
    t0 = time.time()
    init_args = (args.walker, args.release_time, args.bar_amplitude, args.bar_period, args.ball_count, args.bar)
    results = list(run_jobs(_episode, jobs, args.workers, _init, init_args))
    out: dict = {"latency": args.latency, "split": args.split, "episodes": args.episodes}
    if args.release_time is not None:
        out["release_time"] = args.release_time
    if args.ball_count is not None:
        out["ball_count"] = args.ball_count
    if args.bar is not None:
        out["bar"] = args.bar
    if args.bar_amplitude is not None:
        out["bar_amplitude"] = args.bar_amplitude
    if args.bar_period is not None:
        out["bar_period"] = args.bar_period
    out["shapes"] = {k: {"tokens": t, "commands": n} for k, (t, n) in shapes.items()}
    for shape in shapes:
        for name in names:
            rs = [r for r in results if r["shape"] == shape and r["task"] == name]
            kinds = sorted({r["variant"] for r in rs})
            out.setdefault(shape, {})[name] = {
                "success": float(np.mean([r["success"] for r in rs])),
                "success_by_variant": {
                    k: float(np.mean([r["success"] for r in rs if r["variant"] == k])) for k in kinds
                },
                "episodes_by_variant": {k: sum(r["variant"] == k for r in rs) for k in kinds},
                "failures": dict(Counter(r["failure"] for r in rs if r["failure"])),
            }
    out["wall_s"] = time.time() - t0
    print(json.dumps(out) if args.json else json.dumps(out, indent=1))


if __name__ == "__main__":
    main()
