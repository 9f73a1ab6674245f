import pytest
import torch
from tensorboard.backend.event_processing.event_accumulator import EventAccumulator

from locomotion.config import load_config
from locomotion.policy import CheckpointError, load_walker
from locomotion.train import WalkerConfig, latest_checkpoint, train


def test_quick_training_logs_checkpoints_resumes_and_exports(tmp_path):
    cfg = load_config(WalkerConfig, "configs/walker_quick.yaml", [f"train.log_root={tmp_path}"])
    run = train(cfg)
    events = list(run.glob("events.out.tfevents.*"))
    assert events
    scalars = set()
    for ev in events:
        acc = EventAccumulator(str(ev))
        acc.Reload()
        scalars |= set(acc.Tags()["scalars"])
    assert "Loss/surrogate" in scalars or any(s.startswith("Loss/") for s in scalars)
    ckpt = latest_checkpoint(run)
    assert ckpt is not None and ckpt.name == "model_2.pt"
    policy = load_walker(run / "walker.pt")
    assert policy(torch.zeros(1, policy.obs_dim)).shape == (1, 12)
    # resume continues the iteration count
    cfg2 = load_config(
        WalkerConfig, "configs/walker_quick.yaml", [f"train.log_root={tmp_path}", "train.max_iterations=5"]
    )
    train(cfg2, resume=True)
    assert latest_checkpoint(run).name == "model_4.pt"


def test_bad_walker_files_are_clear_errors(tmp_path):
    with pytest.raises(CheckpointError, match="not found"):
        load_walker(tmp_path / "nope.pt")
    bad = tmp_path / "corrupt.pt"
    bad.write_bytes(b"not a torch file")
    with pytest.raises(CheckpointError, match="corrupt.pt"):
        load_walker(bad)
    foreign = tmp_path / "foreign.pt"
    torch.save({"weights": torch.zeros(3)}, foreign)
    with pytest.raises(CheckpointError, match="not a valid walker checkpoint"):
        load_walker(foreign)
