import numpy as np
import pytest
import torch

from locomotion import commands as cmds


def test_layout_matches_the_paper():
    assert cmds.COMMAND_NAMES == (
        "vx",
        "vy",
        "wz",
        "theta1",
        "theta2",
        "theta3",
        "step_frequency",
        "body_height",
        "pitch",
        "stance_width",
        "foot_swing_height",
        "terminate",
    )
    assert cmds.COMMAND_DIM == 12


def test_clipping_clips_snaps_and_counts():
    clip = cmds.CommandClipper()
    cmd = cmds.make_command("trot", vx=3.0, pitch=-2.0)
    cmd[cmds.IDX["theta2"]] = 0.3  # not a valid gait offset
    out = clip(cmd)
    assert out[cmds.IDX["vx"]] == cmds.COMMAND_HIGH[cmds.IDX["vx"]]
    assert out[cmds.IDX["pitch"]] == cmds.COMMAND_LOW[cmds.IDX["pitch"]]
    assert out[cmds.IDX["theta2"]] == 0.5
    assert clip.num_clipped == 1 and clip.num_commands == 1
    assert clip.clipped_per_dim[cmds.IDX["vx"]] == 1
    clip(cmds.make_command("trot", vx=0.2))
    assert clip.num_clipped == 1 and clip.num_commands == 2


def test_bad_commands_are_errors():
    with pytest.raises(ValueError, match="last dimension"):
        cmds.CommandClipper()(np.zeros(11))
    with pytest.raises(ValueError, match="NaN"):
        cmds.CommandClipper()(np.full(12, np.nan))
    with pytest.raises(ValueError, match="unknown gait"):
        cmds.make_command("gallop")


def test_normalisation_round_trip():
    rng = np.random.default_rng(0)
    x = rng.uniform(cmds.COMMAND_LOW, cmds.COMMAND_HIGH, (100, 12))
    n = cmds.normalize(x)
    assert n.min() >= -1 and n.max() <= 1
    np.testing.assert_allclose(cmds.denormalize(n), x, atol=1e-12)


def test_gait_names():
    for g in cmds.GAITS:
        assert cmds.gait_name(cmds.make_command(g)) == g


def test_snap_discrete_tensor_is_snap_discrete_in_tensor_ops():
    """The planners' decode snaps with tensor ops: the same values as the numpy `snap_discrete`,
    at the midpoints between allowed values (the lower one wins, as argmin picks), out of range
    and for NaN, with the continuous dims untouched."""
    rng = np.random.default_rng(3)
    x = rng.uniform(-0.5, 1.5, (64, 10, cmds.COMMAND_DIM)).astype(np.float32)
    x[0, :, cmds.IDX["theta1"]] = 0.25  # the midpoint of (0, 0.5)
    x[1, :, cmds.IDX["terminate"]] = 0.5  # the midpoint of (0, 1)
    x[2, :, cmds.IDX["theta2"]] = np.nan
    got = cmds.snap_discrete_tensor(torch.as_tensor(x))
    assert got.dtype == torch.float32 and got.shape == x.shape
    np.testing.assert_array_equal(got.numpy(), cmds.snap_discrete(x).astype(np.float32))
    assert got[0, 0, cmds.IDX["theta1"]] == 0.0 and got[1, 0, cmds.IDX["terminate"]] == 0.0
    continuous = [i for i in range(cmds.COMMAND_DIM) if i not in cmds.DISCRETE_DIMS]
    np.testing.assert_array_equal(got.numpy()[..., continuous], x[..., continuous])


def test_snap_discrete_tensor_with_more_than_two_allowed_values(monkeypatch):
    """The general path of `snap_discrete_tensor` (a dim with three or more allowed values,
    which no shipped dim has): still the numpy `snap_discrete`, ties to the lower value."""
    dims = list(cmds.COMMAND_DIMS)
    i = cmds.IDX["theta2"]
    dims[i] = cmds.CommandDim("theta2", "cycle", 0.0, 0.5, 0.0, (0.0, 0.25, 0.5))
    monkeypatch.setattr(cmds, "COMMAND_DIMS", tuple(dims))
    cmds._snap_tables.cache_clear()
    try:
        x = np.random.default_rng(4).uniform(-0.5, 1.5, (32, cmds.COMMAND_DIM)).astype(np.float32)
        x[0, i], x[1, i] = 0.125, 0.375  # midpoints
        got = cmds.snap_discrete_tensor(torch.as_tensor(x)).numpy()
        np.testing.assert_array_equal(got, cmds.snap_discrete(x).astype(np.float32))
        assert set(np.unique(got[:, i])) <= {0.0, 0.25, 0.5} and got[0, i] == 0.0 and got[1, i] == 0.25
    finally:
        cmds._snap_tables.cache_clear()
