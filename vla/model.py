"""The VLA planner: image + instruction (+ proprioception) -> action tokens, autoregressively.

Backbone: a small decoder-only Llama built from a `transformers` config (no download),
with its KV cache, so a pretrained LLM/VLM can take its place on a bigger machine; its linear
layers can compute the prefill's few rows as W @ x^T on a CPU (`FewRowLinear`: equal up to
rounding; `InferenceKernels` says whether, and which convolution kernels the image encoder
runs), and a planner folds the prefix's linear steps per instruction (`FrozenWeights`: FiLM
into the image convs, the image summary's first layer into the 1x1 output conv; equal up to
rounding). The
prefix is [instruction token, proprio token, image tokens (unless `backbone_grid` is off),
image-summary token (with `image_summary`)], then BOS and the answer's action tokens; with
`fused_prefix` the prefix is one vector added to the BOS row, so the prefill is one row.
Vision: a conv encoder trained with the model (no vision weights exist offline).
Language: a frozen sentence embedding (`vla.text`) projected to one token.
Both vocabularies (`vla.actions`) run on the very same backbone and prefix.
"""

from __future__ import annotations

import time
from collections.abc import Iterator
from contextlib import contextmanager, nullcontext
from dataclasses import dataclass

import torch
from torch import nn
from transformers import DynamicCache, LlamaConfig, LlamaModel

from locomotion.commands import COMMAND_DIM, IDX
from vla.text import ENCODERS, named_colour

VARIANTS = ("quart", "quart-online-1", "quart-online-5", "quart-online-10")
VELOCITY_DIMS = 4  # proprio = [base velocity (3), yaw rate, roll, pitch, height, foot contacts (4), command (12)]


FEW_ROWS = 16  # FewRowLinear's path: inference calls of 2..FEW_ROWS rows on the CPU


@dataclass(frozen=True)
class InferenceKernels:
    """Which CPU kernels a planner's inference runs where the quicker one depends on the CPU:
    the prefill's few-row products as W @ x^T (`few_rows_transposed`: 2-3x quicker than
    nn.Linear's x @ W^T on an AMD EPYC, about 3x slower on an Intel Xeon with AMX) and the image
    encoder's convolutions through oneDNN (`onednn_convs`) or PyTorch's own im2col + GEMM
    (on that Xeon oneDNN's convolutions also slow the decode steps that follow them). The same
    weights and answers to float rounding; `vla.planner.Planner.tune_kernels` picks by timing
    whole answers on the machine (BENCHMARKS.md, "Kernels chosen by measurement"). Training,
    batches and GPU runs are unaffected."""

    few_rows_transposed: bool = True
    onednn_convs: bool = True

    @property
    def label(self) -> str:
        """A readable name, e.g. "few_rows_linear+native_convs" (`vla.bench`'s `kernel_tuning_ms` keys)."""
        rows = "few_rows_transposed" if self.few_rows_transposed else "few_rows_linear"
        return f"{rows}+{'onednn' if self.onednn_convs else 'native'}_convs"


@contextmanager
def _onednn(enabled: bool) -> Iterator[None]:
    """PyTorch's oneDNN (mkldnn) kernels on or off inside the block, restored after it."""
    before = torch.backends.mkldnn.enabled
    torch.backends.mkldnn.enabled = enabled
    try:
        yield
    finally:
        torch.backends.mkldnn.enabled = before


class FewRowLinear(nn.Linear):
    """nn.Linear whose few-row inference calls on the CPU compute W @ x^T instead of x @ W^T
    (while `transposed_few_rows`, `InferenceKernels.few_rows_transposed`).

    Why: the prefill of one query is a handful of rows (4 for the shipped planners), and on
    some CPUs the BLAS runs a GEMM with 2-16 rows and a 256-768 inner size 2-3x slower as
    x @ W^T than as W @ x^T at two threads (BENCHMARKS.md, "The prefill's few-row products");
    on others the reverse ("Kernels chosen by measurement"). One row is a GEMV either way and
    keeps nn.Linear's path, as do training (grad on) and batches. The same weights and
    state-dict keys; answers equal to float rounding."""

    transposed_few_rows = True  # the class default; `VLAModel.use_kernels` sets it per layer

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        # the one-row decode step comes first and pays one comparison (it runs 11 times a quart answer)
        if x.numel() == self.in_features or not self.transposed_few_rows:
            return nn.functional.linear(x, self.weight, self.bias)
        rows = x.numel() // self.in_features
        if rows <= FEW_ROWS and x.device.type == "cpu" and not torch.is_grad_enabled():
            # contiguous: a transposed result would send attention down SDPA's slow math path
            y = torch.mm(self.weight, x.reshape(rows, self.in_features).t()).t().contiguous()
            if self.bias is not None:
                y = y + self.bias
            return y.view(*x.shape[:-1], self.out_features)
        return nn.functional.linear(x, self.weight, self.bias)


@dataclass
class VLAConfig:
    variant: str = "quart-online-10"
    hidden: int = 256
    layers: int = 4
    heads: int = 4
    mlp: int = 768
    image_size: int = 64
    image_tokens_side: int = 4  # image becomes side x side tokens
    # the image encoder's three conv stages' widths. Its convolutions are about a third of the
    # fixed part of an answer that both vocabularies pay (BENCHMARKS.md, "The fixed part of an
    # answer"); halved, they took about 0.5 ms off an answer on an AMD EPYC (`scripts/answer_parts.py
    # --image-channels 16,32,64`), but a quart-online-10 trained so lost 0.02-0.03 in the closed
    # loop, most of it in distinguish (BENCHMARKS.md, "Today's machine, and a narrower image encoder")
    image_channels: tuple[int, int, int] = (32, 64, 128)
    text_encoder: str = "minilm"  # vla.text.ENCODERS; "minilm+colour" adds the named colour's RGB
    text_dim: int = 384  # the encoder's output size (388 for "minilm+colour")
    proprio_dim: int = 23
    # False hides the executed command (the last 12 proprio entries) from the planner: it
    # can then not copy the command it is already executing and has to read the image.
    proprio_command: bool = True
    # False hides the measured base velocity and yaw rate (the first 4 entries) for the same
    # reason: "keep turning the way you are turning" predicts the expert's next command
    # well on its own data, but it makes the first decision of an episode a coin toss.
    proprio_velocity: bool = True
    # FiLM-condition the image encoder on the instruction (see ImageEncoder)
    film: bool = False
    # how the conv map is pooled to image_tokens_side^2 tokens: "avg" dilutes a far object of
    # a few pixels 16-fold into its cell's background; "max" keeps its strongest response
    image_pool: str = "avg"
    # one more prefix token: an MLP over the whole (flattened) image-token grid and the
    # instruction. Unlike attention over the grid it sees *where* each feature lies at once;
    # a probe of this form learns the first turn of an episode on held-out scenes
    # (scripts/first_frame_probe.py) where the planners without it did not. With
    # train.turn_weight > 0 a head on it also learns which way the expert turns.
    image_summary: bool = False
    # False: the backbone reads only the image-summary token, not the grid of image tokens
    # (the summary MLP still sees the whole grid). The backbone's prefill is then 4 tokens
    # instead of 20 (with BOS): the prefill is the part of a query both vocabularies share,
    # so the shorter it is, the more the decode steps (where they differ) decide the speed
    # (BENCHMARKS.md, "A shorter prefix, swaps only where the scene decides").
    backbone_grid: bool = True
    # > 0: the planner is told its answer's delay (in 50 Hz control steps, clamped to this
    # many), a learned embedding added to the proprio token (no longer prefill). Trained with
    # train.random_shift_share, labels shifted by the delay it is told, one planner serves any
    # latency: with none it acts on the present, under fuyu-8b 0.2 s ahead (BENCHMARKS.md,
    # "Telling the planner its latency"). 0 = off (a fixed shift is baked into the labels).
    latency_input_steps: int = 0
    # A classification head on the BOS position's output (free: it is computed before the
    # first action token) that says at which step of the answer's chunk the episode ends
    # (or that it does not); the decoded chunk's terminate flag is taken from it instead of
    # the action tokens. Why: the stop signal is one rare event whose timing the ACD codes
    # carried badly (terminate was quart-online-10's largest validation error, BENCHMARKS.md,
    # "A stop head"). Trained with train.stop_weight; works for every variant.
    stop_head: bool = False
    # One more image channel: where the image shows the colour the instruction names
    # (`colour_match_map`; needs text_encoder "minilm+colour", which carries that colour's RGB).
    # Why: trained on four colours, the image encoder learns four colour filters and is lost on
    # a colour it never saw; the map is computed the same way for every colour, so "go where
    # the map lights up" carries over to unseen_visual's colours (BENCHMARKS.md, "A colour map").
    colour_match: bool = False
    # > 0: the image encoder also reads the frame this many control steps before the current
    # one, as three more channels holding the difference (current - earlier). Why: in one
    # frame a rolling ball shows only as its displacement from where it rested; a planner
    # that saw one frame stopped for a ball at rest (which then never rolled) or stood after
    # it had passed. Tried with 10 in the eighteenth session and not shipped: 7-10% lower
    # validation error, a worse closed loop (BENCHMARKS.md, "A second frame"). It must be a
    # multiple of the dataset's frame spacing (tasks.collect --image-every); the closed loop
    # renders the earlier frame for every query (`tasks.loop`), the current one standing in
    # where none exists yet.
    previous_frame_steps: int = 0
    # The whole prefix as one token: the instruction token, the proprio token and the image
    # summary are summed into the BOS position's input, so the backbone's first call (the
    # prefill) is one row like every decode step. Why: on a CPU a matrix product of 2-5 rows
    # costs 2-4 one-row ones (the 4-token prefill cost about 2.2 decode steps on the thirty-second
    # session's AMD EPYC), and the prefill is the share of an answer both vocabularies pay
    # alike. Tried then and not shipped: speed-up 25.67 against 24.04, but trained so
    # quart-online-10 fell under the unseen_visual floor and quart lost about 0.1 on every split
    # (BENCHMARKS.md, "One prefix token"). Needs image_summary and no backbone_grid.
    fused_prefix: bool = False
    # The latency embedding added to every answer row's input (BOS and each action token)
    # instead of to the proprio token. Why: summed with the whole prefix into one vector
    # (fused_prefix) the told latency was read less well (validation error told no latency
    # +11% for quart-online-10, +60% for quart); on every row it stands apart from the scene,
    # at the cost of one vector add per decode step. Tried with fused_prefix in the thirty-third
    # session and not shipped: quart read it better (told no latency 0.0298 against 0.0386),
    # quart-online-10 not, and quart stayed about 0.1 weaker in the closed loop (BENCHMARKS.md,
    # "The latency on every answer row"). Needs latency_input_steps > 0.
    latency_every_row: bool = False
    dropout: float = 0.0

    def __post_init__(self) -> None:
        if self.variant not in VARIANTS:
            raise ValueError(f"unknown variant {self.variant!r}; choose from {VARIANTS}")
        if self.hidden % self.heads:
            raise ValueError("hidden must be divisible by heads")
        if self.image_size % self.image_tokens_side:
            raise ValueError("image_size must be divisible by image_tokens_side")
        widths = tuple(self.image_channels)
        if len(widths) != 3 or any(isinstance(c, bool) or not isinstance(c, int) or c < 1 for c in widths):
            raise ValueError(f"image_channels must be three positive integer widths, got {self.image_channels}")
        self.image_channels = widths  # a tuple however given (a list from JSON): configs compare equal
        if not self.backbone_grid and not self.image_summary:
            raise ValueError("backbone_grid: false needs image_summary: true (the backbone reads only the summary)")
        if self.latency_input_steps < 0:
            raise ValueError(f"latency_input_steps must be >= 0, got {self.latency_input_steps}")
        if self.text_encoder not in ENCODERS:
            raise ValueError(f"unknown text_encoder {self.text_encoder!r}; choose from {sorted(ENCODERS)}")
        if ENCODERS[self.text_encoder].dim != self.text_dim:
            raise ValueError(
                f"text_dim {self.text_dim} does not match text_encoder {self.text_encoder!r} "
                f"(dim {ENCODERS[self.text_encoder].dim})"
            )
        if self.colour_match and self.text_encoder != "minilm+colour":
            raise ValueError("colour_match: true needs text_encoder: minilm+colour (it reads the named colour's RGB)")
        if self.image_pool not in ("avg", "max"):
            raise ValueError(f"image_pool must be 'avg' or 'max', got {self.image_pool!r}")
        if self.previous_frame_steps < 0:
            raise ValueError(f"previous_frame_steps must be >= 0, got {self.previous_frame_steps}")
        if self.fused_prefix and (self.backbone_grid or not self.image_summary):
            raise ValueError("fused_prefix: true needs image_summary: true and backbone_grid: false")
        if self.latency_every_row and not self.latency_input_steps:
            raise ValueError("latency_every_row: true needs latency_input_steps > 0 (a latency to tell)")

    @property
    def prefix_len(self) -> int:
        """Backbone positions before BOS (0 with fused_prefix: the prefix rides on BOS)."""
        if self.fused_prefix:
            return 0
        return 2 + self.image_tokens_side**2 * int(self.backbone_grid) + int(self.image_summary)


COLOUR_MATCH_SIGMA = 0.15  # width of the colour match in brightness-free RGB (below)
COLOUR_MATCH_DARK = 0.2  # pixels darker than this (max channel) fade out of the match: no colour


def colour_match_map(images: torch.Tensor, rgb: torch.Tensor, named: torch.Tensor) -> torch.Tensor:
    """uint8 [B, H, W, 3], named colours [B, 3] in [0, 1], flags [B] -> [B, H, W] in [0, 1]:
    how close each pixel's colour is to the named one, brightness divided out (each RGB over
    its largest channel: shading scales a surface's RGB, this ratio stays), a Gaussian of
    width COLOUR_MATCH_SIGMA; zero where the instruction names no colour."""
    return colour_match_planes(images.permute(0, 3, 1, 2).float(), chromaticity(rgb), named)


def chromaticity(rgb: torch.Tensor) -> torch.Tensor:
    """[..., 3] RGB over its largest channel: what `colour_match_planes` compares, brightness divided out."""
    return rgb / rgb.amax(dim=-1, keepdim=True).clamp(min=1e-3)


def colour_match_planes(planes: torch.Tensor, target: torch.Tensor, named: torch.Tensor) -> torch.Tensor:
    """`colour_match_map` of the frame as float channel planes [B, 3, H, W] (0-255), the form the
    image encoder already holds, for the named colours' `chromaticity` [B, 3] (the instruction's
    alone: computed once per instruction, `ImageEncoder.conditioning`). Over planes the
    reductions over 3 channels run along a long axis instead of a 3-long inner one (quicker
    per query, the same values)."""
    x = planes.contiguous() / 255.0
    value = x.amax(dim=1, keepdim=True)
    pixel = x / value.clamp(min=1e-3)
    d2 = (pixel - target[:, :, None, None]).square().sum(1)
    light = (value[:, 0] / COLOUR_MATCH_DARK).clamp(max=1.0)
    return torch.exp(-d2 / (2 * COLOUR_MATCH_SIGMA**2)) * light * named[:, None, None]


class ImageEncoder(nn.Module):
    """uint8 [B, H, W, 3] (+ instruction embedding) -> [B, side*side, hidden] tokens.

    With `motion`, uint8 [B, H, W, 6]: the current frame, then an earlier one; the encoder
    reads the current frame and the difference (current - earlier), which is zero wherever
    nothing moved.

    With `film_dim` > 0 every conv stage is FiLM-conditioned on the instruction (per-channel
    scale and shift from the text embedding; Perez et al. 2018, as in RT-1's image
    tokenizer): the instruction decides which colours and shapes the image tokens keep.
    Why: a small from-scratch planner that only meets the instruction as one more token
    in the transformer did not learn which of three objects it names (its first turn at
    the start of an episode was a coin toss, BENCHMARKS.md); FiLM makes that binding a
    per-pixel filter instead.
    """

    def __init__(
        self,
        hidden: int,
        side: int,
        film_dim: int = 0,
        pool: str = "avg",
        colour_match: bool = False,
        motion: bool = False,
        channels: tuple[int, int, int] = (32, 64, 128),
    ) -> None:
        super().__init__()
        chans = tuple(channels)
        self.colour_match = colour_match  # one more input channel from the text's named colour (vla.text)
        self.motion = motion  # three more: current - earlier frame
        self.in_channels = 6 if motion else 3
        conv_in = 3 + 3 * int(motion) + int(colour_match)
        # channels-last past 3 conv inputs: PyTorch's CPU conv has a fast path for 3 input
        # channels only; a 4-channel input otherwise takes the slow one (training step 1.6x longer)
        self.channels_last = conv_in != 3
        self.convs = nn.ModuleList(
            [
                nn.Conv2d(conv_in, chans[0], 5, stride=2, padding=2),
                nn.Conv2d(chans[0], chans[1], 3, stride=2, padding=1),
                nn.Conv2d(chans[1], chans[2], 3, stride=2, padding=1),
            ]
        )
        self.film = nn.ModuleList([nn.Linear(film_dim, 2 * c) for c in chans]) if film_dim else None
        if self.film is not None:
            for lin in self.film:  # start as the identity: scale 1, shift 0
                nn.init.zeros_(lin.weight)
                nn.init.zeros_(lin.bias)
        self.pool = nn.AdaptiveMaxPool2d(side) if pool == "max" else nn.AdaptiveAvgPool2d(side)
        self.out = nn.Conv2d(chans[-1], hidden, 1)
        self.pos = nn.Parameter(torch.zeros(side * side, hidden))
        self.onednn_convs = True  # InferenceKernels.onednn_convs: False runs the convs without oneDNN (CPU inference)

    def conditioning(self, text: torch.Tensor | None, fold: bool = False) -> dict:
        """What the encoder takes from the instruction alone: the FiLM scales and shifts of each
        conv stage ("film": the factor 1 + scale, the shift) and the named colour ("colour": its
        `chromaticity` and the flag that one is named).
        Separate from `forward` so that a planner computes it once per instruction, not once
        per query (`VLAModel.text_features`). With `fold` (one instruction, weights that no
        longer change) also "convs": each conv's weight and bias with its FiLM folded in (the
        conv is linear, FiLM a per-channel affine map after it), which `pooled` then runs in
        place of conv + FiLM: the same map to float rounding, two fewer passes per stage."""
        out: dict = {}
        if self.film is not None:
            if text is None:
                raise ValueError("this image encoder is FiLM-conditioned: pass the instruction embedding")
            film = [lin(text)[:, :, None, None].chunk(2, dim=1) for lin in self.film]
            out["film"] = [(1.0 + scale, shift) for scale, shift in film]
            if fold:
                if text.shape[0] != 1:
                    raise ValueError(f"folding FiLM into the convs needs one instruction, got {text.shape[0]}")
                out["convs"] = [_film_folded(conv, *pair) for conv, pair in zip(self.convs, out["film"], strict=True)]
        if self.colour_match:
            if text is None:
                raise ValueError("this image encoder matches the named colour: pass the instruction embedding")
            rgb, named = named_colour(text)
            out["colour"] = (chromaticity(rgb), named)
        return out

    def forward(
        self, images: torch.Tensor, text: torch.Tensor | None = None, conditioning: dict | None = None
    ) -> torch.Tensor:
        """`conditioning`: this instruction's `conditioning(text)`, if already computed."""
        return self.out(self.pooled(images, text, conditioning)).flatten(2).transpose(1, 2) + self.pos

    def pooled(
        self, images: torch.Tensor, text: torch.Tensor | None = None, conditioning: dict | None = None
    ) -> torch.Tensor:
        """The pooled conv map [B, C, side, side] before the 1x1 output conv: everything of
        `forward` but its last, linear step (which `VLAModel.summary_image_weight` folds away)."""
        if images.shape[-1] != self.in_channels:
            raise ValueError(
                f"this image encoder reads {self.in_channels} channels per pixel "
                f"({'current + earlier frame' if self.motion else 'RGB'}), got images of shape {tuple(images.shape)}"
            )
        cond = self.conditioning(text) if conditioning is None else conditioning
        frames = images.permute(0, 3, 1, 2).float()
        x = frames[:, :3] / 127.5 - 1.0
        if self.motion:
            x = torch.cat([x, (frames[:, :3] - frames[:, 3:]) / 127.5], dim=1)
        if self.colour_match:
            match = colour_match_planes(frames[:, :3], *cond["colour"])
            x = torch.cat([x, 2.0 * match[:, None] - 1.0], dim=1)
        if self.channels_last:
            x = x.contiguous(memory_format=torch.channels_last)
        native = not self.onednn_convs and x.device.type == "cpu" and not torch.is_grad_enabled()
        with _onednn(False) if native else nullcontext():
            for k, conv in enumerate(self.convs):
                if "convs" in cond:  # FiLM folded in (see conditioning)
                    x = nn.functional.conv2d(x, *cond["convs"][k], conv.stride, conv.padding)
                else:
                    x = conv(x)
                    if self.film is not None:
                        factor, shift = cond["film"][k]
                        x = x * factor + shift
                x = nn.functional.gelu(x)
        return self.pool(x)


def _film_folded(conv: nn.Conv2d, factor: torch.Tensor, shift: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    """(weight, bias) of `conv` followed by x * factor + shift, factor and shift [1, C, 1, 1];
    the weight in the conv weight's memory layout (channels-last where the planner set it)."""
    weight = conv.weight.clone(memory_format=torch.preserve_format)
    weight.mul_(factor.view(-1, 1, 1, 1))
    return weight, conv.bias * factor.view(-1) + shift.view(-1)


@dataclass
class TextFeatures:
    """Everything the prefix takes from the instruction alone, for one batch of instructions:
    the embedding, its prefix token and the image encoder's conditioning. The instruction is
    constant over an episode, so `vla.planner.Planner` computes these once per instruction;
    `VLAModel.prefix` accepts them wherever it accepts the embedding, with the same result."""

    emb: torch.Tensor
    token: torch.Tensor
    image: dict
    # the image summary's first layer folded for frozen weights (`VLAModel.text_features` with
    # `frozen`): (weight on the pooled conv map, bias holding this instruction's share)
    summary_in: tuple[torch.Tensor, torch.Tensor] | None = None


@dataclass
class FrozenWeights:
    """What `VLAModel.frozen_weights` computes once from weights that no longer change, for
    `VLAModel.text_features` to fold the prefix's linear steps per instruction (a planner's
    inference): the image summary's first layer composed with the image encoder's 1x1 output
    conv (None where the backbone reads the image tokens themselves)."""

    summary_image_weight: torch.Tensor | None
    # [1, 1, hidden]: the BOS row's input, the same in every answer (None where it carries the
    # told latency, `latency_every_row`)
    bos_row: torch.Tensor | None = None


class VLAModel(nn.Module):
    def __init__(self, cfg: VLAConfig, vocab_size: int, tokens_per_query: int, commands_per_query: int = 1) -> None:
        super().__init__()
        self.cfg = cfg
        self.vocab_size = vocab_size
        self.tokens_per_query = tokens_per_query
        self.commands_per_query = commands_per_query
        self.bos_id = vocab_size
        h = cfg.hidden
        self.image = ImageEncoder(
            h,
            cfg.image_tokens_side,
            film_dim=cfg.text_dim if cfg.film else 0,
            pool=cfg.image_pool,
            colour_match=cfg.colour_match,
            motion=bool(cfg.previous_frame_steps),
            channels=cfg.image_channels,
        )
        self.text_proj = nn.Sequential(nn.Linear(cfg.text_dim, h), nn.GELU(), nn.Linear(h, h))
        if cfg.image_summary:
            grid = cfg.image_tokens_side**2 * h
            self.summary = nn.Sequential(nn.Linear(grid + cfg.text_dim, h), nn.GELU(), nn.Linear(h, h))
            self.turn_head = nn.Linear(h, 1)  # auxiliary: logit that the expert turns left
        keep = torch.ones(cfg.proprio_dim)
        if not cfg.proprio_command:
            keep[-COMMAND_DIM:] = 0.0
        if not cfg.proprio_velocity:
            keep[:VELOCITY_DIMS] = 0.0
        # 1 = seen, 0 = hidden proprio dims; built once (not per query), not part of the weights
        self.register_buffer("proprio_keep", None if bool(keep.all()) else keep, persistent=False)
        self.proprio_proj = nn.Sequential(nn.Linear(cfg.proprio_dim, h), nn.GELU(), nn.Linear(h, h))
        if cfg.latency_input_steps:
            self.latency_embed = nn.Embedding(cfg.latency_input_steps + 1, h)
            nn.init.zeros_(self.latency_embed.weight)  # starts as a planner that is not told
        self.action_embed = nn.Embedding(vocab_size + 1, h)
        self.answer_pos = nn.Embedding(tokens_per_query + 1, h)
        llama = LlamaConfig(
            vocab_size=1,
            hidden_size=h,
            intermediate_size=cfg.mlp,
            num_hidden_layers=cfg.layers,
            num_attention_heads=cfg.heads,
            num_key_value_heads=cfg.heads,
            max_position_embeddings=cfg.prefix_len + tokens_per_query + 8,
            attention_dropout=cfg.dropout,
            bos_token_id=None,
            eos_token_id=None,
            pad_token_id=None,
        )
        llama._attn_implementation = "sdpa"
        self.backbone = LlamaModel(llama)
        for module in self.backbone.modules():
            if type(module) is nn.Linear:
                module.__class__ = FewRowLinear  # the prefill's few rows on the faster product
        self.backbone.embed_tokens = None  # we always pass inputs_embeds
        self.head = nn.Linear(h, vocab_size)
        if cfg.stop_head:  # class k < N: the episode ends at the chunk's step k; class N: not in this chunk
            self.stop_head = nn.Linear(h, commands_per_query + 1)

    @property
    def kernels(self) -> InferenceKernels:
        """The CPU inference kernels in use (`use_kernels`)."""
        linear = next(m for m in self.backbone.modules() if isinstance(m, FewRowLinear))
        return InferenceKernels(linear.transposed_few_rows, self.image.onednn_convs)

    def use_kernels(self, kernels: InferenceKernels) -> None:
        """Run inference on these CPU kernels (see `InferenceKernels`); the weights stay as they are."""
        for module in self.backbone.modules():
            if isinstance(module, FewRowLinear):
                module.transposed_few_rows = kernels.few_rows_transposed
        self.image.onednn_convs = kernels.onednn_convs

    def text_features(self, text_emb: torch.Tensor, frozen: FrozenWeights | None = None) -> TextFeatures:
        """The prefix's instruction-only part (see `TextFeatures`). With `frozen` (this model's
        `frozen_weights()`; one instruction, weights that no longer change) its linear steps
        are folded: FiLM into the image encoder's convs (`ImageEncoder.conditioning`) and the
        instruction's share of the image summary's first layer into a bias, which `prefix`
        then computes from the pooled conv map directly: the same prefix to float rounding."""
        features = TextFeatures(
            text_emb, self.text_proj(text_emb), self.image.conditioning(text_emb, fold=frozen is not None)
        )
        if frozen is not None and frozen.summary_image_weight is not None:
            first, grid_weight = self.summary[0], self._summary_grid_weight()
            constant_tokens = self.image.pos + self.image.out.bias  # what every image token adds
            bias = first.bias + (grid_weight * constant_tokens).sum((1, 2))
            text_weight = first.weight[:, grid_weight.shape[1] * grid_weight.shape[2] :]
            features.summary_in = (frozen.summary_image_weight, bias + text_emb @ text_weight.t())
        return features

    @torch.no_grad()
    def frozen_weights(self) -> FrozenWeights:
        """A snapshot of what `text_features` folds with and of the BOS row, from the current weights."""
        bos = torch.full((1, 1), self.bos_id, dtype=torch.long, device=self.action_embed.weight.device)
        return FrozenWeights(
            self.summary_image_weight() if self.folds_summary else None,
            None if self.cfg.latency_every_row else self.embed_answer(bos, 0),
        )

    def _summary_grid_weight(self) -> torch.Tensor:
        """The image summary's first layer's weight on the image tokens, [out, token, channel]."""
        h, cells = self.cfg.hidden, self.cfg.image_tokens_side**2
        return self.summary[0].weight[:, : cells * h].view(h, cells, h)

    @property
    def folds_summary(self) -> bool:
        """Whether `summary_image_weight` applies: the backbone reads the image summary only."""
        return self.cfg.image_summary and not self.cfg.backbone_grid

    @torch.no_grad()
    def summary_image_weight(self) -> torch.Tensor:
        """[hidden, C * side^2]: the image summary's first linear layer over the image tokens
        composed with the image encoder's 1x1 output conv (both linear), so that an inference
        prefix goes from the pooled conv map to the summary in one product of half the weights
        (2 MB instead of 4 at the shipped size) and skips the conv. A snapshot of the current
        weights (`frozen_weights`); only where the backbone reads no image token."""
        if not self.folds_summary:
            raise ValueError("summary_image_weight needs image_summary: true and backbone_grid: false")
        conv = self.image.out.weight[:, :, 0, 0]  # [channel, C]
        folded = torch.einsum("otj,jc->oct", self._summary_grid_weight(), conv)  # [out, C, token]
        return folded.reshape(self.cfg.hidden, -1).contiguous()

    def prefix(
        self,
        images: torch.Tensor,
        text_emb: torch.Tensor | TextFeatures,
        proprio: torch.Tensor,
        latency: torch.Tensor | None = None,
    ) -> torch.Tensor:
        """The backbone's prefix tokens; `latency` [B] (control steps) with latency_input_steps > 0.
        `text_emb`: the instruction embedding, or its `text_features` computed before."""
        text = text_emb if isinstance(text_emb, TextFeatures) else self.text_features(text_emb)
        if self.proprio_keep is not None:
            proprio = proprio * self.proprio_keep
        state = self.proprio_proj(proprio)
        if self.cfg.latency_input_steps and not self.cfg.latency_every_row:
            state = state + self.latency_vector(latency)
        parts = [text.token[:, None], state[:, None]]
        if text.summary_in is not None:  # folded (see text_features): no image tokens needed
            weight, bias = text.summary_in
            first = nn.functional.linear(self.image.pooled(images, conditioning=text.image).flatten(1), weight, bias)
            parts.append(self.summary[2](self.summary[1](first))[:, None])
        else:
            image = self.image(images, conditioning=text.image)
            if self.cfg.backbone_grid:
                parts.append(image)
            if self.cfg.image_summary:
                parts.append(self.summary(torch.cat([image.flatten(1), text.emb], dim=1))[:, None])
        if self.cfg.fused_prefix:
            return parts[0] + parts[1] + parts[2]
        return torch.cat(parts, dim=1)

    def latency_vector(self, latency: torch.Tensor | None) -> torch.Tensor:
        """[B, hidden] embedding of the told latency (control steps, clamped to latency_input_steps)."""
        if latency is None:
            raise ValueError("this planner reads its latency (model.latency_input_steps > 0): pass latency")
        return self.latency_embed(latency.long().clamp(0, self.cfg.latency_input_steps))

    def row_latency(self, latency: torch.Tensor | None) -> torch.Tensor | None:
        """[B, 1, hidden] added to every answer row with latency_every_row, else None."""
        return self.latency_vector(latency)[:, None] if self.cfg.latency_every_row else None

    def backbone_input(self, prefix: torch.Tensor, answer: torch.Tensor) -> torch.Tensor:
        """The backbone's input rows: the prefix, then the embedded answer (from BOS on); with
        fused_prefix the one prefix token is added to the BOS row instead of standing before it."""
        if self.cfg.fused_prefix:
            return torch.cat([answer[:, :1] + prefix, answer[:, 1:]], dim=1)
        return torch.cat([prefix, answer], dim=1)

    def turn_logits(self, prefix: torch.Tensor) -> torch.Tensor:
        """Auxiliary left-turn logit [B] from a prefix's image-summary token."""
        if not self.cfg.image_summary:
            raise ValueError("turn_logits needs model.image_summary: true")
        return self.turn_head(prefix[:, -1])[:, 0]

    def embed_answer(self, ids: torch.Tensor, start: int, row_latency: torch.Tensor | None = None) -> torch.Tensor:
        """Answer rows' inputs: token + position (+ the `row_latency` latency vector)."""
        pos = torch.arange(start, start + ids.shape[1], device=ids.device)
        x = self.action_embed(ids) + self.answer_pos(pos)[None]
        return x if row_latency is None else x + row_latency

    def forward(self, images, text_emb, proprio, targets: torch.Tensor, aux: bool = False, latency=None, prefix=None):
        """Teacher forcing: logits [B, T, V] predicting `targets` [B, T]; with `aux`, also a dict
        of the auxiliary heads' logits: "turn" [B] (image_summary), "stop" [B, N + 1] (stop_head).
        `prefix`: these frames' `prefix(...)` computed before (validation shares it with `generate`)."""
        b = targets.shape[0]
        bos = torch.full((b, 1), self.bos_id, dtype=torch.long, device=targets.device)
        answer_in = torch.cat([bos, targets[:, :-1]], dim=1)
        if prefix is None:
            prefix = self.prefix(images, text_emb, proprio, latency)
        x = self.backbone_input(prefix, self.embed_answer(answer_in, 0, self.row_latency(latency)))
        hidden = self.backbone(inputs_embeds=x, use_cache=False).last_hidden_state
        answer = hidden[:, -targets.shape[1] :]  # answer[:, 0] is the BOS position's output
        logits = self.head(answer)
        if not aux:
            return logits
        heads = {}
        if self.cfg.image_summary:
            heads["turn"] = self.turn_logits(prefix)
        if self.cfg.stop_head:
            heads["stop"] = self.stop_head(answer[:, 0])
        return logits, heads

    @torch.no_grad()
    def generate(
        self,
        images,
        text_emb,
        proprio,
        allowed: list[tuple[int, int]],
        timings: dict | None = None,
        latency=None,
        return_stop: bool = False,
        frozen: FrozenWeights | None = None,
        prefix: torch.Tensor | None = None,
    ):
        """Greedy constrained decoding with the KV cache: position p only picks ids in allowed[p].
        `frozen`: this model's `frozen_weights()`, whose BOS row it then reuses; `prefix`: these
        frames' `prefix(...)` computed before.

        Returns the ids [B, T]; with `return_stop` (needs stop_head) also the stop flags [B, N]."""
        if return_stop and not self.cfg.stop_head:
            raise ValueError("return_stop needs model.stop_head: true")
        b = images.shape[0]
        dev = images.device
        t0 = time.perf_counter()
        cache = DynamicCache()
        row_latency = self.row_latency(latency)
        if frozen is not None and frozen.bos_row is not None:
            bos_row = frozen.bos_row.expand(b, -1, -1)
        else:
            bos = torch.full((b, 1), self.bos_id, dtype=torch.long, device=dev)
            bos_row = self.embed_answer(bos, 0, row_latency)
        if prefix is None:
            prefix = self.prefix(images, text_emb, proprio, latency)
        x = self.backbone_input(prefix, bos_row)
        hidden = self.backbone(inputs_embeds=x, cache=cache, use_cache=True).last_hidden_state[:, -1]
        stop = stop_flags(self.stop_head(hidden)) if return_stop else None
        t1 = time.perf_counter()
        out = torch.empty((b, len(allowed)), dtype=torch.long, device=dev)
        for p, (lo, hi) in enumerate(allowed):
            # only the allowed rows of the head: quart's 3072-way head would otherwise compute
            # 12x the logits it may choose from, and the baseline be slower than it needs to be
            logits = nn.functional.linear(hidden, self.head.weight[lo:hi], self.head.bias[lo:hi])
            out[:, p] = logits.argmax(-1) + lo
            if p + 1 < len(allowed):
                e = self.embed_answer(out[:, p : p + 1], p + 1, row_latency)
                hidden = self.backbone(inputs_embeds=e, cache=cache, use_cache=True).last_hidden_state[:, -1]
        if timings is not None:
            timings["prefill_s"] = t1 - t0
            timings["decode_s"] = time.perf_counter() - t1
        return (out, stop) if return_stop else out


def stop_classes(chunks: torch.Tensor) -> torch.Tensor:
    """[B, N, 12] physical chunks -> [B] stop-head labels: the first step whose terminate flag
    is set, or N where none is (a flag stays set to the chunk's end: past the episode's last
    step a chunk repeats it)."""
    flags = chunks[..., IDX["terminate"]] > 0.5
    return torch.where(flags.any(1), flags.float().argmax(1), flags.shape[1])


def stop_flags(logits: torch.Tensor) -> torch.Tensor:
    """[B, N + 1] stop-head logits -> [B, N] terminate flags: step j is flagged where the
    episode has ended by j with probability > 1/2. Per step that is the median of the flag,
    the choice with the least expected absolute error (the metric the planners are scored on)."""
    p = torch.softmax(logits.float(), dim=-1)
    return p[:, :-1].cumsum(dim=1) > 0.5
