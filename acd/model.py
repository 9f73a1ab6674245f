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


@dataclass(frozen=True)
class FrozenDecoder:
    """The ACD decoder for weights that no longer change (`ACDModel.frozen_decoder`), in as few
    tensor ops as it can be: a planner decodes every answer with it, and on a CPU a decode of
    one chunk costs its number of ops more than its arithmetic (BENCHMARKS.md, "The ACD decode
    in fewer ops"). The same values as `ACDModel.decode_tokens` followed by the output map, to
    float rounding (a test checks it).

    - `table` [C * N_q * K, width]: everything before the first nonlinearity (code lookup, the
      linear map over time, the first convolution) is linear in the codes, so its output is
      the sum of one row per token (row j K + code for token j), the constant folded into the
      rows of token 0; time-major, with the next convolution's zero padding in place (GELU(0)
      = 0 keeps it zero), so one `embedding_bag` makes the next layer's input.
    - `convs`: each later convolution as (weight [out, k * in] in the order of a time-major
      window, bias), one product over the N windows of the padded map; the last one's output
      carries the output map.
    - `low`, `high` [N * 12]: the output map's image of [-1, 1], where the decode is clamped.
    """

    chunk_len: int
    out_dim: int
    kernel_size: int
    table: torch.Tensor
    convs: tuple[tuple[torch.Tensor, torch.Tensor], ...]
    low: torch.Tensor
    high: torch.Tensor
    row_offsets: torch.Tensor  # [C * N_q]: token j reads table rows [j K, (j + 1) K)

    def first_stage(self, tokens: torch.Tensor) -> torch.Tensor:
        """LongTensor [B, C * N_q] codes -> [B, width]: the first layer's output (before its GELU)."""
        return F.embedding_bag(tokens + self.row_offsets, self.table, mode="sum")

    def decode(self, tokens: torch.Tensor) -> torch.Tensor:
        """LongTensor [B, C * N_q] codes in [0, K) -> [B, N, 12], in the output map's units."""
        return self.decode_first_stage(self.first_stage(tokens))

    def decode_first_stage(self, h: torch.Tensor) -> torch.Tensor:
        """[B, width] first-layer output (a sum of `table` rows, or any mix of them) -> [B, N, 12]."""
        b, n, k = h.shape[0], self.chunk_len, self.kernel_size
        for i, (weight, bias) in enumerate(self.convs):
            x = F.gelu(h)
            c = x.shape[1] // (n + k - 1)  # padded time-major: N + k - 1 rows of c channels
            # window t: rows t .. t + k - 1 of the map, contiguous in memory (order step, channel)
            windows = x.as_strided((b, n, k * c), (x.shape[1], c, 1), x.storage_offset()).reshape(b * n, k * c)
            h = F.linear(windows, weight, bias)  # [B N, out]
            if i + 1 < len(self.convs):
                h = F.pad(h.view(b, n, -1), (0, 0, (k - 1) // 2, k // 2)).view(b, -1)
        return torch.clamp(h.reshape(b, -1), self.low, self.high).view(b, n, self.out_dim)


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

    def decode_tokens(self, tokens: torch.Tensor) -> torch.Tensor:
        """LongTensor [B, C * N_q] codes in [0, K) -> [B, N, 12] normalised (differentiable; the
        inference path is `frozen_decoder`)."""
        return self.decode_latent(self.lookup(self.tokens_to_indices(tokens)))

    @torch.no_grad()
    def frozen_decoder(
        self, out_scale: torch.Tensor | None = None, out_shift: torch.Tensor | None = None
    ) -> FrozenDecoder:
        """A snapshot of the current decoder as a `FrozenDecoder` whose output is
        ``clamp(decode_tokens(tokens), -1, 1) * out_scale + out_shift`` (per command dimension,
        `out_scale` > 0; default: the normalised units, clamped): the tokenizer passes its
        denormalisation. 13.6 MB at the shipped chunk-10 size (its table), built in 0.07 s on 2 cores."""
        cfg, dev = self.cfg, self.from_latent.weight.device
        n, k, d = cfg.chunk_len, cfg.kernel_size, cmds.COMMAND_DIM
        scale = torch.ones(d, device=dev) if out_scale is None else torch.as_tensor(out_scale, device=dev).float()
        shift = torch.zeros(d, device=dev) if out_shift is None else torch.as_tensor(out_shift, device=dev).float()
        if bool((scale <= 0).any()):
            raise ValueError("frozen_decoder: out_scale must be positive (the clamp is taken through it)")
        convs = [m for m in self.decoder if isinstance(m, nn.Conv1d)]
        pads = [m for m in self.decoder if isinstance(m, nn.ConstantPad1d)]
        # the first layer's answer to each code (the sum over codebooks is the residual VQ's latent)
        pad, conv = pads[0], convs[0]
        parts = []
        for c in range(cfg.latent_steps):
            for layer in self.rvq.layers:
                h = layer.codebook[:, :, None] * self.from_latent.weight[:, c]  # [K, D, N]: code k at step c
                parts.append(F.conv1d(pad(h), conv.weight))  # [K, out, N], no bias
        const = conv(pad(self.from_latent.bias.expand(1, cfg.dim, -1)))  # the map's bias alone, [1, out, N]
        table = torch.cat(parts).transpose(1, 2)  # [T K, N, out] time-major
        table[: cfg.codebook_size] += const.transpose(1, 2)  # token 0 of every answer carries it
        if len(convs) == 1:  # the table is the decoder's output: the output map goes into it
            table = table * scale
            table[: cfg.codebook_size] += shift
        else:  # the next layer reads a padded map: the padding's rows stay zero
            table = F.pad(table, (0, 0, (k - 1) // 2, k // 2))
        later = []
        for i, layer in enumerate(convs[1:], start=2):
            weight = layer.weight.permute(0, 2, 1).reshape(layer.out_channels, -1)  # columns (step, channel)
            bias = layer.bias
            if i == len(convs):  # the output map
                weight, bias = weight * scale[:, None], bias * scale + shift
            later.append((weight.contiguous(), bias.clone()))
        return FrozenDecoder(
            chunk_len=n,
            out_dim=d,
            kernel_size=k,
            table=table.reshape(table.shape[0], -1).contiguous(),
            convs=tuple(later),
            low=(shift - scale).repeat(n),
            high=(shift + scale).repeat(n),
            row_offsets=torch.arange(cfg.tokens_per_chunk, device=dev) * cfg.codebook_size,
        )

    def lookup(self, indices: torch.Tensor) -> torch.Tensor:
        """[B, C, N_q] indices -> [B, C, D] quantised latents: the sum of each codebook's code.

        The same as `ResidualVQ.get_output_from_indices` for this configuration (no
        projections; a test checks it) at a fraction of its per-call overhead, which
        matters on the planner's latency path. Reads the live codebooks, never a copy.
        """
        return sum(layer.codebook[indices[..., q]] for q, layer in enumerate(self.rvq.layers))
