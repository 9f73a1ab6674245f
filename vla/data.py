"""Planner training data: (image, instruction embedding, proprio, target token ids).

Built on `tasks.dataset.ChunkDataset` with the variant's chunk length; targets are
tokenised once up front (the ACD tokenizer is frozen), instruction embeddings once per
unique string, and images stay as views into the loaded episodes.
"""

from __future__ import annotations

import math

import numpy as np
import torch

from locomotion.constants import CONTROL_HZ
from tasks.dataset import ChunkDataset
from tasks.vocab import UNSEEN_COLORS
from vla.text import draw_variants, with_variants


class PlannerData:
    def __init__(
        self,
        root: str,
        vocab,
        text_encoder,
        episodes: list[str] | None = None,
        tasks: list[str] | None = None,
        splits: list[str] | None = ("seen",),
        extra: tuple[tuple[str, list[str] | None], ...] = (),
        target_shift: int = 0,
        colour_variants: int = 0,
        previous_frame_steps: int = 0,
    ) -> None:
        """`extra`: more (root, episodes) sources merged in, e.g. a DART-style dataset.

        `target_shift` > 0 labels the frame at step s with the commands from s + shift on:
        under a latency of `shift` control steps that is when its answer is executed.
        `colour_variants` > 0 (a `ColourPriorEncoder`): also embed up to that many copies of
        each instruction with its colour name replaced by one of nearly the same colour (never
        a held-out colour of `tasks.vocab.UNSEEN_COLORS`), for `batch(synonym_share=...)`.
        `previous_frame_steps` > 0 (`VLAConfig.previous_frame_steps`): every image also carries
        the frame that many steps earlier as channels 3-5 (the first frame's own copy where the
        episode has none yet, as in the closed loop); the episodes' frames must lie a whole
        number of frames apart at that spacing.
        """
        if target_shift < 0:
            raise ValueError(f"target_shift must be >= 0, got {target_shift}")
        if previous_frame_steps < 0:
            raise ValueError(f"previous_frame_steps must be >= 0, got {previous_frame_steps}")
        sources = [(root, episodes), *extra]
        for k, (src, eps) in enumerate(sources):
            ds = ChunkDataset(
                src,
                chunk_len=vocab.commands_per_query,
                tasks=tasks,
                splits=list(splits) if splits else None,
                episodes=eps,
            )
            if k == 0:
                self.ds = ds
            else:
                self.ds.extend(ds)
        n = len(self.ds)
        self.vocab = vocab
        self.target_shift = target_shift
        if n == 0:
            raise ValueError(f"no samples in {root} for these episodes")
        blocks = [np.arange(a, min(a + 4096, n)) for a in range(0, n, 4096)]
        parts = [self.shifted(b, np.full(len(b), target_shift)) for b in blocks]
        self.chunks = torch.cat([c for c, _ in parts])
        self.targets = torch.cat([t for _, t in parts])
        texts = [ep.meta["instruction"] for ep in self.ds.episodes]
        unique = sorted(set(texts))
        if colour_variants > 0:
            table, self._synonyms = with_variants(text_encoder, unique, colour_variants, exclude=UNSEEN_COLORS)
        else:
            table, self._synonyms = text_encoder.encode(unique), None
        lookup = {t: i for i, t in enumerate(unique)}
        self.text_table = table
        self.text_index = torch.tensor([lookup[texts[int(e)]] for e in self.ds.index[:, 0]])
        # per unique instruction, its task (instruction swapping draws another task's text)
        task_of_text = {ep.meta["instruction"]: ep.meta["task"] for ep in self.ds.episodes}
        task_names = sorted(set(task_of_text.values()))
        self.task_names = task_names
        self.text_task = torch.tensor([task_names.index(task_of_text[t]) for t in unique])
        self._other_task_texts = [torch.nonzero(self.text_task != k)[:, 0] for k in range(len(task_names))]
        self.proprio = torch.tensor(np.stack([self.ds.episodes[int(e)].proprio[int(s)] for e, _, s in self.ds.index]))
        self.previous_frame_steps = previous_frame_steps
        self.previous_frame = self._previous_frames(previous_frame_steps) if previous_frame_steps else None

    def _previous_frames(self, lag: int) -> np.ndarray:
        """Per sample, the index (in its episode) of the frame `lag` steps before its own."""
        out = np.empty(len(self.ds.index), dtype=np.int64)
        for row, (e, k, step) in enumerate(self.ds.index):
            steps = self.ds.episodes[int(e)].image_steps
            want = int(step) - lag
            if want < int(steps[0]):
                out[row] = k  # no frame that early: the loop repeats the current one too
                continue
            j = int(np.searchsorted(steps, want))
            if j >= len(steps) or int(steps[j]) != want:
                path = self.ds.episodes[int(e)].meta.get("path", f"episode {int(e)}")
                raise ValueError(
                    f"{path}: no frame {lag} steps before step {int(step)} (frames at steps "
                    f"{steps[:4].tolist()}...): previous_frame_steps must be a multiple of the "
                    "dataset's --image-every"
                )
            out[row] = j
        return out

    def __len__(self) -> int:
        return len(self.targets)

    def start_indices(self, seconds: float) -> np.ndarray:
        """Samples whose frame lies in the first `seconds` of its episode (the first frame always)."""
        steps = self.ds.index[:, 2]
        return np.nonzero((steps < seconds * CONTROL_HZ) | (self.ds.index[:, 1] == 0))[0]

    def images(self, idx: np.ndarray) -> torch.Tensor:
        """uint8 [B, H, W, 3], or [B, H, W, 6] (current, earlier frame) with previous_frame_steps."""
        rows = self.ds.index[np.asarray(idx)]
        frames = np.stack([self.ds.episodes[int(e)].images[int(k)] for e, k, _ in rows])
        if self.previous_frame is not None:
            earlier = self.previous_frame[np.asarray(idx)]
            before = np.stack(
                [self.ds.episodes[int(e)].images[int(j)] for (e, _, _), j in zip(rows, earlier, strict=True)]
            )
            frames = np.concatenate([frames, before], axis=-1)
        return torch.from_numpy(frames)

    def swap_instructions(
        self,
        text_index: torch.Tensor,
        share: float,
        gen: torch.Generator | None = None,
        tasks: list[str] | None = None,
    ):
        """Replace a `share` of the instructions with one of another task's (labels unchanged).

        Why: the frozen sentence encoder places some paraphrases nearer another task's
        templates than their own ("duck under the barrier" lies nearest "go across the gate").
        A planner that only ever saw each scene with its own task's text takes the task from
        the text alone; trained on some frames whose text names another task, it learns to
        take the task from the scene where the scene decides it (a bar to crawl under, a
        gate, a tray). Swaps stay across tasks: within a task the text still picks the object.

        `tasks` (None = all): only frames of these tasks are swapped. Where the text alone
        names the target among look-alikes (which letter, which gate, which tray), a swapped
        frame's label follows an object its text no longer names: label noise, which cost
        distinguish 0.72 -> 0.62 seen when every task was swapped (BENCHMARKS.md).
        """
        if share <= 0:
            return text_index
        out = text_index.clone()
        swap = torch.rand(len(out), generator=gen) < share
        task = self.text_task[text_index]
        for k, others in enumerate(self._other_task_texts):
            if tasks is not None and self.task_names[k] not in tasks:
                continue
            rows = torch.nonzero(swap & (task == k))[:, 0]
            if len(rows) and len(others):
                out[rows] = others[torch.randint(len(others), (len(rows),), generator=gen)]
        return out

    def of_tasks(self, text_index: torch.Tensor, tasks: list[str]) -> torch.Tensor:
        """[B] bool: which frames (by their instruction's index) belong to one of `tasks`."""
        ids = torch.tensor([self.task_names.index(t) for t in tasks if t in self.task_names], dtype=torch.long)
        return torch.isin(self.text_task[text_index], ids)

    def colour_synonyms(self, text_index: torch.Tensor, share: float, gen: torch.Generator | None = None):
        """Give a `share` of the frames a variant of their instruction that names the same
        colour differently (labels unchanged; needs `colour_variants` > 0)."""
        if share <= 0:
            return text_index
        if self._synonyms is None:
            raise ValueError("synonym_share > 0 needs PlannerData(colour_variants > 0)")
        return draw_variants(text_index, self._synonyms, share, gen)

    def shifted(self, idx: np.ndarray, shifts: np.ndarray) -> tuple[torch.Tensor, torch.Tensor]:
        """(chunks [B, N, 12], target ids [B, T]) of samples `idx`, each labelled `shifts` steps on."""
        rows = self.ds.index[np.asarray(idx)]
        chunks = np.stack([self.ds.chunk(int(e), int(s) + int(k)) for (e, _, s), k in zip(rows, shifts, strict=True)])
        chunks = torch.tensor(chunks, dtype=torch.float32)
        return chunks, self.vocab.encode(chunks)

    def batch(
        self,
        idx: np.ndarray,
        device: torch.device,
        augment: bool = False,
        gen: torch.Generator | None = None,
        swap_share: float = 0.0,
        swap_tasks: list[str] | None = None,
        shift_share: float = 0.0,
        shift_max: int = 0,
        synonym_share: float = 0.0,
        hue_share: float = 0.0,
        hue_tasks: list[str] | None = None,
    ) -> dict[str, torch.Tensor]:
        """A training batch; with `augment`, jittered images, (`swap_share`) swapped
        instructions (on the frames of `swap_tasks`, None = every task), (`shift_share`)
        frames labelled a random 0..`shift_max` steps on instead of `target_shift`,
        (`synonym_share`) colour names replaced by others of the same colour and (`hue_share`
        of the frames of `hue_tasks`) images with every colour turned by a random hue.
        "latency" is each frame's label shift: what a latency-reading planner is told."""
        images = self.images(idx)
        i = torch.as_tensor(idx)
        text_index = self.text_index[i]
        targets, chunks = self.targets[i], self.chunks[i]
        latency = torch.full((len(idx),), self.target_shift, dtype=torch.long)
        swapped = torch.zeros(len(idx), dtype=torch.bool)
        if augment:
            images = augment_images(images, gen)
            if hue_share > 0:
                of_task = self.of_tasks(text_index, hue_tasks or [])
                rows = torch.nonzero(of_task & (torch.rand(len(idx), generator=gen) < hue_share))[:, 0]
                if len(rows):
                    angles = (torch.rand(len(rows), generator=gen) * 2 - 1) * math.pi
                    images[rows] = rotate_hue(images[rows], angles)  # augment_images made a new tensor
            text_index = self.swap_instructions(text_index, swap_share, gen, swap_tasks)
            swapped = text_index != self.text_index[i]
            text_index = self.colour_synonyms(text_index, synonym_share, gen)
            if shift_share > 0:
                rows = torch.nonzero(torch.rand(len(idx), generator=gen) < shift_share)[:, 0]
                if len(rows):
                    latency[rows] = torch.randint(0, shift_max + 1, (len(rows),), generator=gen)
                    targets, chunks = targets.clone(), chunks.clone()
                    chunks[rows], targets[rows] = self.shifted(np.asarray(idx)[rows.numpy()], latency[rows].numpy())
        return {
            "images": images.to(device),
            "text": self.text_table[text_index].to(device),
            "swapped": swapped,
            "proprio": self.proprio[i].to(device),
            "targets": targets.to(device),
            "chunks": chunks,
            "latency": latency.to(device),
        }


def rotate_hue(images: torch.Tensor, angles: torch.Tensor) -> torch.Tensor:
    """uint8 [B, H, W, 3k], angles [B] (radians) -> uint8: every pixel's RGB (of each of the k
    stacked frames) turned by its image's
    angle about the grey axis (Rodrigues' rotation), so greys stay grey and a red bar becomes
    orange, purple or teal. Why: on a task whose instruction names no colour (crawl's bar) the
    colour is a nuisance; trained on four colours, the planner missed a bar of a held-out one."""
    k = torch.full((3,), 3**-0.5)
    cross = torch.tensor([[0.0, -k[2], k[1]], [k[2], 0.0, -k[0]], [-k[1], k[0], 0.0]])
    cos, sin = angles.cos()[:, None, None], angles.sin()[:, None, None]
    turn = cos * torch.eye(3) + sin * cross + (1 - cos) * torch.outer(k, k)  # [B, 3, 3]
    b, h, w, c = images.shape
    rgb = images.float().reshape(b, h, w, c // 3, 3)
    out = torch.einsum("bhwfc,bdc->bhwfd", rgb, turn).reshape(b, h, w, c)
    return out.round().clamp(0, 255).to(torch.uint8)


def augment_images(images: torch.Tensor, gen: torch.Generator | None = None, shift: int = 4) -> torch.Tensor:
    """Random translation (pad + crop) and brightness/contrast jitter, uint8 in and out; the
    stacked frames of one image ([B, H, W, 3k]) get the same shift and jitter."""
    b, h, w, _ = images.shape
    padded = torch.nn.functional.pad(images.permute(0, 3, 1, 2).float(), (shift,) * 4, mode="replicate")
    dx = torch.randint(0, 2 * shift + 1, (b,), generator=gen)
    dy = torch.randint(0, 2 * shift + 1, (b,), generator=gen)
    out = torch.stack([padded[k, :, dy[k] : dy[k] + h, dx[k] : dx[k] + w] for k in range(b)])
    gain = 1.0 + 0.2 * (torch.rand(b, 1, 1, 1, generator=gen) - 0.5)
    bias = 20.0 * (torch.rand(b, 1, 1, 1, generator=gen) - 0.5)
    out = (out - 128.0) * gain + 128.0 + bias
    return out.clamp(0, 255).to(torch.uint8).permute(0, 2, 3, 1).contiguous()
