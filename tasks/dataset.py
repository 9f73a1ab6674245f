"""On-disk episode format and the chunk loader.

Format (version 1): a dataset directory holds ``manifest.jsonl`` (one JSON line per
episode) and ``episodes/<task>/<split>/<seed>.npz`` for successful expert episodes
(``failed/...`` for failures, kept apart for analysis). Each npz holds

- ``commands`` (T, 12) float32, the expert's (clipped) command at each 50 Hz step: the
  label. For a clean expert it is the executed command; with ``--noise`` (DART-style
  collection) the robot executed ``executed`` (T, 12) = label + noise instead,
- ``proprio`` (T, PROPRIO_DIM) float32, the planner-visible proprioception before each step,
- ``position`` (T, 3), ``yaw`` (T,) float32, privileged robot pose after each step,
- ``images`` (K, H, W, 3) uint8 egocentric frames every ``image_every`` steps and
  ``image_steps`` (K,) int32, the step index each frame was taken at,
- ``meta``: a JSON string (task, split, seed, instruction, success, failure, length, version;
  since 2026-12-15 also ``referent_xy``, the privileged position of what the instruction
  names; older episodes recover it with ``make_task(task, split, seed).generate()`` +
  ``referent_xy()``, which draws the same layout without building the scene).

Why compressed npz per episode: numpy only, one file = one atomic unit (written to a
temporary name and renamed), trivially resumable and parallel (workers never share a
file), and the synthetic frames compress several-fold. The loader decompresses each
episode once and then serves any (image, instruction, future command chunk) window by
indexing, for any chunk length, without copying the data per sample.
"""

from __future__ import annotations

import json
import os
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

FORMAT_VERSION = 1


def episode_path(root: Path, task: str, split: str, seed: int, success: bool) -> Path:
    return root / ("episodes" if success else "failed") / task / split / f"{seed:06d}.npz"


def write_episode(path: Path, arrays: dict[str, np.ndarray], meta: dict[str, Any]) -> None:
    """Atomically write one episode (temporary file, fsync, rename)."""
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(path.name + f".{os.getpid()}.tmp")
    with open(tmp, "wb") as f:
        np.savez_compressed(f, meta=np.array(json.dumps(meta)), **arrays)
        f.flush()
        os.fsync(f.fileno())
    tmp.replace(path)


def read_meta(path: Path) -> dict[str, Any]:
    with np.load(path) as z:
        return json.loads(str(z["meta"]))


def load_manifest(root: Path) -> list[dict[str, Any]]:
    """Manifest entries; episode files missing from it (a crash between write and append) are added."""
    root = Path(root)
    entries: dict[str, dict] = {}
    manifest = root / "manifest.jsonl"
    if manifest.exists():
        for line in manifest.read_text().splitlines():
            line = line.strip()
            if not line:
                continue
            try:
                e = json.loads(line)
            except json.JSONDecodeError:
                continue  # a torn last line from an interrupted append
            entries[e["path"]] = e
    for sub in ("episodes", "failed"):
        for p in (root / sub).rglob("*.npz") if (root / sub).exists() else []:
            rel = str(p.relative_to(root))
            if rel not in entries:
                try:
                    meta = read_meta(p)
                except Exception:  # noqa: BLE001 - unreadable file: drop it, it will be re-collected
                    p.unlink()
                    continue
                entries[rel] = {**meta, "path": rel}
    return sorted(entries.values(), key=lambda e: e["path"])


def append_manifest(root: Path, entry: dict[str, Any]) -> None:
    with open(Path(root) / "manifest.jsonl", "a") as f:
        f.write(json.dumps(entry) + "\n")
        f.flush()
        os.fsync(f.fileno())


@dataclass
class Episode:
    meta: dict[str, Any]
    commands: np.ndarray
    proprio: np.ndarray
    images: np.ndarray
    image_steps: np.ndarray


class ChunkDataset:
    """(image, instruction, proprio, future command chunk) samples from successful episodes.

    Sample i is an image frame k of an episode; its chunk is the `chunk_len` commands
    executed from that frame's step on, padded with the episode's last command past the
    end. Works for any chunk length; `commands_only=True` skips images (for ACD).
    """

    def __init__(
        self,
        root: str | Path,
        chunk_len: int,
        tasks: list[str] | None = None,
        splits: list[str] | None = None,
        episodes: list[str] | None = None,
        commands_only: bool = False,
    ) -> None:
        if chunk_len < 1:
            raise ValueError("chunk_len must be >= 1")
        self.root = Path(root)
        if not (self.root / "manifest.jsonl").exists() and not (self.root / "episodes").exists():
            raise FileNotFoundError(f"no dataset at {self.root} (run python -m tasks.collect)")
        entries = [e for e in load_manifest(self.root) if e.get("success")]
        if tasks:
            entries = [e for e in entries if e["task"] in tasks]
        if splits:
            entries = [e for e in entries if e["split"] in splits]
        if episodes is not None:
            keep = set(episodes)
            entries = [e for e in entries if e["path"] in keep]
        self.entries = entries
        self.chunk_len = chunk_len
        self.commands_only = commands_only
        self.episodes: list[Episode] = []
        index = []
        for ei, e in enumerate(entries):
            with np.load(self.root / e["path"]) as z:
                images = np.zeros((0, 1, 1, 3), np.uint8) if commands_only else z["images"]
                ep = Episode(e, z["commands"], z["proprio"], images, z["image_steps"])
            self.episodes.append(ep)
            steps = np.arange(len(ep.commands)) if commands_only else ep.image_steps
            index.extend((ei, k, int(s)) for k, s in enumerate(steps))
        self.index = np.array(index, dtype=np.int64).reshape(-1, 3)

    def __len__(self) -> int:
        return len(self.index)

    def extend(self, other: ChunkDataset) -> None:
        """Append another dataset's episodes (e.g. a second root with DART data); same chunk length."""
        if other.chunk_len != self.chunk_len or other.commands_only != self.commands_only:
            raise ValueError("can only extend with a dataset of the same chunk length and kind")
        offset = np.array([len(self.episodes), 0, 0], dtype=np.int64)
        self.entries = self.entries + other.entries
        self.episodes = self.episodes + other.episodes
        self.index = np.concatenate([self.index, other.index + offset])

    def chunk(self, episode: int, step: int) -> np.ndarray:
        cmds = self.episodes[episode].commands
        idx = np.minimum(np.arange(step, step + self.chunk_len), len(cmds) - 1)
        return cmds[idx]

    def __getitem__(self, i: int) -> dict[str, Any]:
        ei, k, step = self.index[i]
        ep = self.episodes[ei]
        sample = {
            "chunk": self.chunk(ei, step),
            "instruction": ep.meta["instruction"],
            "task": ep.meta["task"],
            "proprio": ep.proprio[step],
            "episode": int(ei),
            "step": int(step),
        }
        if not self.commands_only:
            sample["image"] = ep.images[k]
        return sample
