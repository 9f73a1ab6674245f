"""How do planners meet go_avoid's rolling ball? One line per rolling-ball episode.

    python scripts/ball_approach.py --planners expert,quart,quart-online-10 --balls 6

For the first `--balls` rolling-ball episodes of the seen split (seeds from 100000), under
`--latency` (the expert: none): the outcome, how far from the ball's lane the robot was
when the ball started rolling (it is released on the robot's time to reach it), the mean
commanded and measured forward speed while the robot was within 2.2 m of the lane before
the release, and how far past the lane the robot got. A planner that stops before the
release never sees the ball roll.

It also says where the robot's first stop near the ball came from (the first executed
forward command under `STOP_VX` within 2.2 m of the lane, after it has walked): the answer that brought it was
computed on a frame taken some time before or after the ball started rolling. A stop on a
frame from before the release is anticipation (the planner stops where the ball usually
rolls), not a reaction to the roll; the last lines count the outcomes of each kind.

`--ball-count K` puts the row of K look-alike balls of `tasks.go_avoid.set_ball_release`
beside the path (one drawn per episode rolls; "the lane" is then the rolling ball's), and
each line also says which ball rolled and before which balls the robot stopped: a planner
that anticipates the row stops before every ball, one that reacts only before the rolling one.
"""

from __future__ import annotations

import argparse
from collections import Counter

import numpy as np
import torch

from locomotion import constants as LC
from tasks import make_task
from tasks.evaluate import build_planner
from tasks.go_avoid import DEFAULT_BALL_COUNT, ball_count_arg
from tasks.latency import make_latency
from tasks.loop import run_episode

STOP_VX = 0.2  # m/s: a forward command below this counts as stopping for the ball


def first_stop(res, cross: float, step_starts: list[float], release_t: float | None) -> tuple[str, str]:
    """(kind, detail) of the first stop within 2.2 m of the ball's lane: whether the answer
    that brought it was computed on a frame from before or after the ball's release.
    `step_starts`: the simulated time at the start of each control step."""
    x = np.array(res.record["position"])[:, 0]
    vx_cmd = np.array(res.record["commands"])[:, 0]
    walked = np.maximum.accumulate(vx_cmd >= STOP_VX)  # not the stand before the first answer
    near = np.flatnonzero((x > cross - 2.2) & (vx_cmd < STOP_VX) & np.concatenate([[False], walked[:-1]]))
    if len(near) == 0:
        return "never stopped", ""
    step = int(near[0])
    k = int(np.searchsorted(np.asarray(res.arrival_times) - 1e-9, step_starts[step], side="right")) - 1
    frame_t = res.query_times[k] if k >= 0 else 0.0
    detail = f"stopped {cross - x[step]:.2f} m before the lane"
    if release_t is None:
        return "stopped, never released", detail
    kind = "stopped on a frame before the release" if frame_t < release_t - 1e-9 else "stopped on a frame after it"
    return kind, f"{detail}, on the frame of {frame_t - release_t:+.2f} s from the release"


def stops_before_balls(res, lanes: list[float]) -> list[int]:
    """Indices of the balls (lanes along x, in order) the robot stopped before: each stop (a
    forward command dropping under `STOP_VX` after walking) counts for the first lane ahead of
    it, if that lane is within 2.2 m."""
    x = np.array(res.record["position"])[:, 0]
    walking = np.array(res.record["commands"])[:, 0] >= STOP_VX
    stops = np.flatnonzero(walking[:-1] & ~walking[1:]) + 1
    out: list[int] = []
    for step in stops:
        ahead = [j for j, lane in enumerate(lanes) if x[step] < lane <= x[step] + 2.2]
        if ahead and ahead[0] not in out:
            out.append(ahead[0])
    return out


def ball_lanes(layout: dict) -> list[float]:
    """The lanes (x) of every ball beside the path, in order: the resting ones and the rolling one."""
    return sorted([float(b[0]) for b in layout.get("resting_balls", [])] + [float(layout["cross_x"])])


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
    parser.add_argument(
        "--ball-count", type=ball_count_arg, default=DEFAULT_BALL_COUNT, help="balls beside the path, one rolls"
    )
    args = parser.parse_args(argv)
    from locomotion import load_walker
    from tasks.go_avoid import set_ball_release

    set_ball_release(count=args.ball_count)

    torch.set_num_threads(1)
    walker = load_walker(None)
    seeds = ball_seeds(args.balls)
    for name in args.planners.split(","):
        planner = build_planner(name)
        latency = make_latency("none" if name == "expert" else args.latency)
        counts: Counter = Counter()
        for seed in seeds:
            task = make_task("go_avoid", "seen", seed, walker=walker, render=name != "expert")
            starts: list[float] = []  # simulated time at the start of each control step
            released: list[float] = []  # ... of the step in which the ball started rolling

            def note_release(task, command, obs, event, starts=starts, released=released):
                starts.append(task.world.time - LC.CONTROL_DT)
                if task.ball_release_x is not None and not released:
                    released.append(starts[-1])

            res = run_episode(task, planner, seed, latency=latency, on_step=note_release)
            cross, release_x = task.layout["cross_x"], task.ball_release_x
            x = np.array(res.record["position"])[:, 0]
            vx_cmd = np.array(res.record["commands"])[:, 0]
            before = (x > cross - 2.2) & (x < (cross if release_x is None else release_x))
            release = "never released" if release_x is None else f"released at {cross - release_x:.2f} m"
            speed = np.diff(x, prepend=x[0]) / 0.02
            outcome = "ok" if res.success else res.failure
            stop = first_stop(res, cross, starts, released[0] if released else None)
            row = ""
            if args.ball_count > 1:
                lanes = ball_lanes(task.layout)
                stopped_at = stops_before_balls(res, lanes)
                row = f"; ball {task.layout['live_ball']} of {len(lanes)} rolled, stopped before balls {stopped_at}"
            print(
                f"{name} seed {seed}: {outcome}, {release} (release time {task.layout['release_time']:.2f} s), "
                f"before it commanded vx "
                f"{vx_cmd[before].mean():.2f} m/s, moved {speed[before].mean():.2f} m/s, got to "
                f"{x.max() - cross:+.2f} m past the lane; {', '.join(v for v in stop if v)}{row}"
            )
            counts[(stop[0], outcome)] += 1
            task.close()
        for (kind, outcome), n in sorted(counts.items()):
            print(f"  {name}: {kind}: {outcome} {n}")


if __name__ == "__main__":
    main()
