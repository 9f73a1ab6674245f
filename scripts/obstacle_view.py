"""Where go_avoid's static block leaves the head camera's view, and where planners stand before
the sliding bar. One line per episode.

    python scripts/obstacle_view.py --planners expert,quart-online-10 --episodes 50 [--split seen] [--json]

For the static-block and sliding-bar episodes among `--episodes` seeds from 100000 of
`--split`, each planner under `--latency` (the expert: none):

- static block: how far before the block (along x, base to block centre) the robot was when
  the block was last inside the head camera's field of view while the robot was still short
  of it, and for how long it then walked on without the block in view before drawing level
  with it. Visibility is geometric: any of the block's 8 corners inside the camera's frustum
  (its pose and `fovy` read from the MuJoCo model each step; occlusion ignored).
- sliding bar: where the robot stood (forward command under `STOP_VX` for at least
  `STAND_S`, after it had walked), as distances of the base before the bar's lane; a stand
  within `NEAR_LANE` m of the lane is one the expert's clean data almost never holds.

Why (BENCHMARKS.md, "Falls that were collisions"): quart-online-10's failures at the block are
collisions after it turned back to the target early, and every robot, the expert too, passes
the block's last metre with the block out of view; before the bar it stops again just short
of the lane after the bar has passed, out of the bar's sight, and walks into its return.
"""

from __future__ import annotations

import argparse
import json

import mujoco
import numpy as np
import torch

from locomotion import constants as LC
from tasks import make_task
from tasks.evaluate import build_planner
from tasks.go_avoid import DEFAULT_BALL_COUNT, ball_count_arg, set_ball_release, set_bar
from tasks.latency import make_latency
from tasks.loop import run_episode

BLOCK_HALF = 0.25  # m, tasks.go_avoid's static block (a cube)
STOP_VX = 0.1  # m/s: a forward command below this counts as standing
STAND_S = 0.3  # s a stand must last
NEAR_LANE = 0.7  # m: a stand with the base this close to the bar's lane (centre line; the expert stands ~0.85 m)


def in_view(model: mujoco.MjModel, data: mujoco.MjData, points: np.ndarray) -> bool:
    """Is any of `points` [K, 3] (world) inside the head camera's frustum?"""
    cam = model.camera(LC.HEAD_CAMERA)
    pos, rot = data.cam_xpos[cam.id], data.cam_xmat[cam.id].reshape(3, 3)
    local = (points - pos) @ rot  # camera frame: x right, y up, looking along -z
    depth = -local[:, 2]
    half = np.tan(np.deg2rad(model.cam_fovy[cam.id]) / 2)  # square image: the same both ways
    ok = (depth > 0) & (np.abs(local[:, 0]) < half * depth) & (np.abs(local[:, 1]) < half * depth)
    return bool(ok.any())


def block_corners(center_xy) -> np.ndarray:
    cx, cy = center_xy
    h = BLOCK_HALF
    return np.array([[cx + sx * h, cy + sy * h, z] for sx in (-1, 1) for sy in (-1, 1) for z in (0.0, 2 * h)])


def stands(x: np.ndarray, vx_cmd: np.ndarray, lane_x: float) -> list[float]:
    """Distances (m) of the base before `lane_x` at the start of each stand after the first walk."""
    walked = np.maximum.accumulate(vx_cmd >= STOP_VX)
    standing = (vx_cmd < STOP_VX) & np.concatenate([[False], walked[:-1]])
    out, run = [], 0
    for k, s in enumerate(standing):
        run = run + 1 if s else 0
        if run == int(round(STAND_S / LC.CONTROL_DT)):
            out.append(float(lane_x - x[k - run + 1]))
    return out


def episode(planner, split: str, seed: int, latency: str, robot) -> dict | None:
    task = make_task("go_avoid", split, seed, walker=robot, render=planner.name != "expert")
    task.generate(seed)
    kind = task.layout["kind"]
    if kind not in ("static", "sliding_bar"):
        task.close()
        return None
    seen: list[bool] = []
    if kind == "static":
        corners = block_corners(task.layout["obstacle_pos"])

        def on_step(task, command, obs, event) -> None:
            seen.append(in_view(task.world.model, task.world.data, corners))
    else:
        on_step = None
    res = run_episode(task, planner, seed, latency=make_latency(latency), on_step=on_step)
    task.close()
    x = np.array(res.record["position"])[:, 0]
    out = {"seed": seed, "kind": kind, "success": res.success, "failure": res.failure}
    lane_x = float(task.layout["obstacle_pos"][0])
    if kind == "static":
        short = x < lane_x - BLOCK_HALF  # not yet level with the block's near face
        visible = np.array(seen) & short
        last = np.flatnonzero(visible)
        out["last_seen_before_m"] = round(float(lane_x - x[last[-1]]), 3) if len(last) else None
        after = short & (np.arange(len(x)) > (last[-1] if len(last) else -1))
        out["blind_s"] = float(after.sum() * LC.CONTROL_DT)
    else:
        out["stands_before_lane_m"] = [round(d, 3) for d in stands(x, np.array(res.record["commands"])[:, 0], lane_x)]
        out["stood_near_lane"] = any(d < NEAR_LANE for d in out["stands_before_lane_m"])
    return out


def summarize(rows: list[dict]) -> dict:
    static = [r for r in rows if r["kind"] == "static"]
    bar = [r for r in rows if r["kind"] == "sliding_bar"]

    def mean(v: list) -> float | None:
        v = [a for a in v if a is not None]
        return float(np.mean(v)) if v else None

    return {
        "static": len(static),
        "static_solved": sum(r["success"] for r in static),
        "static_last_seen_before_m_mean": mean([r["last_seen_before_m"] for r in static]),
        "static_blind_s_mean": mean([r["blind_s"] for r in static]),
        "bar": len(bar),
        "bar_solved": sum(r["success"] for r in bar),
        "bar_stood_near_lane": sum(r["stood_near_lane"] for r in bar),
        "bar_failed_after_standing_near_lane": sum(r["stood_near_lane"] and not r["success"] for r in bar),
    }


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--planners", default="expert,quart-online-10")
    parser.add_argument("--episodes", type=int, default=50, help="seeds from 100000 (static and bar episodes kept)")
    parser.add_argument("--split", default="seen")
    parser.add_argument("--latency", default="fuyu-8b", help="for the learned planners; the expert: none")
    parser.add_argument("--ball-count", type=ball_count_arg, default=DEFAULT_BALL_COUNT)
    parser.add_argument("--json", action="store_true")
    args = parser.parse_args(argv)

    from locomotion import load_walker

    torch.set_num_threads(1)
    set_ball_release(count=args.ball_count)  # the seeds' draws depend on it (the episodes match the evaluation's)
    set_bar(motion="sliding")  # the stands it measures are before the sliding bar
    robot = load_walker(None)
    report = {}
    for name in args.planners.split(","):
        planner = build_planner(name)
        latency = "none" if name == "expert" else args.latency
        seeds = range(100000, 100000 + args.episodes)
        rows = [r for seed in seeds if (r := episode(planner, args.split, seed, latency, robot))]
        report[name] = {"summary": summarize(rows), "episodes": rows}
        if not args.json:
            for r in rows:
                detail = (
                    f"block last seen {r['last_seen_before_m']} m before it, then {r['blind_s']:.2f} s blind"
                    if r["kind"] == "static"
                    else f"stands at {r['stands_before_lane_m']} m before the lane"
                )
                outcome = "solved" if r["success"] else r["failure"]
                print(f"{name:>16} {r['seed']} {r['kind']:<11} {outcome:<9} {detail}")
            print(name, json.dumps(report[name]["summary"]))
    if args.json:
        print(json.dumps(report))


if __name__ == "__main__":
    main()
