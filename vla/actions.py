"""Action vocabularies: how a planner's answer becomes tokens and back.

Both share one id space per model: ``[0, vocab_size)`` are action tokens, ``bos_id =
vocab_size`` starts the answer. Position p of an answer may only hold the ids in
``allowed_range(p)`` (constrained decoding):

- `BinVocab` (QUART): 256 uniform bins per command dimension over the ranges of
  `locomotion.commands`, 12 tokens per step, one step per query; dimension d uses ids
  ``[256 d, 256 (d + 1))``. Bin b decodes to the bin centre. (QUART's code binned with
  ``int((x - min) / (max - min) * 255)``; centres halve the worst-case error.)
- `ACDVocab` (QUART-Online): the frozen ACD tokenizer's codes, C * N_q tokens per chunk
  of N commands; codebook q uses ids ``[K q, K (q + 1))``.
"""

from __future__ import annotations

import math
from functools import cached_property

import numpy as np
import torch

from locomotion import commands as cmds

NUM_BINS = 256
FEW_ANSWERS = 4  # up to this many answers `check` tests as Python ints


class _Vocab:
    """Shared checks; subclasses define tokens_per_query and allowed_range."""

    tokens_per_query: int

    def allowed_range(self, position: int) -> tuple[int, int]:
        raise NotImplementedError

    def fingerprint(self) -> str:
        """Identifies the token meaning; a planner is only valid with the vocabulary it was trained on."""
        raise NotImplementedError

    def accepts(self, trained_on: str) -> bool:
        """Whether a planner trained on the vocabulary with fingerprint `trained_on` is valid with this one."""
        return trained_on == self.fingerprint()

    def code_points(self) -> list[tuple[int, torch.Tensor]]:
        """(first id, [n, D] points) per group of ids that share an allowed range: how near two
        ids' meanings lie, for `neighbour_targets`."""
        raise NotImplementedError

    def neighbour_targets(self, smoothing: float, neighbours: int = 8) -> torch.Tensor:
        """[vocab_size, vocab_size] training targets: row t keeps 1 - `smoothing` on id t and
        spreads `smoothing` over the `neighbours` ids of its group whose points lie nearest
        (weights exp(-d^2 / d_1^2), d_1 the nearest one's distance). Why: cross-entropy on one-hot
        targets counts a token that decodes to a nearby chunk as wrong as any other, and a
        planner's command error is a distance, not a count."""
        if not 0.0 <= smoothing < 1.0:
            raise ValueError(f"smoothing must be in [0, 1), got {smoothing}")
        size = self.vocab_size
        table = torch.zeros(size, size)
        for lo, points in self.code_points():
            n = points.shape[0]
            if not 1 <= neighbours < n:
                raise ValueError(f"neighbours must be in [1, {n - 1}] (a group holds {n} ids), got {neighbours}")
            d2 = torch.cdist(points.double(), points.double()).square()
            d2.fill_diagonal_(math.inf)
            near, idx = d2.topk(neighbours, dim=1, largest=False)
            weights = torch.softmax(-near / near[:, :1].clamp_min(1e-12), dim=1).float()
            rows = torch.arange(lo, lo + n)
            table[rows[:, None], lo + idx] = smoothing * weights
            table[rows, rows] = 1.0 - smoothing
        return table

    @cached_property
    def _ranges(self) -> torch.Tensor:
        """[tokens_per_query, 2] allowed (lo, hi) per position: one vectorised test per answer."""
        return torch.tensor([self.allowed_range(p) for p in range(self.tokens_per_query)])

    def check(self, ids: torch.Tensor) -> None:
        """Shape and per-position range of an answer; a bad id is a clear error. A planner's
        one answer is checked as Python ints (one op, where the tensor test is five)."""
        if ids.ndim != 2 or ids.shape[1] != self.tokens_per_query:
            raise ValueError(f"expected ids of shape [B, {self.tokens_per_query}], got {tuple(ids.shape)}")
        if ids.shape[0] <= FEW_ANSWERS:
            ranges = self._range_list
            for row in ids.tolist():
                for p, (value, (lo, hi)) in enumerate(zip(row, ranges, strict=True)):
                    if not lo <= value < hi:
                        raise ValueError(f"token at position {p} outside its allowed range [{lo}, {hi})")
            return
        ranges = self._ranges
        bad = (ids < ranges[:, 0]) | (ids >= ranges[:, 1])
        if bool(bad.any()):
            p = int(bad.any(0).nonzero()[0])
            lo, hi = self.allowed_range(p)
            raise ValueError(f"token at position {p} outside its allowed range [{lo}, {hi})")

    @cached_property
    def _range_list(self) -> list[tuple[int, int]]:
        return [self.allowed_range(p) for p in range(self.tokens_per_query)]


class BinVocab(_Vocab):
    name = "bins"

    def __init__(self, num_bins: int = NUM_BINS) -> None:
        self.num_bins = num_bins
        self.commands_per_query = 1
        self.tokens_per_query = cmds.COMMAND_DIM
        self.vocab_size = num_bins * cmds.COMMAND_DIM
        self.bos_id = self.vocab_size
        self._low = torch.tensor(cmds.COMMAND_LOW, dtype=torch.float32)
        self._high = torch.tensor(cmds.COMMAND_HIGH, dtype=torch.float32)

    def allowed_range(self, position: int) -> tuple[int, int]:
        return position * self.num_bins, (position + 1) * self.num_bins

    def fingerprint(self) -> str:
        return f"bins-{self.num_bins}"

    def code_points(self) -> list[tuple[int, torch.Tensor]]:
        """Per command dimension its bins, one apart."""
        bins = torch.arange(self.num_bins, dtype=torch.float32)[:, None]
        return [(d * self.num_bins, bins) for d in range(cmds.COMMAND_DIM)]

    def encode(self, chunks: torch.Tensor) -> torch.Tensor:
        """[B, 1, 12] physical -> [B, 12] ids."""
        x = torch.as_tensor(chunks, dtype=torch.float32)[:, 0]
        frac = (x - self._low) / (self._high - self._low)
        bins = torch.clamp((frac * self.num_bins).floor().long(), 0, self.num_bins - 1)
        return bins + torch.arange(cmds.COMMAND_DIM) * self.num_bins

    @cached_property
    def _centres(self) -> torch.Tensor:
        """[vocab_size]: what each id decodes to, its bin centre (discrete dims snapped)."""
        bins = torch.arange(self.num_bins, dtype=torch.float32)[:, None].expand(-1, cmds.COMMAND_DIM)
        x = self._low + (bins + 0.5) / self.num_bins * (self._high - self._low)
        return cmds.snap_discrete_tensor(x).t().reshape(-1).contiguous()  # id 256 d + b

    def decode(self, ids: torch.Tensor) -> torch.Tensor:
        """[B, 12] ids -> [B, 1, 12] physical (bin centres, discrete dims snapped): one lookup."""
        ids = torch.as_tensor(ids).long().cpu()
        self.check(ids)
        return self._centres.take(ids)[:, None, :]


class ACDVocab(_Vocab):
    name = "acd"

    def __init__(self, tokenizer) -> None:
        self.tok = tokenizer
        self.K = tokenizer.codebook_size
        self.nq = tokenizer.cfg.num_quantizers
        self.commands_per_query = tokenizer.chunk_len
        self.tokens_per_query = tokenizer.tokens_per_chunk
        self.vocab_size = self.K * self.nq
        self.bos_id = self.vocab_size

    def fingerprint(self) -> str:
        return f"acd-{self.tok.fingerprint()}"

    def accepts(self, trained_on: str) -> bool:
        """Also the tokenizers this one's decoder was fine-tuned from: their tokens mean the same."""
        return super().accepts(trained_on) or trained_on in {f"acd-{f}" for f in self.tok.same_tokens_as()}

    def code_points(self) -> list[tuple[int, torch.Tensor]]:
        """Per codebook its codes in the tokenizer's latent space."""
        return [(q * self.K, book) for q, book in enumerate(self.tok.codebooks())]

    def allowed_range(self, position: int) -> tuple[int, int]:
        q = position % self.nq
        return q * self.K, (q + 1) * self.K

    @cached_property
    def _offset_ids(self) -> torch.Tensor:
        return (torch.arange(self.tokens_per_query) % self.nq) * self.K

    def encode(self, chunks: torch.Tensor) -> torch.Tensor:
        return self.tok.encode(chunks).cpu() + self._offset_ids

    def decode(self, ids: torch.Tensor) -> torch.Tensor:
        ids = torch.as_tensor(ids).long().cpu()
        self.check(ids)
        return self.tok.decode(ids - self._offset_ids, checked=True).cpu()


def make_vocab(variant: str, tokenizer_source=None):
    """'quart' -> BinVocab; 'quart-online-N' -> ACDVocab over the shipped chunk-N tokenizer, or
    over the tokenizer file `tokenizer_source` (its chunks must be N long)."""
    if variant == "quart":
        return BinVocab()
    if variant.startswith("quart-online-"):
        from acd import load_tokenizer

        n = int(variant.rsplit("-", 1)[1])
        tok = load_tokenizer(tokenizer_source if tokenizer_source is not None else n)
        if tok.chunk_len != n:
            raise ValueError(f"{variant} reads {n}-command chunks; tokenizer {tokenizer_source} has {tok.chunk_len}")
        return ACDVocab(tok)
    raise ValueError(f"unknown variant {variant!r}")


def numpy_commands(t: torch.Tensor) -> np.ndarray:
    return t.detach().cpu().numpy().astype(np.float64)
