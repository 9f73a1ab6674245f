#!/usr/bin/env bash
# Full reproduction: collect -> train ACD -> train every planner -> evaluate everything.
#
#   bash scripts/reproduce.sh            # keeps the shipped walker
#   WALKER=1 bash scripts/reproduce.sh   # also retrains the walker first (~80 min)
#
# Times are estimates for the 2-core CPU machine of BENCHMARKS.md, from its per-step and
# per-episode figures: about 7 h in all without the walker (evaluation is half of it:
# learned planners take 3-7 s per episode under fuyu-8b, and 12-30 s without latency,
# where they are re-queried at every 50 Hz step). Measured on a quicker 2-core CPU (an Intel Xeon with
# AMX, 2026-12-20; BENCHMARKS.md, "Both planners on their whole recipes" and "quart on its whole recipe"):
# the quart-online-10 (then 13000 steps; 18000 since 2026-12-22: 38 min there) and quart trainings 27 and 40 min,
# their 900 fuyu-8b episodes each 9.4 and 8.4 min,
# the two collections 5 and 15 min. Every training step checkpoints and resumes: rerun a step with `--resume`
# after an interruption. Trained artefacts are exported over the shipped ones in
# locomotion/assets, acd/assets and vla/assets; `git checkout -- '*/assets'` restores them.
set -euo pipefail
cd "$(dirname "$0")/.."
EPISODES=${EPISODES:-50}            # per task and split, with the fuyu-8b profile
NONE_EPISODES=${NONE_EPISODES:-10}  # per task and split, without latency

if [[ "${WALKER:-0}" == "1" ]]; then
  python -m locomotion.train --config configs/walker.yaml --export locomotion/assets/walker.pt   # ~80 min
fi

# expert demonstrations: 6 tasks x 100 seeds, seen split (~5 min)
python -m tasks.collect --out data/quard --tasks all --splits seen --episodes 100 --workers 2 --json
# DART-style recovery data (expert + correlated velocity noise, clean labels), used by every
# planner config (train.extra_data) and the experiment presets (~12 min)
python -m tasks.collect --out data/quard_dart --tasks all --splits seen --episodes 300 --noise 0.8 --seed-base 1000 --workers 2 --json

# ACD tokenizers (~6 + 6 + 40 min)
for n in 1 5 10; do
  python -m acd.train --config "configs/acd_chunk${n}.yaml"
done
python -m acd.bench --json

# planners on one backbone, one recipe, both datasets (2500 steps of first-turn pre-training, then
# under bf16 autocast within the 45-min budget: quart 11000 steps, ~40 min; quart-online-10 18000 steps, 38 min,
# on an Intel Xeon with AMX, thirty-eighth and thirty-ninth sessions; in fp32 on an AMD EPYC the budget stopped
# quart-online-10 at steps 10015-13308, fortieth to forty-fourth: the shipped file is the forty-fourth's, stopped
# at 12667, step 12000; quart-online-5 and -1 18000 steps each, stopped there at 15145 and 15387, forty-fifth)
for v in quart quart-online-1 quart-online-5 quart-online-10; do
  python -m vla.train --config "configs/vla_${v}.yaml"
done
python -m vla.bench --json

# closed-loop evaluation with the fuyu-8b latency profile (~2.5 h), the latency-free upper
# bound (~1 h) and the latency sweeps (~15 min)
for p in expert quart quart-online-1 quart-online-5 quart-online-10; do
  python -m tasks.evaluate --planner "$p" --split all --episodes "$EPISODES" --latency fuyu-8b --json
done
python -m tasks.evaluate --planner quart,quart-online-10 --split all --episodes "$NONE_EPISODES" --latency none --json
for t in crawl go_avoid; do
  python -m tasks.sweep --planners quart,quart-online-10 --scales 0,0.5,1,2 --tasks "$t" --episodes 10 --out "results/sweep_$t" --json
done
echo "results in results/ (JSON, Markdown, TensorBoard under results/tb, latency_sweep.png)"
