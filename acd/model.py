"""Action Chunk Discretization: temporal conv encoder + residual VQ + mirrored decoder.

A chunk of N commands (N x 12, normalised per dimension to [-1, 1] from the ranges in
`locomotion.commands`) is encoded by `num_layers` 1-D convolutions over time (kernel 4,
stride 1, as in the paper) into D channels, mapped by a learned linear map over time
from N to C latent steps, and quantised by `ResidualVQ` with N_q codebooks of K codes.
The decoder mirrors it back to N x 12.

Token layout: ``tokens[b, c * N_q + q]`` is the index (in [0, K)) into codebook q for
latent step c; a chunk is C * N_q tokens.

Discrete dimensions (gait offsets theta1..3 and terminate) are snapped to their nearest
allowed value after decoding. Why snap rather than a separate head: within a chunk
these dims are piecewise constant and their allowed values are 2 normalised units apart,
so any decoder error below 1.0 snaps back exactly; the bench reports the exact-match rate.
"""

from __future__ import annotations

from dataclasses import dataclass
from itertools import islice

import torch
from torch import nn
from torch.nn import functional as F
from vector_quantize_pytorch import ResidualVQ

from locomotion import commands as cmds


@dataclass
class ACDConfig:
    chunk_len: int = 10
    latent_steps: int = 2
    dim: int = 512
    hidden: int = 256
    num_layers: int = 3
    kernel_size: int = 4
    num_quantizers: int = 2
    codebook_size: int = 512
    commitment_weight: float = 1.0
    ema_decay: float = 0.99
    kmeans_init: bool = True
    dead_code_threshold_ratio: float = 0.1  # codes used less than this x the mean cluster size are replaced
    discrete_weight: float = 10.0  # loss weight of the discrete dims (rare terminate flags must survive)

    def __post_init__(self) -> None:
        if self.chunk_len < 1 or self.latent_steps < 1:
            raise ValueError("chunk_len and latent_steps must be >= 1")
        if self.latent_steps > self.chunk_len:
            raise ValueError("latent_steps cannot exceed chunk_len")
        if self.num_layers < 1 or self.kernel_size < 1 or self.num_quantizers < 1 or self.codebook_size < 2:
            raise ValueError("num_layers, kernel_size, num_quantizers >= 1 and codebook_size >= 2 required")

    @property
    def tokens_per_chunk(self) -> int:
        return self.latent_steps * self.num_quantizers


def _conv_stack(c_in: int, hidden: int, c_out: int, layers: int, kernel: int) -> nn.Sequential:
    """`layers` temporal convolutions (stride 1, length-preserving padding), GELU between."""
    mods: list[nn.Module] = []
    chans = [c_in] + [hidden] * (layers - 1) + [c_out]
    for i in range(layers):
        mods.append(nn.ConstantPad1d(((kernel - 1) // 2, kernel // 2), 0.0))
        mods.append(nn.Conv1d(chans[i], chans[i + 1], kernel_size=kernel, stride=1))
        if i < layers - 1:
            mods.append(nn.GELU())
    return nn.Sequential(*mods)


def _conv_as_product(h: torch.Tensor, conv: nn.Conv1d) -> torch.Tensor:
    """[B, L, C] time-major -> [B, L - k + 1, O]: `conv` (stride 1, no padding of its own, as in
    `_conv_stack`) as one product windows [B N, C k] @ W^T (`F.linear`, the bias in it). The
    same values to float rounding; why: on the planner's every answer the CPU runs these
    few-row convolutions (10 steps) slower through the convolution kernels than as a product
    (BENCHMARKS.md, "The image summary folded"), and slower as W @ windows^T than this way
    round ("The ACD decode's products as rows")."""
    b = h.shape[0]
    windows = h.unfold(1, conv.kernel_size[0], 1)  # [B, N, C, k]: column c k + j, as W's
    n = windows.shape[1]
    out = F.linear(windows.reshape(b * n, -1), conv.weight.view(conv.out_channels, -1), conv.bias)
    return out.view(b, n, -1)


class ACDModel(nn.Module):
    def __init__(self, cfg: ACDConfig) -> None:
        super().__init__()
        self.cfg = cfg
        d = cmds.COMMAND_DIM
        self.encoder = _conv_stack(d, cfg.hidden, cfg.dim, cfg.num_layers, cfg.kernel_size)
        self.to_latent = nn.Linear(cfg.chunk_len, cfg.latent_steps)
        self.rvq = ResidualVQ(
            dim=cfg.dim,
            num_quantizers=cfg.num_quantizers,
            codebook_size=cfg.codebook_size,
            decay=cfg.ema_decay,
            commitment_weight=cfg.commitment_weight,
            kmeans_init=cfg.kmeans_init,
            kmeans_iters=10,
            dead_code_threshold_ratio=cfg.dead_code_threshold_ratio,
        )
        self.from_latent = nn.Linear(cfg.latent_steps, cfg.chunk_len)
        self.decoder = _conv_stack(cfg.dim, cfg.hidden, d, cfg.num_layers, cfg.kernel_size)

    def _check(self, x: torch.Tensor) -> None:
        if x.ndim != 3 or x.shape[1] != self.cfg.chunk_len or x.shape[2] != cmds.COMMAND_DIM:
            raise ValueError(
                f"expected chunks of shape [B, {self.cfg.chunk_len}, {cmds.COMMAND_DIM}], got {tuple(x.shape)}"
            )

    def encode_latent(self, x_norm: torch.Tensor) -> torch.Tensor:
        """[B, N, 12] normalised -> [B, C, D] continuous latents."""
        self._check(x_norm)
        h = self.encoder(x_norm.transpose(1, 2))  # B, D, N
        return self.to_latent(h).transpose(1, 2)  # B, C, D

    def decode_latent(self, z: torch.Tensor) -> torch.Tensor:
        """[B, C, D] -> [B, N, 12] normalised."""
        h = self.from_latent(z.transpose(1, 2))  # B, D, N
        return self.decoder(h).transpose(1, 2)

    def forward(self, x_norm: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
        """(reconstruction [B, N, 12], indices [B, C, N_q], commitment loss)."""
        z = self.encode_latent(x_norm)
        zq, indices, commit = self.rvq(z)
        return self.decode_latent(zq), indices, commit.sum()

    def _weighted_mean(self, err: torch.Tensor) -> torch.Tensor:
        """Mean of a per-dimension error with the discrete dims weighted `discrete_weight`x."""
        weights = torch.ones(cmds.COMMAND_DIM, device=err.device)
        weights[list(cmds.DISCRETE_DIMS)] = self.cfg.discrete_weight
        return (err * weights).sum(-1).mean() / weights.sum()

    def loss(self, x_norm: torch.Tensor) -> tuple[torch.Tensor, dict[str, torch.Tensor]]:
        """Weighted reconstruction MSE + commitment (the training objective)."""
        rec, indices, commit = self(x_norm)
        err = (rec - x_norm) ** 2
        weighted = self._weighted_mean(err)
        return weighted + commit, {
            "mse": err.mean().detach(),
            "weighted_mse": weighted.detach(),
            "commitment": commit.detach(),
            "indices": indices,
        }

    def decoder_parameters(self) -> list[nn.Parameter]:
        """The weights that only read the codes: a fine-tune of these keeps every chunk's tokens."""
        return [*self.from_latent.parameters(), *self.decoder.parameters()]

    def decoder_loss(self, indices: torch.Tensor, x_norm: torch.Tensor) -> tuple[torch.Tensor, dict]:
        """Weighted L1 of the decoded codes [B, C, N_q] against their chunks: the objective of a
        decoder-only fine-tune (`acd.train` with `train.decoder_from`). L1 because the
        planners are scored by the decoded commands' absolute error; the codes are fixed, so
        no commitment term and no codebook update."""
        with torch.no_grad():
            zq = self.lookup(indices)
        err = (self.decode_latent(zq) - x_norm).abs()
        weighted = self._weighted_mean(err)
        return weighted, {"mae": err.mean().detach(), "weighted_mae": weighted.detach()}

    def indices_to_tokens(self, indices: torch.Tensor) -> torch.Tensor:
        return indices.reshape(indices.shape[0], -1)

    def tokens_to_indices(self, tokens: torch.Tensor) -> torch.Tensor:
        return tokens.reshape(tokens.shape[0], self.cfg.latent_steps, self.cfg.num_quantizers)

    def decode_tokens(
        self, tokens: torch.Tensor, first_stage: tuple[torch.Tensor, torch.Tensor] | None = None
    ) -> torch.Tensor:
        """LongTensor [B, C * N_q] codes in [0, K) -> [B, N, 12] normalised.

        Without `first_stage`: `decode_latent(lookup(...))`, differentiable. With this model's
        `first_stage_table()` (frozen weights, inference): the same values up to float rounding
        (a test checks it) in fewer, cheaper steps. Why: everything before the decoder's first
        nonlinearity (code lookup, the linear map over time, the first convolution) is linear in
        the codes, so its output is a sum of one precomputed table row per token and a constant,
        one `embedding_bag` in place of a lookup, a linear map, a pad and the largest convolution.
        """
        if first_stage is None:
            return self.decode_latent(self.lookup(self.tokens_to_indices(tokens)))
        table, const = first_stage
        rows = tokens + torch.arange(tokens.shape[1], device=tokens.device) * self.cfg.codebook_size
        return self.decode_first_stage(F.embedding_bag(rows, table, mode="sum") + const)

    def decode_first_stage(self, h: torch.Tensor) -> torch.Tensor:
        """[B, hidden * N] output of the decoder's first convolution (before its GELU: a sum of
        `first_stage_table` rows) -> [B, N, 12] normalised: the decoder from its first GELU on,
        time-major, each later convolution as one matrix product (`_conv_as_product`)."""
        h = h.view(h.shape[0], -1, self.cfg.chunk_len).transpose(1, 2)  # [B, N, hidden]
        for layer in islice(self.decoder, 2, None):  # functional calls: no module call per layer
            if isinstance(layer, nn.Conv1d):
                h = _conv_as_product(h, layer)
            elif isinstance(layer, nn.ConstantPad1d):
                h = F.pad(h, (0, 0, *layer.padding), value=layer.value)  # along time
            elif isinstance(layer, nn.GELU):
                h = F.gelu(h, approximate=layer.approximate)
            else:
                raise TypeError(f"decode_first_stage: unexpected decoder layer {type(layer).__name__}")
        return h

    @torch.no_grad()
    def first_stage_table(self) -> tuple[torch.Tensor, torch.Tensor]:
        """([C * N_q * K, hidden * N], [1, hidden * N]): the decoder's first convolution's output
        (before its GELU) is the sum of row `j K + code` for each token j (latent step j // N_q,
        codebook j % N_q) plus the constant; see `decode_tokens`. A snapshot of the current
        weights (10 MB at the shipped chunk-10 size: 2 x 2 x 512 codes x 128 channels x 10 steps)."""
        pad, conv = self.decoder[0], self.decoder[1]
        parts = []
        for c in range(self.cfg.latent_steps):
            for layer in self.rvq.layers:
                h = layer.codebook[:, :, None] * self.from_latent.weight[:, c]  # [K, D, N]: code k at step c
                parts.append(F.conv1d(pad(h), conv.weight))  # [K, hidden, N], no bias
        const = conv(pad(self.from_latent.bias.expand(1, self.cfg.dim, -1)))  # the map's bias alone
        return torch.cat(parts).flatten(1).contiguous(), const.flatten(1)

    def lookup(self, indices: torch.Tensor) -> torch.Tensor:
        """[B, C, N_q] indices -> [B, C, D] quantised latents: the sum of each codebook's code.

        The same as `ResidualVQ.get_output_from_indices` for this configuration (no
        projections; a test checks it) at a fraction of its per-call overhead, which
        matters on the planner's latency path. Reads the live codebooks, never a copy.
        """
        return sum(layer.codebook[indices[..., q]] for q, layer in enumerate(self.rvq.layers))
