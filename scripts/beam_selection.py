"""Would choosing among beam-search answers lower a planner's decoded-command error?

On held-out frames of the training data (the run's own validation episodes, unshifted labels,
as `vla.bench` scores `val_command_mae_unshifted`), a beam search over the allowed ids keeps
the `--beams` most likely answers; each is decoded into commands and scored against the
expert's chunk. Reported, as the decoded-command MAE in normalised units: greedy decoding (what
the planners do), the most likely beam, the best beam (an oracle: what a perfect chooser could
reach) and the minimum-Bayes-risk beam (the one with the least mean L1 distance to the other
beams' commands, the choice that needs no labels). `expected` decodes greedy answers where the
model is unsure by their token distributions instead of the chosen ids: for quart's bins the
median of each dimension's bin distribution (the least expected absolute error), for ACD tokens
the probability-weighted mean of the last codebook's codes (the fine residual) inside the ACD
decoder's linear first stage (`acd.model.FrozenDecoder.table`).

    python scripts/beam_selection.py --planner quart-online-10 --beams 4 --frames 512 --json
"""

from __future__ import annotations

import argparse
import json

import numpy as np
import torch

from locomotion import commands as cmds
from vla.actions import BinVocab
from vla.model import stop_flags
from vla.planner import TERMINATE, Planner, answer, load_planner


def beam_search(model, batch: dict, allowed: list[tuple[int, int]], beams: int):
    """Beam search with the teacher-forced model: ids [B, K, T], log-probabilities [B, K], and the
    stop head's logits [B, N + 1] (None without one; the head reads BOS, the same for every beam)."""
    b, t = batch["targets"].shape[0], len(allowed)

    def repeat(x):
        return None if x is None else x.repeat_interleave(beams, 0)

    images, text, proprio, latency = (repeat(batch[k]) for k in ("images", "text", "proprio", "latency"))
    ids = torch.zeros(b, beams, t, dtype=torch.long)
    scores = torch.full((b, beams), -torch.inf)
    scores[:, 0] = 0.0  # one live beam to start from
    heads: dict = {}
    for pos, (lo, hi) in enumerate(allowed):
        logits, heads = model(images, text, proprio, ids.reshape(b * beams, t), aux=True, latency=latency)
        logp = torch.log_softmax(logits[:, pos, lo:hi].float(), -1).reshape(b, beams, hi - lo)
        top = (scores[..., None] + logp).reshape(b, -1).topk(beams, -1)
        ids = ids.gather(1, (top.indices // (hi - lo))[..., None].expand(-1, -1, t)).clone()
        ids[:, :, pos] = top.indices % (hi - lo) + lo
        scores = top.values
    stop = heads.get("stop")
    return ids, scores, None if stop is None else stop.reshape(b, beams, -1)[:, 0]


def greedy_distributions(model, batch: dict, allowed: list[tuple[int, int]]):
    """The greedy answer's ids [B, T] and, per position, the allowed ids' probabilities [B, hi - lo]."""
    b, t = batch["targets"].shape[0], len(allowed)
    ids, probs = torch.zeros(b, t, dtype=torch.long), []
    for pos, (lo, hi) in enumerate(allowed):
        logits = model(batch["images"], batch["text"], batch["proprio"], ids, latency=batch["latency"])
        probs.append(torch.softmax(logits[:, pos, lo:hi].float(), -1))
        ids[:, pos] = probs[-1].argmax(-1) + lo
    return ids, probs


@torch.no_grad()
def expected_commands(vocab, ids: torch.Tensor, probs: list[torch.Tensor]) -> torch.Tensor:
    """[B, N, 12] physical commands of the `expected` decode (module doc)."""
    if isinstance(vocab, BinVocab):
        centres = (torch.arange(vocab.num_bins) + 0.5) / vocab.num_bins
        median = torch.stack([centres[(p.cumsum(-1) < 0.5).sum(-1).clamp(max=vocab.num_bins - 1)] for p in probs], -1)
        x = vocab._low + median * (vocab._high - vocab._low)
        return torch.as_tensor(cmds.snap_discrete(x.numpy()), dtype=torch.float32)[:, None]
    k, nq = vocab.K, vocab.nq
    frozen = vocab.tok.frozen_decoder()  # its table's rows of token 0 carry the constant: each p sums to 1
    codes = ids - vocab._offset_ids
    h = torch.zeros(len(ids), frozen.table.shape[1])
    for j, p in enumerate(probs):
        rows = frozen.table[j * k : (j + 1) * k]
        h += p @ rows if j % nq == nq - 1 else rows[codes[:, j]]
    x = frozen.decode_first_stage(h)  # physical units
    return torch.as_tensor(cmds.snap_discrete(x.numpy()), dtype=torch.float32)


def beam_scores(planner: Planner, data_root: str, beams: int, frames: int, batch_size: int = 64) -> dict:
    """The four decoded-command MAEs (see the module doc) over up to `frames` held-out frames."""
    from vla.data import PlannerData
    from vla.train import VLATrainCfg, episode_split

    tc = VLATrainCfg()
    seed, fraction = planner.info.get("seed", tc.seed), planner.info.get("val_fraction", tc.val_fraction)
    _, val_eps = episode_split(data_root, fraction, seed)
    data = PlannerData(
        data_root,
        planner.vocab,
        planner.text,
        episodes=val_eps,
        target_shift=0,
        previous_frame_steps=planner.model.cfg.previous_frame_steps,
    )
    idx = np.unique(np.linspace(0, len(data) - 1, min(len(data), frames)).astype(int))
    model, vocab = planner.model.eval(), planner.vocab
    keys = ("greedy", "most_likely", "oracle", "min_bayes_risk", "expected")
    errors: dict[str, list[np.ndarray]] = {k: [] for k in keys}
    with torch.inference_mode():
        for s in range(0, len(idx), batch_size):
            batch = data.batch(idx[s : s + batch_size], planner.device)
            target = cmds.normalize(batch["chunks"].numpy())
            _, greedy = answer(model, vocab, batch["images"], batch["text"], batch["proprio"], planner.allowed,
                               batch["latency"])  # fmt: skip
            ids, _, stop = beam_search(model, batch, planner.allowed, beams)
            b = ids.shape[0]
            decoded = vocab.decode(ids.reshape(b * beams, -1)).reshape(b, beams, vocab.commands_per_query, -1)
            if stop is not None:
                decoded[..., TERMINATE] = stop_flags(stop).float()[:, None]
            norm = cmds.normalize(decoded.numpy())
            err = np.abs(norm - target[:, None]).mean((2, 3))  # [B, K]
            spread = np.abs(norm[:, :, None] - norm[:, None]).mean((3, 4)).mean(2)  # [B, K]
            rows = np.arange(b)
            errors["greedy"].append(np.abs(cmds.normalize(greedy.numpy()) - target).mean((1, 2)))
            errors["most_likely"].append(err[:, 0])
            errors["oracle"].append(err.min(1))
            errors["min_bayes_risk"].append(err[rows, spread.argmin(1)])
            expected = expected_commands(vocab, *greedy_distributions(model, batch, planner.allowed))
            if stop is not None:
                expected[..., TERMINATE] = stop_flags(stop).float()
            errors["expected"].append(np.abs(cmds.normalize(expected.numpy()) - target).mean((1, 2)))
    out = {f"{k}_mae": float(np.concatenate(v).mean()) for k, v in errors.items()}
    return {"variant": planner.name, "beams": beams, "frames": len(idx), **out}


def main(argv: list[str] | None = None) -> dict:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--planner", default="quart-online-10", help="a variant name or a planner .pt file")
    parser.add_argument("--data", default="data/quard")
    parser.add_argument("--beams", type=int, default=4)
    parser.add_argument("--frames", type=int, default=512)
    parser.add_argument("--threads", type=int, default=2)
    parser.add_argument("--json", action="store_true")
    args = parser.parse_args(argv)
    if args.beams < 1:
        parser.error("--beams must be >= 1")
    torch.set_num_threads(args.threads)
    out = beam_scores(load_planner(args.planner), args.data, args.beams, args.frames)
    print(json.dumps(out) if args.json else json.dumps(out, indent=1))
    return out


if __name__ == "__main__":
    main()
