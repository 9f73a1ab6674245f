"""`Planner`: a trained VLA checkpoint behind the closed loop's planner interface.

planner = load_planner("quart-online-10")
commands, info = planner.act_raw(image, instruction, proprio)   # [N, 12] physical units
commands, info = planner.act_raw(image, instruction, proprio, previous_image=earlier)
    # a planner with `previous_frame_steps` > 0 also reads the frame that many steps earlier
info["tokens"], info["wall_time_s"], info["prefill_s"], info["decode_s"]
planner.tune_kernels()   # optional: the CPU kernels that answer quickest on this machine
"""

from __future__ import annotations

import hashlib
import itertools
import math
import time
from dataclasses import asdict
from pathlib import Path
from typing import Any

import numpy as np
import torch

from locomotion.commands import IDX
from locomotion.config import ConfigError, from_dict
from locomotion.constants import CONTROL_HZ
from locomotion.io import load_checked
from vla.actions import make_vocab
from vla.model import VARIANTS, FrozenWeights, InferenceKernels, TextFeatures, VLAConfig, VLAModel
from vla.text import make_text_encoder

VLA_FORMAT = "quart-vla-v1"
ASSETS = Path(__file__).parent / "assets"
TERMINATE = IDX["terminate"]
# instructions whose text features a planner keeps (then it starts afresh); each holds its
# FiLM-folded conv weights, about 0.4 MB at the shipped size
TEXT_CACHE_SIZE = 256


class PlannerError(RuntimeError):
    """A planner checkpoint is missing, corrupt, or for another variant."""


def shipped_path(variant: str) -> Path:
    return ASSETS / f"{variant}.pt"


def build(cfg: VLAConfig, tokenizer_source=None):
    vocab = make_vocab(cfg.variant, tokenizer_source)
    return VLAModel(cfg, vocab.vocab_size, vocab.tokens_per_query, vocab.commands_per_query), vocab


def answer(
    model: VLAModel,
    vocab,
    images,
    text,
    proprio,
    allowed,
    latency=None,
    timings: dict | None = None,
    frozen: FrozenWeights | None = None,
    prefix: torch.Tensor | None = None,
) -> tuple[torch.Tensor, torch.Tensor]:
    """One decoded answer per frame: (token ids [B, T], commands [B, N, 12] physical units).
    With a stop head the commands' terminate flag is the head's, not the tokens'. `frozen`:
    the model's `frozen_weights()`, for a planner whose weights no longer change; `prefix`:
    the frames' `model.prefix(...)` where it was computed before."""
    if not model.cfg.stop_head:
        ids = model.generate(images, text, proprio, allowed, timings, latency=latency, frozen=frozen, prefix=prefix)
        return ids, vocab.decode(ids.cpu())
    ids, stop = model.generate(
        images, text, proprio, allowed, timings, latency=latency, return_stop=True, frozen=frozen, prefix=prefix
    )
    commands = vocab.decode(ids.cpu())
    commands[..., TERMINATE] = stop.cpu().to(commands.dtype)
    return ids, commands


def save_planner(path: Path, model: VLAModel, info: dict | None = None, half: bool = True, vocab=None) -> None:
    state = {
        k: (v.half() if half and v.is_floating_point() else v).cpu().clone() for k, v in model.state_dict().items()
    }
    blob = {
        "format": VLA_FORMAT,
        "config": asdict(model.cfg),
        "state_dict": state,
        "vocab_size": model.vocab_size,
        "tokens_per_query": model.tokens_per_query,
        "vocab_fingerprint": vocab.fingerprint() if vocab is not None else None,
        "info": info or {},
    }
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_suffix(path.suffix + ".tmp")
    torch.save(blob, tmp)
    tmp.replace(path)


class Planner:
    """Greedy constrained decoding; `act` implements `tasks.loop.Planner`."""

    def __init__(self, model: VLAModel, vocab, device: str = "cpu", text_encoder=None) -> None:
        self.model = model.to(device).eval()
        if model.image.channels_last:
            # weights in the layout the encoder feeds its convs spare a conversion per call
            model.image.to(memory_format=torch.channels_last)
        self.vocab = vocab
        self.device = torch.device(device)
        self.name = model.cfg.variant
        self.text = text_encoder or make_text_encoder(model.cfg.text_encoder, device)
        self.allowed = [vocab.allowed_range(p) for p in range(vocab.tokens_per_query)]
        self.info: dict = {}  # the training run's record (step, val scores, target_shift_steps), set on load
        self.latency_steps: int | None = None  # the delay a latency-reading planner is told; None = as trained
        self.source: Path | None = None  # the file it was loaded from, if any
        self.trained_fingerprint: str | None = None  # the tokens it was trained on (from its file)
        self.tokenizer_file: Path | None = None  # the tokenizer it decodes with, if not the shipped one
        self._text_cache: dict[str, TextFeatures] = {}
        self._latency_tensors: dict[int, torch.Tensor] = {}
        self._frozen: FrozenWeights | None = None
        self.weights_changed()

    def weights_changed(self) -> None:
        """Drop what the planner computed from the model's weights once (each instruction's
        text features, the folded image-summary weight) and compute it afresh: call it after
        changing the weights of a model a planner wraps (it assumes them frozen once loaded)."""
        self._text_cache.clear()
        with torch.inference_mode():
            self._frozen = self.model.frozen_weights()

    def reset(self, task=None) -> None:
        pass

    @torch.inference_mode()
    def tune_kernels(self, rounds: int = 8, answers: int = 5, seed: int = 0) -> dict:
        """Time whole answers under each `InferenceKernels` choice and keep the quickest, as
        `torch.backends.cudnn.benchmark` does for convolutions: which few-row product and which
        convolution kernels are quicker differs between CPUs, and the convolutions' choice
        also changes how fast the decode steps after them run, which timing a kernel alone
        misses (BENCHMARKS.md, "Kernels chosen by measurement"). `rounds` rounds of `answers`
        seeded random queries per choice, the choices alternating so that the machine's drift
        hits each alike; the medians decide. The answers are the same to float rounding. On a
        GPU nothing is chosen. Returns {"kernels": the choice, "median_ms": per choice}."""
        if self.device.type != "cpu":
            return {"kernels": asdict(self.model.kernels), "median_ms": {}}
        rng = np.random.default_rng(seed)
        size = self.model.cfg.image_size
        image = rng.integers(0, 256, (size, size, 3), dtype=np.uint8)
        proprio = rng.normal(size=self.model.cfg.proprio_dim).astype(np.float32)
        instruction = "go to the red ball"
        choices = [InferenceKernels(*flags) for flags in itertools.product((True, False), repeat=2)]
        times: dict[InferenceKernels, list[float]] = {k: [] for k in choices}
        for r in range(rounds + 1):
            for kernels in choices:
                self.model.use_kernels(kernels)
                for _ in range(answers):
                    t0 = time.perf_counter()
                    self.act_raw(image, instruction, proprio)
                    if r:  # round 0 warms each choice up
                        times[kernels].append(time.perf_counter() - t0)
        medians = {k: float(np.median(v)) * 1e3 for k, v in times.items()}
        best = min(medians, key=medians.get)
        self.model.use_kernels(best)
        return {"kernels": asdict(best), "median_ms": {k.label: m for k, m in medians.items()}}

    def describe(self) -> dict:
        """Which planner this is, for a results file: variant, answer shape, the file and its
        hash, the tokenizer that decodes (and, loaded from a file, the tokens it was trained on:
        they differ under a decoder fine-tune), the training step it was exported at."""
        out = {
            "variant": self.name,
            "tokens_per_query": self.vocab.tokens_per_query,
            "commands_per_query": self.vocab.commands_per_query,
            "vocab_fingerprint": self.vocab.fingerprint(),  # the tokenizer it decodes with
        }
        if self.trained_fingerprint is not None:
            out["trained_vocab_fingerprint"] = self.trained_fingerprint  # differs for a decoder fine-tune
        if self.tokenizer_file is not None:
            out["tokenizer_file"] = str(self.tokenizer_file)
        if self.source is not None:
            out["file"] = str(self.source)
            out["file_sha256"] = hashlib.sha256(Path(self.source).read_bytes()).hexdigest()[:16]
        for key in ("step", "steps", "target_shift_steps", "wall_minutes"):
            if key in self.info:
                out[f"trained_{key}" if key in ("step", "steps") else key] = self.info[key]
        return out

    @property
    def tokens_per_query(self) -> int:
        return self.vocab.tokens_per_query

    @property
    def reads_latency(self) -> bool:
        return bool(self.model.cfg.latency_input_steps)

    def expect_latency(self, seconds: float) -> None:
        """Tell the planner how long its answers take to arrive (the closed loop does, after
        every query): a latency-reading planner then plans that far ahead. Ignored otherwise.
        The delay counts the control steps until the first one at or after the arrival, where
        the answer's first command runs (`tasks.loop`): 0.125 s is 7 steps, not 6."""
        self.latency_steps = max(0, math.ceil(float(seconds) * CONTROL_HZ - 1e-6))

    def _latency_input(self) -> torch.Tensor | None:
        if not self.reads_latency:
            return None
        steps = self.latency_steps if self.latency_steps is not None else int(self.info.get("target_shift_steps", 0))
        told = self._latency_tensors.get(steps)
        if told is None:  # one tensor per delay, made once: a few ops less per answer
            told = self._latency_tensors[steps] = torch.tensor([steps], device=self.device)
        return told

    @property
    def previous_frame_steps(self) -> int:
        """How many control steps before the current frame the earlier frame it reads lies (0: none)."""
        return self.model.cfg.previous_frame_steps

    def _text_features(self, instruction: str) -> TextFeatures:
        """The instruction's share of the prefix, computed once per instruction string (it is
        constant over an episode) and reused: the same values as computing it every query
        (with FiLM and the image summary's first layer folded, `VLAModel.text_features`: to
        float rounding). The weights are frozen once loaded; a planner whose model is trained further
        needs `weights_changed()`."""
        features = self._text_cache.get(instruction)
        if features is None:
            if len(self._text_cache) >= TEXT_CACHE_SIZE:
                self._text_cache.clear()
            embedding = self.text.encode([instruction]).to(self.device)
            features = self.model.text_features(embedding, self._frozen)
            self._text_cache[instruction] = features
        return features

    @torch.inference_mode()
    def act_raw(
        self, image: np.ndarray, instruction: str, proprio: np.ndarray, previous_image: np.ndarray | None = None
    ) -> tuple[np.ndarray, dict]:
        """`previous_image`: the frame `previous_frame_steps` earlier, for a planner that reads
        one (None: there is none yet, the current frame stands in); ignored by the others.
        Runs in inference mode: no autograd bookkeeping per op (BENCHMARKS.md, "The instruction
        once per instruction, and inference mode")."""
        t0 = time.perf_counter()
        size = self.model.cfg.image_size
        for name, frame in (("image", image), ("previous_image", previous_image)):
            if frame is not None and np.shape(frame) != (size, size, 3):
                raise ValueError(f"{name} must be {size}x{size}x3, got {tuple(np.shape(frame))}")
            if frame is not None and np.asarray(frame).dtype != np.uint8:
                # a float image in [0, 1] would pass as a near-black uint8 one and be answered wrongly
                dtype = np.asarray(frame).dtype
                raise ValueError(f"{name} must be uint8 RGB (0-255) as the camera renders it, got {dtype}")
        if not isinstance(instruction, str):
            raise ValueError(f"instruction must be a string, got {type(instruction).__name__}")
        if np.shape(proprio) != (self.model.cfg.proprio_dim,):
            raise ValueError(
                f"proprio must have shape ({self.model.cfg.proprio_dim},) (the task's proprioception, "
                f"tasks.PROPRIO_DIM), got {tuple(np.shape(proprio))}"
            )
        if self.previous_frame_steps:
            image = np.concatenate([image, image if previous_image is None else previous_image], axis=-1)
        img = torch.as_tensor(np.asarray(image), device=self.device)[None]
        text = self._text_features(instruction)
        prop = torch.as_tensor(np.asarray(proprio, dtype=np.float32), device=self.device)[None]
        timings: dict[str, float] = {}
        latency = self._latency_input()
        ids, decoded = answer(self.model, self.vocab, img, text, prop, self.allowed, latency, timings, self._frozen)
        commands = decoded[0].numpy().astype(np.float64)
        info = {
            "tokens": int(ids.shape[1]),
            "wall_time_s": time.perf_counter() - t0,
            **timings,
            "token_ids": ids[0].tolist(),
        }
        if latency is not None:
            info["latency_steps_told"] = int(latency[0])
        return commands, info

    def act(self, obs: dict[str, Any], task=None) -> tuple[np.ndarray, dict]:
        return self.act_raw(obs["image"], obs["instruction"], obs["proprio"], obs.get("previous_image"))


# files written before the image encoder became FiLM-able named its layers net.<i>
_UPGRADED_KEYS = {
    f"image.net.{old}.{p}": f"image.{new}.{p}"
    for old, new in ((0, "convs.0"), (2, "convs.1"), (4, "convs.2"), (7, "out"))
    for p in ("weight", "bias")
}


def _trained_vocab(cfg: VLAConfig, blob: dict, path: Path, tokenizer: str | Path | None):
    """The action vocabulary a planner file was trained on. `tokenizer` (a file) if given;
    else the shipped tokenizer, or, where its tokens are not the ones the planner was trained
    on, the tokenizer file its training run recorded (`train.tokenizer`). Returns the vocab
    and the tokenizer file it came from (None: the shipped one)."""
    from acd import TokenizerError

    if tokenizer is not None and cfg.variant == "quart":
        raise PlannerError(f"{path}: a quart planner decodes bins, it takes no tokenizer file")
    trained_on = blob.get("vocab_fingerprint")
    info = blob.get("info") or {}
    recorded = info.get("tokenizer_file")
    sources: list = [tokenizer] if tokenizer is not None else [None]
    if tokenizer is None and recorded and cfg.variant != "quart":
        # the path as given to vla.train (relative to where it ran), then that path made absolute
        sources.append(recorded)
        if info.get("tokenizer_file_resolved"):
            sources.append(info["tokenizer_file_resolved"])
    tried = []
    for source in sources:
        try:
            vocab = make_vocab(cfg.variant, source)
        except TokenizerError as exc:
            tried.append(str(exc))
            continue
        except ValueError as exc:  # a tokenizer of another chunk length
            raise PlannerError(f"{path}: {exc}") from exc
        if trained_on is None or vocab.accepts(trained_on):
            return vocab, source
        tried.append(f"{source or 'the shipped tokenizer'} gives tokens {vocab.fingerprint()!r}")
    raise PlannerError(
        f"{path} was trained on action tokens {trained_on!r}"
        + (f" of {recorded}" if recorded else "")
        + f", but {'; '.join(tried)}: retrain the planner (python -m vla.train) or restore its tokenizer"
    )


def load_planner(
    variant_or_path: str | Path,
    device: str = "cpu",
    expect_variant: str | None = None,
    text_encoder=None,
    tokenizer: str | Path | None = None,
) -> Planner:
    """Load a shipped planner by variant name, or a checkpoint file by path. `tokenizer`: an
    ACD tokenizer file to decode with instead of the one the planner names (its tokens must
    be the planner's, or a decoder fine-tune of them)."""
    if isinstance(variant_or_path, str) and variant_or_path in VARIANTS:
        path, expect_variant = shipped_path(variant_or_path), variant_or_path
    else:
        path = Path(variant_or_path)
    blob = load_checked(path, VLA_FORMAT, PlannerError, "VLA planner checkpoint", "train it: python -m vla.train")
    try:
        cfg = from_dict(VLAConfig, blob["config"], where=str(path))
    except ConfigError as exc:
        raise PlannerError(str(exc)) from exc
    if expect_variant is not None and cfg.variant != expect_variant:
        raise PlannerError(f"{path} holds a {cfg.variant!r} planner, not {expect_variant!r}")
    vocab, tokenizer_file = _trained_vocab(cfg, blob, path, tokenizer)
    model = VLAModel(cfg, vocab.vocab_size, vocab.tokens_per_query, vocab.commands_per_query)
    if model.vocab_size != blob["vocab_size"] or model.tokens_per_query != blob["tokens_per_query"]:
        raise PlannerError(
            f"{path}: its action vocabulary ({blob['vocab_size']} ids, {blob['tokens_per_query']} "
            f"per query) does not match the current tokenizer ({model.vocab_size}, "
            f"{model.tokens_per_query})"
        )
    state = {_UPGRADED_KEYS.get(k, k): v for k, v in blob["state_dict"].items()}
    try:
        model.load_state_dict({k: v.float() if v.is_floating_point() else v for k, v in state.items()})
    except RuntimeError as exc:
        raise PlannerError(f"{path}: weights do not match the model: {exc}") from exc
    planner = Planner(model, vocab, device, text_encoder)
    planner.info = blob.get("info", {})
    planner.source = path
    planner.trained_fingerprint = blob.get("vocab_fingerprint")
    planner.tokenizer_file = None if tokenizer_file is None else Path(tokenizer_file)
    return planner
