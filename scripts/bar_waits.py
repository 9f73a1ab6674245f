"""How long the expert stands before go_avoid's sliding bar, and for how much of it the bar is
far to the side (likely out of the planner's 64x64 view).

Why: the shipped quart-online-10 stands for good after the rolling ball has passed, looking at
a clear path (BENCHMARKS.md, "A second frame"). A clear path in go_avoid is also what the
expert sees while it waits for the bar to come back, so "clear path: stand" is in the data.

    python scripts/bar_waits.py --data data/quard [--aside 1.2] [--json]
    python scripts/bar_waits.py --simulate 99 [--bar-amplitude 1.5 --bar-period 7 9] [--json]

`--simulate N` runs the expert itself (no latency, no rendering) on the sliding-bar episodes
among the first N seen seeds from 100000, with the bar's constants given (default: the
shipped bar), instead of reading a dataset: how observable a candidate bar's waits would be.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import numpy as np

from locomotion.constants import CONTROL_DT
from tasks import make_task
from tasks.dataset import load_manifest
from tasks.go_avoid import bar_motion, bar_y, set_bar


def wait_steps(lay: dict, t, vx, pos, bar_ys, aside: float, stand_vx: float = 0.1) -> tuple[int, int]:
    """(control steps standing before the bar, of them with the bar's centre more than `aside` m
    from the robot's line) for one episode's time, commanded vx, base position and bar y."""
    stand = (vx < stand_vx) & (pos[:, 0] < lay["cross_x"] - 0.3) & (t > 0.5)  # waiting before the bar
    far = np.abs(bar_ys - pos[:, 1]) > aside
    return int(stand.sum()), int((stand & far).sum())


def summary(per_episode: list[tuple[int, int]], aside: float) -> dict:
    steps = [s for s, _ in per_episode]
    return {
        "episodes": len(per_episode),
        "standing_s": sum(steps) * CONTROL_DT,
        "standing_bar_aside_s": sum(a for _, a in per_episode) * CONTROL_DT,
        "standing_per_episode_s": float(np.mean(steps)) * CONTROL_DT if steps else 0.0,
        "standing_max_s": max(steps, default=0) * CONTROL_DT,
        "aside_m": aside,
    }


def bar_waits(root: Path, aside: float = 1.2) -> dict:
    per_episode = []
    for e in load_manifest(root):
        if e["task"] != "go_avoid" or not e.get("success") or e.get("go_avoid_bar", "sliding") != "sliding":
            continue  # (data from before the released bar record no motion: theirs slides)
        task = make_task("go_avoid", e["split"], e["seed"], render=False)
        with bar_motion("sliding"):
            task.generate()  # the episode's layout, without building the scene
        lay = task.layout
        if lay["kind"] != "sliding_bar":
            continue
        with np.load(root / e["path"]) as z:
            vx, pos = z["commands"][:, 0], z["position"]
        t = np.arange(len(vx)) * CONTROL_DT
        per_episode.append(wait_steps(lay, t, vx, pos, bar_y(lay, t), aside))
    return summary(per_episode, aside)


def simulated_waits(episodes: int, aside: float = 1.2, walker: str | None = None) -> dict:
    """The same figures from the expert run here (no latency, no rendering) on the sliding-bar
    episodes among the first `episodes` seen seeds from 100000, with tasks.go_avoid's bar as set."""
    from locomotion import load_walker
    from tasks.loop import ExpertPlanner, run_episode

    robot = load_walker(walker)
    per_episode, solved = [], 0
    for seed in range(100000, 100000 + episodes):
        task = make_task("go_avoid", "seen", seed, render=False, walker=robot)
        task.generate(seed)
        if task.layout["kind"] != "sliding_bar":
            continue
        rows = []

        def record(task, command, obs, info, rows=rows):
            xy = task.robot_xy_yaw()[0]
            rows.append((task.world.time, xy[0], xy[1], command[0], bar_y(task.layout, task.world.time)))

        solved += run_episode(task, ExpertPlanner(), seed, on_step=record).success
        r = np.array(rows)
        per_episode.append(wait_steps(task.layout, r[:, 0], r[:, 3], r[:, 1:3], r[:, 4], aside))
        task.close()
    return {**summary(per_episode, aside), "solved": solved}


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--data", default="data/quard")
    parser.add_argument("--aside", type=float, default=1.2, help="bar centre this far (m) from the robot's line")
    parser.add_argument("--simulate", type=int, default=0, metavar="N", help="run the expert on N seeds instead")
    parser.add_argument("--bar-amplitude", type=float, default=None, help="with --simulate: the bar's sweep (m)")
    parser.add_argument("--bar-period", type=float, nargs=2, default=None, metavar=("LO", "HI"))
    parser.add_argument("--json", action="store_true")
    args = parser.parse_args(argv)
    if not args.simulate and (args.bar_amplitude is not None or args.bar_period is not None):
        raise SystemExit("--bar-amplitude and --bar-period change the bar of --simulate only (a dataset has its own)")
    if args.simulate:
        try:
            set_bar(args.bar_amplitude, args.bar_period, motion="sliding")  # this script studies the sliding bar
        except ValueError as exc:
            raise SystemExit(str(exc)) from None
        out = simulated_waits(args.simulate, args.aside)
    else:
        out = bar_waits(Path(args.data), args.aside)
    if args.json:
        print(json.dumps(out))
    else:
        print(
            f"{out['episodes']} sliding-bar episodes: the expert stands {out['standing_s']:.0f} s before the bar, "
            f"{out['standing_bar_aside_s']:.0f} s of it with the bar more than {args.aside} m aside; "
            f"{out['standing_per_episode_s']:.1f} s per episode (at most {out['standing_max_s']:.1f})"
        )


if __name__ == "__main__":
    main()
