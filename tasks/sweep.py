"""Success against planner latency: sweep the latency profile's scale for several planners.

    python -m tasks.sweep --planners quart,quart-online-10 --scales 0,0.5,1,2 --tasks go_avoid --episodes 10

Writes ``<out>/latency_sweep.json`` and ``latency_sweep.png`` (success vs mean query
latency in simulated seconds, one line per planner).
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

from tasks import SPLITS, TASKS
from tasks.collect import parse_list
from tasks.evaluate import evaluate
from tasks.go_avoid import add_go_avoid_arguments


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--planners", default="quart,quart-online-10")
    parser.add_argument("--scales", default="0,0.5,1,2")
    parser.add_argument("--latency", default="fuyu-8b")
    parser.add_argument("--tasks", default="go_avoid")
    parser.add_argument("--split", default="seen")
    parser.add_argument("--episodes", type=int, default=10)
    parser.add_argument("--workers", type=int, default=2)
    parser.add_argument("--out", type=Path, default=Path("results"))
    add_go_avoid_arguments(parser)
    parser.add_argument("--json", action="store_true")
    args = parser.parse_args(argv)
    tasks = parse_list(args.tasks, list(TASKS), "task(s)")
    splits = parse_list(args.split, SPLITS, "split(s)")
    rows = []
    for planner in args.planners.split(","):
        for scale in [float(s) for s in args.scales.split(",")]:
            latency = "none" if scale == 0 else args.latency
            s = evaluate(
                planner,
                tasks,
                splits,
                args.episodes,
                latency,
                max(scale, 1e-9),
                workers=args.workers,
                out=args.out,
                progress=not args.json,
                save=False,
                go_avoid_balls=args.go_avoid_balls,
                go_avoid_bar=args.go_avoid_bar,
            )
            avg = sum(s["average"].values()) / len(s["average"])
            rows.append(
                {
                    "planner": planner,
                    "scale": scale,
                    "success": avg,
                    "latency_s": s["query_latency_s"],
                    "command_rate_hz": s["command_rate_hz"],
                }
            )
    args.out.mkdir(parents=True, exist_ok=True)
    (args.out / "latency_sweep.json").write_text(json.dumps(rows, indent=1))
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(6, 4))
    for planner in dict.fromkeys(r["planner"] for r in rows):
        pts = [r for r in rows if r["planner"] == planner]
        ax.plot([r["latency_s"] for r in pts], [r["success"] for r in pts], "o-", label=planner)
    ax.set_xlabel("query latency [simulated s]")
    ax.set_ylabel(f"success ({args.tasks}, {args.split})")
    ax.set_ylim(-0.02, 1.02)
    ax.grid(alpha=0.3)
    ax.legend()
    fig.tight_layout()
    fig.savefig(args.out / "latency_sweep.png", dpi=110)
    print(json.dumps(rows) if args.json else "\n".join(str(r) for r in rows))


if __name__ == "__main__":
    main()
