# @package _global_
# One per-agent network for any map and any n (issue 14): local views (observation=fov), attention over
# neighbours (model=comm), trained by iql on env=random_mixed (sizes 8..24, densities 0..0.3, 8 agents), then
# played without retraining on random 10x10 with 2..8 agents and on the POGEMA sets.
# `model.comm_rounds=0` is the no-communication ablation; algo=vdn / qmix swap the learner.
defaults:
  - override /algo: iql
  - override /env: random_mixed
  - override /observation: fov
  - override /model: comm
env:
  num_envs: 64
frames_per_batch: 1024
updates_per_batch: 8
replay:
  batch_size: 256
target_update:
  interval: 100
exploration:
  annealing_frames: 100000
total_frames: 3000000
time_limit_s: 1800
eval_interval: 65536
eval_episodes: 128
cbs_time_limit: 2.0
reference_fallback: LaCAM
stop_success_rate: 0.99
stop_soc_ratio: 1.03
