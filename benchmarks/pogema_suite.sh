#!/usr/bin/env bash
# The README's "On the POGEMA benchmark" rows: every policy on the puzzles and random sets, written to
# benchmarks/results/pogema/<suite>-<tag>/ (benchmark.json, .md, .csv and the two figures).
# Usage: bash benchmarks/pogema_suite.sh [RUN_DIR ...]   (per-agent training runs to add)
# Plans are cached in ~/.cache/mapf_torchrl/plans, so a second pass plans nothing.
set -euo pipefail
cd "$(dirname "$0")/.."
out=benchmarks/results/pogema
run() {  # suite tag args...
  local suite=$1 tag=$2; shift 2
  python -m mapf_torchrl.benchmark suite="$suite" "$@" workers=2 progress=false hydra.run.dir="$out/$suite-$tag"
}
run puzzles lacam policy=lacam
run puzzles rule policy=rule
run puzzles rule-loop-break policy=rule loop_break=true
run random lacam policy=lacam
run random rule policy=rule
run mazes lacam policy=lacam
run mazes rule policy=rule
run puzzles rule-pibt policy=rule shield=pibt
run random rule-pibt policy=rule shield=pibt
run mazes rule-pibt policy=rule shield=pibt
for dir in "$@"; do  # each run: pure, and through the PIBT shield (a hybrid, its own row)
  tag=$(basename "$dir")
  run puzzles "$tag" policy="$dir"
  run puzzles "$tag-loop-break" policy="$dir" loop_break=true
  for suite in puzzles random mazes; do
    [ "$suite" = puzzles ] || run "$suite" "$tag" policy="$dir"
    run "$suite" "$tag-pibt" policy="$dir" shield=pibt
  done
done
