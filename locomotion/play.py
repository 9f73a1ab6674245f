"""Run the shipped walker through a scripted command sequence; write an mp4 and a plot.

    python -m locomotion.play [--walker PATH] [--out runs/play] [--no-video]

The sequence exercises every commanded quantity the tasks rely on: forward and backward
walking, sidestepping, turning, lowering the body (crawl), pitching (unload).
"""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np
from tqdm import tqdm

from locomotion import commands as cmds
from locomotion import constants as C
from locomotion.world import WalkerWorld

# (duration s, label, command overrides)
SCRIPT: list[tuple[float, str, dict[str, float]]] = [
    (2.0, "stand (trot in place)", {}),
    (3.0, "forward 0.5 m/s", {"vx": 0.5}),
    (3.0, "forward 1.0 m/s", {"vx": 1.0}),
    (3.0, "turn left 0.8 rad/s", {"vx": 0.3, "wz": 0.8}),
    (3.0, "sidestep right 0.4 m/s", {"vy": -0.4}),
    (3.0, "crawl: body height 0.20 m", {"vx": 0.3, "body_height": 0.20}),
    (3.0, "pitch nose up -0.3 rad", {"pitch": -0.3}),
    (3.0, "backward -0.5 m/s", {"vx": -0.5}),
]


def run_script(world: WalkerWorld, script=SCRIPT, video_size: tuple[int, int] | None = (480, 360)):
    """Execute the script; returns a log dict of arrays and the video frames."""
    keys = ("t", "cmd", "vx", "vy", "wz", "height", "pitch", "contact", "desired", "fallen")
    log: dict[str, list] = {k: [] for k in keys}
    frames = []
    world.reset()
    steps_total = int(sum(d for d, _, _ in script) * C.CONTROL_HZ)
    with tqdm(total=steps_total, desc="play", unit="step") as bar:
        for duration, _label, overrides in script:
            command = cmds.make_command("trot", **overrides)
            for _ in range(int(duration * C.CONTROL_HZ)):
                s = world.step(command)
                log["t"].append(s.time)
                log["cmd"].append(world.command.copy())
                log["vx"].append(s.lin_vel[0])
                log["vy"].append(s.lin_vel[1])
                log["wz"].append(s.yaw_rate)
                log["height"].append(s.height)
                log["pitch"].append(s.pitch)
                log["contact"].append(s.foot_contact.copy())
                log["desired"].append(world.desired_contact() > 0.5)
                log["fallen"].append(s.fallen)
                if video_size is not None and len(log["t"]) % 2 == 0:  # 25 fps
                    frames.append(world.render(C.TRACKING_CAMERA, *video_size))
                bar.update(1)
    return {k: np.array(v) for k, v in log.items()}, frames


def plot_tracking(log: dict[str, np.ndarray], path: Path, script=SCRIPT) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    rows = [
        ("vx", "vx [m/s]"),
        ("vy", "vy [m/s]"),
        ("wz", "yaw rate [rad/s]"),
        ("body_height", "height [m]"),
        ("pitch", "pitch [rad]"),
    ]
    measured = {"vx": log["vx"], "vy": log["vy"], "wz": log["wz"], "body_height": log["height"], "pitch": log["pitch"]}
    fig, axes = plt.subplots(len(rows), 1, figsize=(11, 11), sharex=True)
    for ax, (key, label) in zip(axes, rows, strict=True):
        ax.plot(log["t"], log["cmd"][:, cmds.IDX[key]], "k--", label="commanded")
        ax.plot(log["t"], measured[key], "C0", label="measured")
        ax.set_ylabel(label)
        ax.grid(alpha=0.3)
    t0 = 0.0
    for duration, label, _ in script:
        for ax in axes:
            ax.axvline(t0, color="grey", lw=0.5)
        axes[-1].text(t0 + 0.05, axes[-1].get_ylim()[0], label, fontsize=6, va="bottom", rotation=90)
        t0 += duration
    axes[0].legend(loc="lower right")
    axes[-1].set_xlabel("time [s]")
    fig.suptitle("walker: commanded vs measured")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--walker", default=None, help="walker checkpoint (default: the shipped one)")
    parser.add_argument("--out", type=Path, default=Path("runs/play"))
    parser.add_argument("--no-video", action="store_true")
    args = parser.parse_args(argv)
    args.out.mkdir(parents=True, exist_ok=True)
    import torch

    torch.set_num_threads(1)
    world = WalkerWorld(walker=args.walker)
    log, frames = run_script(world, video_size=None if args.no_video else (480, 360))
    plot_tracking(log, args.out / "tracking.png")
    print(f"plot: {args.out / 'tracking.png'}")
    if frames:
        import imageio.v2 as imageio

        imageio.mimwrite(args.out / "walker.mp4", frames, fps=25, macro_block_size=8)
        print(f"video: {args.out / 'walker.mp4'}")
    print(
        f"commands clipped: {world.clipper.num_clipped}/{world.clipper.num_commands}; fell: {bool(log['fallen'].any())}"
    )


if __name__ == "__main__":
    main()
