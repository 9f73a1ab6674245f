"""Visual vocabulary and the generalisation splits (colours, shapes, letters, gates).

`seen` visuals are the only ones in training data; `unseen_visual` uses held-out colours
(gold, orange, pink, purple) and held-out shapes/letters. Language splits live in
`instructions.yaml` next to this file.
"""

from __future__ import annotations

from functools import lru_cache
from pathlib import Path

import numpy as np
import yaml

SPLITS = ("seen", "unseen_visual", "unseen_language")

COLORS: dict[str, tuple[float, float, float, float]] = {
    "blue": (0.1, 0.25, 0.9, 1.0),
    "green": (0.1, 0.7, 0.2, 1.0),
    "red": (0.85, 0.1, 0.1, 1.0),
    "yellow": (0.95, 0.9, 0.1, 1.0),
    "gold": (0.83, 0.69, 0.22, 1.0),
    "orange": (1.0, 0.5, 0.0, 1.0),
    "pink": (1.0, 0.45, 0.75, 1.0),
    "purple": (0.5, 0.15, 0.7, 1.0),
}
SEEN_COLORS = ("blue", "green", "red", "yellow")
UNSEEN_COLORS = ("gold", "orange", "pink", "purple")
SEEN_SHAPES = ("ball", "cube", "cylinder")
UNSEEN_SHAPES = ("capsule", "egg")
SEEN_LETTERS = ("E", "F", "H", "L", "T")
UNSEEN_LETTERS = ("C", "U", "P")
GATE_SHAPES = ("rectangle", "triangle")

# Letters as axis-aligned strokes (x0, y0, x1, y1) on a unit square, y up.
LETTER_STROKES: dict[str, list[tuple[float, float, float, float]]] = {
    "E": [(0, 0, 0.25, 1), (0, 0.8, 1, 1), (0, 0.4, 0.8, 0.6), (0, 0, 1, 0.2)],
    "F": [(0, 0, 0.25, 1), (0, 0.8, 1, 1), (0, 0.4, 0.8, 0.6)],
    "H": [(0, 0, 0.25, 1), (0.75, 0, 1, 1), (0, 0.4, 1, 0.6)],
    "L": [(0, 0, 0.25, 1), (0, 0, 1, 0.2)],
    "T": [(0, 0.8, 1, 1), (0.375, 0, 0.625, 1)],
    "C": [(0, 0, 0.25, 1), (0, 0.8, 1, 1), (0, 0, 1, 0.2)],
    "U": [(0, 0, 0.25, 1), (0.75, 0, 1, 1), (0, 0, 1, 0.2)],
    "P": [(0, 0, 0.25, 1), (0, 0.8, 1, 1), (0.75, 0.4, 1, 1), (0, 0.4, 1, 0.6)],
}


def colors_for(split: str) -> tuple[str, ...]:
    return UNSEEN_COLORS if split == "unseen_visual" else SEEN_COLORS


def shapes_for(split: str) -> tuple[str, ...]:
    return UNSEEN_SHAPES if split == "unseen_visual" else SEEN_SHAPES


def letters_for(split: str) -> tuple[str, ...]:
    return UNSEEN_LETTERS if split == "unseen_visual" else SEEN_LETTERS


def check_split(split: str) -> str:
    if split not in SPLITS:
        raise ValueError(f"unknown split {split!r}; choose from {SPLITS}")
    return split


@lru_cache(maxsize=1)
def instruction_templates() -> dict:
    """The instruction-template data file (validated on first use)."""
    data = yaml.safe_load((Path(__file__).parent / "instructions.yaml").read_text())
    for task, entry in data["tasks"].items():
        for split in ("seen", "unseen_language"):
            if not entry.get(split):
                raise ValueError(f"instructions.yaml: task {task!r} has no {split!r} templates")
    return data


def sample_instruction(task: str, split: str, rng: np.random.Generator, **slots: str) -> str:
    """A templated instruction for `task`; `unseen_language` draws from the held-out templates."""
    data = instruction_templates()
    lang = "unseen_language" if split == "unseen_language" else "seen"
    templates = data["tasks"][task][lang]
    text = templates[rng.integers(len(templates))].format(**slots)
    gaits = data["gait_phrases"][lang]
    return text + gaits[rng.integers(len(gaits))]
