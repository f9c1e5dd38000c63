#!/usr/bin/env bash
# Centralized joint DQN vs per-agent IQL / VDN / QMIX side by side on one env option.
#   bash benchmarks/compare_algos.sh seed_2                 # seeds 0,1,2 (SEEDS=0,1,2,3,4 for more)
#   bash benchmarks/compare_algos.sh seed_3 total_frames=400000 stop_soc_ratio=1.10
#   bash benchmarks/compare_algos.sh random_10x10 env.num_agents=3 time_limit_s=900
# Extra overrides apply to every run; add hydra/launcher=joblib_local threads=1 to run two jobs at a
# time, one torch thread each.
set -euo pipefail
env=${1:-seed_2}; shift || true
# an env option with a recipe trains with it (conf/experiment/<env>.yaml)
opt=$(python -c "from mapf_torchrl.cli import training_option; print(training_option('$env'))")
tag=$(printf '%s' "$*" | tr -c 'A-Za-z0-9._-' '_')
out=benchmarks/results/algos_${env}${tag:+_$tag}
python -m mapf_torchrl.train --multirun "$opt" seed="${SEEDS:-0,1,2}" algo=dqn,iql,vdn,qmix \
  progress=false gif=false hydra.sweep.dir="$out" "$@"
python -m mapf_torchrl.compare "$out"
