"""Closed-loop evaluation suite: success per task and split, with real (simulated) latency.

    python -m tasks.evaluate --planner expert --tasks all --split all --episodes 50 --json
    python -m tasks.evaluate --planner quart-online-10 --latency fuyu-8b --episodes 5
    python -m tasks.evaluate --planner quart,quart-online-10 --latency fuyu-8b   # side by side

The walker runs at 50 Hz; the planner is queried asynchronously (`tasks.loop`): an answer
to a query issued at simulated time t arrives at t + L. `--hold last|stop` sets what
the robot does once a chunk runs out. Evaluation seeds are disjoint from the collection
seeds (`--seed`, default 100000). Results (JSON + Markdown table) go to `--out`; with a
comma list of planners each is evaluated on the same episodes and a comparison table
(the paper's Table II: success per split and the effective command rate, one row per
planner) is printed and saved as `compare_<latency>.md`. `--go-avoid-balls K` evaluates
go_avoid with a row of K look-alike balls of which a drawn one rolls (default 3: the row
the shipped planners were trained on; 1: the one ball of the earlier sessions;
`tasks.go_avoid.set_ball_release`); `--go-avoid-bar released|sliding` its bar's motion
(default released: what the shipped planners were trained on; sliding: the
bar of the earlier sessions; `tasks.go_avoid.set_bar`). Every result records both.
"""

from __future__ import annotations

import argparse
import json
import time
from collections import Counter
from pathlib import Path
from typing import Any

import numpy as np
import yaml

from tasks import SPLITS, TASKS, make_task
from tasks.go_avoid import BAR_MOTIONS, DEFAULT_BALL_COUNT, DEFAULT_BAR_MOTION, add_go_avoid_arguments, configure
from tasks.latency import make_latency
from tasks.loop import ExpertPlanner, run_episode
from tasks.parallel import run_jobs
from tasks.video import VideoRecorder

PLANNERS = ("expert", "quart", "quart-online-1", "quart-online-5", "quart-online-10")
_W: dict[str, Any] = {}


def planner_label(name: str) -> str:
    """A file-name-safe label: the name itself, or `<run folder>-<file stem>` for a .pt path."""
    return f"{Path(name).parent.name}-{Path(name).stem}" if name.endswith(".pt") else name


def build_planner(name: str, device: str = "cpu"):
    """The planner object: a name from PLANNERS or a planner checkpoint file (`*.pt`, e.g. a
    training run's). Learned planners come from `vla`; a missing or bad checkpoint is an error."""
    is_file = name.endswith(".pt")
    if name not in PLANNERS and not is_file:
        raise SystemExit(f"unknown planner {name!r}; choose from {PLANNERS} or give a planner .pt file")
    if name == "expert":
        return ExpertPlanner()
    try:
        from vla import load_planner
    except ImportError as exc:
        raise SystemExit(f"planner {name!r} needs the vla package, which is not available: {exc}") from exc
    from vla.planner import PlannerError

    try:
        return load_planner(Path(name) if is_file else name, device=device)
    except PlannerError as exc:
        raise SystemExit(str(exc)) from exc


def load_instructions(path: Path) -> list[dict[str, Any]]:
    """[{task, split, instruction}] from a YAML/JSON file; malformed input is a clear error."""
    if not path.is_file():
        raise SystemExit(f"instructions file not found: {path}")
    try:
        data = yaml.safe_load(path.read_text())  # JSON is YAML
    except yaml.YAMLError as exc:
        raise SystemExit(f"{path}: not valid YAML/JSON: {exc}") from exc
    items = data.get("instructions") if isinstance(data, dict) else data
    if not isinstance(items, list) or not items:
        raise SystemExit(f"{path}: expected a list of {{task, split, instruction(s)}} entries")
    out = []
    for i, item in enumerate(items):
        if not isinstance(item, dict) or "task" not in item:
            raise SystemExit(f"{path}: entry {i} needs a 'task'")
        if item["task"] not in TASKS:
            raise SystemExit(f"{path}: entry {i}: unknown task {item['task']!r}")
        split = item.get("split", "seen")
        if split not in SPLITS:
            raise SystemExit(f"{path}: entry {i}: unknown split {split!r}")
        texts = item.get("instructions", item.get("instruction"))
        texts = [texts] if isinstance(texts, str) else texts
        if not texts or not all(isinstance(t, str) and t.strip() for t in texts):
            raise SystemExit(f"{path}: entry {i}: 'instruction' must be a non-empty string or list of strings")
        out.extend({"task": item["task"], "split": split, "instruction": t} for t in texts)
    return out


def _init(
    planner: str,
    latency: str,
    scale: float,
    hold: str,
    walker: str | None,
    image_size: int,
    go_avoid_balls: int = DEFAULT_BALL_COUNT,
    go_avoid_bar: str = DEFAULT_BAR_MOTION,
) -> None:
    import torch

    from locomotion import load_walker

    torch.set_num_threads(1)
    configure(go_avoid_balls, go_avoid_bar)
    _W.update(
        planner=build_planner(planner),
        latency=make_latency(latency, scale),
        hold=hold,
        walker=load_walker(walker),
        image_size=image_size,
    )


def _episode(job: dict[str, Any]) -> dict[str, Any]:
    task = make_task(
        job["task"],
        job["split"],
        job["seed"],
        image_size=_W["image_size"],
        walker=_W["walker"],
        instruction=job.get("instruction"),
        render=_W["planner"].name != "expert" or job["video"],
    )
    recorder = VideoRecorder() if job["video"] else None
    t0 = time.time()
    res = run_episode(task, _W["planner"], job["seed"], latency=_W["latency"], hold=_W["hold"], on_step=recorder)
    if recorder is not None:
        recorder.write(Path(job["video_dir"]) / f"{job['task']}_{job['split']}_{job['seed']}.mp4")
    task.close()
    return {
        "task": res.task,
        "split": res.split,
        "seed": res.seed,
        "success": res.success,
        "failure": res.failure,
        "sim_time": res.sim_time,
        "queries": res.queries,
        "command_rate_hz": res.command_rate_hz,
        "held_steps": res.held_steps,
        "wall_s": time.time() - t0,
        "instruction": res.instruction,
        "variant": task.variant(),
        "mean_latency_s": mean_latency(res),
    }


def mean_latency(res) -> float:
    """Mean simulated time between issuing a query and its answer arriving."""
    n = len(res.arrival_times)
    return float(np.mean(np.array(res.arrival_times) - np.array(res.query_times[:n]))) if n else 0.0


def summarize(results: list[dict], planner: str, latency: str) -> dict[str, Any]:
    success: dict[str, dict[str, float]] = {}
    failures: dict[str, dict[str, dict[str, int]]] = {}
    episodes: dict[str, dict[str, int]] = {}
    for task in sorted({r["task"] for r in results}):
        for split in sorted({r["split"] for r in results if r["task"] == task}):
            rs = [r for r in results if r["task"] == task and r["split"] == split]
            success.setdefault(task, {})[split] = float(np.mean([r["success"] for r in rs]))
            episodes.setdefault(task, {})[split] = len(rs)
            failures.setdefault(task, {})[split] = dict(Counter(r["failure"] for r in rs if r["failure"]))
    # success per scene kind where a task draws several (go_avoid: static / rolling ball / sliding bar)
    success_by_variant: dict[str, dict[str, dict[str, float]]] = {}
    episodes_by_variant: dict[str, dict[str, dict[str, int]]] = {}
    for task, split, kind in sorted({(r["task"], r["split"], r["variant"]) for r in results if r.get("variant")}):
        rs = [r["success"] for r in results if (r["task"], r["split"], r.get("variant")) == (task, split, kind)]
        success_by_variant.setdefault(task, {}).setdefault(split, {})[kind] = float(np.mean(rs))
        episodes_by_variant.setdefault(task, {}).setdefault(split, {})[kind] = len(rs)
    splits = sorted({r["split"] for r in results})
    average = {s: float(np.mean([success[t][s] for t in success if s in success[t]])) for s in splits}
    return {
        "planner": planner,
        "latency": latency,
        "success": success,
        "average": average,
        "episodes": episodes,
        "total_episodes": len(results),
        "failures": failures,
        "success_by_variant": success_by_variant,
        "episodes_by_variant": episodes_by_variant,
        "command_rate_hz": float(np.mean([r["command_rate_hz"] for r in results])) if results else 0.0,
        "queries_per_episode": float(np.mean([r["queries"] for r in results])) if results else 0.0,
    }


def markdown_table(summary: dict[str, Any]) -> str:
    splits = sorted(summary["average"])
    head = "| task | " + " | ".join(splits) + " |\n|---|" + "---|" * len(splits) + "\n"
    rows = "".join(
        f"| {t} | " + " | ".join(f"{summary['success'][t].get(s, float('nan')):.2f}" for s in splits) + " |\n"
        for t in summary["success"]
    )
    avg = "| **average** | " + " | ".join(f"{summary['average'][s]:.2f}" for s in splits) + " |\n"
    kinds = "".join(
        f"\n{task}, {split}, by scene: "
        + ", ".join(
            f"{v} {rate:.2f} ({summary['episodes_by_variant'][task][split][v]})" for v, rate in per_kind.items()
        )
        + "\n"
        for task, per_split in summary.get("success_by_variant", {}).items()
        for split, per_kind in per_split.items()
    )
    return (
        f"planner `{summary['planner']}`, latency `{summary['latency']}`, effective command rate "
        f"{summary['command_rate_hz']:.1f} Hz\n\n" + head + rows + avg + kinds
    )


def comparison_table(summaries: list[dict[str, Any]]) -> str:
    """One row per planner: average success per split, command rate, mean query latency."""
    splits = sorted({s for summary in summaries for s in summary["average"]})
    head = (
        "| planner | latency | " + " | ".join(splits) + " | command rate (Hz) | query latency (s) |\n"
        "|---|---|" + "---|" * (len(splits) + 2) + "\n"
    )
    rows = "".join(
        f"| {s['planner']} | {s['latency']} | "
        + " | ".join(f"{s['average'][sp]:.2f}" if sp in s["average"] else "-" for sp in splits)
        + f" | {s['command_rate_hz']:.1f} | {s.get('query_latency_s', 0.0):.3f} |\n"
        for s in summaries
    )
    return head + rows


def evaluate(
    planner: str,
    tasks: list[str],
    splits: list[str],
    episodes: int,
    latency: str = "none",
    latency_scale: float = 1.0,
    hold: str = "last",
    seed: int = 100000,
    workers: int = 2,
    image_size: int = 64,
    walker: str | None = None,
    video: int = 0,
    instructions: Path | None = None,
    out: Path = Path("results"),
    progress: bool = True,
    save: bool = True,
    go_avoid_balls: int = DEFAULT_BALL_COUNT,
    go_avoid_bar: str = DEFAULT_BAR_MOTION,
) -> dict[str, Any]:
    """Run the suite and return the summary (also saved as JSON + Markdown under `out`).
    `go_avoid_balls`: go_avoid's row of look-alike balls, one of which rolls (the default, 3, is
    what the shipped planners were trained on; 1: the one ball of the earlier sessions;
    `tasks.go_avoid.set_ball_release`); `go_avoid_bar`: its bar's motion (`tasks.go_avoid.BAR_MOTIONS`)."""
    if go_avoid_balls < 1:
        raise SystemExit(f"--go-avoid-balls must be >= 1, got {go_avoid_balls}")
    if go_avoid_bar not in BAR_MOTIONS:
        raise SystemExit(f"--go-avoid-bar must be one of {BAR_MOTIONS}, got {go_avoid_bar!r}")
    try:
        make_latency(latency)  # validate before any simulation
    except ValueError as exc:
        raise SystemExit(str(exc)) from exc
    built = build_planner(planner)  # a missing checkpoint fails here, not in a worker
    jobs = []
    video_dir = str(out / "videos" / f"{planner_label(planner)}_{latency}")
    if instructions is not None:
        for item in load_instructions(instructions):
            for i in range(episodes):
                jobs.append({**item, "seed": seed + i, "video": i < video, "video_dir": video_dir})
    else:
        for task in tasks:
            for split in splits:
                for i in range(episodes):
                    jobs.append(
                        {"task": task, "split": split, "seed": seed + i, "video": i < video, "video_dir": video_dir}
                    )
    results = list(
        run_jobs(
            _episode,
            jobs,
            workers,
            _init,
            (planner, latency, latency_scale, hold, walker, image_size, go_avoid_balls, go_avoid_bar),
            desc=f"eval {planner}",
            progress=progress,
            postfix=lambda rs: f"success={sum(r['success'] for r in rs)}/{len(rs)}",
        )
    )
    summary = summarize(results, planner, latency)
    summary["latency_scale"] = latency_scale
    summary["go_avoid_balls"] = go_avoid_balls  # the default may change: every result says which go_avoid
    summary["go_avoid_bar"] = go_avoid_bar
    # which planner gave these figures (file, hash, tokens, training step), where it can say
    summary["planner_info"] = built.describe() if hasattr(built, "describe") else {"name": built.name}
    summary["query_latency_s"] = float(np.mean([r["mean_latency_s"] for r in results])) if results else 0.0
    if save:
        out.mkdir(parents=True, exist_ok=True)
        stem = f"{planner_label(planner)}_{latency}" + (f"_x{latency_scale:g}" if latency_scale != 1.0 else "")
        (out / f"{stem}.json").write_text(json.dumps({**summary, "runs": results}, indent=1))
        (out / f"{stem}.md").write_text(markdown_table(summary))
        log_tensorboard(summary, out / "tb" / stem)
    return summary


def log_tensorboard(summary: dict[str, Any], logdir: Path) -> None:
    from torch.utils.tensorboard import SummaryWriter

    writer = SummaryWriter(str(logdir))
    for task, per_split in summary["success"].items():
        for split, value in per_split.items():
            writer.add_scalar(f"success/{task}/{split}", value, 0)
    for split, value in summary["average"].items():
        writer.add_scalar(f"average/{split}", value, 0)
    writer.add_scalar("command_rate_hz", summary["command_rate_hz"], 0)
    writer.close()


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument(
        "--planner", default="expert", help=f"one of {PLANNERS} or a planner .pt file; a comma list compares"
    )
    parser.add_argument("--tasks", default="all")
    parser.add_argument("--split", default="seen", help="seen | unseen_visual | unseen_language | all | a,b")
    parser.add_argument("--episodes", type=int, default=5, help="per task and split")
    parser.add_argument("--latency", default="none", help="none | measured | a profile in configs/latency.yaml")
    parser.add_argument("--latency-scale", type=float, default=1.0)
    parser.add_argument("--hold", default="last", choices=["last", "stop"])
    parser.add_argument("--seed", type=int, default=100000)
    parser.add_argument("--workers", type=int, default=2)
    parser.add_argument("--image-size", type=int, default=64)
    parser.add_argument("--walker", default=None)
    parser.add_argument("--video", type=int, default=0, help="mp4s of the first K episodes per task/split")
    parser.add_argument("--instructions", type=Path, default=None)
    parser.add_argument("--out", type=Path, default=Path("results"))
    add_go_avoid_arguments(parser)
    parser.add_argument("--json", action="store_true")
    args = parser.parse_args(argv)

    from tasks.collect import parse_list

    tasks = parse_list(args.tasks, list(TASKS), "task(s)")
    splits = parse_list(args.split, SPLITS, "split(s)")
    planners = [p.strip() for p in args.planner.split(",") if p.strip()]
    if not planners:
        raise SystemExit(f"--planner: name at least one of {PLANNERS}")
    for name in planners:  # every name and checkpoint is checked before any simulation
        build_planner(name)
    summaries = [run_one(name, tasks, splits, args) for name in planners]
    if len(summaries) == 1:
        print(json.dumps(summaries[0]) if args.json else markdown_table(summaries[0]))
        return
    table = comparison_table(summaries)
    args.out.mkdir(parents=True, exist_ok=True)
    (args.out / f"compare_{args.latency}.md").write_text(table)
    if args.json:
        print(json.dumps({"planners": {s["planner"]: s for s in summaries}}))
    else:
        print("\n\n".join(markdown_table(s) for s in summaries) + "\n\n" + table)


def run_one(planner: str, tasks: list[str], splits: list[str], args: argparse.Namespace) -> dict[str, Any]:
    return evaluate(
        planner,
        tasks,
        splits,
        args.episodes,
        args.latency,
        args.latency_scale,
        args.hold,
        args.seed,
        args.workers,
        args.image_size,
        args.walker,
        args.video,
        args.instructions,
        args.out,
        progress=not args.json,
        go_avoid_balls=args.go_avoid_balls,
        go_avoid_bar=args.go_avoid_bar,
    )


if __name__ == "__main__":
    main()
