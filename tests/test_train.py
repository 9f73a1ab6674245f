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


def test_resume_checkpoint_round_trips_and_a_bad_one_is_a_clear_error(tmp_path):
    """The helper both planner and tokenizer training resume through: a missing, corrupt or
    mismatched (another config's) checkpoint is a clear error naming the file."""
    import pytest
    import torch

    from locomotion.io import CheckpointError, load_resume_checkpoint, save_resume_checkpoint

    model = torch.nn.Linear(4, 3)
    opt = torch.optim.AdamW(model.parameters(), lr=1e-3)
    model(torch.ones(2, 4)).sum().backward()
    opt.step()
    save_resume_checkpoint(tmp_path / "checkpoint.pt", model, opt, best=0.5, elapsed=12.0, step=7)
    fresh = torch.nn.Linear(4, 3)
    fresh_opt = torch.optim.AdamW(fresh.parameters(), lr=1e-3)
    blob = load_resume_checkpoint(tmp_path, fresh, fresh_opt)
    assert (blob["step"], blob["best"], blob["elapsed"]) == (7, 0.5, 12.0)
    assert torch.equal(fresh.weight, model.weight) and fresh_opt.state_dict()["state"][0]["step"] == 1
    with pytest.raises(FileNotFoundError, match="no checkpoint"):
        load_resume_checkpoint(tmp_path / "elsewhere", fresh, fresh_opt)
    wider = torch.nn.Linear(4, 5)
    with pytest.raises(CheckpointError, match="another config"):
        load_resume_checkpoint(tmp_path, wider, torch.optim.AdamW(wider.parameters()))
    (tmp_path / "checkpoint.pt").write_bytes(b"half a file")
    with pytest.raises(CheckpointError, match="corrupt"):
        load_resume_checkpoint(tmp_path, fresh, fresh_opt)


def test_the_shared_adamw_is_fused_on_a_cpu_steps_as_the_default_and_resumes_either_kind(tmp_path):
    """`locomotion.io.adamw` (the planner's and tokenizer's optimiser) uses the fused kernel
    on a CPU, updates as the default AdamW does up to rounding, and a `--resume` checkpoint
    written by the default optimiser continues in the fused one."""
    from locomotion.io import adamw, load_resume_checkpoint, save_resume_checkpoint

    torch.manual_seed(0)
    ref, fast = torch.nn.Linear(8, 5), torch.nn.Linear(8, 5)
    fast.load_state_dict(ref.state_dict())
    ref_opt = torch.optim.AdamW(ref.parameters(), lr=1e-2, weight_decay=0.05)
    fast_opt = adamw(fast.parameters(), lr=1e-2, weight_decay=0.05)
    assert fast_opt.defaults["fused"] and not ref_opt.defaults["fused"]
    x, start = torch.randn(16, 8), ref.weight.detach().clone()

    def step(model, opt):
        opt.zero_grad()
        model(x).square().mean().backward()
        opt.step()

    for _ in range(3):
        step(ref, ref_opt)
        step(fast, fast_opt)
    assert torch.allclose(ref.weight, fast.weight, atol=1e-6) and not torch.allclose(ref.weight, start, atol=1e-3)
    save_resume_checkpoint(tmp_path / "checkpoint.pt", ref, ref_opt, best=1.0, elapsed=1.0, step=3)
    resumed = torch.nn.Linear(8, 5)
    resumed_opt = adamw(resumed.parameters(), lr=1e-2, weight_decay=0.05)
    load_resume_checkpoint(tmp_path, resumed, resumed_opt)
    step(ref, ref_opt)
    step(resumed, resumed_opt)
    assert torch.allclose(ref.weight, resumed.weight, atol=1e-6)
