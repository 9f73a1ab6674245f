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


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--base", required=True, help="git revision to compare against")
    ap.add_argument("--other", default=str(ROOT), help="the other code tree (default: this checkout)")
    ap.add_argument("--pairs", type=int, default=4)
    ap.add_argument("--queries", type=int, default=200)
    ap.add_argument("--bench-args", default="", help="more vla.bench arguments, e.g. '--threads 1'")
    ap.add_argument("--out", default="runs/bench_ab")
    ap.add_argument("--json", action="store_true")
    args = ap.parse_args()
    if args.pairs < 1:
        raise SystemExit("--pairs must be >= 1")
    other = Path(args.other).resolve()
    if not (other / "vla" / "bench.py").exists():
        raise SystemExit(f"--other {other} is not a checkout of this project")
    out = Path(args.out).resolve()
    out.mkdir(parents=True, exist_ok=True)
    trees = {"base": base_tree(args.base, out), "other": other}
    extra = shlex.split(args.bench_args)
    runs: dict[str, list[dict]] = {"base": [], "other": []}
    for i, side in run_order(args.pairs):
        result = bench_once(trees[side], out / f"{side}_{i}.json", args.queries, extra)
        runs[side].append(result)
        print(f"pair {i} {side}: speed-up {result['quart-online-10']['speedup_vs_quart']:.2f}", file=sys.stderr)
    summary = {side: {"tree": str(trees[side]), **summarize(rs)} for side, rs in runs.items()}
    summary["paired"] = paired(runs["base"], runs["other"])
    if args.json:
        print(json.dumps(summary, indent=1))
        return
    pairs = summary.pop("paired")
    for side, s in summary.items():
        print(
            f"{side:5s} {s['tree']}\n  speed-ups {', '.join(f'{x:.2f}' for x in s['speedups'])}\n"
            f"  median {s['speedup_median']:.2f}, {s['runs_at_target']} of {s['runs']} at >= {TARGET:g}; "
            f"quart {s['quart_latency_ms']:.1f} ms (prefill {s['quart_prefill_ms']:.2f}, per token "
            f"{s['quart_per_token_ms']:.2f}), quart-online-10 {s['quart-online-10_latency_ms']:.1f} ms "
            f"(prefill {s['quart-online-10_prefill_ms']:.2f}, per token {s['quart-online-10_per_token_ms']:.2f})"
        )
    print(
        f"paired (other - base, {pairs['pairs']} pairs): speed-up {pairs['speedup_difference_median']:+.2f} "
        f"in the median ({pairs['speedup_difference_mean']:+.2f} mean), higher in {pairs['pairs_other_higher']}; "
        f"answers quart {pairs['quart_latency_ms_difference_median']:+.2f} ms, "
        f"quart-online-10 {pairs['quart-online-10_latency_ms_difference_median']:+.2f} ms"
    )


if __name__ == "__main__":
    main()
