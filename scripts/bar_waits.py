"""How long the expert stands before go_avoid's sliding bar, and for how much of it the bar is
far to the side (likely out of the planner's 64x64 view).

Why: the shipped quart-online-10 stands for good after the rolling ball has passed, looking at
a clear path (BENCHMARKS.md, "A second frame"). A clear path in go_avoid is also what the
expert sees while it waits for the bar to come back, so "clear path: stand" is in the data.

    python scripts/bar_waits.py --data data/quard [--aside 1.2] [--json]
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import numpy as np

from locomotion.constants import CONTROL_DT
from tasks import make_task
from tasks.dataset import load_manifest


def bar_waits(root: Path, aside: float = 1.2, stand_vx: float = 0.1) -> dict:
    standing, standing_aside, per_episode = 0, 0, []
    for e in load_manifest(root):
        if e["task"] != "go_avoid" or not e.get("success"):
            continue
        task = make_task("go_avoid", e["split"], e["seed"], render=False)
        task.generate()  # the episode's layout, without building the scene
        lay = task.layout
        if lay["kind"] != "sliding_bar":
            continue
        with np.load(root / e["path"]) as z:
            vx, pos = z["commands"][:, 0], z["position"]
        t = np.arange(len(vx)) * CONTROL_DT
        bar_y = lay["obstacle_pos"][1] + lay["bar_amplitude"] * np.sin(
            2 * np.pi / lay["bar_period"] * t + lay["bar_phase"]
        )
        stand = (vx < stand_vx) & (pos[:, 0] < lay["cross_x"] - 0.3) & (t > 0.5)  # waiting before the bar
        far = np.abs(bar_y - pos[:, 1]) > aside
        standing += int(stand.sum())
        standing_aside += int((stand & far).sum())
        per_episode.append(float(stand.sum() * CONTROL_DT))
    return {
        "episodes": len(per_episode),
        "standing_s": standing * CONTROL_DT,
        "standing_bar_aside_s": standing_aside * CONTROL_DT,
        "standing_per_episode_s": float(np.mean(per_episode)) if per_episode else 0.0,
        "standing_max_s": max(per_episode, default=0.0),
        "aside_m": aside,
    }


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--data", default="data/quard")
    parser.add_argument("--aside", type=float, default=1.2, help="bar centre this far (m) from the robot's line")
    parser.add_argument("--json", action="store_true")
    args = parser.parse_args(argv)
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
