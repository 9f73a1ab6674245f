#!/usr/bin/env bash
# Repeat the DDP test's 2-process run (tests/test_vla.py::test_ddp_two_cpu_processes) to
# count hangs, optionally with busy processes loading the CPUs (a hang is a timing race that
# load makes likelier). A run past the limit gets its processes' Python stacks dumped (py-spy
# --native where installed, else faulthandler on SIGABRT) into runs/ddp_repeat/<i>/.
#
#   scripts/ddp_repeat.sh [RUNS=20] [BUSY=2] [LIMIT_S=150]
#
# Last line: "runs N hung H failed F" (the hung ones among the failed). Run from the repository root in the project's venv.
set -uo pipefail
runs=${1:-20} busy=${2:-2} limit=${3:-150}
out=runs/ddp_repeat
mkdir -p "$out"
export PYTHONFAULTHANDLER=1 OMP_NUM_THREADS=1
python -c "from pathlib import Path; from tests.test_vla import make_fake_dataset; \
p = Path('$out/data'); p.exists() or make_fake_dataset(p)"

hogs=()
for _ in $(seq 1 "$busy"); do python -c "while True: pass" & hogs+=($!); done
trap 'kill "${hogs[@]}" 2>/dev/null' EXIT

hung=0 failed=0
for i in $(seq 1 "$runs"); do
  d="$out/$i" && rm -rf "$d" && mkdir -p "$d"
  start=$(date +%s)
  python -m torch.distributed.run --standalone --nproc_per_node 2 -m vla.train --config configs/vla_quick.yaml \
    "train.data=$out/data" "train.log_root=$d" train.steps=4 train.eval_every=2 train.fit_to_budget=true \
    >"$d/out" 2>"$d/err" &
  agent=$!
  while kill -0 "$agent" 2>/dev/null && [ $(($(date +%s) - start)) -lt "$limit" ]; do sleep 1; done
  if kill -0 "$agent" 2>/dev/null; then
    hung=$((hung + 1))
    for p in $(pgrep -f "vla.train --config configs/vla_quick.yaml train.data=$out/data train.log_root=$d "); do
      command -v py-spy >/dev/null && py-spy dump --native --pid "$p" >>"$d/stacks" 2>&1
      kill -ABRT "$p" 2>/dev/null
    done
    sleep 3
    pkill -9 -f "train.log_root=$d " 2>/dev/null
  fi
  wait "$agent"
  rc=$?
  [ "$rc" -ne 0 ] && failed=$((failed + 1))
  echo "run $i: exit $rc after $(($(date +%s) - start)) s"
done
echo "runs $runs hung $hung failed $failed"
