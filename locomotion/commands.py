"""The 12-d high-level command: the contract between planner and walker.

Order, names, units and ranges are defined here once. Ranges follow Walk These Ways
(Margolis and Agrawal, CoRL 2022), adapted to a Go1-class robot: body height is the
absolute trunk height (low enough to crawl under a bar), pitch reaches far enough to tip a
ball off the back. `theta1..3` are the WTW gait offsets (phase, offset, bound), each in
{0, 0.5}; `terminate` is the planner's stop signal and is ignored by the walker.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import cache

import numpy as np
import torch


@dataclass(frozen=True)
class CommandDim:
    name: str
    unit: str
    low: float
    high: float
    nominal: float
    discrete: tuple[float, ...] = ()
    doc: str = ""


COMMAND_DIMS: tuple[CommandDim, ...] = (
    CommandDim("vx", "m/s", -1.0, 1.0, 0.0, doc="forward velocity, body yaw frame"),
    CommandDim("vy", "m/s", -0.6, 0.6, 0.0, doc="lateral velocity, body yaw frame"),
    CommandDim("wz", "rad/s", -1.0, 1.0, 0.0, doc="yaw rate"),
    CommandDim("theta1", "cycle", 0.0, 0.5, 0.5, (0.0, 0.5), "gait phase offset (WTW 'phase')"),
    CommandDim("theta2", "cycle", 0.0, 0.5, 0.0, (0.0, 0.5), "gait offset (WTW 'offset')"),
    CommandDim("theta3", "cycle", 0.0, 0.5, 0.0, (0.0, 0.5), "gait bound (WTW 'bound')"),
    CommandDim("step_frequency", "Hz", 2.0, 4.0, 3.0, doc="gait clock frequency"),
    CommandDim("body_height", "m", 0.18, 0.34, 0.30, doc="absolute trunk height above ground"),
    CommandDim("pitch", "rad", -0.4, 0.4, 0.0, doc="trunk pitch, positive nose down"),
    CommandDim("stance_width", "m", 0.20, 0.35, 0.26, doc="lateral distance between feet"),
    CommandDim("foot_swing_height", "m", 0.04, 0.15, 0.08, doc="peak foot height in swing"),
    CommandDim("terminate", "flag", 0.0, 1.0, 0.0, (0.0, 1.0), "planner stop signal (ignored by walker)"),
)

COMMAND_NAMES: tuple[str, ...] = tuple(d.name for d in COMMAND_DIMS)
COMMAND_DIM = len(COMMAND_DIMS)
IDX = {name: i for i, name in enumerate(COMMAND_NAMES)}
COMMAND_LOW = np.array([d.low for d in COMMAND_DIMS])
COMMAND_HIGH = np.array([d.high for d in COMMAND_DIMS])
COMMAND_NOMINAL = np.array([d.nominal for d in COMMAND_DIMS])
DISCRETE_DIMS: tuple[int, ...] = tuple(i for i, d in enumerate(COMMAND_DIMS) if d.discrete)
GAIT_DIMS = (IDX["theta1"], IDX["theta2"], IDX["theta3"])
WALKER_DIMS = tuple(range(COMMAND_DIM - 1))  # everything but terminate

GAITS: dict[str, tuple[float, float, float]] = {
    "trot": (0.5, 0.0, 0.0),
    "pronk": (0.0, 0.0, 0.0),
    "bound": (0.0, 0.5, 0.0),
    "pace": (0.0, 0.0, 0.5),
}


class CommandClipper:
    """Clips commands into range (discrete dims snapped to their nearest value) and counts it."""

    def __init__(self) -> None:
        self.num_commands = 0
        self.num_clipped = 0
        self.clipped_per_dim = np.zeros(COMMAND_DIM, dtype=np.int64)

    def __call__(self, command: np.ndarray) -> np.ndarray:
        return self.clip(command)

    def clip(self, command: np.ndarray) -> np.ndarray:
        cmd = np.asarray(command, dtype=np.float64)
        if cmd.shape[-1] != COMMAND_DIM:
            raise ValueError(f"command must have last dimension {COMMAND_DIM}, got shape {cmd.shape}")
        if not np.all(np.isfinite(cmd)):
            raise ValueError("command contains NaN or inf")
        out = np.clip(cmd, COMMAND_LOW, COMMAND_HIGH)
        out = snap_discrete(out)
        changed = ~np.isclose(out, cmd, atol=1e-9)
        flat = changed.reshape(-1, COMMAND_DIM)
        self.num_commands += flat.shape[0]
        self.num_clipped += int(flat.any(axis=1).sum())
        self.clipped_per_dim += flat.sum(axis=0)
        return out


def snap_discrete(command: np.ndarray) -> np.ndarray:
    """Snap the discrete dims (gait offsets, terminate) to their nearest allowed value."""
    out = np.array(command, dtype=np.float64, copy=True)
    for i in DISCRETE_DIMS:
        values = np.array(COMMAND_DIMS[i].discrete)
        nearest = np.abs(out[..., i : i + 1] - values).argmin(axis=-1)
        out[..., i] = values[nearest]
    return out


@cache
def _snap_tables(device: torch.device, dtype: torch.dtype) -> tuple[torch.Tensor, ...]:
    """What `snap_discrete_tensor` looks up, on `device`, over all 12 dims: which are discrete
    [12]; the midpoints between each one's sorted allowed values [12, V - 1] (+inf where a dim
    has fewer values, and for the continuous ones); its allowed values [12, V] (NaN-padded)."""
    width = max(len(COMMAND_DIMS[i].discrete) for i in DISCRETE_DIMS)
    values = torch.full((COMMAND_DIM, width), float("nan"), dtype=torch.float64)
    mids = torch.full((COMMAND_DIM, width - 1), float("inf"), dtype=torch.float64)
    for i in DISCRETE_DIMS:
        allowed = torch.tensor(sorted(COMMAND_DIMS[i].discrete), dtype=torch.float64)
        values[i, : len(allowed)] = allowed
        mids[i, : len(allowed) - 1] = (allowed[1:] + allowed[:-1]) / 2
    discrete = torch.zeros(COMMAND_DIM, dtype=torch.bool)
    discrete[list(DISCRETE_DIMS)] = True
    return discrete.to(device), mids.to(device, dtype), values.to(device, dtype)


def snap_discrete_tensor(command: torch.Tensor) -> torch.Tensor:
    """`snap_discrete` of a float tensor [..., 12], in three tensor ops where every discrete dim
    has two allowed values (as all do) instead of a numpy round trip (the planners decode every
    answer with it): the same values, each discrete dim at its nearest allowed value, the lower
    one at a tie (as `argmin` picks)."""
    discrete, mids, values = _snap_tables(command.device, command.dtype)
    if mids.shape[1] == 1:
        snapped = torch.where(command > mids[:, 0], values[:, 1], values[:, 0])
    else:  # the index of the nearest value = the number of midpoints below
        nearest = (command[..., None] > mids).sum(-1, keepdim=True)
        snapped = values.expand(*command.shape, -1).gather(-1, nearest)[..., 0]
    return torch.where(discrete, snapped, command)


def make_command(gait: str = "trot", **values: float) -> np.ndarray:
    """Build a 12-d command from nominal values, a gait name and named overrides."""
    if gait not in GAITS:
        raise ValueError(f"unknown gait {gait!r}; choose from {sorted(GAITS)}")
    cmd = COMMAND_NOMINAL.copy()
    cmd[list(GAIT_DIMS)] = GAITS[gait]
    for name, value in values.items():
        if name not in IDX:
            raise ValueError(f"unknown command dimension {name!r}; choose from {COMMAND_NAMES}")
        cmd[IDX[name]] = value
    return cmd


def normalize(command: np.ndarray) -> np.ndarray:
    """Map physical units to [-1, 1] per dimension."""
    return 2.0 * (np.asarray(command) - COMMAND_LOW) / (COMMAND_HIGH - COMMAND_LOW) - 1.0


def denormalize(command: np.ndarray) -> np.ndarray:
    """Map [-1, 1] per dimension back to physical units."""
    return COMMAND_LOW + (np.asarray(command) + 1.0) * 0.5 * (COMMAND_HIGH - COMMAND_LOW)


def gait_name(command: np.ndarray) -> str:
    """Name of the gait encoded in a command's theta1..3 (after snapping)."""
    offsets = tuple(float(v) for v in snap_discrete(command)[list(GAIT_DIMS)])
    for name, g in GAITS.items():
        if np.allclose(offsets, g):
            return name
    return "other"
