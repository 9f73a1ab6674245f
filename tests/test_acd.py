import numpy as np
import pytest
import torch

from acd import ACDConfig, ACDModel, ACDTokenizer, TokenizerError, load_tokenizer
from acd.data import split_episodes, synthetic_episodes, windows
from acd.metrics import reconstruction_metrics
from locomotion import commands as cmds
from locomotion.config import load_config


@pytest.mark.parametrize("n,c", [(1, 1), (5, 1), (10, 2)])
def test_shapes_for_every_preset(n, c):
    cfg = ACDConfig(chunk_len=n, latent_steps=c, dim=32, hidden=32, codebook_size=16, kmeans_init=False)
    tok = ACDTokenizer(ACDModel(cfg))
    chunks = torch.tensor(cmds.denormalize(np.zeros((3, n, 12))), dtype=torch.float32)
    tokens = tok.encode(chunks)
    assert tokens.shape == (3, c * 2) and tokens.dtype == torch.int64
    assert tok.decode(tokens).shape == (3, n, 12)


def test_presets_load():
    from acd.train import ACDRunConfig

    for n, tokens in [(1, 2), (5, 2), (10, 3)]:
        cfg = load_config(ACDRunConfig, f"configs/acd_chunk{n}.yaml")
        assert cfg.model.tokens_per_chunk == tokens


def test_normalisation_round_trip():
    tok = ACDTokenizer(ACDModel(ACDConfig(chunk_len=5, latent_steps=1, dim=16, hidden=16, codebook_size=8)))
    x = torch.tensor(
        np.random.default_rng(0).uniform(cmds.COMMAND_LOW, cmds.COMMAND_HIGH, (4, 5, 12)), dtype=torch.float32
    )
    torch.testing.assert_close(tok.denormalize(tok.normalize(x)), x, atol=1e-5, rtol=0)


def test_tiny_model_overfits_and_discrete_dims_are_exact(tmp_path):
    torch.manual_seed(0)
    eps = synthetic_episodes(2, seed=1, length=120)
    x = torch.tensor(windows(eps, 5, stride=4))
    cfg = ACDConfig(chunk_len=5, latent_steps=1, dim=64, hidden=64, num_layers=2, codebook_size=64)
    model = ACDModel(cfg)
    opt = torch.optim.AdamW(model.parameters(), lr=2e-3)
    for _ in range(250):
        loss, _ = model.loss(x)
        opt.zero_grad()
        loss.backward()
        opt.step()
    tok = ACDTokenizer(model)
    phys = torch.tensor(cmds.denormalize(x.numpy()), dtype=torch.float32)
    rec = tok.reconstruct(phys)
    mae = np.abs(cmds.normalize(rec.numpy()) - x.numpy()).mean()
    assert mae < 0.05
    disc = list(cmds.DISCRETE_DIMS)
    np.testing.assert_allclose(rec.numpy()[..., disc], phys.numpy()[..., disc], atol=1e-5)
    # save / load round trip keeps the tokens
    tok.save(tmp_path / "t.pt", half=False)
    again = load_tokenizer(tmp_path / "t.pt")
    assert torch.equal(again.encode(phys), tok.encode(phys))


def test_encode_is_deterministic():
    torch.manual_seed(0)
    tok = ACDTokenizer(
        ACDModel(ACDConfig(chunk_len=10, latent_steps=2, dim=32, hidden=32, codebook_size=16, kmeans_init=False))
    )
    x = torch.tensor(cmds.denormalize(windows(synthetic_episodes(1, length=50), 10)), dtype=torch.float32)
    assert torch.equal(tok.encode(x), tok.encode(x))


def test_fast_codebook_lookup_matches_the_rvq():
    torch.manual_seed(0)
    model = ACDModel(ACDConfig(chunk_len=10, latent_steps=2, dim=16, hidden=16, codebook_size=32, num_quantizers=3))
    model.rvq(torch.randn(64, 2, 16))  # initialise the codebooks (k-means on first use)
    idx = torch.randint(0, 32, (5, 2, 3))
    torch.testing.assert_close(model.lookup(idx), model.rvq.get_output_from_indices(idx))


@pytest.mark.parametrize(
    "layers,kernel,latent_steps,nq", [(3, 4, 2, 3), (3, 3, 1, 2), (4, 5, 2, 1), (2, 4, 2, 2), (1, 4, 1, 2)]
)
def test_frozen_decoder_decodes_like_the_layers(layers, kernel, latent_steps, nq):
    """`FrozenDecoder` (one table row per token, the middle convolutions as window products,
    the last as one matrix, the output map and its clamp folded in): the same commands as the
    model's layers followed by the clamp and the map, for any depth, kernel and batch, and for
    inputs the decoder would clamp."""
    torch.manual_seed(0)
    cfg = ACDConfig(
        chunk_len=10,
        latent_steps=latent_steps,
        dim=16,
        hidden=12,
        num_layers=layers,
        kernel_size=kernel,
        codebook_size=32,
        num_quantizers=nq,
    )
    model = ACDModel(cfg)
    model.rvq(torch.randn(64, latent_steps, 16))  # initialise the codebooks (k-means on first use)
    model.eval()
    with torch.no_grad():  # outputs past [-1, 1] where the decode clamps
        [m for m in model.decoder if isinstance(m, torch.nn.Conv1d)][-1].weight.mul_(30.0)
    scale = torch.rand(12) + 0.1
    shift = torch.randn(12)
    frozen = model.frozen_decoder(scale, shift)
    for batch in (1, 7):
        tokens = torch.randint(0, 32, (batch, cfg.tokens_per_chunk))
        with torch.no_grad():
            reference = model.decode_tokens(tokens)  # lookup, linear map over time, every conv
        assert bool((reference.abs() > 1).any()), "the check must reach the clamp"
        torch.testing.assert_close(frozen.decode(tokens), reference.clamp(-1, 1) * scale + shift)
    with pytest.raises(ValueError, match="positive"):
        model.frozen_decoder(-scale, shift)


def test_tokenizer_keeps_its_frozen_decoder_until_the_codebooks_change():
    torch.manual_seed(0)
    cfg = ACDConfig(chunk_len=10, latent_steps=2, dim=16, hidden=12, codebook_size=32, num_quantizers=3)
    tokens = torch.randint(0, 32, (7, cfg.tokens_per_chunk))
    tok = ACDTokenizer(ACDModel(cfg))  # untrained: its codebooks are set by its first encode
    first = tok.decode(tokens)
    assert tok.frozen_decoder() is tok.frozen_decoder()
    x = torch.tensor(cmds.denormalize(windows(synthetic_episodes(1, length=60), 10)), dtype=torch.float32)
    tok.encode(x)
    after = tok.decode(tokens)
    assert not torch.allclose(first, after)
    with torch.no_grad():
        expected = tok.denormalize(tok.model.decode_tokens(tokens))
    torch.testing.assert_close(after, torch.as_tensor(cmds.snap_discrete(expected.numpy()), dtype=torch.float32))
    tok.model.train()  # weights that change: no frozen decoder, the layers decode
    assert tok.frozen_decoder() is None
    torch.testing.assert_close(tok.decode(tokens), after)


def test_bad_tokens_and_files_are_clear_errors(tmp_path):
    tok = ACDTokenizer(
        ACDModel(ACDConfig(chunk_len=5, latent_steps=1, dim=16, hidden=16, codebook_size=8, kmeans_init=False))
    )
    with pytest.raises(ValueError, match=r"\[0, 8\)"):
        tok.decode(torch.tensor([[0, 8]]))
    with pytest.raises(ValueError, match="shape"):
        tok.decode(torch.tensor([[0, 1, 2]]))
    with pytest.raises(ValueError, match="shape"):
        tok.encode(torch.zeros(2, 4, 12))
    with pytest.raises(TokenizerError, match="not found"):
        load_tokenizer(tmp_path / "missing.pt")
    bad = tmp_path / "bad.pt"
    bad.write_bytes(b"garbage")
    with pytest.raises(TokenizerError, match="bad.pt"):
        load_tokenizer(bad)
    torch.save({"format": "something-else"}, tmp_path / "other.pt")
    with pytest.raises(TokenizerError, match="not a valid ACD tokenizer"):
        load_tokenizer(tmp_path / "other.pt")


def test_metrics_match_their_definitions():
    x = np.array([0.0, 0.5, -0.5, 1.0])
    m = reconstruction_metrics(x, x)
    assert m["mae"] == 0 and m["uqi"] == pytest.approx(1.0) and m["psnr"] > 100
    y = x + 0.1
    m = reconstruction_metrics(x, y)
    assert m["mae"] == pytest.approx(0.1)
    assert m["psnr"] == pytest.approx(10 * np.log10(1 / 0.01))


def test_split_is_by_episode_and_deterministic():
    tr, va = split_episodes(20, 0.15, seed=0)
    assert len(va) == 3 and set(tr).isdisjoint(va) and len(tr) + len(va) == 20
    tr2, va2 = split_episodes(20, 0.15, seed=0)
    assert np.array_equal(va, va2)


def test_quick_training_run(tmp_path):
    from acd.train import ACDRunConfig, train

    cfg = load_config(ACDRunConfig, "configs/acd_quick.yaml", [f"train.log_root={tmp_path}"])
    run = train(cfg)
    assert (run / "tokenizer.pt").exists() and (run / "checkpoint.pt").exists()
    assert list(run.glob("events.out.tfevents.*"))
    cfg2 = load_config(ACDRunConfig, "configs/acd_quick.yaml", [f"train.log_root={tmp_path}", "train.epochs=3"])
    train(cfg2, resume=True)
    tok = load_tokenizer(run / "tokenizer.pt")
    assert tok.chunk_len == 5


def test_every_training_step_runs_in_training_mode(tmp_path, monkeypatch):
    """Saving the best model puts it in eval mode; the next epochs must not train with frozen
    codebooks (the EMA updates and dead-code replacement run only in training mode)."""
    from acd.train import ACDRunConfig, train

    modes, original = [], ACDModel.loss

    def recording(self, x):
        modes.append((self.training, self.rvq.training))
        return original(self, x)

    monkeypatch.setattr(ACDModel, "loss", recording)
    train(load_config(ACDRunConfig, "configs/acd_quick.yaml", [f"train.log_root={tmp_path}", "train.epochs=3"]))
    assert len(modes) >= 3 and all(m == (True, True) for m in modes)


def test_decoder_finetune_keeps_the_tokens_and_lowers_the_error(tmp_path):
    """`train.decoder_from`: the decoder alone learns (L1); every chunk keeps its tokens, the
    result names its parent (a planner trained on the parent's tokens is valid with it) and a
    parent of another model config is a clear error."""
    from acd.train import ACDRunConfig, train

    base = "configs/acd_quick.yaml"
    parent_file = train(load_config(ACDRunConfig, base, [f"train.log_root={tmp_path}"])) / "tokenizer.pt"
    parent = load_tokenizer(parent_file)
    overrides = [f"train.log_root={tmp_path}", "train.experiment=dec", f"train.decoder_from={parent_file}"]
    child = load_tokenizer(train(load_config(ACDRunConfig, base, overrides + ["train.epochs=4"])) / "tokenizer.pt")
    x = torch.tensor(cmds.denormalize(windows(synthetic_episodes(3, seed=5, length=80), 5)), dtype=torch.float32)
    assert torch.equal(child.encode(x), parent.encode(x))
    assert child.token_fingerprint() == parent.token_fingerprint()
    assert child.fingerprint() != parent.fingerprint()
    assert child.same_tokens_as() == [parent.fingerprint()]
    assert child.info["val"]["mae"] < parent.info["val"]["mae"]  # the same validation windows
    # a record whose token weights are not this tokenizer's is not believed
    tampered = load_tokenizer(parent_file)
    tampered.info = {"decoder_finetuned_from": {**child.info["decoder_finetuned_from"], "token_fingerprint": "0" * 16}}
    assert tampered.same_tokens_as() == []
    with pytest.raises(ValueError, match="model config"):
        train(load_config(ACDRunConfig, base, overrides + ["train.experiment=dec2", "model.hidden=16"]))


@pytest.mark.parametrize("chunk", [1, 5, 10])
def test_shipped_tokenizer_matches_its_config(chunk):
    """configs/acd_chunk<N>.yaml must describe the tokenizer that acd/assets/acd_chunk<N>.pt holds."""
    from dataclasses import asdict

    from acd.train import ACDRunConfig
    from locomotion.config import load_config

    cfg = load_config(ACDRunConfig, f"configs/acd_chunk{chunk}.yaml")
    tok = load_tokenizer(chunk)
    assert asdict(tok.cfg) == asdict(cfg.model)
    assert tok.tokens_per_chunk == cfg.model.tokens_per_chunk


def test_bench_splits_the_error_by_task(tmp_path):
    from acd.bench import bench_one, heldout_windows
    from tests.test_dataset import fake_episode

    for seed in range(4):
        fake_episode(tmp_path, "crawl", seed, steps=30)
        fake_episode(tmp_path, "go_to", 10 + seed, steps=50)
    x, tasks = heldout_windows(str(tmp_path), 5, val_fraction=0.5, with_tasks=True)
    assert len(tasks) == len(x) and set(tasks.tolist()) <= {"crawl", "go_to"}
    assert torch.equal(torch.as_tensor(x), torch.as_tensor(heldout_windows(str(tmp_path), 5, val_fraction=0.5)))
    tok = ACDTokenizer(ACDModel(ACDConfig(chunk_len=5, latent_steps=1, dim=16, hidden=16, codebook_size=8)))
    out = bench_one(tok, x, repeats=1, tasks=tasks)
    counts = {t: int((tasks == t).sum()) for t in out["per_task"]}
    weighted = sum(out["per_task"][t]["mae"] * counts[t] for t in counts) / len(x)
    assert abs(weighted - float(np.abs(x - out["_rec"]).mean())) < 1e-6  # the per-task MAEs add up
    assert set(out["per_task"][next(iter(counts))]["mae_per_dim"]) == set(cmds.COMMAND_NAMES)
