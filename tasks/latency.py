"""Latency models for the closed loop: none, measured wall-clock, or a token-count profile."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Any

import yaml

PROFILES_FILE = Path(__file__).resolve().parent.parent / "configs" / "latency.yaml"


@dataclass(frozen=True)
class LatencyProfile:
    name: str
    prefill_s: float
    per_token_s: float
    scale: float = 1.0

    def __call__(self, info: dict[str, Any]) -> float:
        return self.scale * (self.prefill_s + int(info.get("tokens", 0)) * self.per_token_s)

    def query_rate_hz(self, tokens: int) -> float:
        return 1.0 / self(dict(tokens=tokens))


def load_profiles(path: Path = PROFILES_FILE) -> dict[str, LatencyProfile]:
    if not path.exists():
        return {}
    data = yaml.safe_load(path.read_text()) or {}
    out = {}
    for name, p in (data.get("profiles") or {}).items():
        unknown = set(p) - {"prefill_s", "per_token_s"}
        if unknown or "prefill_s" not in p or "per_token_s" not in p:
            raise ValueError(f"{path}: profile {name!r} needs exactly prefill_s and per_token_s")
        out[name] = LatencyProfile(name, float(p["prefill_s"]), float(p["per_token_s"]))
    return out


def make_latency(spec: str, scale: float = 1.0):
    """'none' | 'measured' | a profile name from configs/latency.yaml."""
    if spec == "none":
        return lambda info: 0.0
    if spec == "measured":
        return lambda info: scale * float(info.get("wall_time_s", 0.0))
    profiles = load_profiles()
    if spec not in profiles:
        raise ValueError(f"unknown latency {spec!r}; choose none, measured or one of {sorted(profiles)}")
    p = profiles[spec]
    return LatencyProfile(p.name, p.prefill_s, p.per_token_s, scale)
