#!/usr/bin/env bash
# The README's "On the POGEMA benchmark" rows: every policy on the puzzles and random sets, written to
# benchmarks/results/pogema/<suite>-<tag>/ (benchmark.json, .md, .csv and the two figures).
# Usage: bash benchmarks/pogema_suite.sh [RUN_DIR]   (RUN_DIR: a per-agent training run to add)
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
if [ $# -ge 1 ]; then
  run puzzles "$(basename "$1")" policy="$1"
  run puzzles "$(basename "$1")-loop-break" policy="$1" loop_break=true
  run random "$(basename "$1")" policy="$1"
  run mazes "$(basename "$1")" policy="$1"
fi
