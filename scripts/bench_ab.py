"""Does a code change move the planners' speed-up? `vla.bench` alternately on two code trees.

    python scripts/bench_ab.py --base 06aba94 --pairs 5 --out runs/bench_ab --json

Runs `python -m vla.bench --json --turn-seeds 0 --data /nonexistent --variants
quart,quart-online-10 --queries Q` (plus `--bench-args`) `--pairs` times in each of two trees,
in A-B-B-A order (pair i runs the base first when i is even, the other one first when it is
odd), so that a drift of the machine during the session hits both alike: the speed-up moves
with the machine's state by more than most code changes move it (BENCHMARKS.md, "The
prefill's few-row products"), and a single run of each is no comparison.

`--base` is a git revision, checked out once as a detached worktree under `--out`; `--other`
is the tree to compare it with (default: this checkout, uncommitted changes included; the base's
worktree stays for the next comparison: `git worktree remove <out>/tree_<commit>` drops it). Every
run's JSON is kept under `--out` (written whole or not at all); a run whose file exists is
not repeated, so an interrupted comparison resumes. Prints, per tree: the speed-ups sorted,
their median, how many reach 25, and the median answer, prefill and per-token milliseconds of
both planners, then pair by pair the other tree's figures minus the base's ("paired": the
median and mean speed-up difference, in how many pairs the other tree's is higher, the median
answer and prefill differences); `--json` prints that summary as JSON.

    python scripts/bench_ab.py --base 8c2aa5a --interleave 60 --out runs/bench_ab --json

`--interleave BLOCKS` compares at a finer grain: one worker process per tree loads both
planners (and tunes their kernels, as `vla.bench` does) and waits; the trees then take turns
block by block (A-B, B-A, ...), each block `--block-queries` answers of quart, then of
quart-online-10, the same seeded queries in both trees. Only one worker computes at a time, so
a drift of the machine within minutes hits both trees alike, where whole benchmark runs a minute
apart see different machines (BENCHMARKS.md, "The ACD decode in fewer ops"). Per tree: the
speed-up of the median answers (10 x quart's / quart-online-10's, `vla.bench`'s
`speedup_vs_quart`) and the median of the per-block ones; paired: block by block the other
tree's per-block speed-up and median answers minus the base's.
"""

from __future__ import annotations

import argparse
import json
import os
import shlex
import subprocess
import sys
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
BENCH = "-m vla.bench --json --turn-seeds 0 --data /nonexistent --variants quart,quart-online-10".split()
TARGET = 25.0  # issue #5: speedup_vs_quart >= 25 for quart-online-10


def run_order(pairs: int) -> list[tuple[int, str]]:
    """(pair, side) in the order they run: A-B, B-A, A-B, ..."""
    order = []
    for i in range(pairs):
        sides = ("base", "other") if i % 2 == 0 else ("other", "base")
        order += [(i, side) for side in sides]
    return order


def base_tree(rev: str, out: Path) -> Path:
    """A detached worktree of `rev` under `out` (made once; a clear error for an unknown revision)."""
    found = subprocess.run(
        ["git", "rev-parse", "--verify", f"{rev}^{{commit}}"], cwd=ROOT, capture_output=True, text=True
    )
    if found.returncode != 0:
        raise SystemExit(f"--base {rev!r} is not a commit of this repository")
    commit = found.stdout.strip()
    tree = out / f"tree_{commit[:10]}"
    if not (tree / "vla" / "bench.py").exists():
        # git's own messages go to stderr: stdout is the --json summary
        subprocess.run(
            ["git", "worktree", "add", "--detach", "-f", str(tree), commit], cwd=ROOT, check=True, stdout=sys.stderr
        )
    return tree


def bench_once(tree: Path, path: Path, queries: int, extra: list[str]) -> dict:
    """One `vla.bench` run in `tree` (imports from it, not from this checkout); kept in `path`."""
    if path.exists():
        return json.loads(path.read_text())
    env = {**os.environ, "PYTHONPATH": str(tree)}
    cmd = [sys.executable, *BENCH, "--queries", str(queries), *extra]
    done = subprocess.run(cmd, cwd=tree, env=env, capture_output=True, text=True)
    if done.returncode != 0:
        raise SystemExit(f"vla.bench failed in {tree}:\n{done.stderr[-2000:]}")
    result = json.loads(done.stdout)
    tmp = path.with_suffix(".tmp")
    tmp.write_text(json.dumps(result, indent=1))
    tmp.replace(path)
    return result


def summarize(runs: list[dict]) -> dict:
    """Per tree: the speed-ups and the medians of the planners' timings over its runs."""
    speedups = sorted(r["quart-online-10"]["speedup_vs_quart"] for r in runs)

    def median(variant: str, key: str) -> float:
        return float(np.median([r[variant][key] for r in runs]))

    out = {
        "runs": len(runs),
        "speedups": speedups,
        "speedup_median": float(np.median(speedups)),
        "runs_at_target": sum(s >= TARGET for s in speedups),
    }
    for variant in ("quart", "quart-online-10"):
        for key in ("latency_ms", "prefill_ms", "per_token_ms"):
            out[f"{variant}_{key}"] = median(variant, key)
    return out


def paired(base: list[dict], other: list[dict]) -> dict:
    """Pair by pair (the two runs of a pair are back to back, so they share the machine's state):
    the other tree's speed-up and answer times minus the base's, their median and mean, and in
    how many pairs the other tree's speed-up is the higher. Per-run noise moves a tree's median by
    more than many changes do (BENCHMARKS.md, "The image summary folded"); the paired
    differences resolve them sooner."""
    if len(base) != len(other):
        raise ValueError(f"paired runs need as many of each tree, got {len(base)} and {len(other)}")

    def differences(variant: str, key: str) -> np.ndarray:
        return np.array([o[variant][key] - b[variant][key] for b, o in zip(base, other, strict=True)])

    speedup = differences("quart-online-10", "speedup_vs_quart")
    out = {
        "pairs": len(base),
        "speedup_difference_median": float(np.median(speedup)),
        "speedup_difference_mean": float(np.mean(speedup)),
        "pairs_other_higher": int((speedup > 0).sum()),
    }
    for variant in ("quart", "quart-online-10"):
        for key in ("latency_ms", "prefill_ms"):
            out[f"{variant}_{key}_difference_median"] = float(np.median(differences(variant, key)))
    return out


WORKER = """
import json, sys, time
import numpy as np, torch
from vla.planner import load_planner
threads, tune = int(sys.argv[1]), sys.argv[2] == "1"
torch.set_num_threads(threads)
planners = {v: load_planner(v) for v in ("quart", "quart-online-10")}
kernels = {v: p.tune_kernels()["kernels"] if tune else None for v, p in planners.items()}
rngs = {v: np.random.default_rng(i) for i, v in enumerate(planners)}
print(json.dumps({"kernels": kernels}), flush=True)
for line in sys.stdin:
    variant, n = line.split()
    planner, rng, times = planners[variant], rngs[variant], []
    size = planner.model.cfg.image_size
    for _ in range(int(n)):
        image = rng.integers(0, 256, (size, size, 3), dtype=np.uint8)
        proprio = rng.normal(size=planner.model.cfg.proprio_dim).astype(np.float32)
        t0 = time.perf_counter()
        planner.act_raw(image, "go to the red ball", proprio)
        times.append(time.perf_counter() - t0)
    print(json.dumps(times), flush=True)
"""
VARIANTS = ("quart", "quart-online-10")


class Worker:
    """A process in `tree` (importing from it) that answers blocks of queries on request."""

    def __init__(self, tree: Path, threads: int, tune: bool) -> None:
        env = {**os.environ, "PYTHONPATH": str(tree)}
        cmd = [sys.executable, "-c", WORKER, str(threads), "1" if tune else "0"]
        self.tree = tree
        self.proc = subprocess.Popen(cmd, cwd=tree, env=env, stdin=subprocess.PIPE, stdout=subprocess.PIPE, text=True)
        self.kernels = self._read()["kernels"]

    def _read(self):
        line = self.proc.stdout.readline()
        if not line:
            raise SystemExit(f"the worker in {self.tree} stopped (exit code {self.proc.wait()})")
        return json.loads(line)

    def block(self, variant: str, queries: int) -> list[float]:
        """`queries` answers of `variant`: their wall times in seconds."""
        self.proc.stdin.write(f"{variant} {queries}\n")
        self.proc.stdin.flush()
        return self._read()

    def close(self) -> None:
        self.proc.stdin.close()
        self.proc.wait()


def block_speedup(times: dict[str, list[float]]) -> float:
    """10 x quart's median answer over quart-online-10's: `vla.bench`'s speedup_vs_quart."""
    return 10 * float(np.median(times["quart"])) / float(np.median(times["quart-online-10"]))


def summarize_blocks(blocks: list[dict[str, list[float]]]) -> dict:
    """One tree's interleaved blocks (after the warm-up): the speed-up of the median answers and
    the per-block speed-ups' median, and each planner's median answer in ms."""
    pooled = {v: [t for b in blocks for t in b[v]] for v in VARIANTS}
    out = {"blocks": len(blocks), "speedup": block_speedup(pooled)}
    out["speedup_block_median"] = float(np.median([block_speedup(b) for b in blocks]))
    for v in VARIANTS:
        out[f"{v}_latency_ms"] = float(np.median(pooled[v])) * 1e3
    return out


def paired_blocks(base: list[dict], other: list[dict]) -> dict:
    """Block by block (the two trees' blocks of one round run back to back): the other tree's
    per-block speed-up and median answers minus the base's."""
    if len(base) != len(other):
        raise ValueError(f"paired blocks need as many of each tree, got {len(base)} and {len(other)}")
    speedup = np.array([block_speedup(o) - block_speedup(b) for b, o in zip(base, other, strict=True)])
    out = {
        "blocks": len(base),
        "speedup_difference_median": float(np.median(speedup)),
        "speedup_difference_mean": float(np.mean(speedup)),
        "blocks_other_higher": int((speedup > 0).sum()),
    }
    for v in VARIANTS:
        diff = [np.median(o[v]) - np.median(b[v]) for b, o in zip(base, other, strict=True)]
        out[f"{v}_latency_ms_difference_median"] = float(np.median(diff)) * 1e3
    return out


def interleave(trees: dict[str, Path], blocks: int, queries: int, threads: int, tune: bool) -> dict:
    """`blocks` rounds (and one warm-up round) of both trees' workers, A-B then B-A, ..."""
    workers = {side: Worker(tree, threads, tune) for side, tree in trees.items()}
    try:
        kept: dict[str, list[dict]] = {side: [] for side in trees}
        for r, side in [(-1, "base"), (-1, "other"), *run_order(blocks)]:
            times = {v: workers[side].block(v, queries) for v in VARIANTS}
            if r >= 0:
                kept[side].append(times)
                print(f"block {r} {side}: speed-up {block_speedup(times):.2f}", file=sys.stderr)
    finally:
        for w in workers.values():
            w.close()
    summary = {
        side: {"tree": str(trees[side]), "kernels": workers[side].kernels, **summarize_blocks(kept[side])}
        for side in trees
    }
    summary["paired"] = paired_blocks(kept["base"], kept["other"])
    return summary


def describe_runs(side: str, s: dict) -> str:
    return (
        f"{side:5s} {s['tree']}\n  speed-ups {', '.join(f'{x:.2f}' for x in s['speedups'])}\n"
        f"  median {s['speedup_median']:.2f}, {s['runs_at_target']} of {s['runs']} at >= {TARGET:g}; "
        f"quart {s['quart_latency_ms']:.1f} ms (prefill {s['quart_prefill_ms']:.2f}, per token "
        f"{s['quart_per_token_ms']:.2f}), quart-online-10 {s['quart-online-10_latency_ms']:.1f} ms "
        f"(prefill {s['quart-online-10_prefill_ms']:.2f}, per token {s['quart-online-10_per_token_ms']:.2f})"
    )


def describe_blocks(side: str, s: dict) -> str:
    return (
        f"{side:5s} {s['tree']}: speed-up {s['speedup']:.2f} (per-block median "
        f"{s['speedup_block_median']:.2f}), quart {s['quart_latency_ms']:.2f} ms, "
        f"quart-online-10 {s['quart-online-10_latency_ms']:.2f} ms"
    )


def paired_line(pairs: dict, unit: str) -> str:
    """The paired summary (`paired` or `paired_blocks`, counted in `unit`) as one line."""
    return (
        f"paired (other - base, {pairs[unit]} {unit}): speed-up {pairs['speedup_difference_median']:+.2f} "
        f"in the median ({pairs['speedup_difference_mean']:+.2f} mean), higher in {pairs[f'{unit}_other_higher']}; "
        f"answers quart {pairs['quart_latency_ms_difference_median']:+.2f} ms, "
        f"quart-online-10 {pairs['quart-online-10_latency_ms_difference_median']:+.2f} ms"
    )


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--base", required=True, help="git revision to compare against")
    ap.add_argument("--other", default=str(ROOT), help="the other code tree (default: this checkout)")
    ap.add_argument("--pairs", type=int, default=4)
    ap.add_argument("--queries", type=int, default=200)
    ap.add_argument("--bench-args", default="", help="more vla.bench arguments, e.g. '--threads 1'")
    ap.add_argument("--out", default="runs/bench_ab")
    ap.add_argument("--interleave", type=int, default=0, metavar="BLOCKS", help="blocks in live workers (above)")
    ap.add_argument("--block-queries", type=int, default=10, help="answers per planner per block (--interleave)")
    ap.add_argument("--threads", type=int, default=2, help="torch threads of the workers (--interleave)")
    ap.add_argument("--no-tune-kernels", action="store_true", help="the workers keep the default kernels")
    ap.add_argument("--json", action="store_true")
    args = ap.parse_args()
    if args.pairs < 1 or args.interleave < 0 or args.block_queries < 1:
        raise SystemExit("--pairs and --block-queries must be >= 1, --interleave >= 0")
    other = Path(args.other).resolve()
    if not (other / "vla" / "bench.py").exists():
        raise SystemExit(f"--other {other} is not a checkout of this project")
    out = Path(args.out).resolve()
    out.mkdir(parents=True, exist_ok=True)
    trees = {"base": base_tree(args.base, out), "other": other}
    if args.interleave:
        summary = interleave(trees, args.interleave, args.block_queries, args.threads, not args.no_tune_kernels)
        tmp = out / "interleave.json.tmp"
        tmp.write_text(json.dumps(summary, indent=1))
        tmp.replace(out / "interleave.json")
        unit, describe = "blocks", describe_blocks
    else:
        extra = shlex.split(args.bench_args)
        runs: dict[str, list[dict]] = {"base": [], "other": []}
        for i, side in run_order(args.pairs):
            result = bench_once(trees[side], out / f"{side}_{i}.json", args.queries, extra)
            runs[side].append(result)
            print(f"pair {i} {side}: speed-up {result['quart-online-10']['speedup_vs_quart']:.2f}", file=sys.stderr)
        summary = {side: {"tree": str(trees[side]), **summarize(rs)} for side, rs in runs.items()}
        summary["paired"] = paired(runs["base"], runs["other"])
        unit, describe = "pairs", describe_runs
    if args.json:
        print(json.dumps(summary, indent=1))
        return
    pairs = summary.pop("paired")
    for side, s in summary.items():
        print(describe(side, s))
    print(paired_line(pairs, unit))


if __name__ == "__main__":
    main()
