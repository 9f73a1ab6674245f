"""Episode video frames: third-person + egocentric view with the instruction and chunk overlay."""

from __future__ import annotations

from pathlib import Path

import numpy as np
from PIL import Image, ImageDraw


def video_frame(task, obs, event: dict | None = None) -> np.ndarray:
    """One 560x240 frame; a green bar marks the step a planner answer arrived, red while holding."""
    third = task.render_third_person(320, 240)
    ego = np.array(Image.fromarray(obs["image"]).resize((240, 240), Image.NEAREST))
    frame = Image.fromarray(np.concatenate([third, ego], axis=1))
    draw = ImageDraw.Draw(frame)
    draw.rectangle([0, 0, 560, 14], fill=(0, 0, 0))
    draw.text((4, 2), f"{task.instruction}  t={task.world.time:4.1f}s", fill=(255, 255, 255))
    if event is not None:
        colour = (40, 220, 60) if event["arrived"] else ((220, 40, 40) if not event["fresh"] else (90, 90, 90))
        draw.rectangle([0, 232, 320, 240], fill=colour)
        draw.text((4, 218), f"chunk {event['chunk']}  left {event['left_in_chunk']}", fill=(255, 255, 255))
    return np.array(frame)


class VideoRecorder:
    """Collects every other frame (25 fps) through `on_step` and writes an mp4."""

    def __init__(self) -> None:
        self.frames: list[np.ndarray] = []
        self._arrived = False

    def __call__(self, task, command, obs, event) -> None:
        self._arrived |= event["arrived"]
        if task.steps % 2 == 0:
            self.frames.append(video_frame(task, obs, {**event, "arrived": self._arrived}))
            self._arrived = False

    def write(self, path: Path) -> None:
        if not self.frames:
            return
        import imageio.v2 as imageio

        path.parent.mkdir(parents=True, exist_ok=True)
        imageio.mimwrite(path, self.frames, fps=25, macro_block_size=8)
