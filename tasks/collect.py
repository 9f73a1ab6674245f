"""Collect expert episodes into a dataset (see `tasks.dataset` for the format).

    python -m tasks.collect --out data/quard --tasks all --splits seen --episodes 100 [--workers 2]
                            [--image-size 64] [--image-every 5] [--video 2] [--noise 1.0 --seed-base 1000]
                            [--hesitate 3.0]

Episodes run in worker processes (both cores by default), each written atomically; a
re-run with the same arguments resumes: finished (task, split, seed) triples are skipped,
never duplicated. Only successful episodes go under ``episodes/``; failures go under
``failed/`` for analysis. Seeds are ``seed_base + i`` per task and split.

``--noise S`` collects DART-style recovery data: the robot executes the expert's command
plus correlated velocity noise (`tasks.experts.CommandNoise`; each episode draws its
scale uniformly from [0, S]) while the
episode records the expert's clean command as ``commands`` (the executed one as
``executed``, and the planner-visible proprioception holds the executed one). Use a
separate ``--seed-base`` for noisy episodes so that they add to a clean dataset.

``--hesitate S`` adds recovery data for stopping: the first time the expert walks on after
a stop, the robot keeps standing for a drawn 0 to S seconds while the label already says
"walk on" (`tasks.experts.Hesitation`).

``--go-avoid-balls K`` collects go_avoid with a row of K look-alike balls of which a drawn
one rolls (`tasks.go_avoid.set_ball_release`; default 3, the shipped planners' data; 1: the one ball
of the earlier sessions); the
go_avoid episodes record it as ``go_avoid_balls``. ``--go-avoid-bar released|sliding`` picks
the bar's motion (`tasks.go_avoid.set_bar`; default released, the shipped planners' data),
recorded as ``go_avoid_bar``.
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

import numpy as np

from locomotion import commands as cmds
from tasks import SPLITS, TASKS, make_task
from tasks.dataset import FORMAT_VERSION, append_manifest, episode_path, load_manifest, write_episode
from tasks.go_avoid import DEFAULT_BALL_COUNT, DEFAULT_BAR_MOTION, add_go_avoid_arguments, configure
from tasks.loop import ExpertPlanner, run_episode
from tasks.parallel import run_jobs
from tasks.video import VideoRecorder

_WORKER: dict = {}


def parse_list(value: str, allowed: tuple[str, ...] | list[str], what: str) -> list[str]:
    items = list(allowed) if value == "all" else [v.strip() for v in value.split(",") if v.strip()]
    bad = [v for v in items if v not in allowed]
    if bad:
        raise SystemExit(f"unknown {what} {bad}; choose from {list(allowed)} or 'all'")
    return items


def _init_worker(
    walker: str | None,
    image_size: int,
    noise: float = 0.0,
    hesitate: float = 0.0,
    go_avoid_balls: int = DEFAULT_BALL_COUNT,
    go_avoid_bar: str = DEFAULT_BAR_MOTION,
) -> None:
    import torch

    from locomotion import load_walker

    _WORKER["go_avoid"] = configure(go_avoid_balls, go_avoid_bar)
    torch.set_num_threads(1)
    _WORKER["walker"] = load_walker(walker)
    _WORKER["image_size"] = image_size
    _WORKER["noise"] = noise
    _WORKER["hesitate"] = hesitate


def collect_one(job: tuple[str, str, int, int, str, bool]) -> dict:
    task_name, split, seed, image_every, out, video = job
    task = make_task(task_name, split, seed, image_size=_WORKER["image_size"], walker=_WORKER["walker"])
    recorder = VideoRecorder() if video else None
    t0 = time.time()
    expert = ExpertPlanner(noise=_WORKER["noise"], hesitate=_WORKER["hesitate"])
    res = run_episode(task, expert, seed, image_every=image_every, on_step=recorder)
    rec = res.record
    # the label is the expert's clean command, clipped into range as the walker would
    labels = cmds.CommandClipper().clip(np.array(expert.labels))
    commands = labels.astype(np.float32)
    if res.success:
        commands[-1, cmds.IDX["terminate"]] = 1.0  # the planner's stop signal
    arrays = {
        "commands": commands,
        "executed": np.array(rec["commands"], dtype=np.float32),
        "proprio": np.array(rec["proprio"], dtype=np.float32),
        "position": np.array(rec["position"], dtype=np.float32),
        "yaw": np.array(rec["yaw"], dtype=np.float32),
        "images": np.array(rec["images"], dtype=np.uint8),
        "image_steps": np.array(rec["image_steps"], dtype=np.int32),
    }
    meta = {
        "task": task_name,
        "split": split,
        "seed": seed,
        "instruction": res.instruction,
        "success": res.success,
        "failure": res.failure,
        "length": res.steps,
        "sim_time": res.sim_time,
        "image_every": image_every,
        "image_size": _WORKER["image_size"],
        "noise": _WORKER["noise"],
        "noise_scale": expert.noise.scale,  # this episode's draw from [0, noise]
        "hesitate": _WORKER["hesitate"],
        "hesitation_s": expert.hesitation.total_s,  # the standing added after its first stop
        "referent_xy": [float(v) for v in task.referent_xy()],  # what the instruction names (privileged)
        "version": FORMAT_VERSION,
        **(_WORKER["go_avoid"] if task_name == "go_avoid" else {}),
    }
    path = episode_path(Path(out), task_name, split, seed, res.success)
    write_episode(path, arrays, meta)
    if recorder is not None:
        recorder.write(Path(out) / "videos" / f"{task_name}_{split}_{seed:06d}.mp4")
    task.close()
    return {
        **meta,
        "path": str(path.relative_to(out)),
        "bytes": path.stat().st_size,
        "frames": len(rec["images"]),
        "wall_s": time.time() - t0,
    }


def collect(
    out: Path,
    tasks: list[str],
    splits: list[str],
    episodes: int,
    workers: int = 2,
    image_size: int = 64,
    image_every: int = 5,
    seed_base: int = 0,
    walker: str | None = None,
    video: int = 0,
    progress: bool = True,
    noise: float = 0.0,
    hesitate: float = 0.0,
    go_avoid_balls: int = DEFAULT_BALL_COUNT,
    go_avoid_bar: str = DEFAULT_BAR_MOTION,
) -> dict:
    out.mkdir(parents=True, exist_ok=True)
    done = {(e["task"], e["split"], e["seed"]) for e in load_manifest(out)}
    existing = load_manifest(out)
    (out / "manifest.jsonl").write_text("".join(json.dumps(e) + "\n" for e in existing))  # reconcile
    jobs = []
    for task in tasks:
        for split in splits:
            for i in range(episodes):
                seed = seed_base + i
                if (task, split, seed) not in done:
                    jobs.append((task, split, seed, image_every, str(out), i < video))
    stats = {"episodes": 0, "successes": 0, "frames": 0, "bytes": 0, "skipped": len(done)}
    t0 = time.time()
    results = run_jobs(
        collect_one,
        jobs,
        workers,
        _init_worker,
        (walker, image_size, noise, hesitate, go_avoid_balls, go_avoid_bar),
        desc="collect",
        progress=progress,
        postfix=lambda rs: f"success={sum(r['success'] for r in rs)}/{len(rs)}",
    )
    for r in results:
        append_manifest(out, {k: v for k, v in r.items() if k not in ("bytes", "frames", "wall_s")})
        stats["episodes"] += 1
        stats["successes"] += int(r["success"])
        stats["frames"] += r["frames"]
        stats["bytes"] += r["bytes"]
    wall = time.time() - t0
    stats["wall_s"] = wall
    stats["episodes_per_min"] = stats["episodes"] / wall * 60 if stats["episodes"] else 0.0
    stats["frames_per_s"] = stats["frames"] / wall if stats["episodes"] else 0.0
    stats["bytes_per_episode"] = stats["bytes"] / stats["episodes"] if stats["episodes"] else 0.0
    return stats


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--out", type=Path, default=Path("data/quard"))
    parser.add_argument("--tasks", default="all")
    parser.add_argument("--splits", default="seen")
    parser.add_argument("--episodes", type=int, default=50, help="per task and split")
    parser.add_argument("--workers", type=int, default=2)
    parser.add_argument("--image-size", type=int, default=64)
    parser.add_argument("--image-every", type=int, default=5, help="control steps between frames (5 = 10 Hz)")
    parser.add_argument("--seed-base", type=int, default=0)
    parser.add_argument("--walker", default=None)
    parser.add_argument("--video", type=int, default=0, help="write mp4s of the first K episodes per task/split")
    parser.add_argument("--noise", type=float, default=0.0, help="DART-style command noise scale (0 = clean expert)")
    parser.add_argument(
        "--hesitate", type=float, default=0.0, help="max seconds the robot keeps standing after the expert walks on"
    )
    add_go_avoid_arguments(parser)
    parser.add_argument("--json", action="store_true")
    args = parser.parse_args(argv)
    if args.noise < 0 or args.hesitate < 0:
        raise SystemExit("--noise and --hesitate must be >= 0")
    tasks = parse_list(args.tasks, list(TASKS), "task(s)")
    splits = parse_list(args.splits, SPLITS, "split(s)")
    stats = collect(
        args.out,
        tasks,
        splits,
        args.episodes,
        args.workers,
        args.image_size,
        args.image_every,
        args.seed_base,
        args.walker,
        args.video,
        progress=not args.json,
        noise=args.noise,
        hesitate=args.hesitate,
        go_avoid_balls=args.go_avoid_balls,
        go_avoid_bar=args.go_avoid_bar,
    )
    print(json.dumps(stats) if args.json else "\n".join(f"{k:>18}: {v}" for k, v in stats.items()))


if __name__ == "__main__":
    main()
