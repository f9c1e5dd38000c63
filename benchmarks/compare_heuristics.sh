#!/usr/bin/env bash
# The seed's central experiment: does heuristic shaping speed learning?
# Trains every heuristic on the seed instance with 5 seeds, then writes the compare table.
#   bash benchmarks/compare_heuristics.sh seed_2        # or seed_3; extra overrides may follow
# Add hydra/launcher=joblib_local threads=1 to run two jobs at a time, one torch thread each
# (timings then share the cores).
set -euo pipefail
env=${1:-seed_2}; shift || true
# an env option with a recipe trains with it (conf/experiment/<env>.yaml)
opt=$(python -c "from mapf_torchrl.cli import training_option; print(training_option('$env'))")
out=benchmarks/results/heuristics_${env}
# seed first: Hydra varies the last parameter fastest, so an interrupted sweep still covers every heuristic.
python -m mapf_torchrl.train --multirun "$opt" seed=0,1,2,3,4 heuristic=none,manhattan,inverse,bfs,potential \
  progress=false gif=false hydra.sweep.dir="$out" "$@"
python -m mapf_torchrl.compare "$out"
