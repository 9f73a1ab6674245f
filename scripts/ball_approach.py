"""How do planners meet go_avoid's rolling ball? One line per rolling-ball episode.

    python scripts/ball_approach.py --planners expert,quart,quart-online-10 --balls 6

For the first `--balls` rolling-ball episodes of the seen split (seeds from 100000), under
`--latency` (the expert: none): the outcome, how far from the ball's lane the robot was
when the ball started rolling (it is released on the robot's time to reach it), the mean
commanded and measured forward speed while the robot was within 2.2 m of the lane before
the release, and how far past the lane the robot got. A planner that stops before the
release never sees the ball roll.
"""

from __future__ import annotations

import argparse

import numpy as np
import torch

from tasks import make_task
from tasks.evaluate import build_planner
from tasks.latency import make_latency
from tasks.loop import run_episode


def ball_seeds(count: int, seed0: int = 100000) -> list[int]:
    out, seed = [], seed0
    while len(out) < count:
        task = make_task("go_avoid", "seen", seed, render=False)
        task.generate(seed)
        if task.layout["kind"] == "rolling_ball":
            out.append(seed)
        seed += 1
    return out


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--planners", default="expert,quart,quart-online-10")
    parser.add_argument("--balls", type=int, default=6)
    parser.add_argument("--latency", default="fuyu-8b")
    args = parser.parse_args(argv)
    from locomotion import load_walker

    torch.set_num_threads(1)
    walker = load_walker(None)
    seeds = ball_seeds(args.balls)
    for name in args.planners.split(","):
        planner = build_planner(name)
        latency = make_latency("none" if name == "expert" else args.latency)
        for seed in seeds:
            task = make_task("go_avoid", "seen", seed, walker=walker, render=name != "expert")
            res = run_episode(task, planner, seed, latency=latency)
            cross, release_x = task.layout["cross_x"], task.ball_release_x
            x = np.array(res.record["position"])[:, 0]
            vx_cmd = np.array(res.record["commands"])[:, 0]
            before = (x > cross - 2.2) & (x < (cross if release_x is None else release_x))
            release = "never released" if release_x is None else f"released at {cross - release_x:.2f} m"
            speed = np.diff(x, prepend=x[0]) / 0.02
            outcome = "ok" if res.success else res.failure
            print(
                f"{name} seed {seed}: {outcome}, {release} (release time {task.layout['release_time']:.2f} s), "
                f"before it commanded vx "
                f"{vx_cmd[before].mean():.2f} m/s, moved {speed[before].mean():.2f} m/s, got to "
                f"{x.max() - cross:+.2f} m past the lane"
            )
            task.close()


if __name__ == "__main__":
    main()
