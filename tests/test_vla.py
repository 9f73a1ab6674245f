import json
import math
import os
import sys
from collections import defaultdict
from dataclasses import asdict, replace
from pathlib import Path
from types import SimpleNamespace

import numpy as np
import pytest
import torch

from acd import ACDConfig, ACDModel, ACDTokenizer
from locomotion import commands as cmds
from locomotion.config import load_config
from locomotion.policy import SHIPPED_WALKER
from tests.bounded import run_bounded
from tests.test_dataset import fake_episode
from vla.actions import ACDVocab, BinVocab
from vla.model import FEW_ROWS, FewRowLinear, InferenceKernels, VLAConfig, VLAModel
from vla.planner import Planner, PlannerError, load_planner, save_planner
from vla.text import ColourPriorEncoder, HashingEncoder

TINY = dict(hidden=32, layers=1, heads=2, mlp=64, text_encoder="hashing")


def tiny_acd_vocab(chunk_len=10, latent=2):
    torch.manual_seed(0)
    tok = ACDTokenizer(
        ACDModel(
            ACDConfig(chunk_len=chunk_len, latent_steps=latent, dim=16, hidden=16, codebook_size=32, kmeans_init=False)
        )
    )
    return ACDVocab(tok)


def vocabs():
    return {"quart": BinVocab(), "quart-online-10": tiny_acd_vocab(10, 2), "quart-online-5": tiny_acd_vocab(5, 1)}


def test_bin_round_trip():
    v = BinVocab()
    raw = cmds.snap_discrete(np.random.default_rng(0).uniform(cmds.COMMAND_LOW, cmds.COMMAND_HIGH, (50, 1, 12)))
    x = torch.tensor(raw, dtype=torch.float32)
    dec = v.decode(v.encode(x))
    width = torch.tensor((cmds.COMMAND_HIGH - cmds.COMMAND_LOW) / 256, dtype=torch.float32)
    assert (torch.abs(dec - x) <= width / 2 + 1e-5).all()


def test_acd_round_trip_inside_the_vocab():
    v = tiny_acd_vocab()
    x = torch.tensor(cmds.denormalize(np.zeros((3, 10, 12))), dtype=torch.float32)
    ids = v.encode(x)
    assert ids.shape == (3, 4)
    torch.testing.assert_close(v.decode(ids), v.tok.decode(ids - v._offset_ids))
    with pytest.raises(ValueError, match="allowed range"):
        v.decode(torch.tensor([[0, 0, 0, 0]]))  # position 1 must be in codebook 1's range


def test_neighbour_targets_spread_over_the_nearest_codes_of_the_same_codebook():
    v = tiny_acd_vocab()
    table = v.neighbour_targets(0.2, 3)
    assert table.shape == (v.vocab_size, v.vocab_size)
    torch.testing.assert_close(table.sum(1), torch.ones(v.vocab_size))
    books = v.tok.codebooks()
    for t in (0, 5, v.K + 7):  # codebook 0 twice, codebook 1 once
        q, k = divmod(t, v.K)
        row = table[t]
        assert row[t] == pytest.approx(0.8) and (row > 0).sum() == 4
        lo, hi = v.allowed_range(q)
        assert row[:lo].sum() == 0 and row[hi:].sum() == 0  # never another codebook's ids
        dist = (books[q] - books[q][k]).norm(dim=1)
        dist[k] = math.inf
        nearest = set((dist.topk(3, largest=False).indices + lo).tolist())
        assert set(row.nonzero().flatten().tolist()) == nearest | {t}
        # the nearer neighbour gets the larger share
        order = sorted(nearest, key=lambda i: float(dist[i - lo]))
        assert row[order[0]] >= row[order[1]] >= row[order[2]]
    bins = BinVocab().neighbour_targets(0.2, 2)
    assert bins[300].nonzero().flatten().tolist() == [299, 300, 301]  # the bins beside it, one dimension
    assert bins[256].nonzero().flatten().tolist() == [256, 257, 258]  # a dimension's first bin: two above
    with pytest.raises(ValueError, match="smoothing"):
        v.neighbour_targets(1.0)
    with pytest.raises(ValueError, match="neighbours"):
        v.neighbour_targets(0.1, v.K)


def test_code_smoothing_trains_on_the_soft_targets(tmp_path):
    import vla.train as vt

    make_fake_dataset(tmp_path / "ds")
    over = [f"train.data={tmp_path / 'ds'}", f"train.log_root={tmp_path}", "train.code_smoothing=0.3"]
    over += ["train.code_neighbours=2", "train.steps=3"]
    cfg = load_config(vt.VLARunConfig, "configs/vla_quick.yaml", over)
    run = vt.train(cfg)
    assert load_planner(run / "planner.pt").info["code_smoothing"] == 0.3
    # the loss is the cross-entropy against the table's rows; one-hot rows give the plain one
    model, vocab = vt.build(cfg.model)
    data = vt.PlannerData(cfg.train.data, vocab, vt.make_text_encoder(cfg.model.text_encoder))
    b = data.batch(np.arange(4), "cpu", augment=False)
    table = vocab.neighbour_targets(0.3, 2)
    soft, logits, _ = vt.batch_loss(model, b, cfg.train, cfg.model, "cpu", table)
    logp = torch.log_softmax(logits, -1)
    torch.testing.assert_close(soft, -(table[b["targets"]] * logp).sum(-1).mean())
    hard, _, _ = vt.batch_loss(model, b, cfg.train, cfg.model, "cpu", torch.eye(vocab.vocab_size))
    plain, _, _ = vt.batch_loss(model, b, cfg.train, cfg.model, "cpu")
    torch.testing.assert_close(hard, plain)
    for bad in ("train.code_smoothing=1.0", "train.code_neighbours=0"):
        with pytest.raises(ValueError, match="code_"):
            load_config(vt.VLARunConfig, "configs/vla_quick.yaml", [bad])


@pytest.mark.parametrize("variant", ["quart", "quart-online-10", "quart-online-5"])
def test_decoding_emits_only_valid_ids_and_physical_commands(variant):
    vocab = vocabs()[variant]
    torch.manual_seed(1)
    model = VLAModel(VLAConfig(variant=variant, **TINY), vocab.vocab_size, vocab.tokens_per_query)
    planner = Planner(model, vocab, text_encoder=HashingEncoder())
    rng = np.random.default_rng(0)
    for _ in range(5):
        img = rng.integers(0, 255, (64, 64, 3), dtype=np.uint8)
        commands, info = planner.act_raw(img, "go to the red ball", rng.normal(size=23))
        for p, t in enumerate(info["token_ids"]):
            lo, hi = vocab.allowed_range(p)
            assert lo <= t < hi
        assert commands.shape == (vocab.commands_per_query, 12)
        assert (commands >= cmds.COMMAND_LOW - 1e-5).all() and (commands <= cmds.COMMAND_HIGH + 1e-5).all()
        assert info["tokens"] == vocab.tokens_per_query and info["wall_time_s"] > 0


def test_model_overfits_a_tiny_dataset():
    torch.manual_seed(0)
    vocab = BinVocab()
    model = VLAModel(VLAConfig(variant="quart", **TINY), vocab.vocab_size, vocab.tokens_per_query)
    rng = np.random.default_rng(0)
    images = torch.tensor(rng.integers(0, 255, (8, 64, 64, 3)), dtype=torch.uint8)
    text = HashingEncoder().encode([f"go to thing {i}" for i in range(8)])
    proprio = torch.zeros(8, 23)
    chunks = torch.tensor(rng.uniform(cmds.COMMAND_LOW, cmds.COMMAND_HIGH, (8, 1, 12)), dtype=torch.float32)
    targets = vocab.encode(chunks)
    opt = torch.optim.AdamW(model.parameters(), lr=3e-3)
    for _ in range(200):
        loss = torch.nn.functional.cross_entropy(model(images, text, proprio, targets).flatten(0, 1), targets.flatten())
        opt.zero_grad()
        loss.backward()
        opt.step()
    allowed = [vocab.allowed_range(p) for p in range(12)]
    ids = model.generate(images, text, proprio, allowed)
    assert (ids == targets).float().mean() > 0.95


def test_a_prefix_computed_before_serves_teacher_forcing_and_decoding():
    """Validation encodes each frame once and hands the prefix to both passes: the same logits
    and answers as computing it inside, and the passes do read the prefix they are given."""
    from vla.planner import answer

    torch.manual_seed(0)
    vocab = tiny_acd_vocab(10, 2)
    cfg = VLAConfig(variant="quart-online-10", stop_head=True, **TINY)
    model = VLAModel(cfg, vocab.vocab_size, vocab.tokens_per_query, vocab.commands_per_query).eval()
    images = torch.randint(0, 255, (3, 64, 64, 3), dtype=torch.uint8)
    text, proprio = torch.randn(3, 384), torch.randn(3, 23)
    targets = torch.stack([torch.randint(*vocab.allowed_range(p), (3,)) for p in range(vocab.tokens_per_query)], 1)
    allowed = [vocab.allowed_range(p) for p in range(vocab.tokens_per_query)]
    with torch.no_grad():
        prefix = model.prefix(images, text, proprio)
        assert torch.equal(model(images, text, proprio, targets, prefix=prefix), model(images, text, proprio, targets))
        ids, commands = answer(model, vocab, images, text, proprio, allowed, prefix=prefix)
        ids_inside, commands_inside = answer(model, vocab, images, text, proprio, allowed)
        assert torch.equal(ids, ids_inside) and torch.equal(commands, commands_inside)
        other = model.prefix(images.flip(0), text.flip(0), proprio.flip(0))
        assert not torch.allclose(
            model(images, text, proprio, targets, prefix=other), model(images, text, proprio, targets)
        )


def test_image_channels_set_the_encoder_widths_and_survive_a_checkpoint(tmp_path):
    """model.image_channels: the three conv stages' widths, validated in configs and overrides,
    kept in the planner file (a file without the key, as the shipped ones, loads the default)."""
    from locomotion.config import ConfigError
    from vla.train import VLARunConfig

    vocab = BinVocab()
    cfg = VLAConfig(variant="quart", **TINY, image_channels=[8, 16, 24])
    assert cfg.image_channels == (8, 16, 24)
    model = VLAModel(cfg, vocab.vocab_size, vocab.tokens_per_query)
    assert [c.out_channels for c in model.image.convs] == [8, 16, 24] and model.image.out.in_channels == 24
    save_planner(tmp_path / "p.pt", model)
    loaded = load_planner(tmp_path / "p.pt")
    assert loaded.model.cfg.image_channels == (8, 16, 24)
    image, proprio = np.zeros((64, 64, 3), np.uint8), np.zeros(23, np.float32)
    assert loaded.act_raw(image, "go to the red ball", proprio)[0].shape == (1, 12)
    assert VLAConfig().image_channels == (32, 64, 128)
    assert load_planner("quart").model.cfg.image_channels == (32, 64, 128)  # the shipped files predate the key
    cfg = load_config(VLARunConfig, "configs/vla_quick.yaml", ["model.image_channels=[4,8,12]"])
    assert cfg.model.image_channels == (4, 8, 12)
    for bad in ("[4,8]", "[4,0,8]", "[4,8.5,12]", "16"):
        with pytest.raises(ConfigError, match="image_channels"):
            load_config(VLARunConfig, "configs/vla_quick.yaml", [f"model.image_channels={bad}"])


def test_wrong_variant_or_corrupt_checkpoint_is_clear_error(tmp_path):
    vocab = BinVocab()
    model = VLAModel(VLAConfig(variant="quart", **TINY), vocab.vocab_size, vocab.tokens_per_query)
    save_planner(tmp_path / "p.pt", model)
    loaded = load_planner(tmp_path / "p.pt")
    assert loaded.name == "quart"
    with pytest.raises(PlannerError, match="not 'quart-online-10'"):
        load_planner(tmp_path / "p.pt", expect_variant="quart-online-10")
    (tmp_path / "bad.pt").write_bytes(b"nope")
    with pytest.raises(PlannerError, match="bad.pt"):
        load_planner(tmp_path / "bad.pt")
    with pytest.raises(PlannerError, match="not found"):
        load_planner(tmp_path / "missing.pt")


def test_planner_trained_on_other_tokens_is_clear_error(tmp_path):
    """Same shapes, different token meaning (e.g. a retrained tokenizer): refuse to load."""

    class OtherVocab(BinVocab):
        def fingerprint(self) -> str:
            return "bins-128"

    vocab = BinVocab()
    model = VLAModel(VLAConfig(variant="quart", **TINY), vocab.vocab_size, vocab.tokens_per_query)
    save_planner(tmp_path / "same.pt", model, vocab=vocab)
    assert load_planner(tmp_path / "same.pt").name == "quart"
    with pytest.raises(PlannerError, match="no tokenizer file"):
        load_planner(tmp_path / "same.pt", tokenizer="acd/assets/acd_chunk10.pt")
    save_planner(tmp_path / "other.pt", model, vocab=OtherVocab())
    with pytest.raises(PlannerError, match="trained on action tokens 'bins-128'"):
        load_planner(tmp_path / "other.pt")
    tok = tiny_acd_vocab().tok
    assert tok.fingerprint() == ACDTokenizer(tok.model).fingerprint()
    with torch.no_grad():
        next(tok.model.parameters()).add_(1.0)
    assert tok.fingerprint() != tiny_acd_vocab().tok.fingerprint()


def test_a_decoder_finetune_keeps_the_planners_valid():
    """A tokenizer whose decoder alone was fine-tuned (`acd.train`, `train.decoder_from`) accepts
    planners trained on its parent's tokens; one whose token-deciding weights differ does not."""
    import copy

    parent = tiny_acd_vocab()
    trained_on = parent.fingerprint()

    def derived(change: str) -> ACDVocab:
        model = copy.deepcopy(parent.tok.model)
        with torch.no_grad():
            getattr(model, change)[1].weight.add_(0.1)
        tok = ACDTokenizer(model)
        tok.info = {"decoder_finetuned_from": parent.tok.lineage()}
        return ACDVocab(tok)

    child = derived("decoder")
    assert child.fingerprint() != trained_on and child.accepts(trained_on)
    assert not derived("encoder").accepts(trained_on)
    assert not BinVocab().accepts(trained_on)


def test_a_recorded_relative_tokenizer_path_is_found_from_another_directory(tmp_path, monkeypatch):
    """`train.tokenizer` given relative to where training ran: the planner also records the
    absolute path, so it loads from any working directory; where neither is there, a clear error."""
    vocab = tiny_acd_vocab()
    (tmp_path / "train_dir").mkdir()
    vocab.tok.save(tmp_path / "train_dir" / "tok.pt")
    model = VLAModel(VLAConfig(variant="quart-online-10", **TINY), vocab.vocab_size, vocab.tokens_per_query)
    info = {"tokenizer_file": "tok.pt", "tokenizer_file_resolved": str(tmp_path / "train_dir" / "tok.pt")}
    save_planner(tmp_path / "p.pt", model, info, vocab=vocab)
    monkeypatch.chdir(tmp_path / "train_dir")
    assert load_planner(tmp_path / "p.pt").tokenizer_file == Path("tok.pt")
    monkeypatch.chdir(tmp_path)
    loaded = load_planner(tmp_path / "p.pt")
    assert loaded.tokenizer_file == tmp_path / "train_dir" / "tok.pt"
    assert loaded.vocab.fingerprint() == vocab.fingerprint()
    (tmp_path / "train_dir" / "tok.pt").unlink()
    with pytest.raises(PlannerError, match="restore its tokenizer"):
        load_planner(tmp_path / "p.pt")


def test_a_planner_trained_on_a_tokenizer_file_loads_with_it(tmp_path):
    """`train.tokenizer`: a planner trained on a tokenizer that is not the shipped one records
    the file and loads with it (the shipped tokens are not its tokens); without the file it is a
    clear error, and the option is refused where it means nothing."""
    from locomotion.config import ConfigError
    from locomotion.io import CheckpointError
    from vla.train import VLARunConfig, train

    make_fake_dataset(tmp_path / "ds")
    tiny_acd_vocab().tok.save(tmp_path / "tok.pt")
    over = [
        f"train.data={tmp_path / 'ds'}",
        f"train.log_root={tmp_path}",
        "model.variant=quart-online-10",
        f"train.tokenizer={tmp_path / 'tok.pt'}",
    ]
    run = train(load_config(VLARunConfig, "configs/vla_quick.yaml", over))
    planner = load_planner(run / "planner.pt")
    assert planner.tokenizer_file == tmp_path / "tok.pt"
    assert planner.info["tokenizer_file_resolved"] == str((tmp_path / "tok.pt").resolve())
    described = planner.describe()
    assert described["tokenizer_file"] == str(tmp_path / "tok.pt")
    assert described["vocab_fingerprint"] == described["trained_vocab_fingerprint"] == planner.vocab.fingerprint()
    commands, info = planner.act_raw(np.zeros((64, 64, 3), np.uint8), "go to the red ball", np.zeros(23))
    assert commands.shape == (10, 12) and info["tokens"] == 4
    (tmp_path / "tok.pt").rename(tmp_path / "moved.pt")
    with pytest.raises(PlannerError, match="tok.pt"):
        load_planner(run / "planner.pt")
    assert load_planner(run / "planner.pt", tokenizer=tmp_path / "moved.pt").tokenizer_file == tmp_path / "moved.pt"
    with pytest.raises(PlannerError, match="trained on action tokens"):
        load_planner(run / "planner.pt", tokenizer=tmp_path / "other.pt")  # a file that is not there
    with pytest.raises(ConfigError, match="no tokenizer"):
        load_config(VLARunConfig, "configs/vla_quick.yaml", [f"train.tokenizer={tmp_path / 'moved.pt'}"])
    with pytest.raises(ConfigError, match="not a file"):
        load_config(VLARunConfig, "configs/vla_quick.yaml", [*over[:3], f"train.tokenizer={tmp_path / 'nope.pt'}"])
    # --resume on other tokens (another tokenizer file) is refused, not trained on
    other = tiny_acd_vocab().tok
    with torch.no_grad():
        next(other.model.encoder.parameters()).add_(1.0)
    other.save(tmp_path / "other_tokens.pt")
    resumed = [*over[:3], f"train.tokenizer={tmp_path / 'other_tokens.pt'}", "train.steps=9"]
    with pytest.raises(CheckpointError, match="trained on action tokens"):
        train(load_config(VLARunConfig, "configs/vla_quick.yaml", resumed), resume=True)
    tiny_acd_vocab(chunk_len=5, latent=1).tok.save(tmp_path / "tok5.pt")
    with pytest.raises(PlannerError, match="10-command chunks"):
        load_planner(run / "planner.pt", tokenizer=tmp_path / "tok5.pt")


def make_fake_dataset(root, n=4, turn=0.0):
    """`n` go_to episodes of 40 steps, 8 random frames; with `turn`, even seeds turn left, odd right."""
    for seed in range(n):
        path = fake_episode(root, "go_to", seed, steps=40)
        with np.load(path) as z:
            arrays = {k: z[k] for k in z.files if k != "meta"}
        arrays["images"] = np.random.default_rng(seed).integers(0, 255, (8, 64, 64, 3), dtype=np.uint8)
        wz = turn * (1 if seed % 2 == 0 else -1)
        arrays["commands"] = np.tile(cmds.make_command("trot", vx=0.1 * seed, wz=wz), (40, 1)).astype(np.float32)
        from tasks.dataset import read_meta, write_episode

        write_episode(path, arrays, read_meta(path))


def test_quick_training_and_resume(tmp_path):
    from vla.train import VLARunConfig, episode_split, train

    make_fake_dataset(tmp_path / "ds")
    make_fake_dataset(tmp_path / "dart", n=7)
    cfg = load_config(
        VLARunConfig,
        "configs/vla_quick.yaml",
        [f"train.data={tmp_path / 'ds'}", f"train.log_root={tmp_path}", f"train.extra_data=[{tmp_path / 'dart'}]"],
    )
    run = train(cfg)
    assert (run / "planner.pt").exists() and list(run.glob("events.out.tfevents.*"))
    # train.extra_data adds the training episodes of the second root (8 frames each)
    n_train = [len(episode_split(str(tmp_path / r), 0.15, 0)[0]) * 8 for r in ("ds", "dart")]
    assert n_train[1] > n_train[0] > 0
    assert load_planner(run / "planner.pt").info["train_samples"] == sum(n_train)
    cfg2 = load_config(
        VLARunConfig,
        "configs/vla_quick.yaml",
        [f"train.data={tmp_path / 'ds'}", f"train.log_root={tmp_path}", "train.steps=9"],
    )
    train(cfg2, resume=True)
    planner = load_planner(run / "planner.pt")
    assert planner.name == "quart"
    val = planner.info["val"]
    assert set(val) >= {"loss", "token_accuracy", "command_mae", "first_command_mae"}
    assert val["first_command_mae"] == pytest.approx(val["command_mae"])  # one command per quart query
    assert planner.info["seed"] == 0 and planner.info["val_fraction"] == 0.15  # what vla.bench holds out


def test_weight_average_is_what_is_validated_exported_and_resumed(tmp_path):
    from locomotion.config import ConfigError
    from vla.train import VLARunConfig, train

    make_fake_dataset(tmp_path / "ds")
    over = [f"train.data={tmp_path / 'ds'}", f"train.log_root={tmp_path}", "train.ema_decay=0.9", "train.eval_every=6"]
    run = train(load_config(VLARunConfig, "configs/vla_quick.yaml", [*over, "train.steps=6"]))
    blob = torch.load(run / "checkpoint.pt", weights_only=True)
    assert int(blob["ema"]["n_averaged"]) == 6  # one update per optimiser step
    averaged = {k[len("module.") :]: v for k, v in blob["ema"].items() if k.startswith("module.")}
    exported = torch.load(run / "planner.pt", weights_only=True)
    assert exported["info"]["ema_decay"] == 0.9
    key = "head.weight"
    assert not torch.equal(averaged[key], blob["model"][key])  # the average lags the raw weights
    assert exported["info"]["step"] == 6  # the one validation: the export is the average (float16)
    assert torch.allclose(exported["state_dict"][key].float(), averaged[key], atol=1e-3)
    train(load_config(VLARunConfig, "configs/vla_quick.yaml", [*over, "train.steps=9"]), resume=True)
    assert int(torch.load(run / "checkpoint.pt", weights_only=True)["ema"]["n_averaged"]) == 9
    with pytest.raises(ConfigError, match="ema_decay"):
        load_config(VLARunConfig, "configs/vla_quick.yaml", [*over, "train.ema_decay=1.0"])


def test_bf16_training_keeps_float32_weights_and_the_budget_counts_the_whole_run(tmp_path, capsys):
    from locomotion.config import ConfigError
    from vla.train import VLARunConfig, train

    make_fake_dataset(tmp_path / "ds")
    over = [f"train.data={tmp_path / 'ds'}", f"train.log_root={tmp_path}", "train.precision=bf16"]
    cfg = load_config(VLARunConfig, "configs/vla_quick.yaml", over)
    before = {k: v.clone() for k, v in build_quick_model(cfg).state_dict().items()}
    run = train(cfg)
    blob = torch.load(run / "checkpoint.pt", weights_only=True)
    assert blob["step"] == 6 and all(v.dtype == torch.float32 for v in blob["model"].values() if v.is_floating_point())
    assert all(torch.isfinite(v).all() for v in blob["model"].values())
    assert any(not torch.equal(blob["model"][k], before[k]) for k in before)  # it trained
    planner = load_planner(run / "planner.pt")
    assert planner.info["precision"] == "bf16" and np.isfinite(planner.info["val"]["command_mae"])
    with pytest.raises(ConfigError, match="precision"):
        load_config(VLARunConfig, "configs/vla_quick.yaml", [*over, "train.precision=fp8"])
    # max_minutes counts from the start (data loading, pre-training): a spent budget takes no step
    spent = [f"train.data={tmp_path / 'ds'}", f"train.log_root={tmp_path}", "train.experiment=spent"]
    run = train(load_config(VLARunConfig, "configs/vla_quick.yaml", [*spent, "train.max_minutes=1e-9"]))
    assert "time budget reached" in capsys.readouterr().out and not (run / "checkpoint.pt").exists()


def test_a_run_cut_by_its_budget_keeps_its_last_step_and_resumes(tmp_path, monkeypatch, capsys):
    """The budget's cut checkpoints the step it stopped at (not only the last validated one),
    says how to finish, and --resume finishes the recipe's steps."""
    import vla.train as vt

    make_fake_dataset(tmp_path / "ds")
    over = [f"train.data={tmp_path / 'ds'}", f"train.log_root={tmp_path}", "train.steps=8", "train.eval_every=3"]
    calls = []
    real = vt.out_of_time

    def spent_after_five_steps(*args):
        calls.append(1)
        return len(calls) > 5

    monkeypatch.setattr(vt, "out_of_time", spent_after_five_steps)
    validated = []
    real_evaluate = vt.evaluate

    def counted_evaluate(*args, **kwargs):
        validated.append(1)
        return real_evaluate(*args, **kwargs)

    monkeypatch.setattr(vt, "evaluate", counted_evaluate)
    run = vt.train(load_config(vt.VLARunConfig, "configs/vla_quick.yaml", over))
    assert torch.load(run / "checkpoint.pt", weights_only=True)["step"] == 5  # validated at 3, cut at 5
    assert len(validated) == 2  # step 3, and the cut step 5: its steps are scored, not lost
    out = capsys.readouterr().out
    assert "at step 5 of 8" in out and "--resume" in out
    assert load_planner(run / "planner.pt").info["steps"] == 8  # the recipe's, beside the exported step
    monkeypatch.setattr(vt, "out_of_time", real)
    vt.train(load_config(vt.VLARunConfig, "configs/vla_quick.yaml", over), resume=True)
    assert torch.load(run / "checkpoint.pt", weights_only=True)["step"] == 8


def test_the_budget_keeps_back_time_for_the_cut_steps_validation(tmp_path, monkeypatch):
    """With a clock at 1 s per training step and 10 s per validation, a 1-min budget stops the
    main loop 1.5 validations early, so the cut step's validation ends inside the budget."""
    import types

    import vla.train as vt

    make_fake_dataset(tmp_path / "ds")
    clock = [0.0]
    real_loss, real_evaluate = vt.batch_loss, vt.evaluate

    def counted_loss(*args, **kwargs):
        clock[0] += 1.0
        return real_loss(*args, **kwargs)

    def slow_evaluate(*args, **kwargs):
        clock[0] += 10.0
        return real_evaluate(*args, **kwargs)

    monkeypatch.setattr(vt, "batch_loss", counted_loss)
    monkeypatch.setattr(vt, "evaluate", slow_evaluate)
    monkeypatch.setattr(vt, "time", types.SimpleNamespace(time=lambda: clock[0]))
    over = [f"train.data={tmp_path / 'ds'}", f"train.log_root={tmp_path}", "train.steps=1000", "train.eval_every=10"]
    run = vt.train(load_config(vt.VLARunConfig, "configs/vla_quick.yaml", [*over, "train.max_minutes=1.0"]))
    # 10 steps + a 10-s validation = 20 s a block: step 20 at 40 s; the loop stops once past
    # 60 - 1.5 * 10 = 45 s (step 26 at 46 s), and that step's validation ends at 56 s
    assert torch.load(run / "checkpoint.pt", weights_only=True)["step"] == 26
    assert clock[0] == 56.0
    assert load_planner(run / "planner.pt").info["step"] in (10, 20, 26)


def test_compiled_training_step_is_the_eager_one_and_falls_back_where_compiling_fails(tmp_path, monkeypatch, capsys):
    """train.compile runs the main loop's passes through torch.compile: the first step's loss is
    the eager step's to float rounding; where compiling fails the run warns and goes on eagerly."""
    import vla.train as vt
    from vla.data import PlannerData
    from vla.planner import build
    from vla.text import make_text_encoder

    make_fake_dataset(tmp_path / "ds")
    over = [f"train.data={tmp_path / 'ds'}", f"train.log_root={tmp_path}"]
    cfg = load_config(vt.VLARunConfig, "configs/vla_quick.yaml", [*over, "train.compile=true"])
    model = build_quick_model(cfg)
    data = PlannerData(str(tmp_path / "ds"), build(cfg.model)[1], make_text_encoder(cfg.model.text_encoder))
    b = data.batch(np.arange(8), "cpu")
    eager = vt.compiled_loss(model, replace(cfg.train, compile=False), cfg.model, "cpu", None)(b)[0]
    fast = vt.compiled_loss(model, cfg.train, cfg.model, "cpu", None)(b)[0]
    assert torch.allclose(fast, eager, rtol=1e-4, atol=1e-5)

    def broken_compiler(net, **kwargs):
        def fails(*args, **kw):
            raise RuntimeError("InductorError: no working C++ compiler found")

        return fails

    monkeypatch.setattr(vt.torch, "compile", broken_compiler)
    run = vt.train(load_config(vt.VLARunConfig, "configs/vla_quick.yaml", [*over, "train.compile=true"]))
    assert "compiling failed (RuntimeError: InductorError" in capsys.readouterr().out
    assert torch.load(run / "checkpoint.pt", weights_only=True)["step"] == 6  # it trained eagerly
    assert load_planner(run / "planner.pt").info["compile"] is True


def test_fitted_schedule_takes_the_steps_the_budget_left_holds_at_the_pace_so_far():
    from vla.train import BUDGET_MARGIN, fitted_schedule_steps

    # 100 steps in 50 s of the loop, 80 s of 600 spent: (600 * 0.97 - 80) / 0.5 = 1004 more
    assert fitted_schedule_steps(100, 100, 50.0, 80.0, 600.0, 5000) == 100 + int((600 * (1 - BUDGET_MARGIN) - 80) / 0.5)
    assert fitted_schedule_steps(100, 100, 50.0, 80.0, 600.0, 700) == 700  # the recipe's steps fit: unchanged
    assert fitted_schedule_steps(100, 100, 50.0, 700.0, 600.0, 5000) == 100  # spent: never below the step
    assert fitted_schedule_steps(300, 100, 50.0, 80.0, 600.0, 5000) == 300 + 1004  # resumed: this process's pace
    assert fitted_schedule_steps(0, 0, 0.0, 0.0, 600.0, 5000) == 5000  # no pace yet


def test_a_schedule_fitted_to_the_budget_ends_its_cosine_before_the_budget(tmp_path, monkeypatch, capsys):
    """With a clock at 1 s per training step, a 1-min budget holds 58 of the recipe's 1000 steps:
    the run validates, exports and checkpoints step 58, its last learning rate near 0, and
    is not cut by the budget; --resume then has nothing left to do."""
    import types

    import vla.train as vt

    make_fake_dataset(tmp_path / "ds")
    taken = [0]
    real_loss = vt.batch_loss

    def counted_loss(*args, **kwargs):
        taken[0] += 1
        return real_loss(*args, **kwargs)

    monkeypatch.setattr(vt, "batch_loss", counted_loss)
    monkeypatch.setattr(vt, "time", types.SimpleNamespace(time=lambda: float(taken[0])))
    over = [f"train.data={tmp_path / 'ds'}", f"train.log_root={tmp_path}", "train.steps=1000", "train.eval_every=10"]
    over += ["train.max_minutes=1.0", "train.fit_to_budget=true"]
    run = vt.train(load_config(vt.VLARunConfig, "configs/vla_quick.yaml", over))
    out = capsys.readouterr().out
    assert "time budget reached" not in out and "over 58 of train.steps 1000" in out
    blob = torch.load(run / "checkpoint.pt", weights_only=True)
    assert blob["step"] == 58 and blob["schedule_steps"] == 58
    cfg = load_config(vt.VLARunConfig, "configs/vla_quick.yaml", over)
    assert vt.lr_at(57, cfg.train, 58) < 1e-3 * cfg.train.lr < vt.lr_at(57, cfg.train)
    info = load_planner(run / "planner.pt").info
    assert info["steps"] == 1000 and info["fit_to_budget"] is True and info["schedule_steps"] <= 1000
    vt.train(cfg, resume=True)
    assert "nothing to do" in capsys.readouterr().out
    assert torch.load(run / "checkpoint.pt", weights_only=True)["step"] == 58


def build_quick_model(cfg):
    from vla.planner import build

    torch.manual_seed(cfg.train.seed)
    return build(cfg.model)[0]


def test_ddp_two_cpu_processes(tmp_path):
    make_fake_dataset(tmp_path / "ds")
    env = {**os.environ, "OMP_NUM_THREADS": "1"}
    cmd = [
        sys.executable,
        "-m",
        "torch.distributed.run",
        "--standalone",
        "--nproc_per_node",
        "2",
        "-m",
        "vla.train",
        "--config",
        "configs/vla_quick.yaml",
        f"train.data={tmp_path / 'ds'}",
        f"train.log_root={tmp_path}",
        "train.steps=4",
        "train.eval_every=2",
        "train.fit_to_budget=true",  # rank 0's fitted schedule reaches every rank
    ]
    res = run_bounded(cmd, tmp_path / "logs", timeout=180, env=env)  # a run takes ~12 s
    assert res.returncode == 0, res.stderr[-3000:]
    assert (tmp_path / "vla_quick" / "planner.pt").exists()
    assert torch.load(tmp_path / "vla_quick" / "checkpoint.pt", weights_only=True)["schedule_steps"] == 4


def test_colour_prior_appends_the_named_colour():
    enc = ColourPriorEncoder(base=HashingEncoder())
    assert enc.colour_of("go to the orange egg") == enc.lexicon["orange"]
    assert enc.colour_of("put the ball in the light blue tray") == enc.lexicon["light blue"]  # two words first
    assert enc.colour_of("crawl under the bar") is None
    out = enc.encode(["go to the red ball", "crawl under the bar"])
    assert out.shape == (2, HashingEncoder.dim + 4) and enc.dim == out.shape[1]
    torch.testing.assert_close(out[:, :-4], HashingEncoder().encode(["go to the red ball", "crawl under the bar"]))
    red = torch.tensor(enc.lexicon["red"]) * 2 - 1
    torch.testing.assert_close(out[0, -4:], torch.cat([red, torch.ones(1)]))
    assert (out[1, -4:] == 0).all()
    assert enc.colour_of("go to the pink ball") != enc.colour_of("go to the purple ball")


def test_text_dim_must_match_the_text_encoder():
    VLAConfig(text_encoder="minilm+colour", text_dim=388)
    with pytest.raises(ValueError, match="does not match text_encoder"):
        VLAConfig(text_encoder="minilm+colour")
    with pytest.raises(ValueError, match="unknown text_encoder"):
        VLAConfig(text_encoder="clip")


def test_hidden_proprio_does_not_reach_the_planner():
    """proprio_command / proprio_velocity = False: those proprio dims cannot change the answer."""
    torch.manual_seed(0)
    vocab = BinVocab()
    model = VLAModel(VLAConfig(variant="quart", proprio_command=False, **TINY), vocab.vocab_size, 12).eval()
    images = torch.randint(0, 255, (2, 64, 64, 3), dtype=torch.uint8)
    text = torch.randn(2, 384)
    proprio = torch.randn(2, 23)
    other = proprio.clone()
    other[:, -cmds.COMMAND_DIM :] += 5.0
    with torch.no_grad():
        assert torch.equal(model.prefix(images, text, proprio), model.prefix(images, text, other))
        other[:, 0] += 5.0  # the rest of proprioception still counts
        assert not torch.equal(model.prefix(images, text, proprio), model.prefix(images, text, other))
    # proprio_velocity=False: base velocity and yaw rate (the first 4 dims) are hidden too
    model = VLAModel(
        VLAConfig(variant="quart", proprio_command=False, proprio_velocity=False, **TINY), vocab.vocab_size, 12
    ).eval()
    other = proprio.clone()
    other[:, :4] += 5.0
    other[:, -cmds.COMMAND_DIM :] -= 5.0
    with torch.no_grad():
        assert torch.equal(model.prefix(images, text, proprio), model.prefix(images, text, other))
        other[:, 6] += 1.0  # body height still counts
        assert not torch.equal(model.prefix(images, text, proprio), model.prefix(images, text, other))


def test_film_lets_the_instruction_condition_the_image_tokens():
    from vla.model import ImageEncoder

    torch.manual_seed(0)
    enc = ImageEncoder(hidden=32, side=4, film_dim=384)
    images = torch.randint(0, 255, (1, 64, 64, 3), dtype=torch.uint8)
    a, b = torch.randn(1, 384), torch.randn(1, 384)
    with torch.no_grad():
        plain = ImageEncoder(hidden=32, side=4)
        plain.load_state_dict({k: v for k, v in enc.state_dict().items() if not k.startswith("film")})
        assert torch.allclose(enc(images, a), plain(images))  # zero-initialised FiLM starts as the identity
        for lin in enc.film:
            torch.nn.init.normal_(lin.weight, std=0.05)
        assert not torch.allclose(enc(images, a), enc(images, b))
    with pytest.raises(ValueError, match="FiLM"):
        enc(images)


@pytest.mark.skipif(not SHIPPED_WALKER.is_file(), reason="no shipped walker")
def test_first_turn_agreement_scores_turn_direction():
    from vla.bench import first_turn_agreement

    class Constant:
        def __init__(self, wz):
            self.wz = wz

        def act_raw(self, image, instruction, proprio):
            assert image.shape == (64, 64, 3) and isinstance(instruction, str)
            return np.tile(cmds.make_command("trot", wz=self.wz), (10, 1)), {}

    left, right = first_turn_agreement(Constant(1.0), seeds=2), first_turn_agreement(Constant(-1.0), seeds=2)
    assert left["first_turn_episodes"] == right["first_turn_episodes"] > 0
    assert left["first_turn_agreement"] + right["first_turn_agreement"] == pytest.approx(1.0)
    for task, share in left["first_turn_agreement_per_task"].items():
        assert share + right["first_turn_agreement_per_task"][task] == pytest.approx(1.0)
        assert left["first_turn_left_share_per_task"][task] == 1.0
        assert right["first_turn_left_share_per_task"][task] == 0.0


@pytest.mark.parametrize("path", sorted(str(p) for p in Path("configs").glob("vla_*.yaml")))
def test_every_planner_preset_loads(path):
    from vla.train import VLARunConfig

    cfg = load_config(VLARunConfig, path)
    assert cfg.train.steps > 0


@pytest.mark.parametrize("variant", ["quart", "quart-online-1", "quart-online-5", "quart-online-10"])
def test_shipped_planner_matches_its_config(variant):
    """configs/vla_<variant>.yaml must describe the model that vla/assets/<variant>.pt holds."""
    from dataclasses import asdict

    from vla.planner import shipped_path
    from vla.train import VLARunConfig

    if not shipped_path(variant).exists():
        pytest.skip("no shipped planner")
    cfg = load_config(VLARunConfig, f"configs/vla_{variant}.yaml")
    planner = load_planner(variant)
    assert asdict(planner.model.cfg) == asdict(cfg.model)
    assert planner.info.get("target_shift_steps", 0) == cfg.train.target_shift_steps
    assert planner.info.get("random_shift_share", 0.0) == cfg.train.random_shift_share
    # the recipe's length and weight average too: a config edited without retraining is caught here
    assert planner.info.get("steps") == cfg.train.steps
    assert planner.info.get("ema_decay", 0.0) == cfg.train.ema_decay
    assert planner.info.get("code_smoothing", 0.0) == cfg.train.code_smoothing


def test_train_tasks_filter_is_checked_and_applied(tmp_path):
    from locomotion.config import ConfigError
    from vla.train import VLARunConfig, train

    make_fake_dataset(tmp_path / "ds")  # go_to episodes only
    base = [f"train.data={tmp_path / 'ds'}", f"train.log_root={tmp_path}"]
    with pytest.raises(ConfigError, match="unknown task"):
        load_config(VLARunConfig, "configs/vla_quick.yaml", [*base, "train.tasks=[go_too]"])
    with pytest.raises(ValueError, match="no samples"):
        train(load_config(VLARunConfig, "configs/vla_quick.yaml", [*base, "train.tasks=[crawl]"]))


def test_start_share_draws_episode_starts(tmp_path):
    from locomotion.config import ConfigError
    from vla.data import PlannerData
    from vla.train import VLARunConfig, sample_batch

    make_fake_dataset(tmp_path / "ds")
    data = PlannerData(str(tmp_path / "ds"), BinVocab(), HashingEncoder())
    starts = data.start_indices(0.1)  # 5 control steps: only each episode's first frame
    assert len(starts) == 4 and (data.ds.index[starts, 1] == 0).all()
    assert len(data.start_indices(1.0)) == len(data)  # 40-step episodes lie within their first second
    rng = np.random.default_rng(0)
    idx = sample_batch(rng, len(data), 64, starts, 0.5)
    assert len(idx) == 64 and np.isin(idx[:32], starts).all()
    assert np.isin(sample_batch(rng, len(data), 64, starts, 0.0), starts).mean() < 0.3  # 4 of 32 frames
    for bad in ("train.start_share=1.0", "train.start_seconds=0"):
        with pytest.raises(ConfigError, match=bad.split("=")[0].split(".")[1]):
            load_config(VLARunConfig, "configs/vla_quick.yaml", [bad])


def test_start_turn_agreement_scores_the_first_turn(tmp_path):
    from vla.data import PlannerData
    from vla.train import start_turn_agreement

    make_fake_dataset(tmp_path / "ds", n=6, turn=0.8)  # 3 episodes turn left, 3 right
    vocab = BinVocab()
    data = PlannerData(str(tmp_path / "ds"), vocab, HashingEncoder())
    allowed = [vocab.allowed_range(p) for p in range(vocab.tokens_per_query)]

    class AlwaysLeft:
        cfg = VLAConfig(variant="quart")

        def generate(self, images, text, proprio, allowed, timings=None, latency=None, frozen=None, prefix=None):
            left = torch.tensor(cmds.make_command("trot", wz=0.8), dtype=torch.float32)
            return vocab.encode(left.expand(images.shape[0], 1, -1))

    out = start_turn_agreement(AlwaysLeft(), data, vocab, "cpu", allowed)
    assert out == {"start_turn_agreement": 0.5, "start_turn_frames": 6.0}


def test_image_summary_token_and_turn_head():
    """image_summary adds one prefix token that sees the whole grid; the turn head reads it."""
    torch.manual_seed(0)
    vocab = tiny_acd_vocab(10, 2)
    cfg = VLAConfig(variant="quart-online-10", image_summary=True, film=True, **TINY)
    model = VLAModel(cfg, vocab.vocab_size, vocab.tokens_per_query).eval()
    images = torch.randint(0, 255, (3, 64, 64, 3), dtype=torch.uint8)
    text, proprio = torch.randn(3, 384), torch.randn(3, 23)
    with torch.no_grad():
        prefix = model.prefix(images, text, proprio)
        assert prefix.shape == (3, cfg.prefix_len, 32) and cfg.prefix_len == VLAConfig().prefix_len + 1
        flipped = model.prefix(images.flip(2), text, proprio)  # the mirrored scene
        assert not torch.allclose(model.turn_logits(prefix), model.turn_logits(flipped))
        targets = vocab.encode(torch.zeros(3, 10, cmds.COMMAND_DIM) + torch.tensor(cmds.COMMAND_NOMINAL))
        logits, heads = model(images, text, proprio, targets, aux=True)
        assert logits.shape == (3, vocab.tokens_per_query, vocab.vocab_size) and heads["turn"].shape == (3,)
        assert "stop" not in heads  # no stop head configured
        allowed = [vocab.allowed_range(p) for p in range(vocab.tokens_per_query)]
        assert model.generate(images, text, proprio, allowed).shape == (3, vocab.tokens_per_query)
    with pytest.raises(ValueError, match="image_summary"):
        VLAModel(VLAConfig(**TINY), 10, 2).turn_logits(prefix)


def test_summary_only_prefix_feeds_the_backbone_four_tokens():
    """backbone_grid: false drops the image grid from the prefix; the summary still sees it."""
    torch.manual_seed(0)
    vocab = tiny_acd_vocab(10, 2)
    cfg = VLAConfig(variant="quart-online-10", image_summary=True, film=True, backbone_grid=False, **TINY)
    assert cfg.prefix_len == 3
    model = VLAModel(cfg, vocab.vocab_size, vocab.tokens_per_query).eval()
    images = torch.randint(0, 255, (3, 64, 64, 3), dtype=torch.uint8)
    text, proprio = torch.randn(3, 384), torch.randn(3, 23)
    allowed = [vocab.allowed_range(p) for p in range(vocab.tokens_per_query)]
    with torch.no_grad():
        prefix = model.prefix(images, text, proprio)
        assert prefix.shape == (3, 3, 32)
        # the one image token still changes with the scene (the mirrored image)
        assert not torch.allclose(prefix[:, -1], model.prefix(images.flip(2), text, proprio)[:, -1])
        ids = model.generate(images, text, proprio, allowed)
    for p, (lo, hi) in enumerate(allowed):
        assert ((ids[:, p] >= lo) & (ids[:, p] < hi)).all()
    with pytest.raises(ValueError, match="backbone_grid"):
        VLAConfig(backbone_grid=False)


def test_turn_loss_counts_only_turning_frames():
    from locomotion.config import ConfigError
    from vla.train import VLARunConfig, turn_loss

    chunks = torch.zeros(3, 10, cmds.COMMAND_DIM)
    chunks[0, :, cmds.IDX["wz"]] = 0.8  # left
    chunks[1, :, cmds.IDX["wz"]] = -0.8  # right
    chunks[2, :, cmds.IDX["wz"]] = 0.1  # straight on: ignored
    right_answer = torch.tensor([20.0, -20.0, 20.0])
    assert turn_loss(right_answer, chunks, 0.3).item() < 1e-6
    assert turn_loss(-right_answer, chunks, 0.3).item() > 10
    assert turn_loss(torch.tensor([20.0, -20.0, -20.0]), chunks, 0.3).item() < 1e-6  # frame 2 does not count
    keep = torch.tensor([True, False, True])  # frame 1's instruction was swapped: it names nothing to turn to
    assert turn_loss(torch.tensor([20.0, 20.0, 20.0]), chunks, 0.3, keep).item() < 1e-6
    with pytest.raises(ConfigError, match="image_summary"):
        load_config(VLARunConfig, "configs/vla_quick.yaml", ["train.turn_weight=1.0"])
    load_config(VLARunConfig, "configs/vla_quick.yaml", ["train.turn_weight=1.0", "model.image_summary=true"])
    with pytest.raises(ConfigError, match="turn_pretrain_steps"):
        load_config(VLARunConfig, "configs/vla_quick.yaml", ["train.turn_pretrain_steps=-1"])


def test_turn_pretraining_fits_start_frames_and_touches_only_the_image_path(tmp_path):
    from vla.data import PlannerData
    from vla.train import VLATrainCfg, pretrain_turn

    make_fake_dataset(tmp_path / "ds", n=6, turn=0.8)  # 3 episodes turn left, 3 right
    torch.manual_seed(0)
    vocab = BinVocab()
    data = PlannerData(str(tmp_path / "ds"), vocab, HashingEncoder())
    model = VLAModel(VLAConfig(variant="quart", image_summary=True, **TINY), vocab.vocab_size, 12)
    before = {k: v.clone() for k, v in model.state_dict().items()}
    starts = data.start_indices(0.1)
    tc = VLATrainCfg(turn_pretrain_steps=60, batch_size=16, augment=False, log_root=str(tmp_path))
    pretrain_turn(model, data, starts, tc, "cpu")
    changed = {k.split(".")[0] for k, v in model.state_dict().items() if not torch.equal(v, before[k])}
    assert changed == {"image", "summary", "turn_head"}
    b = data.batch(starts, "cpu")
    with torch.no_grad():
        logits = model.turn_logits(model.prefix(b["images"], b["text"], b["proprio"]))
    wz = b["chunks"][:, :, cmds.IDX["wz"]].mean(1)
    assert torch.equal(logits > 0, wz > 0)


@pytest.mark.skipif(not SHIPPED_WALKER.is_file(), reason="no shipped walker")
def test_first_frame_probe_script_runs(capsys, load_script):
    probe = load_script("first_frame_probe")
    out = probe.main(["--scenes", "4", "--steps", "3", "--workers", "1", "--film", "--json"])
    assert 0.0 <= out["val_turn_accuracy"] <= 1.0 and out["train_frames"] > 0
    assert set(out["val_turn_accuracy_per_task"]) <= set(probe.GROUNDED_TASKS)
    args = ["--scenes", "3", "--steps", "2", "--workers", "1", "--film", "--json", "--text-encoder", "minilm+colour"]
    args += ["--colour-synonyms", "0.5", "--colour-match"]
    out = probe.main([*args, "--test-split", "unseen_visual", "--test-scenes", "3"])
    assert out["colour_match"] and out["test_split"] == "unseen_visual" and out["test_frames"] > 0
    assert 0.0 <= out["test_turn_accuracy"] <= 1.0


def test_answer_parts_times_each_part_without_changing_the_answers(capsys, load_script, tmp_path):
    """scripts/answer_parts.py wraps a planner's image encoder, backbone and decode: the answers
    stay the same, the first backbone call per answer is the prefill and the others the decode
    steps (11 for quart's 12 tokens, 2 for quart-online-10's 3), and the parts sum to the answer.
    Its twins have the widths and the tokenizer asked for."""
    parts = load_script("answer_parts")
    rng = np.random.default_rng(3)
    image = rng.integers(0, 255, (64, 64, 3), dtype=np.uint8)
    proprio = rng.normal(size=23).astype(np.float32)
    for variant, steps in (("quart", 11), ("quart-online-10", 2)):
        plain, timed = load_planner(variant), load_planner(variant)
        current, out = parts.instrument(timed), defaultdict(list)
        for _ in range(2):
            expected, _ = plain.act_raw(image, "go to the red ball", proprio)
            got, info = timed.act_raw(image, "go to the red ball", proprio)
            np.testing.assert_array_equal(got, expected)
            parts.record_answer(current, info["wall_time_s"], out)
        assert out["backbone_steps"] == [steps, steps] and len(out["backbone_step"]) == 2 * steps
        assert all(v == [] for v in current.values())  # cleared for the next answer
        named = sum(out[k][0] for k in ("image_encoder", "backbone_prefill", "action_decode"))
        assert 0 < named + sum(out["backbone_step"][:steps]) <= out["total"][0]
    parts.main(["--variants", "quart,quart-online-10", "--blocks", "1", "--no-tune-kernels", "--json"])
    result = json.loads(capsys.readouterr().out)
    assert result["quart"]["backbone_steps"] == 11 and result["quart-online-10"]["backbone_steps"] == 2
    assert result["speedup_vs_quart_of_medians"] > 1
    assert all(result["quart-online-10"][f"{k}_us"] > 0 for k in parts.PARTS if k != "rest")
    twin = parts.twin(load_planner("quart-online-10"), (8, 16, 32))
    assert [c.out_channels for c in twin.model.image.convs] == [8, 16, 32]
    assert twin.act_raw(image, "go to the red ball", proprio)[0].shape == (10, 12)
    args = ["--variants", "quart,quart-online-10", "--blocks", "1", "--no-tune-kernels", "--json"]
    parts.main([*args, "--image-channels", "8,16,32"])
    result = json.loads(capsys.readouterr().out)
    assert result["quart-online-10 image 8,16,32"]["backbone_steps"] == 2
    assert result["speedup_vs_quart_of_medians image 8,16,32"] > 1 and "speedup_vs_quart_of_medians" in result
    with pytest.raises(SystemExit):
        parts.main([*args, "--image-channels", "8,16"])
    # a tokenizer of 4 tokens per chunk of 10 (2 x 2, the one shipped until the fiftieth session): 3 decode
    # steps per answer; quart takes no tokenizer
    torch.manual_seed(0)
    four = ACDConfig(
        chunk_len=10, latent_steps=2, num_quantizers=2, dim=16, hidden=16, codebook_size=32, kmeans_init=False
    )
    ACDTokenizer(ACDModel(four)).save(tmp_path / "tok4.pt")
    commands, info = parts.twin(load_planner("quart-online-10"), tokenizer=tmp_path / "tok4.pt").act_raw(
        image, "go to the red ball", proprio
    )
    assert commands.shape == (10, 12) and info["tokens"] == 4
    parts.main([*args, "--tokenizer", str(tmp_path / "tok4.pt")])
    result = json.loads(capsys.readouterr().out)
    assert result["quart-online-10 tokenizer tok4"]["backbone_steps"] == 3 and "quart tokenizer tok4" not in result
    assert result["speedup_vs_quart_of_medians tokenizer tok4"] > 1
    tiny_acd_vocab(5, 1).tok.save(tmp_path / "tok5.pt")
    with pytest.raises(SystemExit):  # no quart-online-5 among the planners
        parts.main([*args, "--tokenizer", str(tmp_path / "tok5.pt")])


def test_fp16_products_script_answers_as_fp32_and_times_each_mode(capsys, load_script):
    """scripts/fp16_products.py: its fp32 mode is the planner as shipped; the fp16-weight modes
    compute with the same weights (a layer whose weights are not fp16 values is refused) and give
    the same token ids on its check queries; every mode is timed for both planners."""
    script = load_script("fp16_products")
    plain, swapped = load_planner("quart-online-10"), load_planner("quart-online-10")
    swaps = script.fp16_products(swapped)
    assert len(swaps) == 4 * 7  # 4 layers of q, k, v, o, gate, up, down
    rng = np.random.default_rng(4)
    image, proprio = rng.integers(0, 255, (64, 64, 3), dtype=np.uint8), rng.normal(size=23).astype(np.float32)
    expected, _ = plain.act_raw(image, "go to the red ball", proprio)
    np.testing.assert_array_equal(swapped.act_raw(image, "go to the red ball", proprio)[0], expected)
    layer = FewRowLinear(8, 4)
    with torch.no_grad():
        layer.weight.fill_(0.1)  # not an fp16 value
    with pytest.raises(ValueError, match="not fp16 values"):
        script._Fp16Products(layer)

    script.main(["--blocks", "1", "--warmup", "0", "--check-queries", "4", "--no-tune-kernels", "--json"])
    out = json.loads(capsys.readouterr().out)
    for variant in ("quart", "quart-online-10"):
        for mode in ("fp16_prefill", "fp16"):
            assert out["same_answers"][variant][mode]["same_token_ids"] == 4
        assert set(out["answer_ms"][variant]) == {"fp32", "fp16_prefill", "fp16"}
    assert all(v > 1 for v in out["speedup_vs_quart"].values())


def test_bench_ab_alternates_the_trees_and_summarises_each(load_script, tmp_path):
    """scripts/bench_ab.py runs the two trees A-B, B-A, ... and summarises each tree's runs and
    the pairs' differences; an unknown base revision is a clear error before any bench runs."""
    ab = load_script("bench_ab")
    assert ab.run_order(3) == [(0, "base"), (0, "other"), (1, "other"), (1, "base"), (2, "base"), (2, "other")]

    def run(speedup, quart_ms):
        timing = {"latency_ms": quart_ms, "prefill_ms": 6.0, "per_token_ms": 3.0}
        return {
            "quart": timing,
            "quart-online-10": {**timing, "latency_ms": 10 * quart_ms / speedup, "speedup_vs_quart": speedup},
        }

    s = ab.summarize([run(24.0, 40.0), run(25.5, 44.0), run(25.0, 42.0)])
    assert s["speedups"] == [24.0, 25.0, 25.5] and s["speedup_median"] == 25.0 and s["runs_at_target"] == 2
    assert s["quart_latency_ms"] == 42.0 and s["runs"] == 3
    pairs = ab.paired(
        [run(24.0, 40.0), run(25.5, 44.0), run(25.0, 42.0)], [run(24.5, 40.0), run(25.0, 43.0), run(26.0, 42.0)]
    )
    assert pairs["pairs"] == 3 and pairs["pairs_other_higher"] == 2
    assert pairs["speedup_difference_median"] == 0.5 and pairs["speedup_difference_mean"] == pytest.approx(1 / 3)
    assert pairs["quart_latency_ms_difference_median"] == 0.0 and pairs["quart_prefill_ms_difference_median"] == 0.0
    with pytest.raises(ValueError, match="as many"):
        ab.paired([run(24.0, 40.0)], [])
    with pytest.raises(SystemExit, match="not a commit"):
        ab.base_tree("no-such-revision-xyz", Path("/nonexistent"))
    kept = tmp_path / "base_0.json"  # a run already on disk is read back, not repeated (resume)
    kept.write_text(json.dumps(run(24.5, 41.0)))
    assert ab.bench_once(Path("/nonexistent"), kept, 10, [])["quart-online-10"]["speedup_vs_quart"] == 24.5


def test_bench_ab_interleaved_blocks_pair_the_trees_block_by_block(load_script):
    """`--interleave`: a worker answers blocks of queries in its tree; the summaries take the
    speed-up of the median answers (as vla.bench does), per tree and block by block."""
    ab = load_script("bench_ab")

    def block(quart_ms, qo_ms):
        return {"quart": [quart_ms / 1e3] * 3, "quart-online-10": [qo_ms / 1e3, qo_ms / 1e3, 1.0]}

    assert ab.block_speedup(block(40.0, 16.0)) == pytest.approx(25.0)
    s = ab.summarize_blocks([block(40.0, 16.0), block(48.0, 20.0), block(44.0, 16.0)])
    assert s["blocks"] == 3 and s["speedup_block_median"] == pytest.approx(25.0)
    assert s["quart_latency_ms"] == pytest.approx(44.0) and s["quart-online-10_latency_ms"] == pytest.approx(20.0)
    pairs = ab.paired_blocks([block(40.0, 16.0), block(48.0, 20.0)], [block(40.0, 15.0), block(46.0, 20.0)])
    assert pairs["blocks"] == 2 and pairs["blocks_other_higher"] == 1
    assert pairs["quart-online-10_latency_ms_difference_median"] == pytest.approx(-0.5)
    with pytest.raises(ValueError, match="as many"):
        ab.paired_blocks([block(40.0, 16.0)], [])
    worker = ab.Worker(ab.ROOT, threads=1, tune=False)  # this checkout's code, in its own process
    try:
        times = worker.block("quart-online-10", 2)
    finally:
        worker.close()
    assert len(times) == 2 and all(t > 0 for t in times) and worker.kernels == {"quart": None, "quart-online-10": None}


def test_target_shift_labels_a_frame_with_later_commands(tmp_path):
    from locomotion.config import ConfigError
    from vla.data import PlannerData
    from vla.train import VLARunConfig

    fake_episode(tmp_path / "ds", "go_to", 0, steps=40)  # command row i = arange(12) + i; frames every 5 steps
    plain = PlannerData(str(tmp_path / "ds"), BinVocab(), HashingEncoder())
    shifted = PlannerData(str(tmp_path / "ds"), BinVocab(), HashingEncoder(), target_shift=10)
    steps = plain.ds.index[:, 2]
    assert torch.equal(plain.chunks[:, 0, 0], torch.tensor(steps, dtype=torch.float32))
    # each frame's label starts 10 steps later, held at the episode's last command past its end
    assert torch.equal(shifted.chunks[:, 0, 0], torch.tensor(np.minimum(steps + 10, 39), dtype=torch.float32))
    assert torch.equal(shifted.proprio, plain.proprio) and torch.equal(
        shifted.images(np.arange(3)), plain.images(np.arange(3))
    )
    with pytest.raises(ValueError, match="target_shift"):
        PlannerData(str(tmp_path / "ds"), BinVocab(), HashingEncoder(), target_shift=-1)
    with pytest.raises(ConfigError, match="target_shift_steps"):
        load_config(VLARunConfig, "configs/vla_quick.yaml", ["train.target_shift_steps=-2"])


def test_bench_scores_a_shifted_planner_against_its_own_labels(tmp_path):
    from tasks.dataset import read_meta, write_episode
    from vla.bench import validation_scores

    for seed in range(8):  # vx ramps over each episode, so a shifted label differs from the frame's own
        path = fake_episode(tmp_path, "go_to", seed, steps=40)
        ramp = np.linspace(-1, 1, 40) * (0.3 + 0.1 * seed)  # and each episode's ramp is its own
        arrays = {
            "commands": np.stack([cmds.make_command("trot", vx=v) for v in ramp]).astype(np.float32),
            "proprio": np.zeros((40, 23), np.float32),
            "position": np.zeros((40, 3), np.float32),
            "yaw": np.zeros(40, np.float32),
            "images": np.random.default_rng(seed).integers(0, 255, (8, 64, 64, 3), dtype=np.uint8),
            "image_steps": np.arange(0, 40, 5, dtype=np.int32),
        }
        write_episode(path, arrays, read_meta(path))
    torch.manual_seed(0)
    vocab = BinVocab()
    planner = Planner(
        VLAModel(VLAConfig(variant="quart", **TINY), vocab.vocab_size, 12), vocab, text_encoder=HashingEncoder()
    )
    planner.info = {}
    plain = validation_scores(planner, str(tmp_path), 64)
    assert plain["target_shift_steps"] == 0 and plain["val_command_mae"] == plain["val_command_mae_unshifted"]
    # the split by dimension and by task adds up to the whole (one batch, one task here)
    assert list(plain["val_command_mae_per_dim"]) == list(cmds.COMMAND_NAMES)
    assert np.mean(list(plain["val_command_mae_per_dim"].values())) == pytest.approx(plain["val_command_mae"], abs=1e-4)
    assert plain["val_command_mae_per_task"] == {"go_to": pytest.approx(plain["val_command_mae"], abs=1e-4)}
    planner.info = {"target_shift_steps": 10}
    shifted = validation_scores(planner, str(tmp_path), 64)
    assert shifted["target_shift_steps"] == 10
    assert shifted["val_command_mae_unshifted"] == plain["val_command_mae"]
    assert abs(shifted["val_command_mae"] - plain["val_command_mae"]) > 1e-4
    # a run trained with another seed held out other episodes: those are the ones scored
    from vla.train import episode_split

    assert episode_split(str(tmp_path), 0.15, 0)[1] != episode_split(str(tmp_path), 0.15, 3)[1]
    planner.info = {"seed": 3, "val_fraction": 0.15}
    assert validation_scores(planner, str(tmp_path), 64)["val_command_mae"] != plain["val_command_mae"]
    # 0 (the bench's default) scores every held-out frame: here fewer than 64, so the same figure as 64,
    # and not that of a 5-frame sample
    planner.info = {}
    every = validation_scores(planner, str(tmp_path))["val_command_mae"]
    assert every == plain["val_command_mae"] != validation_scores(planner, str(tmp_path), 5)["val_command_mae"]


def test_instruction_swap_draws_another_tasks_text_only_when_augmenting(tmp_path):
    from locomotion.config import ConfigError
    from vla.data import PlannerData
    from vla.train import VLARunConfig

    for seed in range(3):
        fake_episode(tmp_path / "ds", "go_to", seed)
        fake_episode(tmp_path / "ds", "crawl", 10 + seed)
    data = PlannerData(str(tmp_path / "ds"), BinVocab(), HashingEncoder())
    idx = np.arange(len(data))
    true_task = data.text_task[data.text_index[torch.as_tensor(idx)]]
    b = data.batch(idx, torch.device("cpu"), augment=True, gen=torch.Generator().manual_seed(0), swap_share=0.5)
    swapped = b["swapped"]
    assert 0.3 < swapped.float().mean() < 0.7
    # a swapped frame carries a text of the other task; the others (and the labels) are untouched
    text_task = torch.tensor([int(data.text_task[(data.text_table == t).all(1)][0]) for t in b["text"]])
    assert (text_task[swapped] != true_task[swapped]).all() and (text_task[~swapped] == true_task[~swapped]).all()
    assert torch.equal(b["targets"], data.targets)
    again = data.batch(idx, torch.device("cpu"), augment=True, gen=torch.Generator().manual_seed(0), swap_share=0.5)
    assert torch.equal(again["text"], b["text"])  # seeded
    plain = data.batch(idx, torch.device("cpu"), augment=False, swap_share=0.5)
    assert not plain["swapped"].any()  # validation batches never swap
    # restricted to crawl: go_to frames keep their own text, crawl frames are still swapped
    gen = torch.Generator().manual_seed(0)
    only = data.batch(idx, torch.device("cpu"), augment=True, gen=gen, swap_share=0.5, swap_tasks=["crawl"])
    crawl = true_task == data.task_names.index("crawl")
    assert not only["swapped"][~crawl].any() and 0.3 < only["swapped"][crawl].float().mean() < 0.7
    with pytest.raises(ConfigError, match="instruction_swap"):
        load_config(VLARunConfig, "configs/vla_quick.yaml", ["train.instruction_swap=1.0"])
    with pytest.raises(ConfigError, match="instruction_swap_tasks"):
        load_config(VLARunConfig, "configs/vla_quick.yaml", ["train.instruction_swap_tasks=[crawl,jump]"])


def test_hue_turn_recolours_only_the_named_tasks_and_keeps_greys(tmp_path):
    from locomotion.config import ConfigError
    from vla.data import PlannerData, rotate_hue
    from vla.train import VLARunConfig

    red, grey = [217, 25, 25], [128, 128, 128]
    px = torch.tensor([[[red, grey]]], dtype=torch.uint8).repeat(3, 1, 1, 1)
    turned = rotate_hue(px, torch.tensor([0.0, 2 * np.pi / 3, -2 * np.pi / 3]))
    assert torch.equal(turned[0], px[0]) and (turned[:, 0, 1] == 128).all()  # no turn; greys stay
    assert turned[1, 0, 0].tolist() == [25, 217, 25] and turned[2, 0, 0].tolist() == [25, 25, 217]  # red -> green, blue
    for seed in range(3):
        fake_episode(tmp_path / "ds", "go_to", seed)
        fake_episode(tmp_path / "ds", "crawl", 10 + seed)
    data = PlannerData(str(tmp_path / "ds"), BinVocab(), HashingEncoder())
    for ep in data.ds.episodes:  # the fake frames are grey, which a hue turn leaves alone: colour them
        ep.images = np.ascontiguousarray(np.broadcast_to(np.array(red, np.uint8), ep.images.shape))
    idx = np.arange(len(data))
    crawl = data.of_tasks(data.text_index, ["crawl"])
    assert 0 < crawl.sum() < len(idx)
    kw = dict(augment=True, hue_share=1.0, hue_tasks=["crawl"])
    a = data.batch(idx, torch.device("cpu"), gen=torch.Generator().manual_seed(0), **kw)
    b = data.batch(idx, torch.device("cpu"), gen=torch.Generator().manual_seed(0), augment=True)  # same jitter
    changed = (a["images"] != b["images"]).flatten(1).any(1)
    assert changed[crawl].all() and not changed[~crawl].any()  # only crawl's frames are recoloured
    assert torch.equal(a["targets"], b["targets"]) and torch.equal(a["text"], b["text"])  # labels, texts kept
    with pytest.raises(ConfigError, match="hue_tasks"):
        load_config(VLARunConfig, "configs/vla_quick.yaml", ["train.hue_share=0.5"])
    with pytest.raises(ConfigError, match="unknown task"):
        load_config(VLARunConfig, "configs/vla_quick.yaml", ["train.hue_share=0.5", "train.hue_tasks=[jump]"])


def test_latency_reading_planner_is_told_its_delay_and_trains_on_random_shifts(tmp_path):
    from locomotion.config import ConfigError
    from vla.data import PlannerData
    from vla.train import VLARunConfig

    fake_episode(tmp_path / "ds", "go_to", 0, steps=40)  # command row i = arange(12) + i; frames every 5 steps
    data = PlannerData(str(tmp_path / "ds"), BinVocab(), HashingEncoder(), target_shift=4)
    idx = np.arange(len(data))
    steps = torch.tensor(data.ds.index[:, 2])
    gen = torch.Generator().manual_seed(0)
    b = data.batch(idx, torch.device("cpu"), augment=True, gen=gen, shift_share=1.0, shift_max=20)
    # every frame drew its own shift; its label is the command that many steps on (held past the end)
    assert len(set(b["latency"].tolist())) > 2 and int(b["latency"].max()) <= 20
    assert torch.equal(b["chunks"][:, 0, 0], torch.minimum(steps + b["latency"], torch.tensor(39)).float())
    assert torch.equal(b["targets"], data.vocab.encode(b["chunks"]))
    plain = data.batch(idx, torch.device("cpu"), augment=True, gen=gen)  # no random shift: the fixed one
    assert (plain["latency"] == 4).all() and torch.equal(plain["targets"], data.targets)

    torch.manual_seed(0)
    vocab = BinVocab()
    cfg = VLAConfig(variant="quart", latency_input_steps=20, **TINY)
    model = VLAModel(cfg, vocab.vocab_size, vocab.tokens_per_query).eval()
    torch.nn.init.normal_(model.latency_embed.weight)  # as if trained: the delay changes the prefix
    images = torch.randint(0, 255, (2, 64, 64, 3), dtype=torch.uint8)
    text, proprio = torch.randn(2, 384), torch.randn(2, 23)
    with torch.no_grad():
        now, later = (model.prefix(images, text, proprio, torch.tensor([k, k])) for k in (0, 10))
        assert not torch.allclose(now[:, 1], later[:, 1]) and torch.equal(now[:, 0], later[:, 0])
        far = model.prefix(images, text, proprio, torch.tensor([99, 99]))  # clamped to the largest delay
        assert torch.equal(far, model.prefix(images, text, proprio, torch.tensor([20, 20])))
        with pytest.raises(ValueError, match="pass latency"):
            model.prefix(images, text, proprio)
    planner = Planner(model, vocab, text_encoder=HashingEncoder())
    planner.info = {"target_shift_steps": 10}
    img = np.zeros((64, 64, 3), np.uint8)
    assert planner.act_raw(img, "go", np.zeros(23))[1]["latency_steps_told"] == 10  # untold: as trained
    planner.expect_latency(0.2 * 0.5)
    assert planner.act_raw(img, "go", np.zeros(23))[1]["latency_steps_told"] == 5  # 0.1 s = 5 control steps
    planner.expect_latency(0.125)  # the answer's first command runs at the 7th step (0.14 s), as tasks.loop does
    assert planner.act_raw(img, "go", np.zeros(23))[1]["latency_steps_told"] == 7
    with pytest.raises(ConfigError, match="latency_input_steps"):
        load_config(VLARunConfig, "configs/vla_quick.yaml", ["train.random_shift_share=0.5"])
    with pytest.raises(ConfigError, match="latency_input_steps"):
        load_config(
            VLARunConfig, "configs/vla_quick.yaml", ["model.latency_input_steps=5", "train.target_shift_steps=10"]
        )


def test_colour_synonyms_rename_the_colour_and_keep_labels(tmp_path):
    from locomotion.config import ConfigError
    from vla.data import PlannerData
    from vla.train import VLARunConfig

    for seed, colour in enumerate(("red", "green", "blue")):
        fake_episode(tmp_path / "ds", "go_to", seed, instruction=f"go to the {colour} ball")
    enc = ColourPriorEncoder(base=HashingEncoder())
    data = PlannerData(str(tmp_path / "ds"), BinVocab(), enc, colour_variants=4)
    idx = np.arange(len(data))
    own = data.text_table[data.text_index[torch.as_tensor(idx)]]
    gen = torch.Generator().manual_seed(0)
    b = data.batch(idx, torch.device("cpu"), augment=True, gen=gen, synonym_share=0.5)
    renamed = ~(b["text"] == own).all(1)
    assert 0.3 < renamed.float().mean() < 0.7 and not b["swapped"].any()
    # a renamed frame names a colour of nearly the same RGB (the appended features), never a held-out one
    assert (b["text"][renamed, -3:] - own[renamed, -3:]).abs().max() < 0.4 and (b["text"][renamed, -1] == 1).all()
    assert torch.equal(b["targets"], data.targets)
    assert enc.variants("go to the red ball", 50, exclude=("orange",))
    assert all("orang" not in v for v in enc.variants("go to the red ball", 50, exclude=("orang",)))
    plain = PlannerData(str(tmp_path / "ds"), BinVocab(), enc)
    with pytest.raises(ValueError, match="colour_variants"):
        plain.batch(idx, torch.device("cpu"), augment=True, synonym_share=0.5)
    with pytest.raises(ConfigError, match="minilm\\+colour"):
        load_config(VLARunConfig, "configs/vla_quick.yaml", ["train.colour_synonyms=0.5"])


def test_stop_labels_and_flags():
    """The stop label is the first flagged step (N where none is); a step is flagged where the
    episode has ended by then with probability > 1/2."""
    from vla.model import stop_classes, stop_flags

    chunks = torch.zeros(3, 5, cmds.COMMAND_DIM)
    chunks[0, 2:, cmds.IDX["terminate"]] = 1.0
    chunks[1, 4:, cmds.IDX["terminate"]] = 1.0
    assert stop_classes(chunks).tolist() == [2, 4, 5]
    logits = torch.log(torch.tensor([[0.1, 0.2, 0.3, 0.2, 0.1, 0.1], [0.0, 0.0, 0.0, 0.0, 0.0, 1.0]]) + 1e-9)
    assert stop_flags(logits).tolist() == [[False, False, True, True, True], [False] * 5]
    # the flags of a one-hot distribution reproduce its chunk
    one_hot = torch.nn.functional.one_hot(stop_classes(chunks), 6).float() * 50
    assert torch.equal(stop_flags(one_hot), chunks[..., -1] > 0.5)


def test_stop_head_decides_the_decoded_terminate_flag(tmp_path):
    """With model.stop_head the planner's terminate flags come from the head (tokens unchanged,
    no extra tokens), for an ACD chunk and for quart's single step; it trains and validates."""
    from locomotion.config import ConfigError
    from vla.planner import answer
    from vla.train import VLARunConfig, train

    torch.manual_seed(0)
    images = torch.randint(0, 255, (2, 64, 64, 3), dtype=torch.uint8)
    text, proprio = torch.randn(2, 384), torch.randn(2, 23)
    for vocab, variant in ((tiny_acd_vocab(10, 2), "quart-online-10"), (BinVocab(), "quart")):
        cfg = VLAConfig(variant=variant, stop_head=True, **TINY)
        model = VLAModel(cfg, vocab.vocab_size, vocab.tokens_per_query, vocab.commands_per_query).eval()
        n = vocab.commands_per_query
        allowed = [vocab.allowed_range(p) for p in range(vocab.tokens_per_query)]
        plain = model.generate(images, text, proprio, allowed)
        for end, expected in ((0, [1.0] * n), (n, [0.0] * n)):  # the head sure the episode ends now / not
            with torch.no_grad():
                model.stop_head.weight.zero_()
                model.stop_head.bias.copy_(torch.nn.functional.one_hot(torch.tensor(end), n + 1) * 20.0)
            ids, commands = answer(model, vocab, images, text, proprio, allowed)
            assert torch.equal(ids, plain) and commands.shape == (2, n, cmds.COMMAND_DIM)
            assert commands[..., cmds.IDX["terminate"]].tolist() == [expected] * 2
            # every other dimension is the tokens' decoding
            assert torch.equal(commands[..., :-1], vocab.decode(ids)[..., :-1])
    with pytest.raises(ValueError, match="stop_head"):
        VLAModel(VLAConfig(**TINY), 10, 2).generate(images, text, proprio, [(0, 5)], return_stop=True)
    make_fake_dataset(tmp_path / "ds")
    over = [f"train.data={tmp_path / 'ds'}", f"train.log_root={tmp_path}", "train.steps=4", "model.stop_head=true"]
    run = train(load_config(VLARunConfig, "configs/vla_quick.yaml", over))
    planner = load_planner(run / "planner.pt")
    assert planner.model.cfg.stop_head and "terminate" in planner.info["val"]["command_mae_per_dim"]
    commands, info = planner.act_raw(np.zeros((64, 64, 3), np.uint8), "go to the red ball", np.zeros(23))
    assert commands[:, cmds.IDX["terminate"]].tolist() in ([0.0], [1.0]) and info["tokens"] == 12
    with pytest.raises(ConfigError, match="stop_weight"):
        load_config(VLARunConfig, "configs/vla_quick.yaml", [*over, "train.stop_weight=0"])


def test_colour_match_map_finds_the_named_colour_in_any_light():
    """The map lights up where the image shows the named colour (a shaded side too), not on
    other colours or the grey floor, and is zero where no colour is named; the image encoder
    takes it as a 4th channel and the config asks for the colour prior."""
    from tasks.vocab import COLORS
    from vla.model import ImageEncoder, colour_match_map

    image = torch.full((2, 64, 64, 3), 110, dtype=torch.uint8)  # grey floor
    pink, purple = (torch.tensor(COLORS[c][:3]) * 255 for c in ("pink", "purple"))
    image[:, 10:20, 10:20] = pink.to(torch.uint8)
    image[:, 10:20, 20:30] = (0.5 * pink).to(torch.uint8)  # the same colour in shade
    image[:, 40:50, 40:50] = purple.to(torch.uint8)
    lexicon_pink = torch.tensor([1.0, 0.506, 0.753])  # the xkcd survey's "pink", not the rendered one
    m = colour_match_map(image, lexicon_pink.expand(2, 3), torch.tensor([1.0, 0.0]))
    assert m[0, 10:20, 10:30].min() > 0.7  # lit and shaded pink
    assert m[0, 40:50, 40:50].max() < 0.05 and m[0, 30:40].max() < 0.05  # purple, floor
    assert m[1].abs().max() == 0  # no colour named
    enc = ImageEncoder(32, 4, colour_match=True)
    assert enc.convs[0].in_channels == 4
    text = torch.cat([torch.zeros(2, 384), 2 * lexicon_pink.expand(2, 3) - 1, torch.ones(2, 1)], dim=1)
    assert enc(image, text).shape == (2, 16, 32)
    with pytest.raises(ValueError, match="instruction embedding"):
        enc(image)
    with pytest.raises(ValueError, match="minilm\\+colour"):
        VLAConfig(colour_match=True)
    VLAConfig(colour_match=True, text_encoder="minilm+colour", text_dim=388)


def test_previous_frame_rides_along_as_three_more_channels(tmp_path):
    from tasks.dataset import read_meta, write_episode
    from vla.data import PlannerData, augment_images, rotate_hue

    path = fake_episode(tmp_path / "ds", "go_to", 0, steps=40)  # frames every 5 steps
    with np.load(path) as z:
        arrays = {k: z[k] for k in z.files if k != "meta"}
    arrays["images"] = np.stack([np.full((8, 8, 3), 10 * k, np.uint8) for k in range(8)])  # frame k shows 10k
    write_episode(path, arrays, read_meta(path))
    data = PlannerData(str(tmp_path / "ds"), BinVocab(), HashingEncoder(), previous_frame_steps=10)
    img = data.images(np.arange(8)).numpy()
    assert img.shape == (8, 8, 8, 6)
    np.testing.assert_array_equal(img[:, 0, 0, 0], 10 * np.arange(8))
    # two frames (10 steps) earlier; the first two frames have none, so they repeat themselves
    np.testing.assert_array_equal(img[:, 0, 0, 3], [0, 10, 0, 10, 20, 30, 40, 50])
    with pytest.raises(ValueError, match="multiple of the dataset's --image-every"):
        PlannerData(str(tmp_path / "ds"), BinVocab(), HashingEncoder(), previous_frame_steps=7)
    # augmentation shifts and jitters both frames alike; the hue turn turns each frame's RGB
    gen = torch.Generator().manual_seed(0)
    both = torch.from_numpy(np.concatenate([img[:, :, :, :3], img[:, :, :, :3]], axis=-1))
    out = augment_images(both, gen, shift=2)
    assert torch.equal(out[..., :3], out[..., 3:])
    angles = torch.linspace(-3, 3, 8)
    assert torch.equal(rotate_hue(both, angles)[..., 3:], rotate_hue(both[..., :3].contiguous(), angles))


def test_motion_encoder_reads_the_difference_of_the_two_frames():
    cfg = VLAConfig(variant="quart", hidden=32, layers=1, heads=2, mlp=64, previous_frame_steps=5)
    with pytest.raises(ValueError, match="previous_frame_steps"):
        VLAConfig(previous_frame_steps=-1)
    torch.manual_seed(0)
    planner = Planner(build_model(cfg), BinVocab(), text_encoder=HashingEncoder())
    rng = np.random.default_rng(0)
    now, earlier = (rng.integers(0, 255, (64, 64, 3), dtype=np.uint8) for _ in range(2))
    proprio = np.zeros(23, np.float32)
    still, _ = planner.act_raw(now, "go", proprio)  # no earlier frame yet: the current one stands in
    same, _ = planner.act_raw(now, "go", proprio, previous_image=now)
    np.testing.assert_array_equal(still, same)
    with torch.no_grad():
        enc = planner.model.image
        x = torch.from_numpy(np.concatenate([now, now], -1))[None]
        y = torch.from_numpy(np.concatenate([now, earlier], -1))[None]
        assert not torch.allclose(enc(x, torch.zeros(1, 384)), enc(y, torch.zeros(1, 384)))
        with pytest.raises(ValueError, match="reads 6 channels"):
            enc(torch.from_numpy(now)[None], torch.zeros(1, 384))
    with pytest.raises(ValueError, match="previous_image must be 64x64x3"):
        planner.act_raw(now, "go", proprio, previous_image=now[:32])


def build_model(cfg):
    vocab = BinVocab()
    return VLAModel(cfg, vocab.vocab_size, vocab.tokens_per_query, vocab.commands_per_query)


FUSED = dict(image_summary=True, backbone_grid=False, fused_prefix=True)
ROW_LATENCY = dict(FUSED, latency_input_steps=20, latency_every_row=True)


@pytest.mark.parametrize("shape", [{}, FUSED, ROW_LATENCY], ids=["separate", "fused", "fused-row-latency"])
@pytest.mark.parametrize("variant", ["quart", "quart-online-10"])
def test_cached_greedy_decoding_agrees_with_teacher_forcing(variant, shape):
    """The KV-cached, constrained answer is, position by position, the best allowed id of the
    full model's logits given the answer so far (and only allowed rows of the head are used);
    with the prefix as separate tokens, as one token on the BOS row, and with the latency on
    every answer row alike."""
    vocab = vocabs()[variant]
    torch.manual_seed(3)
    model = VLAModel(VLAConfig(variant=variant, **TINY, **shape), vocab.vocab_size, vocab.tokens_per_query).eval()
    rng = np.random.default_rng(3)
    images = torch.tensor(rng.integers(0, 255, (4, 64, 64, 3)), dtype=torch.uint8)
    text = HashingEncoder().encode([f"go to thing {i}" for i in range(4)])
    proprio = torch.tensor(rng.normal(size=(4, 23)), dtype=torch.float32)
    allowed = [vocab.allowed_range(p) for p in range(vocab.tokens_per_query)]
    latency = None
    if shape.get("latency_input_steps"):
        torch.nn.init.normal_(model.latency_embed.weight)  # trained-like: not the zero start
        latency = torch.tensor([0, 5, 10, 30])
    with torch.no_grad():
        ids = model.generate(images, text, proprio, allowed, latency=latency)
        logits = model(images, text, proprio, ids, latency=latency)
    for p, (lo, hi) in enumerate(allowed):
        assert torch.equal(ids[:, p], logits[:, p, lo:hi].argmax(-1) + lo)


@pytest.mark.parametrize("bias", [True, False])
def test_few_row_linear_equals_linear_and_keeps_training_on_its_path(bias):
    """The backbone's linears compute few-row inference calls as W @ x^T: the same values as
    nn.Linear up to float rounding, a contiguous result (attention's fast kernel needs it),
    the state-dict keys of nn.Linear, and nn.Linear's own path with grad on (training)."""
    torch.manual_seed(5)
    plain = torch.nn.Linear(48, 40, bias=bias)
    few = FewRowLinear(48, 40, bias=bias)
    few.load_state_dict(plain.state_dict())
    for shape in [(1, 48), (2, 48), (1, 4, 48), (3, 5, 48), (1, FEW_ROWS, 48), (2, FEW_ROWS, 48)]:
        x = torch.randn(shape)
        with torch.no_grad():
            got = few(x)
        assert got.shape == (*shape[:-1], 40) and got.is_contiguous()
        torch.testing.assert_close(got, plain(x).detach(), rtol=1e-5, atol=1e-5)
    seen = []
    orig_mm = torch.mm
    try:
        torch.mm = lambda *a: seen.append(1) or orig_mm(*a)
        with torch.no_grad():
            few(torch.randn(1, 4, 48))
        assert seen, "a 4-row inference call takes the W @ x^T path"
        seen.clear()
        x = torch.randn(1, 4, 48, requires_grad=True)
        few(x).sum().backward()
        assert not seen and x.grad is not None, "with grad on nn.Linear's path runs"
    finally:
        torch.mm = orig_mm
    model = build_model(VLAConfig(variant="quart", **TINY))
    kinds = {type(m) for m in model.backbone.modules() if isinstance(m, torch.nn.Linear)}
    assert kinds == {FewRowLinear}


def test_inference_kernels_give_the_same_answers_and_tuning_keeps_the_quickest(monkeypatch):
    """Each `InferenceKernels` choice answers the same (token ids equal, commands to float
    rounding) and runs what it names: the 4-row prefill through torch.mm only with
    few_rows_transposed, the image convolutions with oneDNN off only without onednn_convs (and
    the global flag restored after). `tune_kernels` keeps the choice whose answers are quickest."""
    cfg = VLAConfig(
        **{**TINY, "text_encoder": "minilm+colour", "text_dim": 388},
        film=True,
        colour_match=True,
        image_summary=True,
        backbone_grid=False,
    )
    torch.manual_seed(6)
    model = build_model(cfg)
    planner = Planner(model, BinVocab(), text_encoder=ColourPriorEncoder(base=HashingEncoder()))
    assert model.kernels == InferenceKernels()  # the defaults until chosen
    rng = np.random.default_rng(6)
    queries = [(rng.integers(0, 256, (64, 64, 3), dtype=np.uint8), rng.normal(size=23)) for _ in range(4)]
    choices = [InferenceKernels(rows, convs) for rows in (True, False) for convs in (True, False)]
    orig_mm, orig_conv = torch.mm, torch.nn.functional.conv2d
    answers = {}
    for kernels in choices:
        model.use_kernels(kernels)
        assert model.kernels == kernels
        products, onednn_during_convs = [], []
        monkeypatch.setattr(torch, "mm", lambda *a, seen=products: seen.append(a[0].shape) or orig_mm(*a))
        monkeypatch.setattr(
            torch.nn.functional,
            "conv2d",
            lambda *a, seen=onednn_during_convs: seen.append(torch.backends.mkldnn.enabled) or orig_conv(*a),
        )
        answers[kernels] = [planner.act_raw(image, "go to the red ball", prop) for image, prop in queries]
        monkeypatch.undo()
        assert bool(products) == kernels.few_rows_transposed
        assert set(onednn_during_convs) == {kernels.onednn_convs} and torch.backends.mkldnn.enabled
    for kernels in choices[1:]:
        for (commands, info), (first, first_info) in zip(answers[kernels], answers[choices[0]], strict=True):
            assert info["token_ids"] == first_info["token_ids"]
            np.testing.assert_allclose(commands, first, rtol=1e-5, atol=1e-5)

    quickest = InferenceKernels(few_rows_transposed=False, onednn_convs=True)
    act_raw = planner.act_raw
    clock = [0.0]  # tune_kernels reads this clock: each answer under `quickest` takes 1 ms, under the others 11

    def slow_unless_quickest(*args):
        clock[0] += 0.001 if model.kernels == quickest else 0.011
        return act_raw(*args)

    import vla.planner

    monkeypatch.setattr(planner, "act_raw", slow_unless_quickest)
    monkeypatch.setattr(vla.planner, "time", SimpleNamespace(perf_counter=lambda: clock[0]))
    tuning = planner.tune_kernels(rounds=2, answers=2)
    assert model.kernels == quickest and tuning["kernels"] == asdict(quickest)
    medians = tuning["median_ms"]
    others = [m for label, m in medians.items() if label != quickest.label]
    assert quickest.label == "few_rows_linear+onednn_convs"
    assert medians[quickest.label] == pytest.approx(1.0) and others == pytest.approx([11.0] * 3)


def test_fused_prefix_is_one_row_that_carries_image_instruction_and_proprio():
    """With fused_prefix the backbone's first call reads one row (the prefix summed into BOS),
    and the answer's logits still depend on the image, the instruction and the proprio."""
    with pytest.raises(ValueError, match="fused_prefix: true needs image_summary"):
        VLAConfig(**TINY, fused_prefix=True)
    with pytest.raises(ValueError, match="fused_prefix: true needs image_summary"):
        VLAConfig(**TINY, fused_prefix=True, image_summary=True, backbone_grid=True)
    cfg = VLAConfig(**TINY, **FUSED)
    assert cfg.prefix_len == 0
    vocab = vocabs()["quart-online-10"]
    torch.manual_seed(5)
    model = VLAModel(cfg, vocab.vocab_size, vocab.tokens_per_query).eval()
    rng = np.random.default_rng(5)
    images = torch.tensor(rng.integers(0, 255, (2, 64, 64, 3)), dtype=torch.uint8)
    text = HashingEncoder().encode(["go to the red ball", "go to the blue cube"])
    proprio = torch.tensor(rng.normal(size=(2, 23)), dtype=torch.float32)
    rows = []
    hook = model.backbone.register_forward_hook(
        lambda module, args, kwargs, out: rows.append(kwargs["inputs_embeds"].shape[1]), with_kwargs=True
    )
    targets = torch.zeros((2, vocab.tokens_per_query), dtype=torch.long)
    with torch.no_grad():
        assert model.prefix(images, text, proprio).shape == (2, 1, cfg.hidden)
        model.generate(images, text, proprio, [vocab.allowed_range(p) for p in range(vocab.tokens_per_query)])
        assert rows == [1] * vocab.tokens_per_query  # the prefill is one row, as every decode step
        base = model(images, text, proprio, targets)
        assert base.shape == (2, vocab.tokens_per_query, vocab.vocab_size)
        for changed in (
            model(images.flip(2), text, proprio, targets),
            model(images, text.flip(0), proprio, targets),
            model(images, text, proprio + 1.0, targets),
        ):
            assert not torch.allclose(changed[:, 0], base[:, 0])
    hook.remove()


def test_latency_on_every_row_reaches_every_answer_position_and_not_the_prefix():
    """With latency_every_row the told latency is added to each answer row's input (so the
    logits at every position move with it) and not to the proprio token (the prefix does not)."""
    with pytest.raises(ValueError, match="latency_every_row: true needs latency_input_steps"):
        VLAConfig(**TINY, latency_every_row=True)
    vocab = vocabs()["quart"]
    torch.manual_seed(6)
    model = VLAModel(VLAConfig(**TINY, **ROW_LATENCY), vocab.vocab_size, vocab.tokens_per_query).eval()
    torch.nn.init.normal_(model.latency_embed.weight)
    rng = np.random.default_rng(6)
    images = torch.tensor(rng.integers(0, 255, (2, 64, 64, 3)), dtype=torch.uint8)
    text = HashingEncoder().encode(["go to the red ball", "crawl under the bar"])
    proprio = torch.tensor(rng.normal(size=(2, 23)), dtype=torch.float32)
    targets = torch.zeros((2, vocab.tokens_per_query), dtype=torch.long)
    now, later = torch.tensor([0, 0]), torch.tensor([10, 10])
    with torch.no_grad():
        assert torch.equal(model.prefix(images, text, proprio, now), model.prefix(images, text, proprio, later))
        base = model(images, text, proprio, targets, latency=now)
        moved = model(images, text, proprio, targets, latency=later)
        with pytest.raises(ValueError, match="pass latency"):
            model(images, text, proprio, targets)
    assert not torch.isclose(base, moved).all(-1).any()  # no position is untouched


def test_text_features_computed_once_per_instruction_give_the_same_answer():
    """The planner computes the instruction's share of the prefix (text token, FiLM scales,
    named colour) once per instruction string and reuses it: the prefix and the answer are
    exactly those of computing it from the embedding every query."""
    text_enc = ColourPriorEncoder(base=HashingEncoder())
    cfg = VLAConfig(
        **{**TINY, "text_encoder": "minilm+colour", "text_dim": 388},
        film=True,
        colour_match=True,
        image_summary=True,
        backbone_grid=False,
    )
    vocab = vocabs()["quart-online-10"]
    torch.manual_seed(4)
    model = VLAModel(cfg, vocab.vocab_size, vocab.tokens_per_query).eval()
    for lin in model.image.film:  # zero-initialised FiLM would be the identity
        torch.nn.init.normal_(lin.weight, std=0.05)
    rng = np.random.default_rng(4)
    images = torch.tensor(rng.integers(0, 255, (2, 64, 64, 3)), dtype=torch.uint8)
    proprio = torch.tensor(rng.normal(size=(2, 23)), dtype=torch.float32)
    text = text_enc.encode(["go to the red ball", "go to the blue cube"])
    with torch.no_grad():
        once = model.prefix(images, model.text_features(text), proprio)
        assert torch.equal(model.prefix(images, text, proprio), once)
    planner = Planner(model, vocab, text_encoder=text_enc)
    image, prop = images[0].numpy(), proprio[0].numpy()
    first, info = planner.act_raw(image, "go to the red ball", prop)
    again, info_again = planner.act_raw(image, "go to the red ball", prop)
    planner.act_raw(image, "go to the blue cube", prop)
    assert list(planner._text_cache) == ["go to the red ball", "go to the blue cube"]
    np.testing.assert_array_equal(first, again)
    with torch.no_grad():
        ids = model.generate(images[:1], text[:1], proprio[:1], planner.allowed)
    assert info["token_ids"] == info_again["token_ids"] == ids[0].tolist()
    red, blue = planner._text_cache["go to the red ball"], planner._text_cache["go to the blue cube"]
    assert not torch.equal(red.token, blue.token)
    assert not torch.equal(red.image["colour"][0], blue.image["colour"][0])


def test_folded_image_summary_gives_the_prefix_of_the_layers_one_by_one():
    """A planner folds the prefix's linear steps (`frozen_weights`): FiLM into the image
    encoder's convs, and the image summary computed from the pooled conv map in one product
    (its first layer composed with the 1x1 output conv, the image tokens' constants and the
    instruction folded into a bias): the same prefix as the layers one by one, to float
    rounding, query by query for three instructions; a fresh snapshot after the weights
    change (`Planner.weights_changed`); the summary not folded where the backbone reads the
    image tokens themselves."""
    cfg = VLAConfig(**TINY, film=True, image_summary=True, backbone_grid=False, latency_input_steps=20)
    vocab = BinVocab()
    torch.manual_seed(5)
    model = VLAModel(cfg, vocab.vocab_size, vocab.tokens_per_query).eval()
    with torch.no_grad():
        for lin in model.image.film:
            torch.nn.init.normal_(lin.weight, std=0.05)
        torch.nn.init.normal_(model.image.pos, std=0.5)  # zero-initialised: its fold would go untested
        torch.nn.init.normal_(model.image.out.bias, std=0.5)
    rng = np.random.default_rng(5)
    images = torch.tensor(rng.integers(0, 255, (3, 64, 64, 3)), dtype=torch.uint8)
    proprio = torch.tensor(rng.normal(size=(3, 23)), dtype=torch.float32)
    text = HashingEncoder().encode(["go to the red ball", "crawl under the bar", "go to the blue cube"])
    latency = torch.tensor([0, 7, 20])
    with torch.no_grad():
        layers = model.prefix(images, text, proprio, latency)
        frozen = model.frozen_weights()
        with pytest.raises(ValueError, match="one instruction"):
            model.text_features(text, frozen)  # FiLM folded into the convs: one instruction's weights
        one = [slice(i, i + 1) for i in range(3)]
        folded = torch.cat(
            [model.prefix(images[i], model.text_features(text[i], frozen), proprio[i], latency[i]) for i in one]
        )
    assert folded.shape == layers.shape
    torch.testing.assert_close(folded, layers, rtol=1e-5, atol=1e-5)
    assert not torch.equal(folded[:, 2], model.prefix(images.flip(0), text, proprio, latency)[:, 2])

    planner = Planner(model, vocab, text_encoder=HashingEncoder())
    image, prop = images[0].numpy(), proprio[0].numpy()
    before = planner._text_features("go to the red ball").summary_in[0].clone()
    with torch.no_grad():
        model.image.out.weight.mul_(2.0)
    planner.weights_changed()
    assert planner._text_cache == {}
    after = planner._text_features("go to the red ball")
    torch.testing.assert_close(after.summary_in[0], 2.0 * before)
    with torch.no_grad():
        want = model.generate(images[:1], text[:1], proprio[:1], planner.allowed, latency=latency[:1])
    planner.latency_steps = 0
    assert planner.act_raw(image, "go to the red ball", prop)[1]["token_ids"] == want[0].tolist()

    grid = VLAModel(VLAConfig(**TINY, film=True, image_summary=True), vocab.vocab_size, vocab.tokens_per_query)
    with pytest.raises(ValueError, match="backbone_grid: false"):
        grid.summary_image_weight()
    features = Planner(grid, vocab, text_encoder=HashingEncoder())._text_features("go")
    assert features.summary_in is None and len(features.image["convs"]) == 3


def test_frozen_bos_row_answers_as_the_embedding_does():
    """A planner's answers reuse the BOS row's input from `frozen_weights` (the same every
    answer): the same ids as embedding it each time, a new snapshot after the weights change
    (`Planner.weights_changed`), and none where the row carries the told latency."""
    vocab = BinVocab()
    rng = np.random.default_rng(6)
    images = torch.tensor(rng.integers(0, 255, (2, 64, 64, 3)), dtype=torch.uint8)
    proprio = torch.tensor(rng.normal(size=(2, 23)), dtype=torch.float32)
    text = HashingEncoder().encode(["go to the red ball", "crawl under the bar"])
    latency = torch.tensor([3, 9])
    for every_row in (False, True):
        cfg = VLAConfig(
            **TINY, image_summary=True, backbone_grid=False, latency_input_steps=20, latency_every_row=every_row
        )
        torch.manual_seed(6)
        model = VLAModel(cfg, vocab.vocab_size, vocab.tokens_per_query).eval()
        with torch.no_grad():
            torch.nn.init.normal_(model.latency_embed.weight)  # zero-initialised: the latency would go untested
            frozen = model.frozen_weights()
            assert (frozen.bos_row is None) == every_row
            allowed = [vocab.allowed_range(p) for p in range(vocab.tokens_per_query)]
            plain = model.generate(images, text, proprio, allowed, latency=latency)
            reused = model.generate(images, text, proprio, allowed, latency=latency, frozen=frozen)
        assert torch.equal(plain, reused)
    cfg = VLAConfig(**TINY, image_summary=True, backbone_grid=False)
    model = VLAModel(cfg, vocab.vocab_size, vocab.tokens_per_query).eval()
    planner = Planner(model, vocab, text_encoder=HashingEncoder())
    before = planner._frozen.bos_row.clone()
    with torch.no_grad():
        model.action_embed.weight.add_(1.0)
    planner.weights_changed()
    torch.testing.assert_close(planner._frozen.bos_row, before + 1.0)


def test_colour_match_map_over_channel_planes_equals_the_per_pixel_formula():
    """The map is computed over channel planes for speed; it must equal, to the bit, the
    per-pixel formula the shipped planners were trained with."""
    from vla.model import COLOUR_MATCH_DARK, COLOUR_MATCH_SIGMA, colour_match_map

    rng = np.random.default_rng(5)
    images = torch.tensor(rng.integers(0, 255, (4, 64, 64, 3)), dtype=torch.uint8)
    images[2:] //= 8  # dark scenes: the light term and the clamp on the brightness
    rgb = torch.tensor(rng.random((4, 3)), dtype=torch.float32)
    named = torch.tensor([1.0, 1.0, 1.0, 0.0])
    x = images.float() / 255.0
    value = x.amax(dim=-1, keepdim=True)
    target = rgb / rgb.amax(-1, keepdim=True).clamp(min=1e-3)
    d2 = (x / value.clamp(min=1e-3) - target[:, None, None]).square().sum(-1)
    light = (value[..., 0] / COLOUR_MATCH_DARK).clamp(max=1.0)
    expected = torch.exp(-d2 / (2 * COLOUR_MATCH_SIGMA**2)) * light * named[:, None, None]
    assert torch.equal(colour_match_map(images, rgb, named), expected)


def test_bench_times_the_shipped_planners_and_the_speedup_per_block(capsys):
    import json

    from vla.bench import main

    main(["--variants", "quart,quart-online-10", "--queries", "20", "--turn-seeds", "0", "--data", "/none", "--json"])
    out = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    quart, ours = out["quart"], out["quart-online-10"]
    assert (quart["tokens_per_query"], quart["commands_per_query"]) == (12, 1)
    assert ours["commands_per_query"] == 10 and ours["tokens_per_query"] < 12
    assert ours["commands_per_s"] == pytest.approx(10 / (ours["latency_ms"] / 1e3))
    assert quart["speedup_vs_quart"] == 1.0 and ours["speedup_vs_quart"] > 1.0
    blocks = ours["speedup_vs_quart_per_block"]
    assert blocks["blocks"] == 2 and blocks["p25"] <= blocks["median"] <= blocks["p75"]
    assert quart["speedup_vs_quart_per_block"]["median"] == 1.0
    for variant in (quart, ours):  # each planner timed on the CPU kernels its own answers chose
        assert (
            set(variant["kernels"]) == {"few_rows_transposed", "onednn_convs"} and len(variant["kernel_tuning_ms"]) == 4
        )
        chosen = InferenceKernels(**variant["kernels"]).label
        assert variant["kernel_tuning_ms"][chosen] == min(variant["kernel_tuning_ms"].values())
    machine = out["machine"]  # the machine's state the timings were taken in
    assert machine["python_loop_ns"] > 0 and machine["torch_small_op_us"] > 0 and machine["matmul_512_gflops"] > 0
    assert machine["processor"] and isinstance(machine["cpu_fast_bf16"], bool)


def test_beam_selection_script_scores_greedy_as_the_bench_does(tmp_path, load_script):
    """scripts/beam_selection.py: its greedy figure is vla.bench's unshifted validation MAE on
    the same frames, no chooser among the beams beats the oracle, and one beam is greedy."""
    from vla.bench import validation_scores

    beams = load_script("beam_selection")
    for seed in range(8):
        fake_episode(tmp_path, "go_to", seed, steps=40)
    torch.manual_seed(0)
    vocab = BinVocab()
    planner = Planner(
        VLAModel(VLAConfig(variant="quart", **TINY), vocab.vocab_size, 12), vocab, text_encoder=HashingEncoder()
    )
    planner.info = {}
    out = beams.beam_scores(planner, str(tmp_path), beams=3, frames=32)
    assert out["frames"] > 0
    bench = validation_scores(planner, str(tmp_path), 32)
    assert out["greedy_mae"] == pytest.approx(bench["val_command_mae_unshifted"])
    assert out["oracle_mae"] <= min(out["most_likely_mae"], out["min_bayes_risk_mae"]) + 1e-7
    one = beams.beam_scores(planner, str(tmp_path), beams=1, frames=32)  # one beam is greedy decoding
    assert one["most_likely_mae"] == pytest.approx(one["greedy_mae"]) == pytest.approx(one["oracle_mae"])
    # the expected decode of a certain answer (one-hot distributions) is that answer's decode
    for v in (vocab, tiny_acd_vocab()):
        ids = torch.stack([torch.randint(lo, hi, (5,)) for lo, hi in v._ranges.tolist()], 1)
        probs = [torch.nn.functional.one_hot(ids[:, p] - lo, hi - lo).float() for p, (lo, hi) in enumerate(v._ranges)]
        torch.testing.assert_close(beams.expected_commands(v, ids, probs), v.decode(ids), atol=1e-5, rtol=0)


def test_planner_rejects_float_images_and_misshapen_inputs_before_answering():
    vocab = BinVocab()
    torch.manual_seed(0)
    model = VLAModel(VLAConfig(variant="quart", **TINY), vocab.vocab_size, 12)
    planner = Planner(model, vocab, text_encoder=HashingEncoder())
    image, proprio = np.zeros((64, 64, 3), np.uint8), np.zeros(23, np.float32)
    assert planner.act_raw(image, "go to the red ball", proprio)[0].shape == (1, 12)
    with pytest.raises(ValueError, match="uint8"):
        planner.act_raw(image.astype(np.float32) / 255.0, "go to the red ball", proprio)
    with pytest.raises(ValueError, match="proprio must have shape \\(23,\\)"):
        planner.act_raw(image, "go to the red ball", proprio[:22])
    with pytest.raises(ValueError, match="instruction must be a string"):
        planner.act_raw(image, None, proprio)


def test_auto_precision_is_bf16_only_where_the_device_has_fast_bf16(monkeypatch):
    from vla.train import resolve_precision

    cpu = torch.device("cpu")
    assert resolve_precision("fp32", cpu) == "fp32" and resolve_precision("bf16", cpu) == "bf16"
    monkeypatch.setattr(torch.cpu, "_is_amx_tile_supported", lambda: False, raising=False)
    monkeypatch.setattr(torch.cpu, "_is_avx512_bf16_supported", lambda: False, raising=False)
    assert resolve_precision("auto", cpu) == "fp32"
    monkeypatch.setattr(torch.cpu, "_is_avx512_bf16_supported", lambda: True, raising=False)
    assert resolve_precision("auto", cpu) == "bf16"
    assert resolve_precision("auto", torch.device("meta")) == "fp32"  # no device it knows: float32


def test_cpu_training_attention_is_the_math_backend_with_the_same_loss_and_gradients():
    """`training_attention`: a float32 CPU training pass runs SDPA's math backend instead of
    the CPU flash kernel (the planners' short sequences train quicker so), with the same loss
    and gradients to float rounding; under bf16 SDPA keeps its own choice."""
    from contextlib import nullcontext

    from torch.profiler import ProfilerActivity, profile

    from vla.train import training_attention

    torch.manual_seed(8)
    model = build_model(VLAConfig(variant="quart", **TINY))
    images = torch.randint(0, 256, (3, 64, 64, 3), dtype=torch.uint8)
    text, proprio = torch.randn(3, 384), torch.randn(3, 23)
    ranges = [BinVocab().allowed_range(p) for p in range(12)]
    targets = torch.stack([torch.randint(lo, hi, (3,)) for lo, hi in ranges], 1)

    def run(context):
        model.zero_grad(set_to_none=True)
        with profile(activities=[ProfilerActivity.CPU]) as prof, context:
            logits = model(images, text, proprio, targets)
            loss = torch.nn.functional.cross_entropy(logits.flatten(0, 1), targets.flatten())
        loss.backward()
        flash = any("flash" in e.key for e in prof.key_averages())
        return loss.item(), [p.grad.clone() for p in model.parameters() if p.grad is not None], flash

    loss, grads, flash = run(nullcontext())
    math_loss, math_grads, math_flash = run(training_attention("cpu", "fp32"))
    assert flash and not math_flash  # SDPA's default on a CPU is the flash kernel; the math backend replaces it
    assert math_loss == pytest.approx(loss, rel=1e-6)
    for g, h in zip(grads, math_grads, strict=True):
        torch.testing.assert_close(h, g, rtol=1e-4, atol=1e-6)
    assert isinstance(training_attention("cpu", "bf16"), nullcontext)
