"""`ACDTokenizer`: the frozen tokenizer API the planner uses.

tok = load_tokenizer(10)                   # shipped acd/assets/acd_chunk10.pt
tokens = tok.encode(chunks)                # [B, 10, 12] physical -> LongTensor [B, 3]
chunks = tok.decode(tokens)                # -> [B, 10, 12] physical units, discrete dims exact
"""

from __future__ import annotations

import hashlib
from dataclasses import asdict
from pathlib import Path

import numpy as np
import torch

from acd.model import ACDConfig, ACDModel, FrozenDecoder
from locomotion import commands as cmds
from locomotion.config import ConfigError, from_dict
from locomotion.io import load_checked

ACD_FORMAT = "quart-acd-v1"
ASSETS = Path(__file__).parent / "assets"
_LOW = torch.tensor(cmds.COMMAND_LOW, dtype=torch.float32)
_HIGH = torch.tensor(cmds.COMMAND_HIGH, dtype=torch.float32)
_HALF_RANGE = (_HIGH - _LOW) * 0.5


# the modules that decide a chunk's tokens; the decoder (`from_latent`, `decoder`) only reads them
TOKEN_MODULES = ("encoder.", "to_latent.", "rvq.")


def _hash_state(state: dict[str, torch.Tensor]) -> str:
    digest = hashlib.sha256()
    for k, v in sorted(state.items()):
        digest.update(k.encode())
        digest.update(v.detach().reshape(-1).numpy().tobytes())
    return digest.hexdigest()[:16]


class TokenizerError(RuntimeError):
    """A tokenizer file is missing, corrupt or of the wrong kind."""


def shipped_path(chunk_len: int) -> Path:
    return ASSETS / f"acd_chunk{chunk_len}.pt"


class ACDTokenizer:
    """A trained `ACDModel` frozen for use: eval mode, no gradients. Its decoder is precomputed
    once as a `FrozenDecoder` (`frozen_decoder`: at load, or on the first `decode`) and kept:
    after changing the model's weights, wrap it in a new tokenizer (`encode`, which may
    initialise untrained codebooks, and training mode drop it themselves)."""

    def __init__(self, model: ACDModel, device: str | torch.device = "cpu") -> None:
        self.model = model.to(device).eval()
        self.cfg = model.cfg
        self.device = torch.device(device)
        self._frozen: FrozenDecoder | None = None
        self.info: dict = {}  # the training run's record, set on load

    # ---- shape facts the planner needs
    @property
    def chunk_len(self) -> int:
        return self.cfg.chunk_len

    @property
    def tokens_per_chunk(self) -> int:
        return self.cfg.tokens_per_chunk

    @property
    def codebook_size(self) -> int:
        return self.cfg.codebook_size

    def codebooks(self) -> torch.Tensor:
        """[N_q, K, D] float32 on the CPU: each residual quantizer's codes. Their distances say
        which tokens stand for nearby chunks (a planner's training can spread its targets over
        them: `vla.actions`' `neighbour_targets`)."""
        return torch.stack([layer.codebook.detach().float().cpu() for layer in self.model.rvq.layers])

    def normalize(self, chunks: torch.Tensor) -> torch.Tensor:
        low, high = _LOW.to(chunks.device), _HIGH.to(chunks.device)
        return 2.0 * (chunks - low) / (high - low) - 1.0

    def denormalize(self, x: torch.Tensor) -> torch.Tensor:
        low, half_range = _LOW, _HALF_RANGE
        if x.device.type != "cpu":
            low, half_range = low.to(x.device), half_range.to(x.device)
        # low + (x + 1) * (high - low) / 2 in place on the clamped copy: the same rounding step by step
        return x.clamp(-1.0, 1.0).add_(1.0).mul_(half_range).add_(low)

    @torch.no_grad()
    def encode(self, chunks: torch.Tensor | np.ndarray) -> torch.Tensor:
        """[B, N, 12] physical commands -> LongTensor [B, C * N_q]."""
        x = torch.as_tensor(chunks, dtype=torch.float32, device=self.device)
        if x.ndim != 3 or x.shape[1:] != (self.chunk_len, cmds.COMMAND_DIM):
            raise ValueError(f"chunks must have shape [B, {self.chunk_len}, {cmds.COMMAND_DIM}], got {tuple(x.shape)}")
        z = self.model.encode_latent(self.normalize(x))
        _, indices, _ = self.model.rvq(z)  # initialises the codebooks of an untrained model
        self._frozen = None
        return self.model.indices_to_tokens(indices)

    @torch.no_grad()
    def decode(self, tokens: torch.Tensor | np.ndarray, checked: bool = False) -> torch.Tensor:
        """LongTensor [B, C * N_q] -> [B, N, 12] physical commands (discrete dims snapped).

        `checked`: the caller has already checked the tokens' shape and range (`vla.actions`
        does, per position): skip the same checks here, on the planner's every query."""
        t = torch.as_tensor(tokens, device=self.device)
        if not checked:
            if t.dtype not in (torch.int64, torch.int32, torch.int16, torch.uint8):
                raise ValueError(f"tokens must be integers, got {t.dtype}")
            if t.ndim != 2 or t.shape[1] != self.tokens_per_chunk:
                raise ValueError(f"tokens must have shape [B, {self.tokens_per_chunk}], got {tuple(t.shape)}")
            if bool(((t < 0) | (t >= self.codebook_size)).any()):
                raise ValueError(
                    f"token ids must be in [0, {self.codebook_size}); got range [{int(t.min())}, {int(t.max())}]"
                )
        frozen = self.frozen_decoder()
        if frozen is None:
            return cmds.snap_discrete_tensor(self.denormalize(self.model.decode_tokens(t.long())))
        return cmds.snap_discrete_tensor(frozen.decode(t.long()))

    def frozen_decoder(self) -> FrozenDecoder | None:
        """The decoder precomputed for inference (`ACDModel.frozen_decoder`, this tokenizer's
        denormalisation folded in: its `decode` gives physical units), built once and kept; None
        while the wrapped model is in training mode (its weights are changing: decode layer by
        layer). `load_tokenizer` builds it, so that a planner's first query does not."""
        if self.model.training:
            self._frozen = None
        elif self._frozen is None:
            self._frozen = self.model.frozen_decoder(_HALF_RANGE.to(self.device), (_LOW + _HALF_RANGE).to(self.device))
        return self._frozen

    def reconstruct(self, chunks: torch.Tensor | np.ndarray) -> torch.Tensor:
        return self.decode(self.encode(chunks))

    # ---- files
    def _stored_state(self, half: bool = True) -> dict[str, torch.Tensor]:
        """The weights as a file stores them (codebooks stay float32: they are compared by distance)."""
        return {
            k: (v.half() if half and v.is_floating_point() and "rvq" not in k else v).cpu().clone()
            for k, v in self.model.state_dict().items()
        }

    def fingerprint(self) -> str:
        """A short hash of the stored weights: a planner trained on other tokens can be told apart."""
        return _hash_state(self._stored_state())

    def token_fingerprint(self) -> str:
        """A short hash of the weights that decide which tokens a chunk gets (encoder, map to
        the latent steps, codebooks): equal for tokenizers whose decoders alone differ."""
        return _hash_state({k: v for k, v in self._stored_state().items() if k.startswith(TOKEN_MODULES)})

    def same_tokens_as(self) -> list[str]:
        """Fingerprints of the tokenizers whose tokens mean what this one's do: those its decoder
        was fine-tuned from (`acd.train` with `train.decoder_from`), so a planner trained on
        their tokens is valid with this one. Checked, not trusted: the recorded token
        fingerprint must be this tokenizer's own."""
        parent = self.info.get("decoder_finetuned_from")
        if not isinstance(parent, dict) or parent.get("token_fingerprint") != self.token_fingerprint():
            return []
        return [str(parent["fingerprint"]), *map(str, parent.get("same_tokens_as", []))]

    def lineage(self) -> dict:
        """What a decoder fine-tuned from this tokenizer records of it (`same_tokens_as`)."""
        return {
            "fingerprint": self.fingerprint(),
            "token_fingerprint": self.token_fingerprint(),
            "same_tokens_as": self.same_tokens_as(),
        }

    def save(self, path: str | Path, half: bool = True, info: dict | None = None) -> None:
        state = self._stored_state(half)
        blob = {"format": ACD_FORMAT, "config": asdict(self.cfg), "state_dict": state, "info": info or {}}
        path = Path(path)
        path.parent.mkdir(parents=True, exist_ok=True)
        tmp = path.with_suffix(path.suffix + ".tmp")
        torch.save(blob, tmp)
        tmp.replace(path)


def load_tokenizer(chunk_len_or_path: int | str | Path = 10, device: str = "cpu") -> ACDTokenizer:
    """Load a shipped tokenizer by chunk length, or any tokenizer file by path."""
    path = shipped_path(chunk_len_or_path) if isinstance(chunk_len_or_path, int) else Path(chunk_len_or_path)
    blob = load_checked(path, ACD_FORMAT, TokenizerError, "ACD tokenizer", "train it: python -m acd.train")
    try:
        cfg = from_dict(ACDConfig, blob["config"], where=str(path))
    except ConfigError as exc:
        raise TokenizerError(str(exc)) from exc
    model = ACDModel(cfg)
    try:
        model.load_state_dict({k: v.float() if v.is_floating_point() else v for k, v in blob["state_dict"].items()})
    except RuntimeError as exc:
        raise TokenizerError(f"{path}: weights do not match the ACD model: {exc}") from exc
    tok = ACDTokenizer(model, device)
    tok.info = blob.get("info", {})
    tok.frozen_decoder()  # at load (0.07 s at chunk 10 on 2 cores), not in the first query's latency
    return tok
