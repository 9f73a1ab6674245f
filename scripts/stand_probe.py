"""Why does a planner stand? Swap the image or the proprioception of a standing moment with
those of a walking one and see which makes it walk.

Runs one go_avoid episode with the planner under a latency profile, keeps the observation at
`--walk-at` (walking) and `--stand-at` (standing) seconds, then asks the planner again with the
standing image and the walking proprio (roll, pitch, height, foot contacts) and vice versa.

    python scripts/stand_probe.py --planner quart-online-10 --seed 100024 --walk-at 1.5 --stand-at 6 10
"""

from __future__ import annotations

import argparse

import numpy as np

from tasks import make_task
from tasks.latency import make_latency
from tasks.loop import run_episode
from vla.planner import load_planner

BODY = slice(4, 11)  # proprio: roll, pitch, height, four foot contacts (vla.model.VELOCITY_DIMS = 4 before)


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--planner", default="quart-online-10")
    parser.add_argument("--task", default="go_avoid")
    parser.add_argument("--seed", type=int, default=100024)
    parser.add_argument("--latency", default="fuyu-8b")
    parser.add_argument("--walk-at", type=float, default=1.5)
    parser.add_argument("--stand-at", type=float, nargs="+", default=[6.0, 10.0])
    args = parser.parse_args(argv)
    planner = load_planner(args.planner)
    latency = make_latency(args.latency)
    wanted = {round(args.walk_at, 2), *(round(t, 2) for t in args.stand_at)}
    snaps: dict[float, tuple] = {}

    def keep(task, command, obs, event):
        t = round(task.world.time, 2)
        if t in wanted:
            where = task.robot_xy_yaw()[0].copy()
            if hasattr(task, "obstacle_state"):  # go_avoid: how far the obstacle is to the side, executed vx
                where = np.array([*where, task.obstacle_state()[0][1] - where[1], command[0]])
            snaps[t] = (obs["image"].copy(), np.array(obs["proprio"]), obs["instruction"], where)

    task = make_task(args.task, "seen", args.seed)
    steps = int(round(max(wanted) / 0.02)) + 2
    run_episode(task, planner, args.seed, latency=latency, on_step=keep, max_steps=steps)
    planner.expect_latency(latency({"tokens": planner.tokens_per_query, "wall_time_s": 0.0}))
    walk_img, walk_prop, text, walk_xy = snaps[round(args.walk_at, 2)]

    def vx(image, proprio) -> float:
        return float(planner.act_raw(image, text, proprio)[0][:, 0].mean())

    head = f"{args.planner} {args.task} seed {args.seed}"
    print(f"{head}; walking at {args.walk_at} s (x {walk_xy[0]:.2f} m): vx {vx(walk_img, walk_prop):.2f}")
    for t in args.stand_at:
        img, prop, _, xy = snaps[round(t, 2)]
        mixed = prop.copy()
        mixed[BODY] = walk_prop[BODY]
        side = f", obstacle {xy[2]:+.2f} m aside, executing vx {xy[3]:.2f}" if len(xy) > 2 else ""
        print(
            f"  at {t} s (x {xy[0]:.2f} m{side}): as is vx {vx(img, prop):.2f}; with the walking body state "
            f"{vx(img, mixed):.2f}; the walking image with this body state {vx(walk_img, prop):.2f}"
        )


if __name__ == "__main__":
    main()
