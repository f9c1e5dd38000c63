#!/usr/bin/env bash
# The README's "On the POGEMA benchmark" rows: every policy on the puzzles and random sets, written to
# benchmarks/results/pogema/<suite>-<tag>/ (benchmark.json, .md, .csv and the two figures).
# Usage: bash benchmarks/pogema_suite.sh [RUN_DIR ...]   (per-agent training runs to add)
#        bash benchmarks/pogema_suite.sh --joint RUN_DIR ... (joint dqn runs: the puzzles at each one's agent count)
# Plans are cached in ~/.cache/mapf_torchrl/plans, so a second pass plans nothing.
set -euo pipefail
cd "$(dirname "$0")/.."
out=benchmarks/results/pogema
run() {  # suite tag args...
  local suite=$1 tag=$2; shift 2
  python -m mapf_torchrl.benchmark suite="$suite" "$@" workers=2 progress=false hydra.run.dir="$out/$suite-$tag"
}
if [ "${1:-}" = "--joint" ]; then  # one network per agent count: pure, and with loop_break (no per-agent shield)
  shift
  for dir in "$@"; do
    tag=$(basename "$dir")
    n=$(python -c "import sys, yaml; print(yaml.safe_load(open(sys.argv[1]))['env']['num_agents'])" "$dir/config.yaml")
    run puzzles "$tag" policy="$dir" agents="[$n]"
    run puzzles "$tag-loop-break" policy="$dir" agents="[$n]" loop_break=true
  done
  exit 0
fi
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
